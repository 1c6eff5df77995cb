"""What every steady method returns, :class:`MethodResult`, and what it is given, :class:`Context`.

A method takes the flattened groups of its points (:class:`~beadflow.model.groups.Groups`) and a
:class:`Context` and returns one :class:`MethodResult` for exactly those points, in order. The index
bookkeeping of putting the answers of several methods (and of fallbacks) together is
:meth:`MethodResult.take` and :meth:`MethodResult.merge`, written once here.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from beadflow.model.wall import MembraneWall

#: Per-point fields of a method's answer and their dtypes.
POINT_FIELDS = {"Q": float, "nodes": int, "iterations": int, "est": float, "status": object, "treatment": object,
                "edge": float}


@dataclass
class MethodResult:
    """The answer of one method for ``n`` points (arrays of shape ``(n,)``).

    Attributes
    ----------
    Q, nodes, iterations, est : ndarray
        Flow-rate magnitude (NaN where not solved), resolution (Chebyshev order, or grid points), Newton
        iterations, estimated relative error of ``Q``.
    status : ndarray of str
        ``ok``, ``not-converged`` or ``no-steady-state``.
    treatment : ndarray of str
        How ``chi`` was computed (``exact``, ``boundary-layer``, ``zero-width-layers``, ``none``; ``""``
        where the point has no solution).
    edge : ndarray
        The edge of existence ``P*`` where the method used one (else NaN).
    profiles : list of (z, rows, phi, chi)
        Each point's final profile, grouped by node set: nodes ``z``, the rows (into this result) and the
        porosity and ``chi`` there, shape ``(len(rows), len(z))``. A row appears at most once.
    spectral : bool
        Whether the profiles are on Chebyshev nodes (else finite-difference grids).
    warnings : list of str
    """

    Q: np.ndarray
    nodes: np.ndarray
    iterations: np.ndarray
    est: np.ndarray
    status: np.ndarray
    treatment: np.ndarray
    edge: np.ndarray
    profiles: list = field(default_factory=list)
    spectral: bool = True
    warnings: list = field(default_factory=list)

    @classmethod
    def empty(cls, n: int, status: str = "not-converged", **fields) -> "MethodResult":
        """``n`` points without an answer (``Q`` NaN, ``est`` inf), ``fields`` set on top."""
        base = dict(Q=np.full(n, np.nan), nodes=np.zeros(n, dtype=int), iterations=np.zeros(n, dtype=int),
                    est=np.full(n, np.inf), status=np.full(n, status, dtype=object),
                    treatment=np.full(n, "", dtype=object), edge=np.full(n, np.nan))
        for k, v in fields.items():
            base[k] = np.broadcast_to(np.asarray(v, dtype=POINT_FIELDS[k]), (n,)).copy() if k in base else v
        return cls(**{k: v for k, v in base.items() if k in POINT_FIELDS},
                   **{k: v for k, v in fields.items() if k not in POINT_FIELDS})

    @property
    def size(self) -> int:
        return int(self.Q.shape[0])

    def take(self, rows) -> "MethodResult":
        """The points ``rows`` (indices into this result), profiles included."""
        rows = np.asarray(rows, dtype=int)
        where = np.full(self.size, -1)
        where[rows] = np.arange(rows.size)
        profiles = []
        for z, r, phi, chi in self.profiles:
            sel = where[r] >= 0
            if sel.any():
                profiles.append((z, where[r[sel]], phi[sel], chi[sel]))
        return replace(self, **{k: getattr(self, k)[rows] for k in POINT_FIELDS}, profiles=profiles,
                       warnings=list(self.warnings))

    def merge(self, rows, other: "MethodResult") -> "MethodResult":
        """This result with the points ``rows`` replaced by ``other`` (``other.size == len(rows)``): their
        fields and profiles are ``other``'s; warnings are joined."""
        rows = np.asarray(rows, dtype=int)
        if rows.size != other.size:
            raise ValueError(f"merge: {rows.size} rows for a result of {other.size} points")
        out = {k: getattr(self, k).copy() for k in POINT_FIELDS}
        for k in POINT_FIELDS:
            out[k][rows] = getattr(other, k)
        replaced = np.zeros(self.size, dtype=bool)
        replaced[rows] = True
        profiles = []
        for z, r, phi, chi in self.profiles:
            keep = ~replaced[r]
            if keep.any():
                profiles.append((z, r[keep], phi[keep], chi[keep]))
        profiles += [(z, rows[r], phi, chi) for z, r, phi, chi in other.profiles]
        warnings = list(self.warnings) + [w for w in other.warnings if w not in self.warnings]
        return replace(self, **out, profiles=_join_profiles(profiles), spectral=self.spectral and other.spectral,
                       warnings=warnings)

    @classmethod
    def assemble(cls, n: int, parts) -> "MethodResult":
        """One result for ``n`` points from ``[(rows, MethodResult)]`` covering them."""
        out = cls.empty(n)
        for rows, part in parts:
            out = out.merge(rows, part)
        return out


def _join_profiles(profiles):
    """Groups on the same nodes joined into one (rows in order), so each node set appears once."""
    by = {}
    for z, r, phi, chi in profiles:
        key = (len(z), z.tobytes())
        by.setdefault(key, []).append((z, r, phi, chi))
    out = []
    for groups in by.values():
        if len(groups) == 1:
            out.append(groups[0])
            continue
        r = np.concatenate([g[1] for g in groups])
        order = np.argsort(r, kind="stable")
        out.append((groups[0][0], r[order], np.concatenate([g[2] for g in groups])[order],
                    np.concatenate([g[3] for g in groups])[order]))
    out.sort(key=lambda g: len(g[0]))
    return out


@dataclass(frozen=True)
class Context:
    """What a method is given besides its points: the validated wall and closure, accuracy and knobs.

    ``edges`` is the solver's :class:`~beadflow.model.edge.cache.EdgeCache`; ``P_edge`` the caller's known
    edges (flattened, or ``None``); ``hand_off`` the declared fallback for hard points (a function of the
    points' groups returning their :class:`MethodResult`, or ``None``).
    """

    wall: object
    closure: object
    rtol: float
    bending: bool
    method: str = "kirchhoff"
    resolution: int | None = None
    max_nodes: int | None = None
    edges: object = None
    P_edge: np.ndarray | None = None
    hand_off: object = None

    @property
    def u_form(self) -> bool:
        """Whether the u form applies: a membrane (simplified or coupled) with bending, a closure it is written
        for (the paper's; other laws are decided by the Kirchhoff ladder and its march)."""
        return bool(self.bending and self.closure.supports("u-form") and isinstance(self.wall, MembraneWall))

    @property
    def u_wall(self) -> str:
        return "coupled" if getattr(self.wall, "coupled", False) else "membrane"
