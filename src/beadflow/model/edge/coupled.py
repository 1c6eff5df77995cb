"""The coupled wall's edge of existence: a pseudo-arclength continuation of its branch of steady states.

The branch is followed from half the membrane's no-flow estimate (:func:`_trace`: predictor along the
tangent, Newton on the plane normal to it) until the largest porosity reaches 1 (then Newton on the
system with ``max u = u(1)``, :func:`_touch`) or ``P`` turns back with ``max phi < 1`` (a fold, located
by regula falsi on ``dP/ds``, :func:`_fold`); each finer resolution starts from the coarser edge
(:func:`_coupled_edge`). The u-form method uses :func:`_coupled_start` and :func:`_trace` too, to reach
points below a fold along the branch.
"""
from __future__ import annotations

import numpy as np

from beadflow.model import chebyshev as cheb
from beadflow.model.steady.usystem import (ARC_MAX, G_SHEAR, N_EDGE, U_TOUCH, _Coupled, _initial_edge, _jacobian,
                                           _largest, _membrane, _newton, _start, _system, phi_of_u)

def _scales(y, N, P_scale=None):
    """Scales of ``(u, q, P)`` for the arclength: ``u(1) sqrt(N + 1)`` for u, the start's ``q``, and its ``P``
    or ``P_scale`` if larger (with gravity the start can be at a tiny load)."""
    D = np.empty_like(y)
    D[:, : N + 1] = U_TOUCH * np.sqrt(N + 1.0)
    D[:, N + 1], D[:, N + 2] = y[:, N + 1], y[:, N + 2]
    if P_scale is not None:
        D[:, N + 2] = np.maximum(D[:, N + 2], P_scale)
    return D


def _tangent(y, L, Phi, mem, row):
    """Tangent ``dy/ds`` of the branch ``F(u, q, P) = 0`` at ``y`` (the rows of :func:`_system` without its
    last), normalised by ``row . t = 1`` (``row``: the previous tangent over the scales squared)."""
    N = mem.N
    J = cheb.cumint_matrix(N)
    m = mem.take(np.arange(y.shape[0]))
    m.arc = (row, y)
    _, parts = _system(y[:, : N + 1], y[:, N + 1], y[:, N + 2], L, Phi, m, J, True)
    A = _jacobian(parts, J, N, True, arc=True)
    e = np.zeros(y.shape)
    e[:, -1] = 1.0
    return np.linalg.solve(A, e[..., None])[..., 0]


def _unit(t, D):
    """The tangent in scaled units, of unit length."""
    w = t / D
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def _correct(y, tw, D, sig, L, Phi, mem, tol):
    """The point of the branch on the plane through ``y + sig tw D`` normal to ``tw`` (in scaled units)."""
    N = mem.N
    yp = y + sig[:, None] * tw * D
    m = mem.take(np.arange(y.shape[0]))
    m.arc = (tw / D, yp)
    u, q, P, ok = _newton(yp[:, : N + 2], yp[:, N + 2], L, Phi, m, edge=True, tol=tol)
    return np.concatenate([u, q[:, None], P[:, None]], axis=1), ok


def _dP(y, tw, D, L, Phi, mem):
    """``dP/ds`` (scaled) of the branch at ``y`` and its unit tangent there, oriented along ``tw``."""
    t = _tangent(y, L, Phi, mem, tw / D)
    w = _unit(t, D)
    return w[:, -1], w


