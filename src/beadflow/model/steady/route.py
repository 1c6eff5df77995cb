"""Which method solves which point: :func:`route`, pure and vectorised, and the near-edge screen.

For the Kirchhoff method on a deformable wall a point goes

- ``beyond``: past a known edge of existence (the caller's ``P_edge``, or the solver's cache), decided
  ``no-steady-state`` without a solve;
- ``u-form``: next to the edge (:func:`near_edge`), where the Kirchhoff iteration fails before it could
  hand the point on (membrane or coupled wall with bending, the paper's closure);
- ``kirchhoff``: everywhere else.

The rigid wall takes its closed form (``rigid``), ``method="newton-fd"`` the paper's scheme.
"""
from __future__ import annotations

import numpy as np

from beadflow.model.edge.limit import known_edge
from beadflow.model.steady.methods import MethodResult
from beadflow.model.steady.usystem import _initial_edge, _membrane

#: With the edge known (maps), points above this fraction of it go to the u form first.
NEAR_EDGE_KNOWN = 0.92
#: Fraction of the membrane's no-flow edge estimate above which a point is near the membrane's edge ...
NEAR_MEMBRANE = 0.95
#: ... and the coupled wall's (whose edge is 0.91..1.40 times that estimate for S in 1e-2..1e7 at
#: T = 1e-4, Phi = 0.05).
NEAR_COUPLED = 0.85


#: The coupled wall's edge is above this fraction of the membrane's no-flow bound (measured, not proved).
COUPLED_EDGE_FRACTION = 0.873


def edge_lower_bound(L, S, wall: str = "membrane"):
    """A load below the edge of existence, free to compute: the membrane's ``chi`` stays below
    ``(P + L)/(S + 2)``, so its edge lies above ``P = (S + 2)/3 - L`` (where ``max chi`` could first reach
    1/3); the coupled wall's above :data:`COUPLED_EDGE_FRACTION` of that."""
    return ((S + 2.0) / 3.0 - L) * (COUPLED_EDGE_FRACTION if wall == "coupled" else 1.0)


def screen(P, L, S) -> np.ndarray:
    """The free first screen of :func:`near_edge`: ``P + L >= 0.8 (S + 2)/3`` and ``P > 1e-3 L``.

    The membrane's ``chi`` stays below ``(P + L)/(S + 2)``, so the no-flow edge estimate is above
    ``(S + 2)/3 - L`` (the coupled wall's edge is at least :data:`COUPLED_EDGE_FRACTION` of that); points driven by the bed's weight
    alone (``P <= 1e-3 L``) have no edge in ``P``. A point this screen passes over is far from its edge.
    """
    P, L, S = (np.asarray(a, dtype=float) for a in (P, L, S))
    return ((P + L) >= 0.8 * (S + 2.0) / 3.0) & (P > 1e-3 * L)


def near_edge(P, L, S, T, Phi, wall: str = "membrane") -> np.ndarray:
    """Whether each point is near the edge of existence of ``wall`` ("membrane" or "coupled", with bending),
    without locating the edge: at or above :data:`NEAR_MEMBRANE` (coupled: :data:`NEAR_COUPLED`) of the
    no-flow estimate of the edge, the load at which ``max chi = 1/3``.

    The estimate is below the edge (the flow compacts the bed: 0.71..0.75 of ``P*`` at Phi = 0.05), so
    every point beyond the edge is flagged, and so are those just below it where the Kirchhoff iteration
    fails. Costs :func:`screen`, then the membrane shape on 65 nodes for the points it keeps.
    """
    P, L, S, T, Phi = (np.asarray(a, dtype=float).reshape(-1) for a in np.broadcast_arrays(P, L, S, T, Phi))
    near = screen(P, L, S)
    if near.any():
        i = np.flatnonzero(near)
        near[i] = above_estimate(P[i], L[i], S[i], T[i], Phi[i], wall)
    return near


def above_estimate(P, L, S, T, Phi, wall: str = "membrane") -> np.ndarray:
    """:func:`near_edge` without its screen (1-D inputs): ``P`` at or above the fraction of the no-flow estimate."""
    frac = NEAR_COUPLED if wall == "coupled" else NEAR_MEMBRANE
    return P >= frac * _initial_edge(_membrane(64, S, T), L, Phi)


def route(g, ctx, edges) -> dict:
    """``{method: rows}`` for the flattened groups ``g`` (rows: indices into ``g``, each in one method).

    ``ctx`` (:class:`~beadflow.model.steady.methods.Context`) carries the wall, closure, ``P_edge`` and
    whether the u form applies; ``edges`` is the solver's cache (only read).
    """
    n = g.size
    rows = np.arange(n)
    if ctx.method == "newton-fd":
        return {"newton-fd": rows}
    if not ctx.wall.deformable:
        return {"rigid": rows}
    beyond = _beyond(g, ctx, edges)
    near = np.zeros(n, dtype=bool)
    if ctx.u_form:
        if ctx.P_edge is not None:
            near = np.isfinite(ctx.P_edge) & (g.P > NEAR_EDGE_KNOWN * ctx.P_edge) & (g.P > 1e-3 * g.L)
        else:
            near = near_edge(g.P, g.L, g.S, g.T, g.Phi, wall=ctx.u_wall)
        near &= ~beyond
    return {"beyond": rows[beyond], "u-form": rows[near], "kirchhoff": rows[~beyond & ~near]}


def _beyond(g, ctx, edges) -> np.ndarray:
    """Points past a known edge: the caller's ``P_edge`` (by more than 1e-6), or (u form) the cache's (by more
    than its estimated error)."""
    beyond = np.zeros(g.size, dtype=bool)
    if ctx.P_edge is not None:
        beyond = np.isfinite(ctx.P_edge) & (g.P > ctx.P_edge * (1.0 + 1e-6))
    if ctx.u_form:
        Pe, est = cached(g, ctx, edges)
        beyond |= np.isfinite(Pe) & (g.P > Pe * (1.0 + est))
    return beyond


def cached(g, ctx, edges):
    """The cache's edge ``P*`` and its error for each point of ``g`` (NaN, inf where not located yet)."""
    if edges is None or len(edges) == 0 or g.size == 0:
        return np.full(g.size, np.nan), np.full(g.size, np.inf)
    cols = np.stack([g.S, g.T, g.Phi, g.L], axis=1)
    uniq, inv = np.unique(cols, axis=0, return_inverse=True)
    Pe, est = known_edge(edges, *uniq.T, wall=ctx.u_wall)
    inv = np.ravel(inv)
    return Pe[inv], est[inv]


def beyond(g, ctx) -> MethodResult:
    """The points past a known edge: ``no-steady-state`` unsolved, with the cache's edge where it has one."""
    Pe, _ = cached(g, ctx, ctx.edges) if ctx.u_form else (np.full(g.size, np.nan), None)
    return MethodResult.empty(g.size, status="no-steady-state", nodes=1, edge=Pe)
