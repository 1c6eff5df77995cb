"""Reference flow rates and the paper's asymptotic solution, evaluated without cancellation.

All flow rates are magnitudes in the paper's scaling (``Q* = Q eps^2 k_bar E_s l0 / mu``, pi included).
"""
from __future__ import annotations

import numpy as np

from beadflow.model.laws import Closure

#: Regime thresholds of the regime-map caption.
DARCY_TOL = 1e-3
PLATEAU_TOL = 0.025
REGIMES = ("darcy", "sub-darcy", "plateau", "super-darcy")


def Q_darcy(P, L, Phi, closure: Closure | None = None):
    """Undeformable-medium (Darcy) flow rate ``pi (P + L) k(Phi)`` = ``pi (P + L) Phi^3/(1-Phi)^2``.

    With ``L = 0`` this is the caption's ``pi P Phi^3 / (1 - Phi)^2``; gravity drives an undeformable bed
    exactly like an equal imposed pressure.
    """
    closure = closure or Closure()
    P, L, Phi = (np.asarray(x, dtype=float) for x in (P, L, Phi))
    return np.pi * (P + L) * closure.permeability.k(Phi)


def Q_plateau(Phi, closure: Closure | None = None):
    """Hewitt's compaction plateau ``W(Phi) - W(0)``; for the paper's closure ``kappa (-Phi - ln(1 - Phi))``,
    ``kappa = 4 pi Phi/(9 (1-Phi)^2)`` (``inf`` for type-1 media, whose ``W`` diverges at zero porosity).

    The paper's appendix prints ``4/(9 Phi) Phi^2/(1-Phi)^2 (ln(1-Phi) + Phi)``: without the factor pi and
    with the opposite sign (the paper quotes ``-Q``).
    """
    closure = closure or Closure()
    return closure.plateau(np.asarray(Phi, dtype=float))


def Q_rigid(P, L, Phi, closure: Closure | None = None):
    """Closed-form rigid-wall flow rate ``W(Phi) - W(varphi)`` (stable as ``P + L -> 0``)."""
    closure = closure or Closure()
    return closure.delta_W(np.asarray(P, dtype=float) + np.asarray(L, dtype=float), np.asarray(Phi, dtype=float))


def _log1p_over(u):
    """``log1p(u)/u`` with its limit 1 at ``u = 0``."""
    u = np.asarray(u, dtype=float)
    small = np.abs(u) < 1e-6
    us = np.where(small, 1.0, u)
    return np.where(small, 1.0 - u / 2.0 + u * u / 3.0, np.log1p(us) / us)


def Q_asymptotic(P, S, Phi):
    """The paper's asymptotic flow rate (eq. asympflowrate), for ``L = 0``, ``1 >> gamma >> Phi``, ``Omega >> 1``.

    ``Q = pi Phi^3 B (1+B) P / (2 (1-Phi)) [1 + 3 gamma (2 + B^2/(1+B))
    - Phi/(1-Phi) (2/3 (1 + B^2/(1+B)) - 1 + (1-Phi) B ln(B^2) / (2 (1-B)))]``,
    ``B = varphi/Phi``, ``gamma = 2 P/(S + 2)``. With ``u = 9 P (1-Phi)/4``, ``B = 1/(1+u)`` and
    ``B ln(B^2)/(2(1-B)) = -log1p(u)/u``, which tends to ``-1`` as ``B -> 1`` instead of 0/0.
    """
    P, S, Phi = (np.asarray(x, dtype=float) for x in (P, S, Phi))
    u = 9.0 * P * (1.0 - Phi) / 4.0
    B = 1.0 / (1.0 + u)
    gamma = 2.0 * P / (S + 2.0)
    r = B * B / (1.0 + B)
    blog = -_log1p_over(u)
    bracket = 1.0 + 3.0 * gamma * (2.0 + r) - Phi / (1.0 - Phi) * (2.0 / 3.0 * (1.0 + r) - 1.0 + (1.0 - Phi) * blog)
    return np.pi * Phi**3 * B * (1.0 + B) * P / (2.0 * (1.0 - Phi)) * bracket


def asymptotic_valid(P, L, S, T, Phi, margin: float = 3.0, omega_min: float = 10.0):
    """Where eq. asympflowrate is meant to hold: ``L = 0``, ``1 >> gamma >> Phi`` (read as
    ``gamma < 1/margin`` and ``gamma > margin Phi``) and ``Omega >> 1`` (``Omega > omega_min``).

    With ``margin = 3`` the window exists for ``Phi < 1/9`` (at ``Phi = 0.05``: ``0.15 < gamma < 0.33``).
    """
    P, L, S, T, Phi = (np.asarray(x, dtype=float) for x in (P, L, S, T, Phi))
    gamma = 2.0 * P / (S + 2.0)
    with np.errstate(divide="ignore"):
        Om = ((S + 2.0) / (4.0 * S * T)) ** 0.25
    return (L == 0) & (gamma * margin < 1.0) & (gamma > margin * Phi) & (Om > omega_min)


def phi_asymptotic(z, P, S, T, Phi):
    """The paper's asymptotic porosity (eq. asympporo), ``phi = Phi * phi_tilde(z)``.

    ``phi_tilde = sqrt(s) + (3 gamma/2) [ (B^3 + (1-B^3) z)/sqrt(s) - e^(-Omega z) s (sin + cos)(Omega z)
    - e^(-Omega (1-z)) s (sin + cos)(Omega (1-z)) ]``, ``s = (1 - B^2) z + B^2``: both layer terms carry
    the full ``(sin + cos)`` (a public implementation halves only the cosine of the last one).
    """
    z = np.asarray(z, dtype=float)
    P, S, T, Phi = (np.asarray(x, dtype=float)[..., None] for x in (P, S, T, Phi))
    u = 9.0 * P * (1.0 - Phi) / 4.0
    B = 1.0 / (1.0 + u)
    gamma = 2.0 * P / (S + 2.0)
    Om = ((S + 2.0) / (4.0 * S * T)) ** 0.25
    s = (1.0 - B * B) * z + B * B
    rs = np.sqrt(s)
    with np.errstate(under="ignore"):
        lay0 = np.exp(-Om * z) * s * (np.sin(Om * z) + np.cos(Om * z))
        lay1 = np.exp(-Om * (1.0 - z)) * s * (np.sin(Om * (1.0 - z)) + np.cos(Om * (1.0 - z)))
    tilde = rs + 1.5 * gamma * ((B**3 + (1.0 - B**3) * z) / rs - lay0 - lay1)
    return Phi * tilde


def classify(Q, Q_D, Q_p):
    """Regime label of the regime-map caption, per point.

    ``darcy``: within 0.1% of ``Q_D``; ``super-darcy``: above ``Q_D`` otherwise; ``plateau``: within 2.5%
    of Hewitt's plateau; ``sub-darcy``: the rest (below ``Q_D``).
    """
    Q, Q_D, Q_p = (np.asarray(x, dtype=float) for x in (Q, Q_D, Q_p))
    if not Q.shape == Q_D.shape == Q_p.shape:
        Q, Q_D, Q_p = np.broadcast_arrays(Q, Q_D, Q_p)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel_d = np.where(Q_D > 0, Q / Q_D - 1.0, 0.0)
        rel_p = np.abs(Q / Q_p - 1.0)
    out = np.full(Q.shape, "sub-darcy", dtype=object)
    out[rel_p <= PLATEAU_TOL] = "plateau"
    out[rel_d > DARCY_TOL] = "super-darcy"
    out[np.abs(rel_d) <= DARCY_TOL] = "darcy"
    return out
