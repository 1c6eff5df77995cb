"""An independent reference solution for the tests: adaptive shooting on the flow rate.

The Kirchhoff form ``W' = c(phi) chi' - Q (1+chi)^-4`` is integrated from the outlet with scipy's
DOP853 at rtol 1e-13 and ``Q`` is found by Brent's method so that ``W(1) = W(Phi)``. It shares no
code with the package's solvers beyond the closure functions and the membrane shape, which have
their own tests (against mpmath and scipy's BVP solver).
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from beadflow.model.laws import Closure
from beadflow.model.wall import MembraneWall


def membrane_chi_function(P, L, S, T, G=1.0 / 3.0):
    """chi(z), chi'(z) of the membrane (exact amplitudes) as fast scalar functions."""
    wall = MembraneWall("exact")
    amps, Om, A, _, _ = wall.amplitudes(np.array([P]), np.array([L]), np.array([S]), np.array([T]), G)
    a1, a2, a3, a4 = amps[0]
    Om = float(Om[0])
    A = float(A[0])

    def chi(z):
        u = 1.0 - z
        e0, e1 = np.exp(-Om * z), np.exp(-Om * u)
        c0, s0, c1, s1 = np.cos(Om * z), np.sin(Om * z), np.cos(Om * u), np.sin(Om * u)
        val = (P + L * u) / A + a1 * e0 * c0 + a2 * e0 * s0 + a3 * e1 * c1 + a4 * e1 * s1
        der = (-L / A + a1 * (-Om) * e0 * (c0 + s0) + a2 * Om * e0 * (c0 - s0)
               + a3 * Om * e1 * (c1 + s1) - a4 * Om * e1 * (c1 - s1))
        return val, der

    return chi


def shooting_Q(P, L, S, T, Phi, closure=None, rtol=1e-13):
    """Flow-rate magnitude by shooting (membrane wall)."""
    cl = closure or Closure()
    chi = membrane_chi_function(P, L, S, T, cl.G(Phi))
    varphi = float(cl.outlet_porosity(P + L, Phi))
    W0, W1 = float(cl.W(varphi, Phi)), float(cl.W(Phi, Phi))
    cap = float(cl.W(0.995, Phi))

    def rhs(z, W, Q):
        c, dc = chi(z)
        phi = float(cl.W_inverse(max(W[0], 0.0), Phi))
        return [float(cl.c(phi, Phi)) * dc - Q * (1.0 + c) ** -4]

    def end(Q):
        ev = lambda z, W, Q: W[0] - cap
        ev.terminal = True
        sol = solve_ivp(rhs, (0.0, 1.0), [W0], args=(Q,), method="DOP853", rtol=rtol, atol=1e-22 + 1e-16 * W1,
                        events=ev)
        return (sol.y[0, -1] - W1) if sol.status == 0 else np.inf

    Qr = -(W1 - W0)
    lo, hi = 3.0 * Qr, 0.3 * Qr
    for _ in range(20):
        flo = end(lo)
        if flo > 0:
            break
        lo *= 2.0
    return -brentq(end, lo, hi, xtol=1e-25, rtol=4e-15)


def _porosity_march(P, L, S, T, Phi, closure=None, rtol=1e-12):
    """``q -> phi(z)`` (dense) of the outlet initial-value problem in the porosity form, continued past 1.

    ``phi' = (c/a) chi' + q (1+chi)^-4 / a``; for the paper's closure ``c/a = 3 (1-Phi) phi^2/Phi`` and
    ``1/a = (1 - phi)/(kappa phi)``, both regular through ``phi = 1``.
    """
    cl = closure or Closure()
    chi = membrane_chi_function(P, L, S, T, cl.G(Phi))
    kap = float(cl.kappa(Phi))
    al = 3.0 * (1.0 - Phi) / Phi
    vphi = float(cl.outlet_porosity(P + L, Phi))

    def rhs(z, y, q):
        c, dc = chi(z)
        p = y[0]
        return [al * p * p * dc + q * (1.0 - p) * (1.0 + c) ** -4 / (kap * p)]

    def run(q):
        ev = lambda z, y, q: y[0] - 50.0  # blown up: far beyond any edge
        ev.terminal = True
        return solve_ivp(rhs, (0.0, 1.0), [vphi], args=(q,), method="DOP853", rtol=rtol, atol=1e-16,
                         dense_output=True, events=ev)

    return run, float(cl.delta_W(P + L, Phi))


def shooting_max_porosity(P, L, S, T, Phi):
    """Largest porosity of the solution found by shooting over Q (Brent), or inf if it blows up."""
    from scipy.optimize import minimize_scalar

    run, qr = _porosity_march(P, L, S, T, Phi)
    q = _shoot_q(run, qr, Phi, rtol=1e-15)
    sol = run(q).sol
    zz = np.linspace(0.0, 1.0, 2001)
    ph = sol(zz)[0]
    j = int(np.argmax(ph))
    best = minimize_scalar(lambda z: -sol(z)[0], bounds=(zz[max(j - 1, 0)], zz[min(j + 1, 2000)]),
                           method="bounded", options={"xatol": 1e-12})
    return max(-best.fun, ph[j])


def shooting_edge(S, T, Phi, L=0.0, P_lo=None, P_hi=None, rtol=1e-9):
    """The edge load (largest porosity 1) by Brent's method on P over :func:`shooting_max_porosity`."""
    g = lambda P: shooting_max_porosity(P, L, S, T, Phi) - 1.0
    return brentq(g, P_lo, P_hi, rtol=rtol, xtol=1e-300)


def shooting_Q_porosity(P, L, S, T, Phi, rtol=1e-13):
    """Flow-rate magnitude by shooting over Q in the porosity form (no cap: valid right up to phi = 1)."""
    run, qr = _porosity_march(P, L, S, T, Phi, rtol=rtol)
    return _shoot_q(run, qr, Phi, rtol=4e-15)


def _shoot_q(run, qr, Phi, rtol):
    """The Q whose march from the outlet ends at ``phi(1) = Phi``: a bracket doubled from ``qr``, then Brent."""

    def end(q):
        s = run(q)
        return s.y[0, -1] - Phi if s.status == 0 else np.inf

    hi = qr
    while end(hi) < 0:
        hi *= 2.0
    return brentq(end, 0.0, hi, xtol=1e-30, rtol=rtol)