def _trace(y, L, Phi, mem, tol, max_steps=200, stop=None, P_scale=None):
    """Follow the coupled wall's branch from the solution ``y = (u, q, P)`` towards larger ``P`` (pseudo-
    arclength: predictor along the tangent, Newton on the plane normal to it) until the largest porosity
    reaches 1 (kind 1) or ``P`` turns back (kind 2, a fold), or (kind 3) passes ``stop``. Returns ``kind`` (0: neither found), the last
    point before the event, its unit tangent, the scales, the step across the event and the point after."""
    n, N = y.shape[0], mem.N
    y = y.copy()
    D = _scales(y, N, P_scale)
    e = np.zeros_like(y)
    e[:, -1] = 1.0
    tw = _unit(_tangent(y, L, Phi, mem, e / D), D)
    ds = np.full(n, 0.25 * ARC_MAX)
    kind = np.zeros(n, dtype=int)
    alive = np.ones(n, dtype=bool)
    after = y.copy()
    g_after = np.zeros(n)
    pm_last = phi_of_u(_largest(y[:, : N + 1], N)[0])
    for _ in range(max_steps):
        act = np.flatnonzero((kind == 0) & alive)
        if act.size == 0:
            break
        yn, ok = _correct(y[act], tw[act], D[act], ds[act], L[act], Phi[act], mem.take(act), tol)
        bad = act[~ok]
        ds[bad] *= 0.5
        alive[bad[ds[bad] < 1e-7]] = False
        g = act[ok]
        if g.size == 0:
            continue
        yg = yn[ok]
        pmax = phi_of_u(_largest(yg[:, : N + 1], N)[0])
        dPg, twg = _dP(yg, tw[g], D[g], L[g], Phi[g], mem.take(g))
        touch = pmax >= 1.0
        fold = ~touch & (dPg < 0)
        # a step across phi = 1 from far below it is taken again, shorter (the edge's Newton starts there)
        far = touch & (pm_last[g] < 0.95) & (ds[g] > 1e-4)
        ds[g[far]] *= 0.25
        touch &= ~far
        kind[g[touch]], kind[g[fold]] = 1, 2
        if stop is not None:  # past the load asked for (kind 3)
            past = ~touch & ~fold & (yg[:, -1] >= stop[g])
            kind[g[past]] = 3
            fold |= past
        after[g], g_after[g] = yg, dPg
        adv = ~touch & ~fold & ~far
        y[g[adv]], tw[g[adv]], pm_last[g[adv]] = yg[adv], twg[adv], pmax[adv]
        ds[g[adv]] = np.minimum(1.5 * ds[g[adv]], ARC_MAX)
    return kind, y, tw, D, ds, after, g_after


def _fold(y, tw, D, lo, hi, glo, ghi, L, Phi, mem, tol, xtol=1e-9, iters=40):
    """The fold between ``y + lo tw D`` and ``y + hi tw D`` on the branch (``dP/ds`` has the signs of ``glo > 0
    > ghi`` there): regula falsi (Illinois) on ``dP/ds``. Returns the fold's point and whether it converged."""
    n = y.shape[0]
    lo, hi, glo, ghi = (np.array(a, dtype=float, copy=True) for a in (lo, hi, glo, ghi))
    best = np.full(y.shape, np.nan)
    done = np.zeros(n, dtype=bool)
    side = np.zeros(n, dtype=int)
    for _ in range(iters):
        act = np.flatnonzero(~done)
        if act.size == 0:
            break
        den = ghi[act] - glo[act]
        sig = np.where(den != 0, hi[act] - ghi[act] * (hi[act] - lo[act]) / np.where(den != 0, den, 1.0),
                       0.5 * (lo[act] + hi[act]))
        sig = np.clip(sig, np.minimum(lo[act], hi[act]), np.maximum(lo[act], hi[act]))
        yc, ok = _correct(y[act], tw[act], D[act], sig, L[act], Phi[act], mem.take(act), tol)
        gc = np.full(act.size, -1.0)
        if ok.any():
            gc[ok] = _dP(yc[ok], tw[act[ok]], D[act[ok]], L[act[ok]], Phi[act[ok]], mem.take(act[ok]))[0]
        best[act[ok]] = yc[ok]
        pos = ok & (gc > 0)
        a = act[pos]
        lo[a], glo[a] = sig[pos], gc[pos]
        ghi[a[side[a] == 1]] *= 0.5  # Illinois: the end kept twice has its value halved
        side[a] = 1
        b = act[~pos]
        hi[b], ghi[b] = sig[~pos], np.where(ok[~pos], gc[~pos], ghi[b])
        glo[b[side[b] == -1]] *= 0.5
        side[b] = -1
        done[act] = (np.abs(hi[act] - lo[act]) <= xtol) | (ok & (np.abs(gc) <= 1e-12))
    return best, done & np.all(np.isfinite(best), axis=1)


