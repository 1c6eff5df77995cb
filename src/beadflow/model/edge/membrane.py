"""The membrane's edge of existence: the load ``P*`` at which the largest porosity of the steady solution reaches 1.

Newton on the u form's augmented system (profile, ``q`` and ``P``, with ``max u = u(1)``;
:mod:`beadflow.model.steady.usystem`), from the static profile that touches 1 or from a solution below
the edge, the resolution doubling over :data:`~beadflow.model.steady.usystem.N_EDGE` until ``P*``
agrees to ``rtol``. Also the closed form without bending.
"""
from __future__ import annotations

import numpy as np

from beadflow.model import chebyshev as cheb
from beadflow.model.steady.usystem import (G_SHEAR, N_EDGE, U_TOUCH, _initial_edge, _largest, _membrane, _newton,
                                           _start, u_of_phi)

#: Ratio of the edge to the no-flow estimate :func:`_initial_edge` (1.33..1.40 at Phi = 0.05 for S in
#: 1e-2..1e7): the flow compacts the bed, so it takes more load to bulge the porosity up to 1.
FLOW_RATIO = 1.36


def _touching(mem, L, Phi):
    """A start on the edge: ``1/phi = 1 + alpha (max chi - chi)`` (no flow, touching 1 at the top of chi)
    at ``FLOW_RATIO`` times the no-flow edge, with the rigid-wall flow rate: ``iterate, P``."""
    P = FLOW_RATIO * _initial_edge(mem, L, Phi)
    chi = P[:, None] * mem.cP + L[:, None] * mem.cL
    al = 3.0 * (1.0 - Phi) / Phi
    phi = 1.0 / (1.0 + al[:, None] * (np.max(chi, axis=1, keepdims=True) - chi))
    x = _start(P, L, Phi, mem)
    x[:, :-1] = u_of_phi(phi)
    return x, P


def edge_without_bending(S):
    """The edge with zero-width clamping layers (bending off): ``P* = (S + 6G)/3``, whatever ``L``.

    Across a layer of vanishing width the flow term integrates to nothing, and ``u' = alpha phi^3 (1 + phi)
    chi'`` is ``(1/phi)' = -alpha chi'``: ``1/phi`` falls by ``alpha = 3 (1 - Phi)/Phi`` times the jump
    of ``chi``. At the inlet ``chi`` falls from ``P/(S + 6G)`` to 0 and ``phi(1) = Phi``, so just inside
    ``1/phi = 1/Phi - alpha P/(S + 6G)``, which is 1 at ``P = (S + 6G)/3``. Inside, ``chi`` is linear and
    not increasing (``chi' = -L/(S + 6G)``), so the porosity cannot reach 1 there first (at ``phi = 1``,
    ``u' = 2 alpha chi'`` needs a local maximum of ``chi``), nor inside the outlet layer (``phi(0+) < Phi``).
    Below ``P*`` a solution exists; as ``P -> P*`` the inlet porosity tends to 1 and the flow rate grows
    without bound (the permeability of Kozeny-Carman diverges).
    """
    return (np.asarray(S, dtype=float) + 6.0 * G_SHEAR) / 3.0


def _below_edge(mem, L, Phi):
    """A solution below the edge to start the edge's Newton from: ``iterate, P``.

    The flow term lowers the porosity, so the load at ``max chi = 1/3`` is below the edge; where the
    solution there still has ``max phi >= 1`` (or Newton fails) the load is lowered. Where the bed's weight
    alone already bulges the wall to ``max chi = 1/3`` (the estimate is at its floor) ``P = 0`` is tried
    first: if even it has ``max phi >= 1`` no load has a steady state (the halving would end there too).
    """
    P = _initial_edge(mem, L, Phi)
    x = _start(P, L, Phi, mem)
    low = np.zeros(P.size, dtype=bool)
    ok = np.zeros(P.size, dtype=bool)
    floor = np.flatnonzero(P <= FLOOR)
    if floor.size:
        zero = np.zeros(floor.size)
        u, q, _, okz = _newton(_start(zero, L[floor], Phi[floor], mem.take(floor)), zero, L[floor], Phi[floor],
                               mem.take(floor), edge=False)
        over = okz & (np.max(u, axis=1) >= U_TOUCH)
        f = floor[over]
        P[f], x[f], ok[f], low[f] = 0.0, np.concatenate([u[over], q[over, None]], axis=1), True, True
    stuck = np.zeros(P.size, dtype=bool)  # Newton fails alike whatever the load: halving it cannot help
    if floor.size:
        # Newton failed at P = 0: the loads left to halve through (FLOOR and below, at least (S + 2)/3 of
        # gravity L) are the same problem to 1e-6, and it fails alike there; the edge's Newton starts
        # from the failed iterate, as after the halving
        f = floor[~okz]
        P[f], x[f], stuck[f] = 0.5 * P[f], np.concatenate([u[~okz], q[~okz, None]], axis=1), True
    last = np.full(P.size, np.nan)
    for k in range(11):
        if np.all(low | stuck):
            break
        r = np.flatnonzero(~low & ~stuck)  # points already below the edge keep their solution (row-independent)
        u, q, _, okr = _newton(x[r], P[r], L[r], Phi[r], mem.take(r), edge=False)
        x[r] = np.concatenate([u, q[:, None]], axis=1)
        ok[r] = okr
        top = np.max(u, axis=1)
        low[r] = okr & (top < U_TOUCH)
        stuck[r] = ~okr & (np.abs(top - last[r]) <= 1e-6 * top)
        last[r] = top
        if np.all(low | stuck) or k == 10:
            break
        r = np.flatnonzero(~low & ~stuck)
        P[r] = 0.0 if k == 9 else 0.5 * P[r]
        x[r] = _start(P[r], L[r], Phi[r], mem.take(r))
    # the bed's weight alone bulges the wall too far: no P >= 0 has a steady state
    none = ok & (P == 0.0) & (np.max(x[:, :-1], axis=1) >= U_TOUCH)
    return x, P, none


