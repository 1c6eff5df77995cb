"""Flow-rate families: truncation at the strain limit, direct solves, and the paper's claims about them
(plateau on Hewitt's value, P/S collapse, Q(P) against Q(L/2), weak T dependence, soft walls)."""
import numpy as np
import pytest

import beadflow
from beadflow import maps as curves
from beadflow import maps as gallery

P = np.logspace(-3, 6, 37)


@pytest.fixture(scope="module")
def flow():
    return curves.compute_flow_rates(S=(1e4, 1e5, 1e6, 1e7), P=P, executor="serial")


@pytest.fixture(scope="module")
def soft():
    return curves.compute_soft_wall(S=(0.2, 1.0, 5.0), n=30, executor="serial")


def on(df, S):
    d = df[(df.S == S) & df.shown]
    assert len(d) >= 5
    return d


def at(d, x, col="P"):
    return float(np.exp(np.interp(np.log(x), np.log(d[col]), np.log(d.Q))))


def test_curves_stop_before_the_first_point_over_the_strain_limit(flow):
    df = flow["pressure"]
    for s, d in df.groupby("S"):
        shown = d.shown.to_numpy()
        k = int(np.argmin(shown)) if not shown.all() else len(shown)
        assert shown[:k].all() and not shown[k:].any()  # a prefix
        assert (d.max_strain[d.shown] <= 0.2).all()
        if k < len(d):
            first = d.iloc[k]
            assert first.status != "ok" or first.max_strain > 0.2
    assert not df.shown.all()  # every stiffness reaches the limit within P <= 1e6 except the stiffest
    assert {"family", "S", "P", "Q", "Q_darcy", "Q_plateau", "Q_asymptotic", "max_strain", "shown"} <= set(df.columns)


def test_values_are_direct_solves(flow):
    d = flow["pressure"]
    rows = d[d.shown].iloc[[0, 20, 40]]
    r = beadflow.solve(rows.P.to_numpy(), S=rows.S.to_numpy(), T=1e-4, Phi=0.05)
    assert np.allclose(rows.Q, r.Q, rtol=1e-9)
    assert np.allclose(d.Q_darcy, np.pi * d.P * 0.05**3 / 0.95**2, rtol=1e-12)
    g = flow["gravity"]
    assert (g.P == 0).all() and np.allclose(g.L, np.tile(2 * P, 4))


def test_plateau_within_a_tenth_of_a_percent_of_hewitt_for_stiff_walls(flow):
    for S in (1e6, 1e7):
        d = on(flow["pressure"], S)
        rel = np.abs(d.Q / d.Q_plateau - 1.0)
        assert rel.min() < 1e-3
        band = d.P[rel <= 0.025]
        assert np.log10(band.max() / band.min()) >= 2.0  # on the plateau for two decades of P or more


def test_collapse_against_P_over_S(flow):
    for x in (0.01, 0.03):
        q = [at(on(flow["pressure"], S).assign(x=lambda d: d.P / d.S), x, "x") for S in (1e5, 1e6, 1e7)]
        assert max(q) / min(q) - 1.0 < 1e-3
        assert q[0] > 1.05 * float(flow["pressure"].Q_plateau.iloc[0])  # past breakthrough, not the plateau


def test_gravity_half_as_effective_as_pressure(flow):
    for S in (1e4, 1e6):
        dp, dg = on(flow["pressure"], S), on(flow["gravity"], S).assign(half=lambda d: d.L / 2)
        for load in (10.0, 100.0):
            assert at(dg, load, "half") / at(dp, load) == pytest.approx(1.0, abs=0.01)
        # undeformed bed: an L drives exactly like an equal P, i.e. twice as much per L/2
        assert at(dg, 1e-3, "half") / at(dp, 1e-3) == pytest.approx(2.0, rel=0.01)


def test_weak_dependence_on_T(flow):
    d4, d7 = on(flow["pressure"], 1e4), on(flow["pressure_T_small"], 1e4)
    for load in (1.0, 10.0, 100.0):
        assert at(d7, load) / at(d4, load) == pytest.approx(1.0, abs=0.03)
    d4, d7 = on(flow["pressure"], 1e6), on(flow["pressure_T_small"], 1e6)
    common = d4.merge(d7, on="P", suffixes=("", "_7"))
    change = np.abs(common.Q_7 / common.Q - 1.0)
    assert change[common.P <= 100].max() < 1e-3  # on the plateau: no T dependence
    assert change[common.P / common.S <= 0.01].max() < 0.03  # weak until close to the strain limit
    assert change.max() > 0.05  # where the wall bulges most, bending matters


def test_asymptotic_formula_tracks_the_model(flow):
    d = flow["pressure"]
    d = d[d.shown & (d.P >= 1.0)]
    assert np.max(np.abs(d.Q_asymptotic / d.Q - 1.0)) < 0.12


def test_soft_walls_admissible_super_darcy_only_under_pressure(soft):
    pr, gr = soft["pressure"], soft["gravity"]
    for df in (pr, gr):
        assert df[df.shown].contact_ok.all() and (df[df.shown].max_strain <= 0.2).all()
    assert (on(pr, 0.2).regime == "super-darcy").any()
    assert not (on(pr, 5.0).regime == "super-darcy").any()
    assert not (gr[gr.shown].regime == "super-darcy").any()
    ins = soft["pressure_inset"]
    assert ins["chi"].shape == (3, ins["z"].size) and np.all(ins["chi"].max(axis=1) > 0.01)


def test_require_contact_stops_soft_curves_early():
    loads = np.logspace(-3, -1, 8)
    free = curves.flow_curves([0.05], loads, executor="serial")
    kept = curves.flow_curves([0.05], loads, executor="serial", require_contact=True)
    assert not free.contact_ok.all()  # the contact condition fails at S = 0.05
    assert kept.shown.sum() < free.shown.sum() and kept[kept.shown].contact_ok.all()


def test_figures_draw(flow, soft):
    fig = curves.figure_flow_rates(flow)
    assert len(fig.axes) == 3 and len(fig.axes[0].child_axes) == 1
    assert len(fig.axes[0].get_legend().get_texts()) == 4 + 2  # the S values, Darcy and plateau
    assert len(curves.figure_soft_wall(soft).axes) == 2
    plat = curves.compute_plateau_error(S=(1e4,), n=20, executor="serial")
    assert len(curves.figure_plateau_error(plat).axes) == 1


def test_coupled_and_simplified_walls_agree_for_stiff_walls():
    df = gallery.coupled_error_data(S=(1e-2, 1e4), P=np.logspace(-3, 2, 12), executor="serial")
    assert (df.status_coupled == "ok").all()
    stiff, softest = df[df.S == 1e4], df[df.S == 1e-2]
    assert stiff.rel_error.max() < 1e-4
    assert 1e-3 < softest.rel_error.max() < 0.06  # a few percent near the strain limit (paper: up to 6%)
    r = beadflow.solve(softest.P.iloc[-1], S=1e-2, wall="coupled")
    assert softest.Q_coupled.iloc[-1] == pytest.approx(r.Q, rel=1e-6)
