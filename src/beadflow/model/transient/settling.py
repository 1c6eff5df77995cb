"""Settling after each step: the per-hold settling times, and the linear theory they are checked against."""
from __future__ import annotations

import numpy as np

from beadflow.errors import OptionError
from beadflow.model.laws import make_closure

SETTLING_LEVELS = (1e-2, 1e-3)
SETTLING_KEYS = ("1%", "0.1%")


def _level_key(level: float) -> str:
    return f"{100.0 * level:g}%"


def _settling(run, protocol, Q_steady_of, levels=SETTLING_LEVELS):
    """Per hold: steady flow, hold-end flow, the settling times to each level and whether the outflow turns
    negative (an unloading step draws water back in through the outlet), sampled on the settling grid."""
    holds = []
    seg_of = np.concatenate([np.full(len(t), k) for k, t in enumerate(run["t_steps"])])
    seg_ta = np.array([sg[0] for sg in run["segments"]])
    seg_tb = np.array([sg[1] for sg in run["segments"]])
    t_steps = np.concatenate(run["t_steps"])
    Q_steps = np.concatenate(run["Q_steps"])
    for ta, tb, P, P_before in protocol.holds():
        Qss = Q_steady_of(P)
        Qss_before = Q_steady_of(P_before)
        # the samples inside the hold (at its start: the state just after the step)
        sel = np.flatnonzero((seg_ta[seg_of] >= ta) & (seg_tb[seg_of] <= tb))
        tt = t_steps[sel]
        Q = Q_steps[sel]
        scale = abs(Qss) if Qss != 0 else max(abs(Qss_before), 1e-300)
        dev = np.abs(Q - Qss) / scale
        st, ok = {}, {}
        for lev in levels:
            key = _level_key(lev)
            above = np.flatnonzero(dev > lev)
            if dev[-1] > lev:
                st[key], ok[key] = float("nan"), False
            elif above.size == 0:
                st[key], ok[key] = 0.0, True
            else:
                j = above[-1]
                # crossing between tt[j] and tt[j+1]: interpolate log(dev) linearly in t
                d0, d1 = np.log(dev[j]), np.log(max(dev[j + 1], 1e-300))
                frac = (d0 - np.log(lev)) / (d0 - d1) if d0 != d1 else 1.0
                st[key], ok[key] = float(tt[j] + frac * (tt[j + 1] - tt[j]) - ta), True
        holds.append(dict(t_start=ta, t_end=tb, P=P, P_before=P_before, Q_steady=Qss, Q_end=float(Q[-1]),
                          bias=float(Q[-1] / Qss - 1.0) if Qss != 0 else float("nan"),
                          settling_time=st, settled=ok, unloading=bool(np.min(Q) < 0.0),
                          Q_out_min=float(np.min(Q))))
    return holds


def consolidation_series(t, D, *, inlet: bool = False, terms: int | None = None):
    """Linear consolidation after a small step from rest: ``Q(t)/Q_ss`` at the outlet or inlet.

    ``1 + 2 sum_n exp(-n^2 pi^2 D t)`` (outlet) and ``1 + 2 sum_n (-1)^n exp(-n^2 pi^2 D t)`` (inlet), the
    solution of ``phi_t = D phi_zz`` with ``phi(0) = Phi - d``, ``phi(1) = Phi``, ``phi(z, 0) = Phi``.
    """
    t = np.asarray(t, dtype=float)
    tD = np.maximum(t * D, 1e-300)
    if terms is None:
        terms = int(np.ceil(np.sqrt(40.0 / (np.pi**2 * max(float(np.min(tD)), 1e-8))))) + 1
    n = np.arange(1, terms + 1)[:, None]
    sign = (-1.0) ** n if inlet else 1.0
    return 1.0 + 2.0 * np.sum(sign * np.exp(-(n**2) * np.pi**2 * tD[None, ...].reshape(1, -1)), axis=0).reshape(t.shape)


def linear_diffusivity(Phi, closure=None) -> float:
    """``D = k(Phi) M(Phi)`` times ``(1 - Phi)`` over ``J'``: the diffusivity of the linearised rigid problem.

    From ``dJ/dt = (1/pi) W''``: ``D = a(Phi) (1 - Phi)/pi``, which for the paper's closure is
    ``4 Phi^2 / (9 (1 - Phi)^2) = k(Phi) M(Phi)``.
    """
    if not (np.ndim(Phi) == 0 and np.isfinite(Phi) and 0 < Phi < 1):
        raise OptionError("Phi", Phi, message=f"Phi={Phi!r} is out of range; need 0 < Phi < 1 (the reference porosity)")
    closure = closure or make_closure()
    return float(closure.a(Phi, Phi) * (1.0 - Phi) / np.pi)


def relaxation_time(Phi, closure=None) -> float:
    """``1/(pi^2 D)``: the slowest decay time of the linearised rigid column (dimensionless).

    A small step settles to a fraction ``f`` of its flow in ``ln(2/f)`` of these; compaction lowers the
    diffusivity near the outlet, so large steps take somewhat longer (measured: ~1.4x at P = 100).
    """
    return 1.0 / (np.pi**2 * linear_diffusivity(Phi, closure))
