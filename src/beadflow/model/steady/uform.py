"""The u form as a steady method: points next to the edge of existence (membrane or coupled wall, paper's closure).

The system of :mod:`beadflow.model.steady.usystem` at the given ``P`` (``u = u(varphi) + J[u']``,
``u(1) = u(Phi)``), well-posed up to the edge and beyond. The edge comes from the solver's
:class:`~beadflow.model.edge.cache.EdgeCache` (located there when missing): beyond it there is no
steady state, below it Newton starts from the edge's own solution where the rigid start fails.
"""
from __future__ import annotations

import numpy as np

from beadflow.errors import OptionError
from beadflow.model import chebyshev as cheb
from beadflow.model.edge.cache import EdgeCache
from beadflow.model.edge.coupled import _coupled_start, _trace
from beadflow.model.edge.limit import edges_of
from beadflow.model.steady.methods import MethodResult
from beadflow.model.steady.usystem import (G_SHEAR, _Coupled, _initial_edge, _largest, _membrane, _newton, _start,
                                           phi_of_u)


def _from_edge(states, ids, N):
    return np.stack([np.concatenate([cheb.resample(states[int(i)][0], N), [states[int(i)][1]]]) for i in ids])


def _continue(xs, Ps, P, L, Phi, mem, fracs=(0.5, 0.75, 0.9, 1.0)):
    """Newton continued in the load from the edge's solutions ``xs`` (at ``Ps``) down to ``P``."""
    N = mem.N
    ok = np.zeros(P.size, dtype=bool)
    u, q = xs[:, : N + 1].copy(), xs[:, N + 1].copy()
    for frac in fracs:
        Pt = Ps + frac * (P - Ps)
        ut, qt, _, okt = _newton(xs, Pt, L, Phi, mem, edge=False)
        xs = np.where(okt[:, None], np.concatenate([ut, qt[:, None]], axis=1), xs)
        ok = okt
    u[ok], q[ok] = ut[ok], qt[ok]
    return u, q, ok


