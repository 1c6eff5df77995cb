"""The regime map: the paper's qualitative structure, class labels against direct solves, and the Darcy
and plateau boundaries located by bisection with direct solves to within one grid cell."""
import numpy as np
import pytest

import beadflow
from beadflow.errors import InputError, OptionError
from beadflow.model.asymptotics import DARCY_TOL, PLATEAU_TOL
from beadflow.maps.regime import CLASS_COLORS
from beadflow.maps import (COLUMNS, Mark, check_plane, compute_map, plot_map, read_table,
                           scene_mark, write_map)

from tests.conftest import DATA_RAW

# Half a decade per cell over the paper's ranges; one chunk (a map this small is dominated by the
# fixed cost of a chunk's hard points).
GRID = dict(resolution=(23, 19), executor="serial", workers=1)


@pytest.fixture(scope="module")
def ps():
    return compute_map("P-S", L=0.0, T=1e-4, Phi=0.05, transects=(1e4,), **GRID)


@pytest.fixture(scope="module")
def ls():
    return compute_map("L-S", P=0.0, T=1e-4, Phi=0.05, **GRID)


def cls_at(m, load, S):
    i = int(np.argmin(np.abs(np.log(m.load / load))))
    j = m.column(S)
    return m.classes()[i, j], m.load[i], m.S[j]


def test_axes_shape_and_settings(ps):
    assert ps.shape == (23, 19) and ps.result.shape == (23, 19)
    assert ps.load[0] == pytest.approx(1e-5) and ps.load[-1] == pytest.approx(1e6)
    assert ps.S[0] == pytest.approx(1e-2) and ps.S[-1] == pytest.approx(1e7)
    assert np.all(np.diff(np.log10(ps.load)) == pytest.approx(0.5))
    assert np.all(np.asarray(ps.result.L) == 0) and np.all(np.asarray(ps.result.P)[:, 0] == ps.load)
    assert ps.settings["plane"] == "P-S" and ps.settings["T"] == 1e-4 and ps.settings["Phi"] == 0.05
    assert sum(ps.settings["counts"].values()) == 23 * 19


def test_darcy_band_at_low_P(ps, ls):
    for m in (ps, ls):
        low = m.load <= 1e-4
        assert np.all(m.regime[low] == "darcy")
        # and above the band nothing is Darcy once the load is large (P >= 1) for stiff walls
        assert not np.any(m.regime[np.ix_(m.load >= 1.0, m.S >= 3.0)] == "darcy")


def test_super_darcy_only_for_soft_walls(ps):
    i, j = np.nonzero(ps.regime == "super-darcy")
    assert i.size > 10
    assert ps.S[j].max() < 2.0  # paper: S below about 1
    assert ps.S[j].min() == ps.S[0]  # present down to the softest wall


def test_plateau_wedge_for_stiff_walls(ps):
    count = np.sum(ps.regime == "plateau", axis=0)
    # a genuine plateau (over a decade of P or more) only for S >= 1e3 ...
    assert np.all(count[ps.S < 300] <= 1)
    assert np.all(count[ps.S >= 1e4] >= 2)
    # ... widening with S: the breakthrough P grows like S Phi
    stiff = ps.S >= 1e3
    assert np.all(np.diff(count[stiff]) >= 0) and count[-1] >= count[ps.column(1e4)] + 5


def test_no_super_darcy_for_gravity_alone(ls):
    assert not np.any(ls.regime == "super-darcy")
    assert np.any(ls.regime == "plateau") and np.any(ls.regime == "sub-darcy")
    assert ls.settings["plane"] == "L-S" and np.all(np.asarray(ls.result.P) == 0)


@pytest.mark.parametrize("P,S,expected", [
    (1e-5, 1e3, "darcy"), (1e-2, 0.1, "super-darcy"), (0.1, 100.0, "sub-darcy"), (100.0, 1e6, "plateau"),
    (1e5, 1.0, "no-steady-state"),
])
def test_labels_well_inside_each_region_match_direct_solves(ps, P, S, expected):
    label, P_grid, S_grid = cls_at(ps, P, S)
    assert label == expected
    r = beadflow.solve(P_grid, S=S_grid, T=1e-4, Phi=0.05, errors="flag")
    assert (r.regime if r.status == "ok" else r.status) == expected


def bisect(f, lo, hi, n=40):
    """Root of f (sign change between lo and hi), bisected in log."""
    f_lo = f(lo)
    assert np.sign(f_lo) != np.sign(f(hi))
    for _ in range(n):
        mid = np.sqrt(lo * hi)
        if np.sign(f(mid)) == np.sign(f_lo):
            lo = mid
        else:
            hi = mid
    return np.sqrt(lo * hi)


