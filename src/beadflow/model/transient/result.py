"""The result of a time-dependent run: histories, profiles, per-hold settling, and its JSON form."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from beadflow.model.transient.column import N_DEFAULT, RTOL_DEFAULT
from beadflow.model.transient.protocol import Protocol
from beadflow.model.transient.settling import SETTLING_KEYS
from beadflow.serialize import jsonable


#: What the fields of :meth:`TransientResult.to_dict` mean (written into the JSON beside them).
DESCRIPTION = {
    "t": "output times, in mu l0^2/(k_bar E_s)",
    "P": "imposed pressure P*/E_s at t",
    "Q_out": "signed outflow (pi included; Q* = Q k_bar E_s r0^2/(mu l0)), positive towards the outlet; negative "
             "when the model draws water back in through the outlet (an unloading step), which a free-draining "
             "outlet cannot supply",
    "Q_in": "signed inflow at the inlet, positive towards the outlet",
    "volume_change": "change of the bed's volume since t = 0 (the fluid it took up)",
    "fluid_expelled": "int_0^t Q_out dt (signed)",
    "fluid_in": "int_0^t Q_in dt (signed)",
    "length_change": "bed height change over its initial height",
    "holds": "per hold: steady and hold-end flow, bias, settling times, settled, unloading (Q_out < 0 somewhere "
             "in the hold) and Q_out_min",
}


@dataclass
class TransientResult:
    """Histories and profiles of a time-dependent run (dimensionless; time in ``mu l0^2/(k_bar E_s)``).

    Attributes
    ----------
    t : ndarray
        Output times.
    P : ndarray
        Imposed pressure at ``t``.
    Q_out, Q_in : ndarray
        Signed flow rates at the outlet (what the balance sees) and at the inlet, pi included
        (``Q* = Q eps^2 k_bar E_s l0 / mu``): positive towards the outlet. After an unloading step the
        decompacting bed takes fluid up through both ends, so ``Q_out`` can be negative: the model then
        draws water back in through the outlet, which a free-draining outlet (a beaker on a balance)
        cannot supply (such holds have ``unloading = True``).
    volume_change : ndarray
        Change of the bed's volume since ``t = 0``, ``pi int (J - J(0)) dz`` (the fluid it took up).
    fluid_expelled : ndarray
        ``int_0^t Q_out dt`` (the integrator's own quadrature).
    fluid_in : ndarray
        ``int_0^t Q_in dt``.
    length_change : ndarray
        ``int_0^1 eps_zz dz``: bed height change over its initial height (as the steady ``length_change``).
    z : ndarray
        Points of the profiles: outlet 0, the cell centres, inlet 1.
    phi : ndarray
        ``phi(z, t)``, shape ``(len(t), len(z))``.
    holds : list of dict
        Per hold: ``t_start``, ``t_end``, ``P``, ``P_before``, ``Q_steady`` (steady solver at ``P``),
        ``Q_end`` (model at hold end), ``bias`` (``Q_end/Q_steady - 1``), ``settling_time``
        ``{"1%": ..., "0.1%": ...}`` (time after the step to come and stay within that fraction of
        ``Q_steady``; NaN if the hold ended first), ``settled`` (the same keys, bool), ``unloading``
        (the outflow turns negative within the hold) and ``Q_out_min``.
    estimated_rel_error : float
        Max over ``t`` of the relative difference of ``Q_out``/``Q_in`` from a rerun at half the cells and
        ten times the time tolerance (NaN if not estimated).
    status : str
        ``"ok"``.
    diagnostics : dict
        ``phi_min``, ``phi_max``, ``max_strain``, ``balance_residual`` (relative), steps, cells, ...
    """

    t: np.ndarray
    P: np.ndarray
    Q_out: np.ndarray
    Q_in: np.ndarray
    volume_change: np.ndarray
    fluid_expelled: np.ndarray
    fluid_in: np.ndarray
    length_change: np.ndarray
    z: np.ndarray
    phi: np.ndarray
    holds: list
    groups: dict
    wall: str
    protocol: Protocol
    estimated_rel_error: float = float("nan")
    status: str = "ok"
    elapsed_s: float = 0.0
    rtol: float = RTOL_DEFAULT
    cells: int = N_DEFAULT
    diagnostics: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    _ARRAYS = ("t", "P", "Q_out", "Q_in", "volume_change", "fluid_expelled", "fluid_in", "length_change", "z", "phi")

    @property
    def Q_steady(self) -> float:
        """Steady flow at the final pressure (steady solver)."""
        return self.holds[-1]["Q_steady"] if self.holds else float("nan")

    @property
    def settling_time(self) -> dict:
        """Settling times of the last hold, ``{"1%": t, "0.1%": t}`` (time after its step)."""
        return dict(self.holds[-1]["settling_time"]) if self.holds else {k: float("nan") for k in SETTLING_KEYS}

    def to_dict(self) -> dict:
        """Data only (lists and numbers; NaN as None), inverse of :meth:`from_dict`."""
        d = {k: getattr(self, k) for k in self._ARRAYS}
        d.update(holds=self.holds, groups=self.groups, wall=self.wall, protocol=self.protocol.to_dict(),
                 estimated_rel_error=self.estimated_rel_error, status=self.status, elapsed_s=self.elapsed_s,
                 rtol=self.rtol, cells=self.cells, diagnostics=self.diagnostics, warnings=list(self.warnings))
        d["description"] = DESCRIPTION
        return jsonable(d)

    @classmethod
    def from_dict(cls, d) -> "TransientResult":
        def arr(v):
            return np.array([np.nan if x is None else x for x in np.ravel(v)] if np.ndim(v) <= 1 else
                            [[np.nan if x is None else x for x in row] for row in v], dtype=float)

        def unnone(x):
            if isinstance(x, dict):
                return {k: unnone(v) for k, v in x.items()}
            if isinstance(x, list):
                return [unnone(v) for v in x]
            return float("nan") if x is None else x

        kw = {k: arr(d[k]) for k in cls._ARRAYS}
        kw["phi"] = kw["phi"].reshape(len(kw["t"]), len(kw["z"]))
        return cls(**kw, holds=unnone(d["holds"]), groups=d["groups"], wall=d["wall"],
                   protocol=Protocol.from_dict(d["protocol"]), estimated_rel_error=unnone(d["estimated_rel_error"]),
                   status=d["status"], elapsed_s=d["elapsed_s"], rtol=d["rtol"], cells=d["cells"],
                   diagnostics=unnone(d["diagnostics"]), warnings=list(d.get("warnings", [])))

    def summary(self) -> str:
        lines = [f"transient, wall {self.wall}: {len(self.holds)} hold(s), t_end = {self.t[-1]:.6g}, "
                 f"status {self.status}, est. rel. error {self.estimated_rel_error:.2g}, {self.elapsed_s:.3g} s"]
        for k, h in enumerate(self.holds):
            st = h["settling_time"]
            fmt = lambda v: "not settled" if not np.isfinite(v) else f"{v:.4g}"
            lines.append(f"  hold {k + 1}: P {h['P_before']:.4g} -> {h['P']:.4g}, Q_steady {h['Q_steady']:.6g}, "
                         f"Q_end {h['Q_end']:.6g} (bias {h['bias']:+.2e}), settling 1% {fmt(st['1%'])}, 0.1% {fmt(st['0.1%'])}")
        return "\n".join(lines)
