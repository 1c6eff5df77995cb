"""Regime maps over the exponents of the power-law family: the (n, S) plane at fixed P, and (n, m) at fixed S.

The family (Bouckley et al.): stiffness ``M = (4/9) phi^-n`` (``n = 1`` is Mackenzie), permeability
``k = phi^m`` or Kozeny-Carman (``k ~ phi^3`` as ``phi -> 0``). Rows are ``n`` (linear axis), columns
``S`` (log) or ``m`` (linear); each point is one steady solve with its own closure
(:func:`beadflow.solve` with ``elastic_law="power:n=<n>"``), classified as the (P, S) map classifies
(:mod:`beadflow.maps.regime`).

The rigid limit, derived (docs/laws-gallery.md): on a rigid wall ``Q = W(Phi) - W(varphi)`` with
``W' = a = pi lam sigma' ~ A phi^(m - n - 1)`` as ``phi -> 0``, ``A = 4 pi n Phi / (9 (1 - Phi)^2)``, and the
outlet porosity ``varphi ~ (4 Phi / (9 (1 - Phi) (P + L)))^(1/n) -> 0`` as ``P + L`` grows. So a plateau
exists exactly when ``m > n`` (type-2 media; :func:`plateau_exists`); for ``n > m`` the flow grows like
``(P + L)^(1 - m/n)`` and for ``n = m`` like ``(A/n) ln(P + L)`` (type-1; :func:`rigid_growth`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from beadflow.errors import OptionError
from beadflow.maps.regime import COLUMNS, MAP_MAX_NODES, MAP_RTOL, S_RANGE, RegimeMap, axis, _check_range
from beadflow.model import asymptotics
from beadflow.model.result import STRAIN_LIMIT

EXPONENT_PLANES = ("n-S", "n-m")
#: Default axis ranges: the stiffness exponent spans both classes of Kozeny-Carman (boundary n = 3).
N_RANGE = (0.25, 4.5)
M_RANGE = (1.0, 5.0)
#: The fixed groups' defaults: a pressure well into compaction on a rigid wall, and a stiff-ish wall.
P_DEFAULT = 100.0
S_DEFAULT = 1e3
#: Default resolutions (30-60 s on two shared cores at load 7-8).
RESOLUTION = (20, 20)


def permeability_exponent(permeability_law: str | None) -> float:
    """``m`` of ``k ~ phi^m`` as ``phi -> 0``: 3 for Kozeny-Carman, ``m`` for ``power:m=<m>``."""
    from beadflow.model.laws import parse_permeability

    return float(parse_permeability(permeability_law or "kozeny-carman").exponent)


def plateau_exists(n, m):
    """Whether a rigid tube's flow plateaus as the pressure grows (type-2): ``m > n``. Derived: ``W`` stays
    finite as the outlet porosity goes to 0 exactly when ``a ~ phi^(m - n - 1)`` is integrable there."""
    return np.asarray(m, dtype=float) > np.asarray(n, dtype=float)


def rigid_growth(n, m):
    """The large-pressure growth of the rigid flow, ``Q ~ (P + L)^gamma``: ``gamma = 1 - m/n`` for ``n > m``, 0
    for ``n <= m`` (``n = m``: logarithmic, ``Q ~ (A/n) ln(P + L)``; ``n < m``: the plateau)."""
    n, m = np.asarray(n, dtype=float), np.asarray(m, dtype=float)
    return np.where(n > m, 1.0 - m / np.where(n > 0, n, 1.0), 0.0)


def log_slope_coefficient(Phi):
    """``A/n = 4 pi Phi / (9 (1 - Phi)^2)``: the rate of the logarithmic growth ``Q ~ (A/n) ln P`` at ``n = m``
    (the paper's ``kappa``)."""
    return 4.0 * np.pi * Phi / (9.0 * (1.0 - Phi) ** 2)


@dataclass
class ExponentMap(RegimeMap):
    """A regime map over exponents: :class:`~beadflow.maps.regime.RegimeMap` with ``load`` the ``n`` of each
    row and ``S`` the columns' ``S`` (plane ``n-S``) or ``m`` (plane ``n-m``).

    Attributes (besides those of RegimeMap)
    ----------------------------------------
    m : ndarray
        The permeability exponent of each point (``(len(n), len(columns))``; 3 for Kozeny-Carman's
        small-porosity behaviour).
    """

    m: np.ndarray | None = None

    @property
    def n(self) -> np.ndarray:
        return self.load

    @property
    def load_name(self) -> str:
        return "n"

    @property
    def column_name(self) -> str:
        return self.plane.split("-")[1]

    def columns(self) -> dict:
        """The long-form table: ``n``, ``m`` (the small-porosity exponent), then :data:`COLUMNS`."""
        r = self.result
        n = np.repeat(self.load[:, None], len(self.S), axis=1)
        return {"n": n.ravel(), "m": np.ravel(self.m), "type": np.where(plateau_exists(n, self.m), "type-2", "type-1").ravel(),
                **{c: np.ravel(np.asarray(getattr(r, c))) for c in COLUMNS}}


def compute_exponent_map(plane: str = "n-S", *, P: float = P_DEFAULT, L: float = 0.0, S: float | None = None,
                         T: float = 1e-4, Phi: float = 0.05, resolution=RESOLUTION, n_range=N_RANGE,
                         S_range=S_RANGE, m_range=M_RANGE, permeability_law: str | None = None,
                         wall: str = "membrane", rtol: float = MAP_RTOL, max_nodes: int = MAP_MAX_NODES,
                         executor: str = "process", workers: int | None = None, scheduler=None,
                         progress=None) -> ExponentMap:
    """The regime of every point of an exponent grid.

    Parameters
    ----------
    plane : {"n-S", "n-m"}
        ``n-S``: the stiffness exponent against the stiffness ratio at fixed ``P`` (permeability
        ``permeability_law``, default Kozeny-Carman); ``n-m``: against the permeability exponent of
        ``k = phi^m`` at fixed ``P`` and ``S`` (default :data:`S_DEFAULT`).
    P, L, T, Phi : float
        The fixed groups.
    resolution : int or (int, int)
        Points along ``n`` and along the other axis (at least 2 each).
    n_range, S_range, m_range : (float, float)
        Axis ranges (``n`` and ``m`` linear, ``S`` log-spaced).
    wall, rtol, max_nodes, executor, workers, scheduler, progress :
        As :func:`beadflow.maps.compute_map` (``progress(k)``: ``k`` more points finished). The ``n-S`` plane
        solves a row per sweep on ``executor``; the ``n-m`` plane, a closure per point, solves serially.

    Returns
    -------
    ExponentMap
    """
    from beadflow.sweep import sweep

    if plane not in EXPONENT_PLANES:
        raise OptionError("plane", plane, EXPONENT_PLANES)
    if wall not in ("membrane", "coupled"):
        raise OptionError("wall", wall, ("membrane", "coupled"))
    nn, nx = (resolution, resolution) if np.ndim(resolution) == 0 else tuple(resolution)
    if int(nn) != nn or int(nx) != nx or nn < 2 or nx < 2:
        raise OptionError("resolution", resolution, message=f"resolution={resolution!r}; need integers >= 2")
    nn, nx = int(nn), int(nx)
    for name, value in (("P", P), ("L", L), ("T", T)):
        if not (np.isfinite(value) and value >= 0):
            raise OptionError(name, value, message=f"{name}={value!r}; need a finite value >= 0")
    if not 0 < Phi < 1:
        raise OptionError("Phi", Phi, message=f"Phi={Phi!r}; need 0 < Phi < 1")
    n_lo, n_hi = _linear_range("n_range", n_range)
    n = np.linspace(n_lo, n_hi, nn)
    if plane == "n-S":
        if S is not None:
            raise OptionError("S", S, message="S is the horizontal axis of the n-S plane and cannot also be fixed")
        x = axis(*_check_range("S_range", S_range), nx)
        m_small = np.full((nn, nx), permeability_exponent(permeability_law))
        laws = [[(f"power:n={v:.12g}", permeability_law)] for v in n]  # one closure per row
    else:
        if permeability_law is not None:
            raise OptionError("permeability_law", permeability_law, message="the n-m plane sets k = phi^m itself")
        S = S_DEFAULT if S is None else float(S)
        if not (np.isfinite(S) and S > 0):
            raise OptionError("S", S, message=f"S={S!r}; need a positive finite stiffness ratio")
        x = np.linspace(*_linear_range("m_range", m_range), nx)
        m_small = np.repeat(x[None, :], nn, axis=0)
        laws = [[(f"power:n={v:.12g}", f"power:m={w:.12g}") for w in x] for v in n]
    fields = {c: np.empty((nn, nx), dtype=object if c in ("regime", "status") else float) for c in COLUMNS}
    t0 = time.perf_counter()
    method = None
    for i, row in enumerate(laws):
        for j, (el, perm) in enumerate(row):
            cols = slice(None) if plane == "n-S" else slice(j, j + 1)
            Sv = x if plane == "n-S" else np.array([S])
            r = sweep(P, L=L, S=Sv, T=T, Phi=Phi, wall=wall, rtol=rtol, max_nodes=max_nodes,
                      elastic_law=el, permeability_law=perm,
                      executor=executor if plane == "n-S" else "serial", workers=workers, scheduler=scheduler,
                      progress=progress)
            method = r.method
            for c in COLUMNS:
                fields[c][i, cols] = np.broadcast_to(np.asarray(getattr(r, c)), Sv.shape)
    result = SimpleNamespace(**fields, elapsed_s=time.perf_counter() - t0, method=method)
    fixed = {"P": float(P), "L": float(L), "T": float(T), "Phi": float(Phi)}
    if plane == "n-m":
        fixed["S"] = float(S)
    m = ExponentMap(plane=plane, load=n, S=x, fixed=fixed, result=result, m=m_small)
    from beadflow._version import __version__

    m.settings = {
        "kind": "beadflow exponent regime map", "plane": plane, "vertical_axis": "n", "horizontal_axis": plane[2:],
        **fixed, "elastic_law": "power:n=<row>",
        "permeability_law": (permeability_law or "kozeny-carman") if plane == "n-S" else "power:m=<column>",
        "n_range": [float(n[0]), float(n[-1])], f"{plane[2:]}_range": [float(x[0]), float(x[-1])],
        "resolution": [nn, nx], "spacing": {"n": "linear", plane[2:]: "log" if plane == "n-S" else "linear"},
        "wall": wall, "method": method, "rtol": rtol, "max_nodes": max_nodes, "darcy_tol": asymptotics.DARCY_TOL,
        "plateau_tol": asymptotics.PLATEAU_TOL, "strain_limit": STRAIN_LIMIT,
        "rigid_limit": "plateau (type-2) exactly when m > n; boundary n = m (derived, docs/laws-gallery.md)",
        "row_order": "n-major (all columns for the first n, then the next)",
        "regime_values": list(asymptotics.REGIMES) + ["none"], "counts": m.counts(),
        "elapsed_s": round(result.elapsed_s, 3), "beadflow_version": __version__,
    }
    return m


def _linear_range(name, rng):
    lo, hi = (float(v) for v in rng)
    if not (0 < lo < hi and np.isfinite(hi)):
        raise OptionError(name, rng, message=f"{name}={tuple(rng)!r}; need 0 < low < high")
    return lo, hi


__all__ = ["EXPONENT_PLANES", "N_RANGE", "M_RANGE", "P_DEFAULT", "S_DEFAULT", "RESOLUTION", "ExponentMap",
           "compute_exponent_map", "permeability_exponent", "plateau_exists", "rigid_growth", "log_slope_coefficient"]
