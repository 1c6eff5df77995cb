"""Results of a steady solve: flow rate, profiles, validity diagnostics, and how they were computed.

A :class:`SteadyResult` holds arrays of the broadcast shape of the inputs (plain Python scalars for
scalar input). It reports itself and turns into a plain dictionary and back; files and tables are
:mod:`beadflow.results_io` (the model writes no files).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from beadflow.serialize import jsonable

#: Small-strain validity bound used by the paper (max |eps_zz|).
STRAIN_LIMIT = 0.2

#: Every per-point field and its dtype, in order (the one place they are declared).
FIELD_DTYPES = {
    "P": float, "L": float, "S": float, "T": float, "Phi": float,
    "Q": float, "Q_darcy": float, "Q_plateau": float, "Q_asymptotic": float, "asymptotic_valid": bool,
    "varphi": float, "max_strain": float, "contact_margin": float, "contact_ok": bool, "compacted": bool,
    "valid_small_strain": bool, "regime": object, "length_change": float, "nodes": int, "iterations": int,
    "estimated_rel_error": float, "status": object, "chi_treatment": object,
}
SCALAR_FIELDS = tuple(FIELD_DTYPES)
STRING_FIELDS = tuple(k for k, v in FIELD_DTYPES.items() if v is object)
BOOL_FIELDS = tuple(k for k, v in FIELD_DTYPES.items() if v is bool)
INT_FIELDS = tuple(k for k, v in FIELD_DTYPES.items() if v is int)


def field_array(name: str, values) -> np.ndarray:
    """``values`` as an array of the declared dtype of field ``name``."""
    return np.asarray(values).astype(FIELD_DTYPES[name])
PROFILE_FIELDS = ("phi", "chi", "p", "D_z", "u_z", "eps_zz")


@dataclass
class SteadyResult:
    """Flow rate, profiles and diagnostics of the reduced model (dimensionless).

    Attributes
    ----------
    Q : float or ndarray
        Flow-rate magnitude in the paper's scaling, pi included (``Q* = Q eps^2 k_bar E_s l0 / mu``).
    Q_darcy, Q_plateau : float or ndarray
        Undeformable (Darcy) flow ``pi (P + L) Phi^3/(1-Phi)^2`` and Hewitt's plateau ``W(Phi)``.
    Q_asymptotic : float or ndarray
        The paper's eq. asympflowrate (meaningful where ``asymptotic_valid``).
    varphi : float or ndarray
        Outlet porosity (eq. varphieqn).
    max_strain : float or ndarray
        ``max_z |eps_zz|``, ``eps_zz = (phi - Phi)/(1 - Phi) - 2 chi``.
    contact_margin : float or ndarray
        ``min_z [P + L(1-z) + 2G (phi-Phi)/(1-Phi) - 6G chi]`` (eq. contcondnond); ``>= 0`` keeps contact.
    compacted : bool or ndarray
        ``phi <= Phi`` everywhere (needed for granular packings).
    valid_small_strain : bool or ndarray
        ``max_strain <= 0.2``.
    regime : str or ndarray
        ``darcy``, ``sub-darcy``, ``plateau`` or ``super-darcy`` (regime-map caption).
    length_change : float or ndarray
        ``D_z(1)``: change of the bed height over its initial height.
    nodes, iterations, estimated_rel_error, status, chi_treatment :
        How the point was solved; ``status`` is ``ok``, ``not-converged`` or ``no-steady-state``.
    z : ndarray
        Nodes of the profiles (clustered at both ends).
    profiles : dict
        ``phi, chi, p`` (pore pressure), ``D_z`` (axial displacement), ``u_z`` (magnitude of the
        Eulerian axial Darcy velocity ``(1 + eps_zz) (1-phi)/(1-Phi) |Q|/pi``), ``eps_zz``; each of shape
        ``shape + (len(z),)``. Empty when profiles were not kept.
    """

    P: object
    L: object
    S: object
    T: object
    Phi: object
    Q: object
    Q_darcy: object
    Q_plateau: object
    Q_asymptotic: object
    asymptotic_valid: object
    varphi: object
    max_strain: object
    contact_margin: object
    contact_ok: object
    compacted: object
    valid_small_strain: object
    regime: object
    length_change: object
    nodes: object
    iterations: object
    estimated_rel_error: object
    status: object
    chi_treatment: object
    wall: str = "membrane"
    method: str = "kirchhoff"
    effects: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    rtol: float = 1e-8
    elapsed_s: float = 0.0
    warnings: list = field(default_factory=list)
    z: np.ndarray | None = None
    profiles: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ access
    @property
    def shape(self):
        return np.shape(self.Q)

    @property
    def converged(self):
        st = np.asarray(self.status)
        out = st == "ok"
        return bool(out) if out.ndim == 0 else out

    def __len__(self):
        return int(np.size(self.Q)) if np.ndim(self.Q) else 1

    def __getitem__(self, idx) -> "SteadyResult":
        """One point (or a slice) of a batch result."""
        if not np.ndim(self.Q):
            raise TypeError("a scalar result cannot be indexed")
        kw = {}
        for name in SCALAR_FIELDS:
            v = np.asarray(getattr(self, name))[idx]
            kw[name] = v.item() if isinstance(v, np.generic) or (isinstance(v, np.ndarray) and v.ndim == 0) else v
        prof = {k: np.asarray(v)[idx] for k, v in self.profiles.items()}
        return SteadyResult(**kw, wall=self.wall, method=self.method, effects=dict(self.effects),
                            options=dict(self.options), rtol=self.rtol, elapsed_s=self.elapsed_s,
                            warnings=list(self.warnings), z=self.z, profiles=prof)

    # ------------------------------------------------------------------ export
    def to_dict(self, profiles: bool = False) -> dict:
        """JSON-ready dictionary (lists for batch results)."""
        out = {}
        for name in SCALAR_FIELDS:
            out[name] = jsonable(getattr(self, name))
        out["wall"] = self.wall
        out["method"] = self.method
        out["effects"] = self.effects
        out["options"] = self.options
        out["rtol"] = self.rtol
        out["elapsed_s"] = self.elapsed_s
        out["warnings"] = list(self.warnings)
        if profiles and self.profiles:
            out["z"] = jsonable(self.z)
            out["profiles"] = {k: jsonable(v) for k, v in self.profiles.items()}
        return out

    def to_json(self, **kw) -> str:
        return json.dumps(self.to_dict(**kw), allow_nan=False)

    @classmethod
    def from_dict(cls, d: dict) -> "SteadyResult":
        """Inverse of :meth:`to_dict` (``None`` back to NaN; lists back to arrays of the declared dtypes)."""
        scalar = not isinstance(d["Q"], list)
        kw = {}
        for name in SCALAR_FIELDS:
            v = d[name]
            if FIELD_DTYPES[name] is float:
                v = np.where(np.equal(np.asarray(v, dtype=object), None), np.nan, np.asarray(v, dtype=object))
            a = field_array(name, v)
            kw[name] = a.item() if scalar else a
        prof = {k: np.asarray(np.where(np.equal(np.asarray(v, dtype=object), None), np.nan, v), dtype=float)
                for k, v in d.get("profiles", {}).items()}
        z = np.asarray(d["z"], dtype=float) if d.get("z") is not None else None
        return cls(**kw, wall=d["wall"], method=d["method"], effects=d["effects"], options=d["options"],
                   rtol=d["rtol"], elapsed_s=d["elapsed_s"], warnings=list(d["warnings"]), z=z, profiles=prof)

    def profile(self, name: str, z):
        """A profile evaluated anywhere in [0, 1] by Chebyshev interpolation (single point)."""
        from beadflow.model import chebyshev as cheb

        values = np.asarray(self.profiles[name])
        if self.z is not None and len(self.z) == values.shape[-1] and np.allclose(self.z, cheb.nodes(len(self.z) - 1)):
            return cheb.interpolate(values, z)
        return np.interp(z, self.z, values)

    def summary(self) -> str:
        """A few readable lines about a single point."""
        if np.ndim(self.Q):
            return f"{len(self)} points, wall={self.wall}, method={self.method}, " \
                   f"{int(np.sum(self.converged))} converged, elapsed {self.elapsed_s:.3g} s"
        flags = []
        if not self.valid_small_strain:
            flags.append(f"max strain {self.max_strain:.3g} > {STRAIN_LIMIT}")
        if not self.contact_ok:
            flags.append("wall contact lost")
        if not self.compacted:
            flags.append("dilated somewhere (phi > Phi)")
        lines = [
            f"P={self.P:g} L={self.L:g} S={self.S:g} T={self.T:g} Phi={self.Phi:g}  wall={self.wall} method={self.method}",
            f"Q = {self.Q + 0.0:.10g}   (Darcy {self.Q_darcy + 0.0:.6g}, plateau {self.Q_plateau:.6g}; regime {self.regime})",
            f"max |eps_zz| = {self.max_strain:.4g}, contact margin = {self.contact_margin:.4g}, "
            f"outlet porosity = {self.varphi:.4g}",
            f"nodes {self.nodes}, iterations {self.iterations}, estimated rel. error {self.estimated_rel_error:.2g}, "
            f"{self.elapsed_s * 1e3:.3g} ms, status {self.status}",
        ]
        laws = {k: self.effects.get(k) for k in ("elastic_law", "permeability_law")}
        if laws != {"elastic_law": "mackenzie", "permeability_law": "kozeny-carman"} and None not in laws.values():
            lines.insert(1, f"laws: elastic {laws['elastic_law']}, permeability {laws['permeability_law']}")
        if flags:
            lines.append("validity: " + "; ".join(flags))
        for w in self.warnings:
            lines.append("warning: " + w)
        return "\n".join(lines)