def _coupled_start(S, T, Phi, L, N, tol):
    """A coupled solution well below the edge, ``y = (u, q, P)``: at half the membrane's no-flow estimate,
    from the membrane's solution there (the coupling strength raised in two steps where one fails)."""
    mem = _membrane(N, S, T)
    P = 0.5 * _initial_edge(mem, L, Phi)
    u, q, _, ok = _newton(_start(P, L, Phi, mem), P, L, Phi, mem, edge=False, tol=tol)
    x = np.concatenate([u, q[:, None]], axis=1)
    got = np.zeros(S.size, dtype=bool)
    r = np.flatnonzero(ok)
    for scales in ((1.0,), (0.5, 1.0)):
        xr = x[r]
        for s in scales:
            uc, qc, _, okc = _newton(xr, P[r], L[r], Phi[r], _Coupled(N, S[r], T[r], Phi[r], scale=s), edge=False,
                                     tol=tol)
            xr = np.where(okc[:, None], np.concatenate([uc, qc[:, None]], axis=1), xr)
        x[r[okc]], got[r[okc]] = xr[okc], True
        r = r[~okc]
        if r.size == 0:
            break
    return np.concatenate([x, P[:, None]], axis=1), got


def _touch(y, L, Phi, mem, tol):
    """Newton on the coupled edge's system ``max u = u(1)`` from ``y``: ``y`` at the touch, converged."""
    N = mem.N
    u, q, P, ok = _newton(y[:, : N + 2], y[:, N + 2], L, Phi, mem, edge=True, tol=tol)
    return np.concatenate([u, q[:, None], P[:, None]], axis=1), ok


def _resample_y(y, N, Nn):
    return np.concatenate([cheb.resample(y[:, : N + 1], Nn), y[:, N + 1:]], axis=1)


def _refine_fold(y, tw_old, D_old, N, Nn, L, Phi, mem, tol):
    """The fold at ``Nn`` nodes from the fold ``y`` (and its tangent) at ``N``: corrected onto the new branch,
    bracketed by steps of growing size in the direction where ``P`` rises, then :func:`_fold`."""
    n = y.shape[0]
    t = tw_old * D_old
    y0 = _resample_y(y, N, Nn)
    tn = _resample_y(t, N, Nn)
    D = _scales(y0, Nn)
    D[:, Nn + 1:] = D_old[:, N + 1:]
    tw = _unit(tn, D)
    y0, ok = _correct(y0, tw, D, np.zeros(n), L, Phi, mem, tol)
    g0 = np.zeros(n)
    if ok.any():
        g0[ok], tw[ok] = _dP(y0[ok], tw[ok], D[ok], L[ok], Phi[ok], mem.take(np.flatnonzero(ok)))
    sgn = np.where(g0 > 0, 1.0, -1.0)
    lo, glo = np.zeros(n), g0.copy()
    hi, ghi = np.zeros(n), g0.copy()
    found = np.zeros(n, dtype=bool)
    step = np.full(n, 1e-3)
    last = np.zeros(n)  # the largest step on the same side as the start
    for _ in range(24):
        act = np.flatnonzero(ok & ~found)
        if act.size == 0:
            break
        sig = sgn[act] * step[act]
        yc, okc = _correct(y0[act], tw[act], D[act], sig, L[act], Phi[act], mem.take(act), tol)
        gc = np.full(act.size, np.nan)
        if okc.any():
            gc[okc] = _dP(yc[okc], tw[act[okc]], D[act[okc]], L[act[okc]], Phi[act[okc]], mem.take(act[okc]))[0]
        cross = okc & (np.sign(gc) != np.sign(g0[act]))
        c = act[cross]
        # the bracket as (lo: dP/ds > 0, hi: dP/ds < 0)
        pos = sgn[c] > 0
        lo[c], glo[c] = np.where(pos, 0.0, sig[cross]), np.where(pos, g0[c], gc[cross])
        hi[c], ghi[c] = np.where(pos, sig[cross], 0.0), np.where(pos, gc[cross], g0[c])
        found[c] = True
        same = act[okc & ~cross]
        last[same] = step[same]
        step[same] *= 3.0
        fail = act[~okc]  # Newton did not reach the branch from that far: halfway back
        step[fail] = 0.5 * (last[fail] + step[fail])
    best, okf = _fold(y0, tw, D, lo, hi, glo, ghi, L, Phi, mem, tol)
    return best, tw, D, okf & found