def direct(S):
    return lambda P: beadflow.solve(P, S=S, T=1e-4, Phi=0.05)


@pytest.mark.parametrize("S", [10.0, 1e2, 1e5])
def test_darcy_boundary_within_one_cell_of_direct_bisection(ps, S):
    j = ps.column(S)
    solve = direct(ps.S[j])
    P_star = bisect(lambda P: (r := solve(P)).Q / r.Q_darcy - 1.0 + DARCY_TOL, 1e-6, 1.0)
    col = ps.regime[:, j]
    last = int(np.argmax(col != "darcy")) - 1  # last row of the band
    assert last >= 0 and np.all(col[: last + 1] == "darcy")
    assert ps.load[last] <= P_star <= ps.load[last + 1]


@pytest.mark.parametrize("S,P_mid", [(1e4, 10.0), (1e6, 100.0)])
def test_plateau_boundaries_within_one_cell_of_direct_bisection(ps, S, P_mid):
    j = ps.column(S)
    solve = direct(ps.S[j])
    rel = lambda P: (r := solve(P)).Q / r.Q_plateau - 1.0
    assert abs(rel(P_mid)) < PLATEAU_TOL
    P_in = bisect(lambda P: rel(P) + PLATEAU_TOL, 1e-2, P_mid)  # rising Q reaches the plateau band
    P_out = bisect(lambda P: rel(P) - PLATEAU_TOL, P_mid, 0.3 * ps.S[j])  # and leaves it (breakthrough)
    rows = np.flatnonzero(ps.regime[:, j] == "plateau")
    assert np.all(np.diff(rows) == 1)  # one contiguous run
    first, last = rows[0], rows[-1]
    assert ps.load[first - 1] < P_in <= ps.load[first]
    assert ps.load[last] <= P_out < ps.load[last + 1]


def test_overlays_fields_make_sense(ps):
    r = ps.result
    ok = ps.status == "ok"
    # globally compacted on the south-east side (stiff wall, low P), dilated where super-Darcy
    assert np.all(np.asarray(r.compacted)[np.ix_(ps.load <= 1e-3, ps.S >= 1e3)])
    assert not np.any(np.asarray(r.compacted)[ps.regime == "super-darcy"])
    # max strain rises with P along a stiff column
    j = ps.column(1e4)
    strain = np.asarray(r.max_strain)[ok[:, j], j]
    assert np.all(np.diff(strain) > 0) and strain[0] < 1e-3 and strain[-1] > 0.2
    # the contact condition fails for the softest walls only
    lost = ~np.asarray(r.contact_ok) & ok
    assert np.any(lost) and ps.S[np.nonzero(lost)[1]].max() < 0.5


def test_transects_are_solved_at_exactly_their_S(ps):
    t = ps.transects
    assert np.asarray(t.Q).shape == (23, 1) and np.all(np.asarray(t.S) == 1e4)
    i = 10
    d = beadflow.solve(ps.load[i], S=1e4, T=1e-4, Phi=0.05)
    assert float(np.asarray(t.Q)[i, 0]) == pytest.approx(d.Q, rel=1e-5)


def test_cells_next_to_the_edge_at_small_S_solve_as_alone():
    """The example report's map (T = 1.6e-7): cells at 0.77-0.83 of the edge at small S, and cells that need
    512 Chebyshev nodes, converge on the map as they do alone (once ``not-converged``: the edge as a
    ``P_edge`` hint sent them to Kirchhoff, and the cap was 256)."""
    g = dict(L=0.035602993799632034, T=1.620286901965736e-07, Phi=0.14998267907309687)
    m = compute_map("P-S", **g, resolution=(2, 3), load_range=(0.45815977, 0.70381356), S_range=(1e-2, 1.66e-1),
                    executor="serial")
    assert np.all(m.status == "ok"), m.status
    alone = beadflow.solve(m.load[:, None], S=m.S[None, :], **g, rtol=1e-6)
    assert np.allclose(np.asarray(m.result.Q), np.asarray(alone.Q), rtol=1e-5, atol=0)


def test_files_round_trip(ps, tmp_path):
    paths = write_map(ps, tmp_path, marks=[Mark(S=1e4, load=890.0, label="a star")])
    for kind in ("png", "svg", "csv", "json"):
        assert paths[kind].exists() and paths[kind].stat().st_size > 500
    df, settings = read_table(paths["csv"])
    assert list(df.columns) == list(COLUMNS) and len(df) == 23 * 19
    assert set(df.regime) <= {"darcy", "sub-darcy", "plateau", "super-darcy", "none"}
    assert settings["plane"] == "P-S" and settings["resolution"] == [23, 19] and settings["T"] == 1e-4
    # load-major rows, values as computed
    assert np.allclose(df.P.to_numpy().reshape(23, 19)[:, 0], ps.load, rtol=1e-11)
    Q = df.Q.to_numpy().reshape(23, 19)
    ok = ps.status == "ok"
    assert np.allclose(Q[ok], np.asarray(ps.result.Q)[ok], rtol=1e-11)
    assert np.all(np.isnan(Q[~ok])) and np.all(df.regime.to_numpy().reshape(23, 19)[~ok] == "none")
    assert (df.status == "no-steady-state").sum() == ps.counts()["no-steady-state"]