def solve(P, L, S, T, Phi, *, edges: EdgeCache, rtol=1e-8, n_start=64, n_max=512, wall="membrane"):
    """Points the Kirchhoff iteration could not converge, in the ``u`` form (membrane wall, paper's closure).

    The points handed here sit next to the edge of existence, so the edge comes first (once per
    ``(S, T, Phi, L)``, cached): beyond it there is no steady state; below it Newton starts from the
    edge's own solution (and is continued in the load from it where that fails). Points below the
    no-flow estimate of the edge (:func:`_initial_edge`) try the rigid start first and need the edge
    only if that fails. Resolution doubles from ``n_start`` until two flow rates agree to ``rtol``.
    A converged solution with ``max phi >= 1`` is no steady state either (once two levels agree).

    Returns a dict of arrays: ``Q, N, est, status`` ("ok", "no-steady-state", "not-converged"),
    ``edge`` (``P*`` where it was computed, else NaN), ``phi_max`` and ``profiles`` ``{N: (idx, phi, chi)}``.

    ``wall="coupled"``: the coupled wall (eq. nonDFvk2), see :func:`_solve_hard_coupled`; same dict.
    """
    P, L, S, T, Phi = (np.asarray(a, dtype=float).reshape(-1) for a in np.broadcast_arrays(P, L, S, T, Phi))
    if wall == "coupled":
        return _solve_coupled(P, L, S, T, Phi, rtol, n_start, n_max, edges)
    if wall != "membrane":
        raise OptionError("wall", wall, ("membrane", "coupled"))
    n = P.size
    out_Q, out_N, out_est = np.full(n, np.nan), np.zeros(n, int), np.full(n, np.inf)
    status = np.full(n, "not-converged", dtype=object)
    edge, phi_max = np.full(n, np.nan), np.full(n, np.nan)
    profiles = {}
    edge_state = {}
    asked = np.zeros(n, dtype=bool)  # the edge was looked up (cache or computed)
    edge_level = np.zeros(n, dtype=int)  # nodes of the edge's solution

    def lookup(ids):
        """Edges of the points ``ids``: classify those beyond, keep the state of the others."""
        Pe, est_e, states = edges_of(edges, S[ids], T[ids], Phi[ids], L[ids])
        asked[ids] = True
        oke = np.isfinite(Pe)
        edge[ids] = np.where(oke, Pe, np.inf)
        beyond = oke & (P[ids] > Pe * (1.0 + est_e))
        status[ids[beyond]] = "no-steady-state"
        for j in np.flatnonzero(oke & ~beyond):
            edge_state[int(ids[j])] = states[j]
            edge_level[ids[j]] = states[j][0].size - 1

    N = n_start
    mem = _membrane(N, S, T)
    near = P >= _initial_edge(mem, L, Phi)
    if np.any(near):
        lookup(np.flatnonzero(near))
    prev_q = np.full(n, np.nan)
    active = np.flatnonzero(status != "no-steady-state")
    carried, x_carried = np.zeros(active.size, dtype=bool), None  # rows of `active` with a coarser solution
    while active.size and N <= n_max:
        mem = _membrane(N, S[active], T[active])
        Pa, La, Phia = P[active], L[active], Phi[active]
        x = _start(Pa, La, Phia, mem)
        if carried.any():
            x[carried] = x_carried
        has = np.array([int(i) in edge_state for i in active], dtype=bool)
        from_edge = has & ~carried
        if from_edge.any():
            x[from_edge] = _from_edge(edge_state, active[from_edge], N)
        # where the edge needed four times these nodes (two levels disagreed), so would its neighbours:
        # they start at the next level
        coarse = from_edge & (edge_level[active] >= 4 * N)
        u, q = x[:, : N + 1].copy(), x[:, N + 1].copy()
        ok = np.zeros(active.size, dtype=bool)
        d = np.flatnonzero(~coarse)
        if d.size:
            u[d], q[d], _, ok[d] = _newton(x[d], Pa[d], La[d], Phia[d], mem.take(d), edge=False)
        fresh = np.flatnonzero(~ok & ~from_edge & ~asked[active])
        if fresh.size:  # the rigid start failed: now the edge, to classify and to continue from
            lookup(active[fresh])
        retry = np.flatnonzero(~ok & ~coarse & (status[active] != "no-steady-state")
                               & np.array([int(i) in edge_state for i in active], dtype=bool))
        if retry.size:
            ids = active[retry]
            ur, qr, okr = _continue(_from_edge(edge_state, ids, N), edge[ids], Pa[retry], La[retry], Phia[retry],
                                    mem.take(retry))
            u[retry[okr]], q[retry[okr]], ok[retry[okr]] = ur[okr], qr[okr], True
        ok &= status[active] != "no-steady-state"
        good, over, e = _level_outcome(ok, u, q, N, active, prev_q, status, (out_Q, out_N, out_est, phi_max))
        idx = active[good]
        if idx.size:
            chi = P[idx, None] * mem.cP[good] + L[idx, None] * mem.cL[good]
            profiles[N] = (idx, phi_of_u(u[good]), chi)
        fin = good & (e <= rtol)
        status[active[fin]] = "ok"
        prev_q[active] = np.where(good | over, q, np.nan)
        keep = ~fin & (status[active] != "no-steady-state")
        if 2 * N > n_max:
            break
        # converged points start the next level from their solution (the nodes nest), the others afresh
        gk = (good | over)[keep]
        x_carried = np.concatenate([cheb.resample(u[keep][gk], 2 * N), q[keep][gk, None]], axis=1)
        carried = gk
        active = active[keep]
        N *= 2
    edge[~np.isfinite(edge)] = np.nan
    return dict(Q=out_Q, N=out_N, est=out_est, status=status, edge=edge, phi_max=phi_max,
                profiles=_final_profiles(profiles, out_N))