def _locate(S, T, Phi, L, N, tol):
    """The coupled edge at one resolution from scratch: ``kind`` (1 touch, 2 fold, 0 none), the edge's
    ``y = (u, q, P)``, its unit tangent and scales (a fold), and whether it converged; rows of the inputs."""
    n = S.size
    kind_all, good_all = np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
    ys_all, tw_all, D_all = (np.full((n, N + 3), np.nan) for _ in range(3))
    y, ok = _coupled_start(S, T, Phi, L, N, tol)
    active = np.flatnonzero(ok)
    mem = _Coupled(N, S[active], T[active], Phi[active])
    kind, yb, tw, D, ds, _, g_after = _trace(y[active], L[active], Phi[active], mem, tol,
                                             P_scale=0.25 * (S[active] + 6.0 * G_SHEAR) / 3.0)
    ys = np.full((active.size, N + 3), np.nan)
    good = np.zeros(active.size, dtype=bool)
    t1 = np.flatnonzero(kind == 1)
    if t1.size:
        ys[t1], good[t1] = _touch(yb[t1], L[active[t1]], Phi[active[t1]], mem.take(t1), tol)
    t2 = np.flatnonzero(kind == 2)
    if t2.size:
        g0 = tw[t2, -1]
        ys[t2], good[t2] = _fold(yb[t2], tw[t2], D[t2], np.zeros(t2.size), ds[t2], g0, g_after[t2],
                                 L[active[t2]], Phi[active[t2]], mem.take(t2), tol)
        # a fold is one below phi = 1; where the regula falsi did not find one there, the edge is the touch
        # of 1 from the last point before (the branch's dP/ds can dip where a coarse grid resolves a steep
        # peak poorly: Phi = 0.01, S = 1e3 at 64 nodes)
        top = np.full(t2.size, np.inf)
        if good[t2].any():
            top[good[t2]] = phi_of_u(_largest(ys[t2[good[t2]], : N + 1], N)[0])
        bad = t2[top >= 1.0]
        kind[bad] = 1
        if bad.size:
            ys[bad], good[bad] = _touch(yb[bad], L[active[bad]], Phi[active[bad]], mem.take(bad), tol)
        tt = t2[top < 1.0]
        if tt.size:
            tw[tt] = _dP(ys[tt], tw[tt], D[tt], L[active[tt]], Phi[active[tt]], mem.take(tt))[1]
    kind_all[active], ys_all[active], tw_all[active], D_all[active], good_all[active] = kind, ys, tw, D, good
    return kind_all, ys_all, tw_all, D_all, good_all & (kind_all > 0)


