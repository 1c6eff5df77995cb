"""The exponent maps (maps/exponents.py) and the rigid limit's plateau condition, against the solver.

Derived (docs/laws-gallery.md): on a rigid wall a plateau exists exactly when ``m > n``; for ``n > m`` the
flow grows like ``P^(1 - m/n)``, for ``n = m`` like ``(4 pi Phi / (9 (1 - Phi)^2)) ln P``. Checked here against
``beadflow.solve(..., wall="rigid")`` at large P, and the plateau against scipy's adaptive quadrature.
"""
import numpy as np
import pytest
from scipy.integrate import quad

import beadflow
from beadflow.errors import OptionError
from beadflow.maps.exponents import (compute_exponent_map, log_slope_coefficient, permeability_exponent,
                                     plateau_exists, rigid_growth)

PHI = 0.3
#: (n, permeability law, small-porosity m): both classes and the boundary, with Kozeny-Carman and k = phi^m.
CASES = [(0.5, None, 3.0), (1.0, None, 3.0), (2.0, None, 3.0), (2.7, None, 3.0), (3.0, None, 3.0),
         (3.5, None, 3.0), (4.5, None, 3.0), (1.5, "power:m=2", 2.0), (2.0, "power:m=2", 2.0),
         (2.0, "power:m=1", 1.0), (1.0, "power:m=4", 4.0)]


def rigid_Q(P, n, perm):
    kw = {} if perm is None else {"permeability_law": perm}
    return np.asarray(beadflow.solve(np.asarray(P, dtype=float), wall="rigid", Phi=PHI, elastic_law=f"power:n={n:g}",
                                     **kw).Q, dtype=float)


def plateau_by_quadrature(n, perm):
    """``W(Phi) - W(0) = int_0^Phi pi lam sigma'``, the law written out here."""
    m = None if perm is None else float(perm.split("=")[1])

    def a(phi):
        k = phi**3 / (1 - phi) ** 2 if m is None else phi**m
        dsig = (-n * 4 / 9 * phi ** (-n - 1) * (phi - PHI) + 4 / 9 * phi**-n) / (1 - PHI)
        return np.pi * k * (1 - phi) / (1 - PHI) * dsig

    return quad(a, 0.0, PHI, epsabs=0, epsrel=1e-11, limit=400)[0]


@pytest.mark.parametrize("n,perm,m", CASES)
def test_the_rigid_flow_plateaus_exactly_when_m_exceeds_n(n, perm, m):
    assert permeability_exponent(perm) == m
    # pressures that compact the outlet to porosities 1e-5, 1e-6, 1e-7 (varphi ~ (4 Phi / (9 (1 - Phi) P))^(1/n))
    P = 4 * PHI / (9 * (1 - PHI)) * np.array([1e-5, 1e-6, 1e-7]) ** -n
    Q = rigid_Q(P, n, perm)
    assert np.all(np.isfinite(Q)) and np.all(np.diff(Q) >= 0)
    slope = np.diff(np.log(Q)) / np.diff(np.log(P))
    if plateau_exists(n, m):
        # the flow stops growing and reaches Hewitt's plateau W(Phi), as quadrature gives it
        assert slope[-1] < 0.02
        assert Q[-1] == pytest.approx(plateau_by_quadrature(n, perm), rel=2e-2)
        assert rigid_growth(n, m) == 0.0
    elif n > m:
        gamma = rigid_growth(n, m)
        assert gamma == pytest.approx(1 - m / n)
        assert slope[-1] == pytest.approx(gamma, rel=2e-2, abs=2e-3)
    else:  # n = m: logarithmic growth at the rate 4 pi Phi / (9 (1 - Phi)^2) per unit of ln P
        assert (Q[-1] - Q[-2]) / np.log(P[-1] / P[-2]) == pytest.approx(log_slope_coefficient(PHI), rel=1e-2)
        assert slope[-1] < 0.5


def test_the_boundary_is_n_equals_m():
    n = np.array([1.0, 2.999, 3.0, 3.001, 4.0])
    np.testing.assert_array_equal(plateau_exists(n, 3.0), [True, True, False, False, False])
    np.testing.assert_allclose(rigid_growth(n, 3.0), [0, 0, 0, 1 - 3 / 3.001, 0.25])