def _final_profiles(profiles, out_N) -> dict:
    """``{N: (points, phi, chi)}`` keeping each point's profile at its final level ``out_N`` only."""
    final = {}
    for Nk, (idx, phi, chi) in profiles.items():
        sel = out_N[idx] == Nk
        if np.any(sel):
            final[Nk] = (idx[sel], phi[sel], chi[sel])
    return final


def _level_outcome(ok, u, q, N, active, prev_q, status, outputs):
    """One level of a u-form ladder for the points ``active`` (Newton converged where ``ok``): the estimate
    ``e`` against the previous level's flow ``prev_q``, ``no-steady-state`` where the largest porosity is
    at least 1 once resolved (two levels agree to 1e-6; else the next level decides), and the points
    below 1 (``good``) written to ``outputs = (Q, N, est, phi_max)``. Returns ``good, over, e``."""
    pmax = phi_of_u(_largest(u, N)[0])
    e = np.abs(q - prev_q[active]) / np.maximum(q, 1e-300)
    e = np.where(np.isfinite(e), np.maximum(e, 1e-14), np.inf)
    over = ok & (pmax >= 1.0)
    status[active[over & (e <= 1e-6)]] = "no-steady-state"
    good = ok & ~over
    idx = active[good]
    out_Q, out_N, out_est, phi_max = outputs
    out_Q[idx], out_N[idx], out_est[idx], phi_max[idx] = q[good], N, e[good], pmax[good]
    return good, over, e


#: The Kirchhoff method's default resolution cap (the u form's is :func:`u_form_cap` of it).
N_MAX = 2048


def u_form_cap(n_max: int) -> int:
    """Resolution cap of the u form for a solve capped at ``n_max`` Chebyshev nodes: twice it, within [64, 512].

    Its points are the hard ones next to the edge, where the porosity's peak is steep; a map's cap of
    256 (which bounds the cost of the old march) left some of them unresolved at small S.
    """
    return int(min(max(2 * int(n_max), 64), 512))


