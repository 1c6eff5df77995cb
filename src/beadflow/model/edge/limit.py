"""The edge of existence of steady states: :func:`existence_limit`, and the edges a solver classifies points by.

See :mod:`beadflow.model.edge.membrane` (the membrane, and the closed form without bending) and
:mod:`beadflow.model.edge.coupled` (the coupled wall's continuation). :func:`edges_of` is how the
steady solver gets an edge: from its :class:`~beadflow.model.edge.cache.EdgeCache`, or located at
:data:`EDGE_RTOL` and stored there.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from beadflow.errors import OptionError
from beadflow.model.edge.cache import EdgeCache, edge_key
from beadflow.model.edge.coupled import _coupled_edge
from beadflow.model.edge.membrane import _edge, edge_without_bending
from beadflow.model.groups import make_groups


@dataclass
class ExistenceLimit:
    """The edge of existence of steady states (arrays of the broadcast shape of the inputs).

    Attributes
    ----------
    P : ndarray
        Largest pressure group with a steady state at the given ``L`` (``inf``: every P has one).
    z_touch : ndarray
        Where the porosity reaches 1 at the edge (a local maximum of the wall displacement ``chi``).
    Q : ndarray
        Flow-rate magnitude of the limiting solution.
    bracket : (ndarray, ndarray)
        ``P (1 -+ est)``: below the lower end a solution with ``max phi < 1`` exists; above the upper one
        the only solution of the flux equation has ``max phi > 1`` at ``z_touch``.
    est : ndarray
        Estimated relative error of ``P`` (difference of the last two resolutions).
    nodes : ndarray
        Chebyshev order of the final resolution.
    converged : ndarray
        ``False`` where the edge could not be located (``P`` is NaN there).
    """

    P: np.ndarray
    z_touch: np.ndarray
    Q: np.ndarray
    est: np.ndarray
    nodes: np.ndarray
    converged: np.ndarray
    S: np.ndarray = None
    T: np.ndarray = None
    Phi: np.ndarray = None
    L: np.ndarray = None
    reason: str = "the porosity reaches 1 at z_touch (the wall bulges more than the skeleton can follow)"
    extra: dict = field(default_factory=dict)

    @property
    def bracket(self):
        return self.P * (1.0 - self.est), self.P * (1.0 + self.est)

    def certificate(self, i=None) -> str:
        """One line: the bracket and what fails beyond it, for point ``i`` (flat index) or a scalar result."""
        P = np.ravel(self.P)[0 if i is None else i]
        if not np.isfinite(P):
            return "no edge: a steady state exists for every P (rigid wall)" if np.isinf(P) else "edge not located"
        zt = np.ravel(self.z_touch)[0 if i is None else i]
        e = np.ravel(self.est)[0 if i is None else i]
        if "fold" in self.extra and np.ravel(self.extra["fold"])[0 if i is None else i]:
            pm = np.ravel(self.extra["phi_max"])[0 if i is None else i]
            return (f"steady states exist for P < {P * (1 - e):.10g}; beyond P = {P * (1 + e):.10g} there is none: "
                    f"the branch of steady states turns back (a fold, largest porosity {pm:.4f} near z = {zt:.4f})")
        return (f"steady states exist for P < {P * (1 - e):.10g}; beyond P = {P * (1 + e):.10g} the porosity "
                f"exceeds 1 near z = {zt:.4f}")


def existence_limit(S, T=1e-4, Phi=0.05, L=0.0, wall: str = "membrane", *, bending: str = "on",
                    rtol: float = 1e-10, edges: EdgeCache | None = None) -> ExistenceLimit:
    """Largest pressure group ``P*`` with a steady state, for the paper's closure.

    Parameters
    ----------
    S, T, Phi, L : float or array_like
        Stiffness ratio, bending parameter, reference porosity and gravity group (broadcast).
    wall : {"membrane", "rigid", "coupled"}
        ``rigid``: every ``P`` has a steady state (``P* = inf``). ``coupled``: the full membrane equation
        (eq. nonDFvk2, ``chi`` forced by ``2G (phi - Phi)/(1 - Phi)`` too); its edge is the first of the
        porosity reaching 1 and a fold of the branch of steady states (``P`` turns back with ``max phi < 1``;
        ``extra["fold"]``, ``extra["phi_max"]``), see :func:`_coupled_edge`.
    bending : {"on", "off"}
        ``off``: the membrane's clamping layers have zero width (``T`` is not used), and the edge has a
        closed form, ``P* = (S + 6G)/3 = (S + 2)/3`` for every ``L`` (see :func:`edge_without_bending`).
        The coupled wall needs ``on`` (without bending its problem is ill-posed: see Raises).
    rtol : float
        Requested relative accuracy of ``P*`` (resolution doubles from N = 64 to 256 until met).
    edges : EdgeCache, optional
        Where edges located at the solver's own accuracy (``rtol == EDGE_RTOL``) are stored, so that the
        solver owning the cache reuses them (:meth:`beadflow.SteadySolver.existence_limit` passes its own).

    Returns
    -------
    ExistenceLimit
        ``.P`` has the broadcast shape (a float for scalar input) and ``inf`` where every P has one.

    Raises
    ------
    OptionError
        An unknown wall or ``bending`` value, or ``wall="coupled"`` with ``bending="off"``: with zero-width
        layers the coupled ``chi`` is local in the porosity, and the flux equation's diffusivity
        ``a - 2G c/((1 - Phi)(S + 6G))`` changes sign where ``phi^2 > (S + 6G) Phi/(6G)``.
    """
    if bending not in ("on", "off"):
        raise OptionError("bending", bending, ("on", "off"))
    if wall == "coupled" and bending == "off":
        raise OptionError("bending", bending, ("on",), message=(
            "the coupled wall has no edge with bending off: without bending its chi = (P + L(1 - z) + 2G (phi - Phi)"
            "/(1 - Phi))/(S + 6G) is local in the porosity, and the flux equation's diffusivity a - c 2G/((1 - Phi)"
            "(S + 6G)) changes sign where phi^2 > (S + 6G) Phi/(6G) (phi > 0.27 at S = 1, Phi = 0.05): the problem is "
            "ill-posed before any edge (solve refuses the coupled wall with bending off too); bending='on' "
            "regularises it, and wall='membrane' with bending='off' has the closed form (S + 2)/3"))
    if wall not in ("membrane", "rigid", "coupled"):
        raise OptionError("wall", wall, ("membrane", "rigid", "coupled"),
                          message=f"existence_limit covers the membrane, coupled and rigid walls, not wall={wall!r}")
    S, T, Phi, L = (np.asarray(a, dtype=float) for a in (S, T, Phi, L))
    shape = np.broadcast_shapes(S.shape, T.shape, Phi.shape, L.shape)
    S, T, Phi, L = (np.broadcast_to(a, shape).reshape(-1).copy() for a in (S, T, Phi, L))
    deformable = wall != "rigid"
    on = bending == "on"
    if not on:
        T = np.ones_like(S)
    make_groups(np.zeros(S.shape), L, S if deformable else np.inf, T, Phi, need_S=deformable,
                need_T=deformable and on)
    n = S.size
    shaped = lambda a: a.reshape(shape) if shape else a.item() if isinstance(a, np.ndarray) else a
    if wall == "rigid":
        inf = np.full(n, np.inf)
        return ExistenceLimit(shaped(inf), shaped(np.full(n, np.nan)), shaped(inf), shaped(np.zeros(n)),
                              shaped(np.zeros(n, int)), shaped(np.ones(n, bool)), S=S, T=T, Phi=Phi, L=L)
    if not on:
        Pe = edge_without_bending(S)
        return ExistenceLimit(shaped(Pe), shaped(np.ones(n)), shaped(np.full(n, np.inf)), shaped(np.zeros(n)),
                              shaped(np.zeros(n, int)), shaped(np.ones(n, bool)), S=S, T=T, Phi=Phi, L=L,
                              reason="the porosity just inside the inlet's zero-width layer reaches 1 (the flow "
                                     "rate grows without bound as it does)")
    if wall == "coupled":
        states = {} if edges is not None and rtol == EDGE_RTOL else None
        with np.errstate(all="ignore"):
            Pe, zt, Qe, pm, est, Ns, ok, fold = _coupled_edge(S, T, Phi, L, rtol, states=states)
        if states is not None:
            edges.put(_entries(S, T, Phi, L, Pe, est, ok, states, wall="coupled"))
        return ExistenceLimit(shaped(Pe), shaped(zt), shaped(Qe), shaped(est), shaped(Ns), shaped(ok),
                              S=S, T=T, Phi=Phi, L=L,
                              reason="the porosity reaches 1 at z_touch, or (fold) the branch of steady states "
                                     "turns back with max phi < 1 there",
                              extra={"phi_max": shaped(pm), "fold": shaped(fold & ok)})
    states = {} if edges is not None and rtol == EDGE_RTOL else None
    with np.errstate(all="ignore"):
        Pe, zt, Qe, est, Ns, ok = _edge(S, T, Phi, L, rtol, states=states)
    if states is not None:  # what the solver would locate itself: it reuses them
        edges.put(_entries(S, T, Phi, L, Pe, est, ok, states))
    return ExistenceLimit(shaped(Pe), shaped(zt), shaped(Qe), shaped(est), shaped(Ns), shaped(ok),
                          S=S, T=T, Phi=Phi, L=L)


#: Accuracy of the edge used to classify points (and to continue from). Points within its estimated
#: error of the edge are solved, and decided by their own largest porosity. Only edges located at exactly
#: this accuracy enter a cache (so a cache never changes an answer).
EDGE_RTOL = 1e-4


def _entries(S, T, Phi, L, Pe, est, ok, states, wall="membrane") -> dict:
    return {edge_key(*v, wall=wall): (float(Pe[j]), float(est[j]), states.get(j)) if ok[j] else (np.nan, np.inf, None)
            for j, v in enumerate(zip(S, T, Phi, L))}


def locate(S, T, Phi, L, wall="membrane") -> dict:
    """The cache entries ``{key: (P*, est, state)}`` of the edges of the points ``(S, T, Phi, L)`` (1-D,
    distinct), located at :data:`EDGE_RTOL` (a pure function of the points)."""
    states = {}
    with np.errstate(all="ignore"):
        if wall == "coupled":
            Pe, _, _, _, est, _, ok, _ = _coupled_edge(S, T, Phi, L, EDGE_RTOL, states=states)
        else:
            Pe, _, _, est, _, ok = _edge(S, T, Phi, L, EDGE_RTOL, states=states)
    return _entries(S, T, Phi, L, Pe, est, ok, states, wall=wall)


def edges_of(cache: EdgeCache, S, T, Phi, L, wall="membrane"):
    """``P*``, its estimated error and ``{row: state}`` for each row, from ``cache`` or located (batched) and
    stored there. The membrane's state is ``(u, q)``, the coupled wall's ``(u, q, P)``."""
    keys = [edge_key(*v, wall=wall) for v in zip(S, T, Phi, L)]
    got = cache.get(keys)
    missing = sorted({k for k, v in zip(keys, got) if v is None})
    if missing:
        Sm, Tm, Phim, Lm = (np.array(v) for v in zip(*(k[-4:] for k in missing)))
        found = locate(Sm, Tm, Phim, Lm, wall=wall)
        cache.put(found)
        got = [v if v is not None else found[k] for k, v in zip(keys, got)]
    return (np.array([v[0] for v in got]), np.array([v[1] for v in got]),
            {j: v[2] for j, v in enumerate(got) if v[2] is not None})


def known_edge(cache: EdgeCache | None, S, T, Phi, L, wall="membrane"):
    """``P*`` and its estimated error where the edge of ``wall`` ("membrane" or "coupled") is in ``cache``
    already (NaN elsewhere); nothing is located."""
    n = len(S)
    if cache is None or len(cache) == 0:
        return np.full(n, np.nan), np.full(n, np.inf)
    got = cache.get([edge_key(*v, wall=wall) for v in zip(S, T, Phi, L)], (np.nan, np.inf, None))
    return np.array([v[0] for v in got], dtype=float), np.array([v[1] for v in got], dtype=float)