def _coupled_edge(S, T, Phi, L, rtol, ladder=N_EDGE, states=None):
    """Edge loads of the coupled wall by resolution doubling (:func:`existence_limit`): ``P, z, Q, phi_max,
    est, N, converged, fold``.

    At the first level the branch of steady states is followed from half the membrane's no-flow estimate
    (:func:`_trace`); the edge is the first of: the largest porosity reaching 1 (then Newton on the system
    with ``max u = u(1)``, as for the membrane) or a fold, where ``P`` turns back with ``max phi < 1``
    (then :func:`_fold`). Each further level starts from the one before. ``states`` (a dict) receives
    ``i -> (u, q, P)`` at the final level.
    """
    n = S.size
    P_out, z_out, Q_out, pm_out = (np.full(n, np.nan) for _ in range(4))
    est, N_out = np.full(n, np.inf), np.zeros(n, int)
    done, fold = np.zeros(n, bool), np.zeros(n, bool)
    tol = min(max(1e-3 * rtol, 1e-12), 1e-9)
    N = ladder[0]
    kind, ys, tw, D, good = _locate(S, T, Phi, L, N, tol)
    active = np.arange(n)
    fold[kind == 2] = True
    prev = np.full(n, np.nan)
    for level, N in enumerate(ladder):
        if level > 0:
            Nn, Np = N, ladder[level - 1]
            mem = _Coupled(Nn, S[active], T[active], Phi[active])
            yn = np.full((active.size, Nn + 3), np.nan)
            good = np.zeros(active.size, dtype=bool)
            isf = fold[active]
            t1 = np.flatnonzero(~isf)
            if t1.size:
                yn[t1], good[t1] = _touch(_resample_y(ys[t1], Np, Nn), L[active[t1]], Phi[active[t1]], mem.take(t1), tol)
            t2 = np.flatnonzero(isf)
            Dn = np.zeros_like(yn)
            twn = np.zeros_like(yn)
            if t2.size:
                yn[t2], twn[t2], Dn[t2], good[t2] = _refine_fold(ys[t2], tw[t2], D[t2], Np, Nn, L[active[t2]],
                                                                 Phi[active[t2]], mem.take(t2), tol)
                okf = t2[good[t2]]
                over = okf[phi_of_u(_largest(yn[okf, : Nn + 1], Nn)[0]) >= 1.0]
                good[over] = False  # not a fold below phi = 1 at this level
            redo = np.flatnonzero(~good)  # the coarser edge did not carry over: this level from scratch
            if redo.size:
                ia = active[redo]
                kr, yn[redo], twn[redo], Dn[redo], good[redo] = _locate(S[ia], T[ia], Phi[ia], L[ia], Nn, tol)
                fold[ia] = kr == 2
            ys, tw, D = yn, twn, Dn
        u, q, P = ys[:, : N + 1], ys[:, N + 1], ys[:, N + 2]
        ok = good & np.isfinite(P)
        top, zt, _ = _largest(np.where(ok[:, None], u, 0.0), N)
        e = np.abs(P - prev[active]) / np.where(ok, np.abs(P), 1.0)
        idx = active[ok]
        P_out[idx], z_out[idx], Q_out[idx], pm_out[idx], N_out[idx] = P[ok], zt[ok], q[ok], phi_of_u(top[ok]), N
        est[idx] = np.maximum(np.where(np.isfinite(e[ok]), e[ok], np.inf), 1e-15)
        if states is not None:  # (u, q, P) at this level
            for j in np.flatnonzero(ok):
                states[int(active[j])] = (u[j].copy(), float(q[j]), float(P[j]))
        # at the last level the edge is returned with its estimate, if it has one (two levels located it)
        fin = ok & ((e <= rtol) | ((N == ladder[-1]) & np.isfinite(e)))
        done[active[fin]] = True
        prev[active] = np.where(ok, P, np.nan)
        keep = ok & ~fin
        if level == len(ladder) - 1 or not keep.any():
            break
        active, ys, tw, D = active[keep], ys[keep], tw[keep], D[keep]
    conv = done & np.isfinite(P_out)
    P_out[~conv] = np.nan
    return P_out, z_out, Q_out, pm_out, est, N_out, conv, fold
