"""Every law of the family through the solver, against solvers that share none of its potential code.

The reference laws are written out here (``M``, ``k`` and ``sigma'`` by hand), the outlet porosity comes
from Brent's method on ``load + sigma = 0``, the rigid flow from scipy's adaptive quadrature of ``a``, and
the membrane points from shooting on the porosity form ``phi' = (c chi' + Q (1 + chi)^-4) / a`` with
DOP853 and Brent on ``Q``: no Kirchhoff potential, no table, no Chebyshev nodes.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from beadflow.model.laws import PotentialTable, make_closure
from beadflow.model.solve import solve
from tests.model.reference import membrane_chi_function

PHI = 0.05
T = 1e-4
#: (elastic, permeability, exponents n, m or None for Kozeny-Carman)
PAIRS = [
    ("mackenzie", "kozeny-carman", 1.0, None),
    ("power:n=1.5", "kozeny-carman", 1.5, None),
    ("power:n=2", "power:m=4", 2.0, 4.0),
    ("power:n=0.5", "power:m=2", 0.5, 2.0),
    ("power:n=3", "kozeny-carman", 3.0, None),  # type 1: W diverges as phi -> 0
    ("power:n=4", "power:m=3", 4.0, 3.0),  # type 1
]


class Law:
    """The pair written out independently of the package."""

    def __init__(self, n, m, Phi=PHI):
        self.n, self.m, self.Phi = n, m, Phi

    def k(self, p):
        return p**3 / (1 - p) ** 2 if self.m is None else p**self.m

    def sigma(self, p):
        return 4.0 / 9.0 * p ** (-self.n) * (p - self.Phi) / (1 - self.Phi)

    def dsigma(self, p):
        return 4.0 / 9.0 * p ** (-self.n - 1) * (self.n * self.Phi - (self.n - 1) * p) / (1 - self.Phi)

    def lam(self, p):
        return self.k(p) * (1 - p) / (1 - self.Phi)

    def a(self, p):
        return np.pi * self.lam(p) * self.dsigma(p)

    def c(self, p):
        return 4.0 * np.pi / 3.0 * self.lam(p)

    def cap(self):
        return min(0.99, self.n * self.Phi / (self.n - 1)) if self.n > 1 else 0.99

    def gap(self, load):
        """``Phi - varphi`` by Brent on the gap itself (``load = M(Phi - d) d / (1 - Phi)``)."""
        M = lambda p: 4.0 / 9.0 * p ** (-self.n)
        return brentq(lambda d: load - M(self.Phi - d) * d / (1 - self.Phi), 0.0, self.Phi * (1 - 1e-15),
                      xtol=1e-300, rtol=1e-15)

    def outlet(self, load):
        d = self.gap(load)
        if d < 0.5 * self.Phi:
            return self.Phi - d
        return brentq(lambda p: load + self.sigma(p), 1e-60, self.Phi, xtol=1e-300, rtol=1e-15)

    def rigid_Q(self, load):
        d = self.gap(load)  # int_varphi^Phi a, as int_0^1 a(Phi - d t) d dt
        vp = self.outlet(load)
        if d < 0.5 * self.Phi:
            return quad(lambda t: self.a(self.Phi - d * t) * d, 0.0, 1.0, epsabs=0.0, epsrel=1e-13, limit=200)[0]
        return quad(lambda u: self.a(np.exp(u)) * np.exp(u), np.log(vp), np.log(self.Phi), epsabs=0.0,
                    epsrel=1e-13, limit=200)[0]


def _march(law, P, S, Q, rtol=1e-12):
    """``phi(1)`` of the outlet initial-value problem (``inf`` where the porosity reaches the law's cap)."""
    chi = membrane_chi_function(P, 0.0, S, T)
    cap = law.cap()

    def rhs(z, y):
        c, dc = chi(z)
        p = y[0]
        return [(law.c(p) * dc + Q * (1.0 + c) ** -4) / law.a(p)]

    ev = lambda z, y: y[0] - cap * (1 - 1e-9)
    ev.terminal = True
    sol = solve_ivp(rhs, (0.0, 1.0), [law.outlet(P)], method="DOP853", rtol=rtol, atol=1e-15, events=ev)
    return float(sol.y[0, -1]) if sol.status == 0 else np.inf


def shooting_Q(law, P, S):
    """The membrane flow by shooting on ``Q`` (``None``: no ``Q`` reaches ``Phi`` before the cap)."""
    f = lambda Q: _march(law, P, S, Q) - law.Phi
    Qr = law.rigid_Q(P)
    hi = Qr
    while np.isfinite(f(hi)) and f(hi) < 0:
        hi *= 2.0
    lo = hi / 2.0
    while f(lo) > 0 or not np.isfinite(f(lo)):
        lo /= 2.0
        if lo < 1e-6 * Qr:
            return None
    if not np.isfinite(f(hi)):  # bisect onto the blow-up, keeping f(lo) < 0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            fm = f(mid)
            if np.isfinite(fm) and fm >= 0:
                hi = mid
                break
            if np.isfinite(fm):
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-13 * hi:
                return None
    return brentq(f, lo, hi, xtol=1e-300, rtol=1e-13)


@pytest.mark.parametrize("el, perm, n, m", PAIRS)
def test_potential_table_against_adaptive_quadrature(el, perm, n, m):
    cl = make_closure(el, perm)
    law = Law(n, m)
    phis = np.array([1e-9, 1e-4, 0.01, 0.03, 0.049, 0.051, 0.9 * law.cap()])
    W = cl.W(phis, PHI)
    for p, w in zip(phis, W):  # differences from Phi: no anchor convention involved
        ref = quad(lambda u: law.a(np.exp(u)) * np.exp(u), np.log(PHI), np.log(p), epsabs=0.0, epsrel=1e-13,
                   limit=400)[0]
        assert (w - float(cl.W(PHI, PHI))) == pytest.approx(ref, rel=1e-11, abs=1e-300)
    assert np.all(np.diff(cl.W_inverse(W, PHI)) > 0)
    np.testing.assert_allclose(cl.W_inverse(W, PHI), phis, rtol=1e-13)


@pytest.mark.parametrize("el, perm, n, m", PAIRS)
def test_the_potential_at_zero_porosity_is_finite_exactly_for_m_above_n(el, perm, n, m):
    cl = make_closure(el, perm)
    m_eff = 3.0 if m is None else m
    assert (cl.W_min == 0.0) == (m_eff > n)
    assert (cl.W_min == -np.inf) == (m_eff <= n)
    if m_eff <= n:  # no plateau: the rigid flow keeps growing with the load
        assert cl.plateau(PHI) == np.inf
        Q = [cl.delta_W(load, PHI) for load in (1e2, 1e4, 1e6)]
        assert Q[0] < Q[1] < Q[2]


@pytest.mark.parametrize("el, perm, n, m", PAIRS)
def test_rigid_closed_form_against_adaptive_quadrature(el, perm, n, m):
    law = Law(n, m)
    P = np.array([1e-12, 1e-6, 0.01, 0.5, 5.0, 100.0, 1e4])
    r = solve(P, wall="rigid", elastic_law=el, permeability_law=perm)
    assert r.effects["elastic_law"] == el and r.effects["permeability_law"] == perm
    ref = np.array([law.rigid_Q(p) for p in P])
    np.testing.assert_allclose(r.Q, ref, rtol=1e-10)
    np.testing.assert_allclose(r.varphi, [law.outlet(p) for p in P], rtol=1e-13)


MEMBRANE = [(0.5, 100.0), (5.0, 1000.0), (30.0, 1e4)]


@pytest.mark.parametrize("el, perm, n, m", PAIRS)
def test_membrane_points_against_porosity_shooting(el, perm, n, m):
    law = Law(n, m)
    for P, S in MEMBRANE:
        r = solve(P, S=S, T=T, Phi=PHI, elastic_law=el, permeability_law=perm, rtol=1e-10)
        ref = shooting_Q(law, P, S)
        assert ref is not None
        assert r.Q == pytest.approx(ref, rel=1e-8), (el, perm, P, S)


def test_the_issues_false_proofs_are_ordinary_compacted_states():
    for el, perm, P, S in (("power:n=1.5", "kozeny-carman", 0.5, 100.0), ("power:n=1.5", "kozeny-carman", 5.0, 1000.0),
                           ("power:n=2", "power:m=4", 0.5, 100.0)):
        r = solve(P, S=S, T=T, Phi=PHI, elastic_law=el, permeability_law=perm)
        assert r.status == "ok" and r.compacted
        assert 0.0 < r.profiles["phi"].min() < r.profiles["phi"].max() <= PHI * (1 + 1e-12)


@pytest.mark.parametrize("el, perm, n, m, S", [
    pytest.param("power:n=1.5", "kozeny-carman", 1.5, None, 100.0, marks=pytest.mark.slow),  # 9 s of shooting
    ("power:n=3", "kozeny-carman", 3.0, None, 100.0),
    pytest.param("power:n=0.5", "power:m=2", 0.5, 2.0, 30.0, marks=pytest.mark.slow)])  # 25 s
def test_no_false_no_steady_state_each_claim_with_its_certificate(el, perm, n, m, S):
    law = Law(n, m)
    # up to chi ~ 3 (beyond, a type-1 bed's steady states have |eps_zz| > 10: the self-check discards them)
    P = np.geomspace(1.0, 3.0 * (S + 2.0), 9)
    r = solve(P, S=S, T=T, Phi=PHI, elastic_law=el, permeability_law=perm, errors="flag")
    assert set(r.status) <= {"ok", "no-steady-state"}
    claims = 0
    for p, status, q in zip(P, r.status, r.Q):
        ref = shooting_Q(law, p, S)
        if status == "ok":
            assert ref is not None and q == pytest.approx(ref, rel=1e-6)
        else:  # the certificate: every Q that keeps the porosity below the cap leaves phi(1) < Phi
            claims += 1
            assert ref is None
            Qb = law.rigid_Q(p)
            while np.isfinite(_march(law, p, S, Qb)):
                Qb *= 2.0
            lo, hi = 0.0, Qb
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if np.isfinite(_march(law, p, S, mid)) else (lo, mid)
            assert _march(law, p, S, lo) < PHI
    assert claims < P.size  # the batch is not all claims


def test_the_stress_peak_caps_the_porosity():
    cl = make_closure("power:n=1.5")
    assert float(cl.phi_cap(PHI)) == pytest.approx(1.5 * PHI / 0.5)
    assert float(cl.elastic.dsigma(cl.phi_cap(PHI), PHI)) == pytest.approx(0.0, abs=1e-12)
    assert float(make_closure().phi_cap(PHI)) == 0.99


def test_the_table_is_built_once_per_Phi_and_kept_on_the_closure():
    cl = make_closure("power:n=1.5", "power:m=3")
    t = cl.table(0.05)
    cl.W(np.array([0.01, 0.02]), 0.05)
    assert cl.table(0.05) is t and isinstance(t, PotentialTable)
    both = cl.W(np.array([[0.01], [0.01]]), np.array([[0.05], [0.1]]))
    np.testing.assert_array_equal(both[:, 0], [cl.W(0.01, 0.05), cl.W(0.01, 0.1)])
    assert set(cl._tables) == {0.05, 0.1}
    from beadflow.model.laws.closure import TABLES_KEPT

    for Phi in np.linspace(0.2, 0.3, TABLES_KEPT + 5):  # a fit over Phi: the cache stays bounded
        cl.W(0.01, Phi)
    assert len(cl._tables) == TABLES_KEPT and 0.3 in cl._tables and 0.05 not in cl._tables


@pytest.mark.parametrize("el, perm, n, m", PAIRS[1:3])
def test_newton_fd_agrees_with_the_kirchhoff_method(el, perm, n, m):
    P, S = 5.0, 1000.0
    k = solve(P, S=S, T=T, Phi=PHI, elastic_law=el, permeability_law=perm)
    fd = solve(P, S=S, T=T, Phi=PHI, elastic_law=el, permeability_law=perm, method="newton-fd", rtol=1e-5)
    assert fd.Q == pytest.approx(k.Q, rel=1e-3)


def test_the_u_form_and_the_edge_locators_are_the_paper_closures():
    from beadflow.errors import OptionError

    cl = make_closure("power:n=1.5")
    assert not cl.supports("u-form") and make_closure().supports("u-form")
    with pytest.raises(OptionError, match="written for the paper's closure.*power:n=1.5"):
        cl.refuse("u-form", "the u form")


@pytest.mark.parametrize("el, perm", [("power:n=1.5", "kozeny-carman"), ("power:n=3", "kozeny-carman")])
def test_coupled_wall_and_zero_width_layers_with_other_laws(el, perm):
    kw = dict(S=1000.0, elastic_law=el, permeability_law=perm)
    coupled = solve(5.0, wall="coupled", **kw)
    fd = solve(5.0, wall="coupled", method="newton-fd", rtol=1e-5, **kw)
    assert coupled.Q == pytest.approx(fd.Q, rel=1e-5)  # two methods, one coupled wall
    # bending off is the T -> 0 limit: the layers' correction to Q shrinks like T^(1/4)
    off = solve(5.0, bending="off", **kw).Q
    gaps = [abs(solve(5.0, T=T_, **kw).Q / off - 1) for T_ in (1e-7, 1e-9, 1e-11)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 2e-4


@pytest.mark.parametrize("el, perm", [("power:n=1.5", "kozeny-carman"), ("power:n=3", "kozeny-carman")])
def test_the_transient_model_settles_to_the_steady_state_of_the_law(el, perm):
    from beadflow.model.transient import step

    r = step(0.5, 2.0, 1e5, S=100.0, elastic_law=el, permeability_law=perm)
    assert r.Q_out[-1] == pytest.approx(solve(2.0, S=100.0, elastic_law=el, permeability_law=perm).Q, rel=1e-6)
