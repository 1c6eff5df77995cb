"""The default method against independent truths: shooting, closed forms, limits, and the hard cases."""
from functools import lru_cache

import mpmath as mp
import numpy as np
import pytest

import beadflow
from beadflow.errors import SolverError
from tests.model.reference import shooting_Q as _shooting_Q

#: the independent reference, once per point (three tolerance tests share the breakthrough case's)
shooting_Q = lru_cache(maxsize=None)(_shooting_Q)

mp.mp.dps = 40

CASES = [  # (P, L, S, T, Phi): breakthrough, gravity-driven, soft wall, S = 1 P = 1 (a NaN in prior code)
    (890.0, 0.0, 1e4, 1e-4, 0.05),
    (0.0, 1350.0, 1e4, 1e-4, 0.05),
    (0.1, 0.0, 0.2, 1e-4, 0.05),
    (1.0, 0.0, 1.0, 1e-4, 0.05),
]
#: the independent (mpmath) shooting costs 14 s for the last case: run with --slow (CI does)
SLOW_CASES = {3}


@pytest.mark.parametrize("case", [pytest.param(c, marks=[pytest.mark.slow] if i in SLOW_CASES else [])
                                  for i, c in enumerate(CASES)])
def test_reaches_1e_minus_10_against_independent_shooting(case):
    P, L, S, T, Phi = case
    r = beadflow.solve(P, L=L, S=S, T=T, Phi=Phi, rtol=1e-10)
    q = shooting_Q(P, L, S, T, Phi)
    assert r.status == "ok"
    assert abs(r.Q / q - 1) < 1e-10
    assert r.estimated_rel_error <= 1e-10


@pytest.mark.parametrize("rtol", [1e-4, 1e-6, 1e-8])
def test_requested_tolerance_is_met_and_the_estimate_bounds_the_error(rtol):
    P, L, S, T, Phi = CASES[0]
    q = shooting_Q(P, L, S, T, Phi)
    r = beadflow.solve(P, L=L, S=S, T=T, Phi=Phi, rtol=rtol)
    err = abs(r.Q / q - 1)
    assert err <= rtol
    assert err <= r.estimated_rel_error + 1e-13