def test_an_n_S_map_near_the_rigid_limit_shows_both_classes(tmp_path):
    """At large S (almost rigid) and P = 1e3: the paper's n = 1 plateaus, n = 4 (type-1) does not."""
    m = compute_exponent_map("n-S", P=1e3, resolution=(2, 2), n_range=(1.0, 4.0), S_range=(1e7, 1e8),
                             executor="serial")
    cols = m.columns()
    assert list(cols["n"]) == [1.0, 1.0, 4.0, 4.0] and set(cols["m"]) == {3.0}
    assert list(cols["type"]) == ["type-2", "type-2", "type-1", "type-1"]
    reg = m.regime
    assert list(reg[0]) == ["plateau", "plateau"]
    assert "plateau" not in set(reg[1]) and set(m.status.ravel()) == {"ok"}
    # a point is what a direct solve with that law gives
    r = beadflow.solve(1e3, S=m.S[1], T=1e-4, Phi=0.05, elastic_law="power:n=4", rtol=1e-6)
    assert m.result.Q[1, 1] == pytest.approx(r.Q, rel=1e-5) and m.regime[1, 1] == r.regime
    assert m.settings["plane"] == "n-S" and m.settings["resolution"] == [2, 2]


def test_an_n_m_map_has_m_on_its_columns():
    m = compute_exponent_map("n-m", P=1e3, S=1e8, resolution=(2, 2), n_range=(1.0, 3.0), m_range=(2.0, 4.0))
    cols = m.columns()
    assert list(cols["m"]) == [2.0, 4.0, 2.0, 4.0]
    assert list(cols["type"]) == ["type-2", "type-2", "type-1", "type-2"]
    assert m.regime[0, 1] == "plateau" and m.regime[1, 0] != "plateau"


@pytest.mark.parametrize("kw,match", [
    (dict(plane="n-P"), "allowed: n-S, n-m"),
    (dict(plane="n-S", S=10.0), "horizontal axis of the n-S plane"),
    (dict(plane="n-m", permeability_law="kozeny-carman"), "sets k = phi"),
    (dict(plane="n-S", resolution=1), "integers >= 2"),
    (dict(plane="n-S", n_range=(2.0, 1.0)), "0 < low < high"),
    (dict(plane="n-S", P=-1.0), "P=-1.0"),
])
def test_bad_arguments_are_one_line(kw, match):
    with pytest.raises(OptionError, match=match):
        compute_exponent_map(**kw)


@pytest.fixture(scope="module")
def small():
    return compute_exponent_map("n-S", P=1e3, resolution=(2, 2), n_range=(1.0, 4.0), S_range=(1e7, 1e8),
                                executor="serial")


def test_the_drawing_has_the_rigid_boundary_and_the_classes(small):
    from beadflow.maps.plot_exponents import plot_exponent_map

    fig = plot_exponent_map(small)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"
    lines = [ln for ln in ax.get_lines() if np.allclose(ln.get_ydata(), 3.0)]
    assert len(lines) == 1  # the horizontal n = m = 3 of Kozeny-Carman
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("rigid limit" in t for t in labels) and any("plateau" in t for t in labels)
    lo, hi = ax.get_ylim()
    assert lo < 1.0 and hi > 4.0


def test_the_cli_writes_an_n_S_map(tmp_path):
    from click.testing import CliRunner

    from beadflow.cli import app
    from beadflow.maps import read_table

    res = CliRunner().invoke(app, ["map", "--plane", "n-S", "--P", "1000", "--out", str(tmp_path), "--resolution", "2",
                                   "--n-range", "1,4", "--S-range", "1e7,1e8", "--executor", "serial"])
    assert res.exit_code == 0, res.output
    df, settings = read_table(tmp_path / "map.csv")
    assert list(df["n"]) == [1.0, 1.0, 4.0, 4.0] and list(df["type"]) == ["type-2", "type-2", "type-1", "type-1"]
    assert settings["plane"] == "n-S" and settings["P"] == 1000.0
    assert (tmp_path / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = CliRunner().invoke(app, ["map", "--plane", "n-S", "--out", str(tmp_path / "b"), "--transects", "1"])
    assert bad.exit_code == 2 and "--range, --transects" in bad.stderr