#: The floor of :func:`~beadflow.model.steady.usystem._initial_edge` (the bed's weight alone bulges the wall).
FLOOR = 1e-6


def _edge(S, T, Phi, L, rtol, ladder=N_EDGE, states=None):
    """Edge loads by resolution doubling; ``states`` (a dict) receives ``i -> (u, q)`` at the final level.

    A point without a coarser state starts from the static profile that touches 1 (:func:`_touching`),
    and where Newton fails from there, from a solution below the edge (:func:`_below_edge`); each further
    level starts from the one before.
    """
    n = S.size
    P_out, z_out, Q_out = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    est, N_out, done = np.full(n, np.inf), np.zeros(n, int), np.zeros(n, bool)
    prev = np.full(n, np.nan)
    active = np.arange(n)
    carried = None  # (rows of `active` with a state from the coarser level, iterate, P)
    tol = min(max(1e-3 * rtol, 1e-11), 1e-7)  # Newton's own accuracy: far below the levels' difference
    for level, N in enumerate(ladder):
        mem = _membrane(N, S[active], T[active])
        La, Phia = L[active], Phi[active]
        x = np.zeros((active.size, N + 2))
        P = np.zeros(active.size)
        fresh = np.ones(active.size, dtype=bool)
        if carried is not None:
            rows, xc, Pc = carried
            x[rows], P[rows], fresh[rows] = xc, Pc, False
        none = np.zeros(active.size, dtype=bool)
        if fresh.any():  # the static profile touching 1, and where Newton fails from it, from below the edge
            f = np.flatnonzero(fresh)
            x[f], P[f] = _touching(mem.take(f), La[f], Phia[f])
        u, q, Pn, okN = _newton(x, P, La, Phia, mem, edge=True, tol=tol)
        f = np.flatnonzero(~okN & fresh)
        if f.size:
            x[f], P[f], none[f] = _below_edge(mem.take(f), La[f], Phia[f])
            u[f], q[f], Pn[f], okN[f] = _newton(x[f], P[f], La[f], Phia[f], mem.take(f), edge=True, tol=tol)
        u[none], q[none], Pn[none], okN[none] = x[none, : N + 1], x[none, N + 1], 0.0, True
        prev[active[none]] = 0.0
        _, zt, _ = _largest(u, N)
        e = np.where(Pn > 0, np.abs(Pn - prev[active]) / np.where(Pn > 0, Pn, 1.0), 0.0)
        fin = okN & ((e <= rtol) | (N == ladder[-1]))
        good = active[okN]
        P_out[good], z_out[good], Q_out[good], N_out[good] = Pn[okN], zt[okN], q[okN], N
        if states is not None:
            for j in np.flatnonzero(okN):
                states[int(active[j])] = (u[j].copy(), float(q[j]))
        est[good] = np.maximum(np.where(np.isfinite(e[okN]), e[okN], np.inf), 1e-15)
        done[active[fin]] = True
        prev[active] = np.where(okN, Pn, prev[active])  # a level that fails leaves the one before to compare with
        keep = ~fin
        if level == len(ladder) - 2:
            # an edge found only at the last level has no error estimate and is not located (below): the
            # last level is for points with an edge at a coarser one
            keep &= np.isfinite(prev[active])
        if level == len(ladder) - 1 or not keep.any():
            break
        # the next level starts from this one where it converged (the nodes nest)
        Nn = ladder[level + 1]
        kept_ok = okN[keep]
        xs = np.concatenate([cheb.resample(u[keep][kept_ok], Nn), q[keep][kept_ok, None]], axis=1)
        carried = (np.flatnonzero(kept_ok), xs, Pn[keep][kept_ok])
        active = active[keep]
    # an edge is located when its last two levels agree: one found only at the last level has no error
    # estimate (est = inf) and may be a spurious root (S = 0.01, Phi = 0.01, L = 1: P* = 0.0837, yet the
    # membrane solves at P = 0.1..0.2)
    conv = done & np.isfinite(P_out) & np.isfinite(est)
    P_out[~conv] = np.nan
    return P_out, z_out, Q_out, est, N_out, conv