def test_observed_convergence_order_is_high():
    P, L, S, T, Phi = CASES[0]
    q = shooting_Q(P, L, S, T, Phi)
    errs = [abs(beadflow.solve(P, L=L, S=S, T=T, Phi=Phi, resolution=N).Q / q - 1) for N in (16, 32, 64)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    # spectral on the smooth parts; the outlet's algebraic behaviour (phi ~ sqrt(z) once compacted) still
    # leaves an observed order above 6 per doubling, against 1 for the finite differences on phi
    assert np.all(orders > 6)


def mp_rigid(P, L, Phi):
    Pm = mp.mpf(Phi)
    varphi = Pm / (1 + 9 * (mp.mpf(P) + mp.mpf(L)) * (1 - Pm) / 4)
    w = lambda p: -p - mp.log(1 - p)
    return float(4 * mp.pi * Pm / (9 * (1 - Pm) ** 2) * (w(Pm) - w(varphi)))


@pytest.mark.parametrize("P,L,Phi", [(1e-6, 0, 0.05), (10, 0, 0.05), (890, 0, 0.05), (0, 1350, 0.05), (1e4, 0, 0.4), (3, 2, 0.001)])
def test_rigid_wall_equals_the_closed_form(P, L, Phi):
    r = beadflow.solve(P, L=L, Phi=Phi, wall="rigid")
    assert r.Q == pytest.approx(mp_rigid(P, L, Phi), rel=1e-12)
    # the iteration with an all-but-rigid membrane reproduces it too (chi ~ P/S <= 1e-16)
    m = beadflow.solve(P, L=L, S=1e20, Phi=Phi, wall="membrane", rtol=1e-12)
    assert m.Q == pytest.approx(mp_rigid(P, L, Phi), rel=1e-12)


def test_rigid_profile_is_the_closed_form():
    r = beadflow.solve(100.0, wall="rigid", Phi=0.05)
    from beadflow.model.laws import Closure
    cl = Closure()
    W = cl.W(r.profiles["phi"], 0.05)
    np.testing.assert_allclose(W, W[0] + (W[-1] - W[0]) * r.z, rtol=1e-13, atol=1e-18)


def test_small_pressure_tends_to_darcy():
    P = np.array([1e-2, 1e-4, 1e-6, 1e-8])
    r = beadflow.solve(P, S=1e4, Phi=0.05)
    dev = np.abs(r.Q / r.Q_darcy - 1)
    assert np.all(np.diff(dev) < 0)
    np.testing.assert_allclose(dev[1:] / P[1:], dev[1] / P[1], rtol=0.05)  # linear in P
    assert dev[-1] < 1e-7 and list(r.regime[1:]) == ["darcy"] * 3


def test_stiff_sleeve_stays_on_hewitts_plateau():
    P = np.logspace(np.log10(20), 3, 40)
    r = beadflow.solve(P, S=1e7, Phi=0.05)
    assert np.max(np.abs(r.Q / r.Q_plateau - 1)) < 1e-3
    rigid = beadflow.solve(10.0, wall="rigid", Phi=0.05)
    assert 0.0018 < 1 - rigid.Q / rigid.Q_plateau < 0.0020  # the paper's 0.19% at P = 10


@pytest.mark.parametrize("S", [1e3, 1e4, 1e5, 1e6])
def test_breakthrough_once_P_exceeds_about_S_Phi(S):
    Phi = 0.05
    r = beadflow.solve(np.array([0.05, 0.1, 1.0, 3.0]) * S * Phi, S=S, Phi=Phi)
    ratio = r.Q / r.Q_plateau
    assert ratio[0] < 1.025 and ratio[1] < 1.05  # still on (or near) the plateau well below S Phi
    assert ratio[2] > 1.3 and ratio[3] > 2.0  # diverging beyond it
    assert np.all(np.diff(ratio) > 0)


def test_breakthrough_curves_collapse_in_P_over_S():
    x = np.array([0.01, 0.05, 0.2])
    a = beadflow.solve(x * 1e4, S=1e4).Q
    b = beadflow.solve(x * 1e6, S=1e6).Q
    np.testing.assert_allclose(a, b, rtol=2e-3)


def test_super_darcy_for_a_soft_wall():
    r = beadflow.solve(0.1, S=0.2, Phi=0.05)
    assert r.regime == "super-darcy" and r.Q > 1.1 * r.Q_darcy


@pytest.mark.parametrize("S", [0.2, 1.0, 10.0, 1e4])
def test_no_super_darcy_for_gravity_alone(S):
    r = beadflow.solve(0.0, L=np.logspace(-3, 4, 30), S=S, Phi=0.05, errors="flag")
    ok = r.status == "ok"
    assert ok.sum() > 10
    assert np.all(r.Q[ok] < r.Q_darcy[ok])


def test_pressure_and_half_gravity_curves_nearly_collapse_beyond_the_darcy_regime():
    S, Phi = 1e4, 0.05
    x = np.logspace(np.log10(2.0), np.log10(S * Phi), 12)
    ratio = beadflow.solve(0.0, L=2 * x, S=S, Phi=Phi).Q / beadflow.solve(x, S=S, Phi=Phi).Q
    assert np.all(np.abs(ratio - 1) < 0.05)
    # at small forcing both drive an undeformed bed alike: Q(L = 2x) = 2 Q(P = x)
    small = beadflow.solve(0.0, L=2e-4, S=S, Phi=Phi).Q / beadflow.solve(1e-4, S=S, Phi=Phi).Q
    assert small == pytest.approx(2.0, rel=1e-3)


def test_bending_off_is_the_limit_of_vanishing_T():
    off = beadflow.solve(890.0, S=1e4, Phi=0.05, bending="off", rtol=1e-10)
    d = {T: beadflow.solve(890.0, S=1e4, T=T, Phi=0.05, rtol=1e-10).Q - off.Q for T in (1e-10, 1e-12, 1e-14)}
    # the layers have width 1/Omega ~ T^(1/4): the difference shrinks by 100^(1/4) per factor 100 in T
    assert d[1e-10] / d[1e-12] == pytest.approx(100**0.25, rel=0.1)
    assert d[1e-12] / d[1e-14] == pytest.approx(100**0.25, rel=0.1)
    assert abs(d[1e-14]) < 2e-3 * off.Q


def test_weak_T_dependence_in_the_plateau_regime():
    a = beadflow.solve(100.0, S=1e5, T=1e-4).Q
    b = beadflow.solve(100.0, S=1e5, T=1e-7).Q
    assert abs(a / b - 1) < 0.01


# ----------------------------------------------------------------------------------- hard cases
def test_hard_huge_load_on_a_stiff_sleeve():
    for P, L in ((1e4, 0.0), (5e3, 5e3)):
        r = beadflow.solve(P, L=L, S=1e7, Phi=0.05, rtol=1e-10)
        assert r.status == "ok" and np.isfinite(r.Q)
        assert r.varphi == pytest.approx(0.05 / (1 + 9e4 * 0.95 / 4), rel=1e-12)  # ~ Phi / 2e4
        assert r.Q == pytest.approx(shooting_Q(P, L, 1e7, 1e-4, 0.05), rel=1e-10)
        assert r.regime == "plateau" and r.compacted and np.all(np.isfinite(r.profiles["phi"]))


def test_hard_tiny_pressure():
    r = beadflow.solve(1e-9, S=1e4, Phi=0.05)
    assert r.status == "ok" and r.regime == "darcy"
    assert abs(r.Q / r.Q_darcy - 1) < 1e-8


@pytest.mark.slow  # the independent shooting reference: ~15 s
def test_hard_thin_bending_layers():
    r = beadflow.solve(890.0, S=1e4, T=1e-10, Phi=0.05, rtol=1e-8)
    assert r.status == "ok" and r.nodes >= 256
    assert r.Q == pytest.approx(shooting_Q(890.0, 0.0, 1e4, 1e-10, 0.05), rel=1e-8)


@pytest.mark.parametrize("Phi", [0.001, 0.4])
@pytest.mark.parametrize("P,S", [(890.0, 1e4), (0.1, 0.2)])
def test_hard_extreme_porosities(Phi, P, S):
    r = beadflow.solve(P, S=S, Phi=Phi, rtol=1e-9)
    assert r.status == "ok"
    assert r.Q == pytest.approx(shooting_Q(P, 0.0, S, 1e-4, Phi), rel=1e-9)


def test_hard_gravity_only_where_the_printed_chi_b_is_zero_over_zero():
    r = beadflow.solve(0.0, L=1350.0, S=1e4, Phi=0.05)
    assert r.status == "ok" and np.isfinite(r.Q)
    assert abs(r.profiles["chi"][0]) < 1e-15 and abs(r.profiles["chi"][-1]) < 1e-14
    assert r.contact_ok  # the margin is exactly P = 0 at the inlet: contact holds (with equality)


def test_hard_contact_lost_on_a_very_soft_sleeve():
    r = beadflow.solve(0.01, S=0.01, Phi=0.05)
    assert r.status == "ok" and np.isfinite(r.Q)
    assert not r.contact_ok and r.contact_margin < 0
    assert r.Q == pytest.approx(shooting_Q(0.01, 0.0, 0.01, 1e-4, 0.05), rel=1e-8)


@pytest.mark.slow  # the independent shooting reference: ~15 s
def test_hard_strain_far_above_the_small_strain_bound():
    r = beadflow.solve(5.0, S=10.0, Phi=0.05)
    assert r.status == "ok" and r.max_strain > 0.5 and not r.valid_small_strain
    assert r.Q == pytest.approx(shooting_Q(5.0, 0.0, 10.0, 1e-4, 0.05), rel=1e-8)


def test_hard_no_steady_state_is_reported_not_returned_as_nan():
    with pytest.raises(SolverError, match="no steady state"):
        beadflow.solve(5.0, S=0.01, Phi=0.05)
    r = beadflow.solve(np.array([0.01, 5.0]), S=0.01, Phi=0.05, errors="flag")
    assert list(r.status) == ["ok", "no-steady-state"]
    assert np.isfinite(r.Q[0]) and np.isnan(r.Q[1]) and r.regime[1] == "none"


def test_boundary_layer_chi_outside_its_range_is_detected():
    r = beadflow.solve(890.0, S=1e4, T=1e-4, chi_form="boundary-layer")
    assert any("Omega" in w for w in r.warnings)
    auto = beadflow.solve(890.0, S=1e4, T=1e-4)
    assert auto.chi_treatment == "exact" and not auto.warnings
    assert abs(r.Q / auto.Q - 1) < 1e-2  # the neglected exp(-Omega) ~ 1e-3 shows, but only there


# ----------------------------------------------------------------------------------- coupled wall
def test_coupled_minus_simplified_is_order_Phi_small():
    stiff = [beadflow.solve(890.0, S=1e7, wall=w, rtol=1e-10).Q for w in ("membrane", "coupled")]
    soft = [beadflow.solve(0.1, S=0.2, wall=w, rtol=1e-10).Q for w in ("membrane", "coupled")]
    assert abs(stiff[1] / stiff[0] - 1) < 1e-7
    assert 3e-3 < abs(soft[1] / soft[0] - 1) < 1e-2


@pytest.mark.parametrize("P,S", [(0.1, 0.2), (1.0, 10.0), (890.0, 1e4)])
def test_coupled_agrees_with_the_independent_finite_difference_version(P, S):
    k = beadflow.solve(P, S=S, wall="coupled", rtol=1e-9)
    fd = beadflow.solve(P, S=S, wall="coupled", method="newton-fd", resolution=10000)
    assert k.status == fd.status == "ok"
    assert abs(k.Q / fd.Q - 1) < 3e-5  # the FD error at M = 10^4 (its own estimate is of that size)


@pytest.mark.parametrize("bending", [True, False])
def test_the_wall_of_one_level_is_every_other_node_of_the_next(bending):
    """The solver computes the wall once for two levels (the nodes nest): it must be the wall itself."""
    from beadflow.model import chebyshev as cheb
    from beadflow.model.steady.kirchhoff import _take_shape
    from beadflow.model.wall import CoupledWall, MembraneWall

    P, L = np.array([890.0, 0.1, 3.0, 0.0]), np.array([0.0, 0.0, 1350.0, 10.0])
    S, T = np.array([1e4, 0.2, 1e4, 1e7]), np.array([1e-4, 1e-4, 1e-9, 1e-2])
    for wall in (MembraneWall(), MembraneWall("boundary-layer"), CoupledWall()):
        for N in (16, 32, 64):
            direct = wall.shape(cheb.nodes(N), P, L, S, T, 1.0 / 3.0, bending=bending)
            fine = wall.shape(cheb.nodes(2 * N), P, L, S, T, 1.0 / 3.0, bending=bending)
            for rows in (None, np.array([1, 3])):
                got = _take_shape(fine, rows, 2)
                sel = slice(None) if rows is None else rows
                for name in ("chi", "dchi", "d2chi", "treatment"):
                    assert np.array_equal(getattr(got, name), getattr(direct, name)[sel]), (name, N)
                if not bending:
                    assert np.array_equal(got.chi_outlet, direct.chi_outlet[sel])
                    assert np.array_equal(got.chi_inlet, direct.chi_inlet[sel])


def test_the_near_edge_screen_keeps_every_point_the_u_form_should_take():
    # route.near_edge screens with P + L >= 0.8 (S + 2)/3 before the membrane's no-flow edge estimate
    from beadflow.model.steady.route import above_estimate

    rng = np.random.default_rng(0)
    n = 3000
    S, T = 10 ** rng.uniform(-2, 7, n), 10 ** rng.uniform(-8, -1, n)
    Phi = rng.uniform(0.01, 0.6, n)
    L = np.where(rng.random(n) < 0.5, 0.0, 10 ** rng.uniform(-3, 3, n))
    P = (S + 2) / 3 * 10 ** rng.uniform(-0.5, 0.5, n)
    flagged = above_estimate(P, L, S, T, Phi)
    assert flagged.sum() > 500
    assert not np.any(flagged & ((P + L) < 0.8 * (S + 2) / 3))