def test_plot_draws_each_class_with_its_colour(ps, ls):
    from matplotlib.colors import to_hex

    fig = plot_map(ps, inset_map=ls, marks=[Mark(S=1e4, load=890.0, label="a star")])
    mesh = fig.axes[0].collections[0]
    codes = np.asarray(mesh.get_array()).reshape(ps.shape)
    faces = [to_hex(c) for c in mesh.cmap(mesh.norm(codes[ps.regime == "darcy"]))]
    assert set(faces) == {CLASS_COLORS["darcy"]}
    faces = [to_hex(c) for c in mesh.cmap(mesh.norm(codes[ps.classes() == "no-steady-state"]))]
    assert set(faces) == {CLASS_COLORS["no-steady-state"]}
    labels = {t.get_text() for t in fig.legends[0].get_texts()}
    assert {"super-Darcy", "no steady state", "max strain > 20%", "contact fails", "a star",
            "transect S = 10000"} <= labels
    assert len(fig.axes[0].child_axes) == 2  # the transect inset and the (L, S) inset


def test_a_map_is_drawn_and_laid_out_without_mathtext(ps, ls, monkeypatch):
    """Every text of a map (labels, legend, ticks, the insets') is plain text: mathtext, parsed by pyparsing at
    every drawing, would cost more than the map; and the margins layout keeps the legend below the axes."""
    import matplotlib.mathtext

    from beadflow import plotting

    def refuse(self, s, *a, **k):
        raise AssertionError(f"mathtext parsed: {s!r}")

    monkeypatch.setattr(matplotlib.mathtext.MathTextParser, "parse", refuse)
    fig = plot_map(ps, inset_map=ls, marks=[Mark(S=1e4, load=890.0, label="a star")])
    assert plotting.figure_bytes(fig, "png", dpi=60)[:4] == b"\x89PNG"
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()
    legend, ax = fig.legends[0].get_window_extent(r), fig.axes[0]
    labels = [t.get_window_extent(r) for t in ax.get_xticklabels() + [ax.xaxis.label] if t.get_text()]
    assert fig.bbox.y0 <= legend.y0 and legend.y1 < min(b.y0 for b in labels)


def test_plane_and_option_errors():
    with pytest.raises(OptionError, match="allowed: P-S, L-S"):
        check_plane("S-P")
    with pytest.raises(OptionError, match="vertical axis of the P-S plane"):
        check_plane("P-S", P=1.0)
    with pytest.raises(OptionError, match="vertical axis of the L-S plane"):
        check_plane("L-S", L=1.0)
    assert check_plane("L-S", P=2.0) == {"P": 2.0} and check_plane("P-S") == {"L": 0.0}
    with pytest.raises(OptionError, match="need an integer >= 2"):
        compute_map(resolution=1)
    with pytest.raises(OptionError, match="need 0 < low < high"):
        compute_map(resolution=3, S_range=(1.0, 0.1))


def test_scene_mark_of_the_flexible_example():
    mark = scene_mark(DATA_RAW / "example" / "silicone-sleeve", 2.5e4)
    P = np.asarray(mark.load)
    assert P.size == 18 and np.allclose(mark.S, 8.4, rtol=1e-9)
    assert 0.1 < P.min() < 0.2 and 1.5 < P.max() < 1.8 and np.all(np.diff(P) > 0)
    gravity = scene_mark(DATA_RAW / "example" / "silicone-sleeve", 2.5e4, plane="L-S")
    assert gravity.load == pytest.approx(0.0356, rel=1e-2)
    with pytest.raises(InputError, match="no \\[wall\\] table"):
        scene_mark(DATA_RAW / "example" / "rigid-syringe", 2.5e4)


def test_parquet_only_with_pyarrow(ps, tmp_path):
    from beadflow.maps import write_parquet

    path = write_parquet(ps, tmp_path / "map.parquet")
    try:
        import pyarrow.parquet as pq
    except ImportError:
        assert path is None and not (tmp_path / "map.parquet").exists()
        return
    table = pq.read_table(path)
    assert table.num_rows == 23 * 19 and b"beadflow" in table.schema.metadata
