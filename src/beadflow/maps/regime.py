"""Regime maps: the flow-rate regime of every point of a log-spaced grid in the (P, S) or (L, S) plane.

The classes are those of the paper's regime-map caption (``beadflow.model.asymptotics.classify``):
``darcy`` (within 0.1 % of the undeformable flow ``Q_D``), ``super-darcy`` (above it), ``plateau``
(within 2.5 % of Hewitt's plateau ``W(Phi)``) and ``sub-darcy`` (the rest). Points where the solver
finds no solution get the fifth value ``none``: their ``status`` says why (``no-steady-state``: the wall
would bulge so far that the porosity exceeds 0.99 somewhere, strains far above 0.2; ``not-converged``:
the adaptive resolution hit the map's ``max_nodes`` cap, only on the edge of existence).

This module computes; :mod:`beadflow.maps.plot_regime` draws and :mod:`beadflow.maps.write` writes.

>>> from beadflow.maps import compute_map, plot_map, write_map                # doctest: +SKIP
>>> m = compute_map("P-S", L=0.0, T=1e-4, Phi=0.05, resolution=100)          # doctest: +SKIP
>>> write_map(m, "out/map", transects=(0.1, 10, 1e4))                        # doctest: +SKIP

Arrays of a :class:`RegimeMap` have shape ``(n_load, n_S)``: rows are the load axis (P or L, the
map's vertical axis), columns the stiffness ratio S (horizontal), as in the paper's figure.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from beadflow import forked
from beadflow.errors import InputError, OptionError
from beadflow.model import asymptotics
from beadflow.model.result import STRAIN_LIMIT, SteadyResult
from beadflow.sweep import sweep


PLANES = ("P-S", "L-S")


#: Default axis ranges of the paper's map.
LOAD_RANGE = (1e-5, 1e6)


S_RANGE = (1e-2, 1e7)


#: Solver settings for maps: enough for the 0.1 % / 2.5 % thresholds, and a cap on the hard points (512: the
#: example report's map, T = 1.6e-7, has cells at small S that need 512 Chebyshev nodes; 256 left them
#: ``not-converged``).
MAP_RTOL = 1e-6


MAP_MAX_NODES = 512


STRAIN_LEVELS = (0.01, 0.05, 0.10)
#: The edge of existence per column, to this accuracy (the drawn line; far finer than the grid; the
#: solver's own, :data:`beadflow.model.edge.limit.EDGE_RTOL`, so that its workers reuse them).
EDGE_RTOL = 1e-4


#: Long-form table columns, in order (one row per grid point, load-major).
COLUMNS = ("P", "L", "S", "T", "Phi", "Q", "Q_darcy", "Q_plateau", "regime", "status", "max_strain",
           "contact_ok", "compacted", "valid_small_strain", "contact_margin", "varphi")


#: Classes drawn on a map: (name, colour, legend label). ``none`` splits by status.
CLASSES = (
    ("darcy", "#3a6fb0", "Darcy (within 0.1% of the Darcy flow)"),
    ("sub-darcy", "#4f9a55", "sub-Darcy"),
    ("plateau", "#f08a24", "plateau (within 2.5% of the plateau flow)"),
    ("super-darcy", "#f2d024", "super-Darcy"),
    ("no-steady-state", "#c8c8c8", "no steady state"),
    ("not-converged", "#6e6e6e", "not converged"),
)


CLASS_COLORS = {name: colour for name, colour, _ in CLASSES}


@dataclass
class RegimeMap:
    """A computed regime map.

    Attributes
    ----------
    plane : {"P-S", "L-S"}
        ``P-S``: rows are P at fixed L; ``L-S``: rows are L at fixed P.
    load : ndarray
        Values of the vertical axis (P or L), increasing.
    S : ndarray
        Values of the horizontal axis, increasing.
    fixed : dict
        The other groups: ``{"L": ..., "T": ..., "Phi": ...}`` or ``{"P": ..., "T": ..., "Phi": ...}``.
    result : SteadyResult
        The batch result, fields of shape ``(len(load), len(S))``.
    settings : dict
        Everything needed to recompute the map (written to the CSV header and ``map.json``).
    transect_S, transects : ndarray, SteadyResult or None
        S values of the flow-rate transects and their results (shape ``(len(load), len(transect_S))``),
        solved in the same sweep as the map.
    edge : ndarray or None
        ``P-S`` plane (either wall): the edge of existence ``P*(S)`` per column
        (:func:`beadflow.existence_limit`); points above it are not solved, and the map draws it as a line.
    """

    plane: str
    load: np.ndarray
    S: np.ndarray
    fixed: dict
    result: SteadyResult
    settings: dict = field(default_factory=dict)
    transect_S: np.ndarray | None = None
    transects: SteadyResult | None = None
    edge: np.ndarray | None = None

    @property
    def load_name(self) -> str:
        """``"P"`` or ``"L"``: the group on the vertical axis."""
        return self.plane.split("-")[0]

    @property
    def shape(self) -> tuple:
        return (len(self.load), len(self.S))

    @property
    def regime(self) -> np.ndarray:
        return np.asarray(self.result.regime)

    @property
    def status(self) -> np.ndarray:
        return np.asarray(self.result.status)

    def classes(self) -> np.ndarray:
        """Drawn class per point: the regime, or ``no-steady-state``/``not-converged`` where there is none."""
        out = self.regime.astype(object).copy()
        none = out == "none"
        out[none] = self.status[none]
        return out

    def counts(self) -> dict:
        """Number of points per drawn class."""
        cls = self.classes()
        return {name: int(np.sum(cls == name)) for name, _, _ in CLASSES}

    def columns(self) -> dict:
        """The long-form table as ``{column: 1-D array}``: one row per grid point, load-major, :data:`COLUMNS`."""
        r = self.result
        return {c: np.ravel(np.asarray(getattr(r, c))) for c in COLUMNS}

    def frame(self):
        """The long-form table (pandas): :meth:`columns` as a DataFrame."""
        import pandas as pd

        return pd.DataFrame(self.columns())

    def column(self, S) -> int:
        """Index of the grid column nearest to ``S`` (in log)."""
        return int(np.argmin(np.abs(np.log(self.S) - np.log(float(S)))))


def axis(lo: float, hi: float, n: int) -> np.ndarray:
    """``n`` log-spaced values from ``lo`` to ``hi``."""
    return np.logspace(np.log10(lo), np.log10(hi), int(n))


def check_plane(plane: str, P=None, L=None) -> dict:
    """Validate the plane and the fixed group; returns the fixed load ``{"L": v}`` or ``{"P": v}``.

    Raises
    ------
    OptionError
        Unknown plane, or the group of the vertical axis given a fixed value (``P`` with ``P-S``).
    """
    if plane not in PLANES:
        raise OptionError("plane", plane, PLANES)
    axis_name, other = ("P", "L") if plane == "P-S" else ("L", "P")
    given = {"P": P, "L": L}
    if given[axis_name] is not None:
        raise OptionError(axis_name, given[axis_name], message=f"{axis_name} is the vertical axis of the {plane} "
                          f"plane and cannot also be fixed; fix {other} instead (or use the other plane)")
    value = 0.0 if given[other] is None else float(given[other])
    if not (np.isfinite(value) and value >= 0):
        raise OptionError(other, value, message=f"{other}={value!r}; need a finite value >= 0")
    return {other: value}


def _check_range(name, rng):
    lo, hi = (float(x) for x in rng)
    if not (0 < lo < hi and np.isfinite(hi)):
        raise OptionError(name, rng, message=f"{name}={tuple(rng)!r}; need 0 < low < high (log-spaced axis)")
    return lo, hi


def _resolution(resolution):
    n = (resolution, resolution) if np.ndim(resolution) == 0 else tuple(resolution)
    if len(n) != 2 or any(int(k) != k or k < 2 for k in n):
        raise OptionError("resolution", resolution, message=f"resolution={resolution!r}; need an integer >= 2 "
                          "(or a pair: points along the load axis and along S)")
    return int(n[0]), int(n[1])


def compute_map(plane: str = "P-S", *, P=None, L=None, T: float = 1e-4, Phi: float = 0.05, resolution=100,
                load_range=LOAD_RANGE, S_range=S_RANGE, wall: str = "membrane", rtol: float = MAP_RTOL,
                max_nodes: int = MAP_MAX_NODES, transects=(), executor: str = "process",
                workers: int | None = None, scheduler=None, progress=None) -> RegimeMap:
    """Compute the regime map on a log-spaced grid.

    Parameters
    ----------
    plane : {"P-S", "L-S"}
        ``P-S``: P against S at fixed ``L`` (default 0); ``L-S``: L against S at fixed ``P`` (default 0).
    P, L : float, optional
        The fixed group (only the one that is not an axis).
    T, Phi : float
        Bending parameter and reference porosity.
    resolution : int or (int, int)
        Grid points per axis (load axis, S axis); at least 2.
    load_range, S_range : (float, float)
        Axis ranges (default the paper's: load in [1e-5, 1e6], S in [1e-2, 1e7]).
    wall : {"membrane", "coupled"}
        Wall model (the paper's map uses the simplified membrane).
    rtol, max_nodes : float, int
        Solver accuracy and resolution cap (defaults are ample for the regime thresholds).
    transects : sequence of float
        S values of flow-rate transects (Q against the load at exactly these S, on the map's load grid),
        solved in the same sweep; :func:`plot_map` draws them.
    executor, workers, scheduler, progress :
        See :func:`beadflow.sweep.sweep`.

    Returns
    -------
    RegimeMap
    """
    fixed = check_plane(plane, P, L)
    n_load, n_S = _resolution(resolution)
    load = axis(*_check_range("load_range", load_range), n_load)
    S = axis(*_check_range("S_range", S_range), n_S)
    if wall not in ("membrane", "coupled"):
        raise OptionError("wall", wall, ("membrane", "coupled"))
    tS = np.asarray(transects, dtype=float).ravel()
    if np.any(~np.isfinite(tS)) or np.any(tS <= 0):
        raise OptionError("transects", list(tS), message="transect S values must be positive and finite")
    groups = dict(fixed)
    groups[plane.split("-")[0]] = load[:, None]
    S_all = np.concatenate([S, tS])
    edge = known = None
    if plane == "P-S":
        # the edge once per column, handed to the solver as located edges: it skips the points above them
        # (no steady state) and routes the others as it would alone. (Not as a ``P_edge`` hint: that
        # routes only points above 0.92 of the edge to the u form, and Kirchhoff then fails some between
        # 0.77 and 0.92 of it at small S that the solver alone sends to the u form.) On two cores half the
        # columns' edges are located in a forked child meanwhile.
        split = executor == "process" and int(workers or os.cpu_count() or 1) > 1
        edge, known = _column_edges(S_all, T, Phi, fixed["L"], wall, split=split)
    both = sweep(groups["P"], L=groups["L"], S=S_all[None, :], T=T, Phi=Phi, wall=wall, rtol=rtol,
                 max_nodes=max_nodes, executor=executor, workers=workers, scheduler=scheduler, progress=progress,
                 edges=known)
    r = both[:, :n_S]
    r.elapsed_s = both.elapsed_s
    m = RegimeMap(plane=plane, load=load, S=S, fixed={**fixed, "T": float(T), "Phi": float(Phi)}, result=r,
                  transect_S=tS if tS.size else None, transects=both[:, n_S:] if tS.size else None,
                  edge=None if edge is None else edge[:n_S])
    from beadflow._version import __version__

    m.settings = {
        "kind": "beadflow regime map", "plane": plane, "vertical_axis": plane.split("-")[0], **m.fixed,
        "load_range": [float(load[0]), float(load[-1])], "S_range": [float(S[0]), float(S[-1])],
        "resolution": [n_load, n_S], "spacing": "log", "wall": wall, "method": r.method, "rtol": rtol,
        "max_nodes": max_nodes, "darcy_tol": asymptotics.DARCY_TOL, "plateau_tol": asymptotics.PLATEAU_TOL,
        "strain_limit": STRAIN_LIMIT, "row_order": "load-major (all S for the first load value, then the next)",
        "regime_values": list(asymptotics.REGIMES) + ["none"],
        "regime_none": "no converged solution; see status (no-steady-state or not-converged)",
        "transect_S": tS.tolist(), "counts": m.counts(), "elapsed_s": round(r.elapsed_s, 3),
        "edge_P": None if edge is None else [None if not np.isfinite(v) else float(v) for v in edge[:n_S]],
        "beadflow_version": __version__,
    }
    return m


def _column_edges(S, T, Phi, L, wall="membrane", *, split=False):
    """The edge of existence of each column (NaN where not located) and the
    :class:`~beadflow.model.edge.cache.EdgeCache` of them that the map's workers get (their u form starts
    the points next to the edge from these edges' solutions).

    ``split``: the odd columns in a forked child while this process does the even ones (the edges of a
    batch agree with those of its halves to rounding, about 1e-13).
    """
    from beadflow.model.steady.solver import SteadySolver

    if split and S.size > 1:
        odd = forked.start(_column_edges, S[1::2], T, Phi, L, wall)
        even_P, known = _column_edges(S[0::2], T, Phi, L, wall)
        odd_P, odd_known = odd()
        known.merge(odd_known)
        edge = np.empty(S.size)
        edge[0::2], edge[1::2] = even_P, odd_P
        return edge, known
    solver = SteadySolver()
    e = solver.existence_limit(S, T, Phi, L=L, wall=wall, rtol=EDGE_RTOL)
    return np.where(e.converged, e.P, np.nan), solver.edges


# ---------------------------------------------------------------------------------------------- marks
@dataclass
class Mark:
    """A point (or a row of points) to mark on a map: ``S`` and the load value(s) of the vertical axis."""

    S: object
    load: object
    label: str
    marker: str = "*"
    color: str = "crimson"
    size: float = 140.0


def scene_mark(run, E_s: float, plane: str = "P-S", *, label: str | None = None, color: str = "crimson") -> Mark:
    """The points of a lab run on a map: its S at skeleton modulus ``E_s`` and P of each pressure step.

    Parameters
    ----------
    run : path
        A raw run folder (its logs are analysed to find the steps, as ``beadflow ingest`` does) or an
        ingest output folder (``steps.csv``).
    E_s : float
        Skeleton Young's modulus (Pa), e.g. the fitted or the true value.
    plane : {"P-S", "L-S"}
        On a ``P-S`` map every step is marked at its ``P``; on an ``L-S`` map the run's ``L``.

    Raises
    ------
    InputError
        The run has no wall properties (a rigid run has no finite S) or cannot be read.
    """
    from beadflow.lab import Scene, analyse_run, load_steps

    run = Path(run)
    if (run / "steps.csv").exists():
        scene, table = load_steps(run)
    else:
        scene = Scene.load(run)
        table = analyse_run(scene).table
    if not scene.has_wall_properties:
        raise InputError("this run has no [wall] table (a rigid run has no finite S to mark); "
                         "mark a flexible run", path=scene.source, key="wall")
    p = np.asarray(table["p_inlet_Pa"], dtype=float)
    p = p[np.isfinite(p)]
    g = scene.groups(E_s, p)
    name = label or f"{scene.run_id} ($E_s$ = {E_s:.3g} Pa; L = {g['L']:.3g}, T = {g['T']:.3g})"
    if plane == "P-S":
        return Mark(S=np.full(p.size, g["S"]), load=np.asarray(g["P"]), label=name, marker="o", color=color,
                    size=22.0)
    return Mark(S=g["S"], load=g["L"], label=name, color=color)