def _solve_coupled(P, L, S, T, Phi, rtol, n_start, n_max, edges):
    """:func:`solve` for the coupled wall (flattened inputs).

    The edge comes first (cached, ``("coupled", S, T, Phi, L)``): beyond ``P* (1 + est)`` no steady state.
    Below it the solution is taken on the branch that starts at small loads: Newton from the membrane's
    solution at the same ``P`` where that lands below the edge's largest porosity (a fold's other branch
    lies above it), else the branch is followed from half the no-flow estimate up to ``P``
    (:func:`_trace`) and Newton at ``P`` starts from its last point below. Resolution doubles from
    ``n_start`` until two flow rates agree to ``rtol``; a resolved solution with ``max phi >= 1`` is no
    steady state.
    """
    n = P.size
    out_Q, out_N, out_est = np.full(n, np.nan), np.zeros(n, int), np.full(n, np.inf)
    status = np.full(n, "not-converged", dtype=object)
    phi_max = np.full(n, np.nan)
    profiles = {}
    Pe, est_e, states = edges_of(edges, S, T, Phi, L, wall="coupled")
    oke = np.isfinite(Pe)
    edge = np.where(oke, Pe, np.nan)
    pm_edge = np.ones(n)
    for j, st in states.items():
        pm_edge[j] = min(float(phi_of_u(_largest(st[0][None], st[0].size - 1)[0][0])), 1.0)
    beyond = oke & (P > Pe * (1.0 + est_e))
    status[beyond] = "no-steady-state"
    out_N[beyond] = 1
    tol = min(max(1e-3 * rtol, 1e-12), 1e-9)
    N = n_start
    act = np.flatnonzero(~beyond)
    x = np.zeros((act.size, N + 2))
    ok = np.zeros(act.size, dtype=bool)
    if act.size:
        Pa, La, Sa, Ta, Phia = P[act], L[act], S[act], T[act], Phi[act]
        mem = _membrane(N, Sa, Ta)
        u, q, _, okm = _newton(_start(Pa, La, Phia, mem), Pa, La, Phia, mem, edge=False, tol=tol)
        r = np.flatnonzero(okm)
        if r.size:
            xm = np.concatenate([u[r], q[r, None]], axis=1)
            uc, qc, _, okc = _newton(xm, Pa[r], La[r], Phia[r], _Coupled(N, Sa[r], Ta[r], Phia[r]), edge=False, tol=tol)
            below = okc & (phi_of_u(_largest(uc, N)[0]) < pm_edge[act[r]] * (1.0 - 1e-9))
            x[r[below]] = np.concatenate([uc[below], qc[below, None]], axis=1)
            ok[r[below]] = True
        r = np.flatnonzero(~ok)
        if r.size:  # along the branch from small loads
            y0, got = _coupled_start(Sa[r], Ta[r], Phia[r], La[r], N, tol)
            r = r[got]
            y0 = y0[got]
            if r.size:
                memc = _Coupled(N, Sa[r], Ta[r], Phia[r])
                kind, yb, *_ = _trace(y0, La[r], Phia[r], memc, tol, stop=Pa[r],
                                      P_scale=0.25 * (Sa[r] + 6.0 * G_SHEAR) / 3.0)
                start = np.where((yb[:, -1] >= Pa[r])[:, None], y0, yb)  # the start itself is past P
                uc, qc, _, okc = _newton(start[:, : N + 2], Pa[r], La[r], Phia[r], memc, edge=False, tol=tol)
                okc &= kind > 0
                x[r[okc]] = np.concatenate([uc[okc], qc[okc, None]], axis=1)
                ok[r[okc]] = True
    prev_q = np.full(n, np.nan)
    keep = ok
    while act.size and N <= n_max:
        act, x = act[keep], x[keep]
        if act.size == 0:
            break
        Pa, La, Phia = P[act], L[act], Phi[act]
        mem = _Coupled(N, S[act], T[act], Phia)
        u, q, _, okN = _newton(x, Pa, La, Phia, mem, edge=False, tol=tol)
        good, _, e = _level_outcome(okN, u, q, N, act, prev_q, status, (out_Q, out_N, out_est, phi_max))
        idx = act[good]
        if idx.size:
            phi = phi_of_u(u[good])
            profiles[N] = (idx, phi, mem.take(np.flatnonzero(good)).chi(phi, Pa[good], La[good], Phia[good])[0])
        fin = good & (e <= rtol)
        status[act[fin]] = "ok"
        prev_q[act] = np.where(okN, q, np.nan)
        keep = okN & ~fin & (status[act] != "no-steady-state")
        if 2 * N > n_max:
            break
        x = np.concatenate([cheb.resample(u, 2 * N), q[:, None]], axis=1)
        N *= 2
    return {"Q": out_Q, "N": out_N, "est": out_est, "status": status, "edge": edge, "phi_max": phi_max,
            "profiles": _final_profiles(profiles, out_N)}


def method(g, ctx) -> MethodResult:
    """The u form as a steady method (:func:`solve` for the points ``g``): resolution from 64 up to
    :func:`u_form_cap` of the solve's cap; ``treatment`` ``exact`` where solved. Its small dense solves
    run on one BLAS thread (restored on return; the caller's settings are not changed outside the call)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        r = solve(g.P, g.L, g.S, g.T, g.Phi, edges=ctx.edges, rtol=ctx.rtol, wall=ctx.u_wall,
                  n_max=u_form_cap(ctx.max_nodes or N_MAX))
    ok = r["status"] == "ok"
    return MethodResult(Q=r["Q"], nodes=np.where(ok, r["N"], np.maximum(r["N"], 1)),
                        iterations=np.zeros(g.size, dtype=int), est=r["est"], status=r["status"],
                        treatment=np.where(ok, "exact", "").astype(object), edge=r["edge"],
                        profiles=[(cheb.nodes(N), idx, phi, chi) for N, (idx, phi, chi) in sorted(r["profiles"].items())])
