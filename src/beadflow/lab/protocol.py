"""Time in the lab and in the model: the poroelastic time unit of a scene, and step protocols for it.

The time-dependent model (:mod:`beadflow.model.transient`) counts time in ``mu l0^2 / (k_bar E_s)``
(the paper's velocity scale ``k_bar E_s/(mu l0)`` over the length ``l0``). A scene knows ``mu``, ``l0``
and ``k_bar``; ``E_s`` comes from a fit or a prior. Times given as text go through the pint registry
(:func:`beadflow.units.to_si`), so ``"30 s"`` and ``"0.5 min"`` are the same hold.
"""
from __future__ import annotations

import numpy as np

from beadflow.errors import InputError
from beadflow.units import to_si


def time_scale(scene, E_s) -> float:
    """``mu l0^2 / (k_bar E_s)`` in seconds: the model's unit of time for this scene and ``E_s`` (Pa)."""
    E_s = float(E_s)
    if not E_s > 0:
        raise InputError(f"E_s must be positive, got {E_s:g} Pa")
    return scene.mu * scene.l0**2 / (scene.k_bar * E_s)


def seconds(value, *, key: str = "time") -> float:
    """A time as SI seconds: a number (already seconds) or a string with units (``"30 s"``)."""
    if isinstance(value, str):
        return to_si(value, "[time]", key=key)
    return float(value)


def to_model_time(scene, t, E_s):
    """Seconds (array or text with units) to the model's dimensionless time."""
    t = seconds(t) if isinstance(t, str) else np.asarray(t, dtype=float)
    return t / time_scale(scene, E_s)


def to_seconds(scene, t, E_s):
    """The model's dimensionless time to seconds."""
    return np.asarray(t, dtype=float) * time_scale(scene, E_s)


def step_protocol(scene, E_s, p_inlet, hold, *, p0: float = 0.0):
    """A :class:`~beadflow.model.transient.Protocol` of holds at inlet pressures ``p_inlet`` (Pa), each
    ``hold`` long (seconds, or text with units; one value or one per step), from the steady state at ``p0`` (Pa)."""
    from beadflow.model.transient import Protocol

    p = np.atleast_1d(np.asarray(p_inlet, dtype=float))
    holds = [seconds(h) for h in hold] if isinstance(hold, (list, tuple, np.ndarray)) else [seconds(hold)] * p.size
    if len(holds) != p.size:
        raise InputError(f"{len(holds)} holds for {p.size} pressures")
    unit = time_scale(scene, E_s)
    return Protocol.from_steps([(float(scene.P(pi, E_s)), h / unit) for pi, h in zip(p, holds)],
                               P0=float(scene.P(p0, E_s)))


#: Default inlet set points of a suggested protocol (mbar): 20 to 400 mbar in 18 geometric steps,
#: the paper's protocol shape (increasing steps, each held).
DEFAULT_SET_POINTS_MBAR = tuple(float(f"{20.0 * (400.0 / 20.0) ** (k / 17):.3g}") for k in range(18))


def plan(scene, E_s, Phi, set_points_Pa=None, *, target: float = 1e-3, window=None, margin: float = 1.25,
         cells: int = 96):
    """Hold time each step needs for its flow to settle to ``target`` of the steady flow, and a step list.

    The time-dependent model is run through the steps (from rest, each held long enough to settle:
    ``3 ln(2/target)`` slowest relaxation times), with the scene's wall and groups at ``E_s`` (Pa) and
    ``Phi``; the inlet pressure is the set point plus the reservoir head at its initial level.
    Ingest drops the scene's ``[protocol] settle`` seconds after each step and averages the rest of the
    hold (at least ``min_window``); so the suggested hold is ``max(margin * settling, settle)`` plus the
    averaging ``window`` (default the scene's ``min_window``), rounded up to whole seconds, and
    ``settle_ok`` says whether the scene's ``settle`` already covers the settling time.

    Returns
    -------
    list of dict
        ``set_point_Pa, P, settling_s, hold_s, settle_ok`` per step; ``settling_s`` is for ``target``.
    """
    from beadflow.model.transient import Protocol, _level_key, relaxation_time, simulate

    if not (0 < target < 1):
        raise InputError(f"the target steadiness must be a fraction in (0, 1), got {target:g}")
    sp = np.asarray(DEFAULT_SET_POINTS_MBAR if set_points_Pa is None else set_points_Pa, dtype=float)
    if set_points_Pa is None:
        sp = sp * 100.0
    if sp.size == 0 or np.any(sp < 0):
        raise InputError("set points must be >= 0 Pa, at least one")
    win = seconds(window) if window is not None else float(scene.min_window)
    head = scene.head_pressure(scene.level0)
    g = scene.groups(E_s)
    wall = scene.model_wall
    hold = 3.0 * np.log(2.0 / target) * relaxation_time(Phi)
    proto = Protocol.from_steps([(float(scene.P(p + head, E_s)), hold) for p in sp], P0=float(scene.P(head, E_s)))
    kw = dict(L=g["L"], Phi=Phi, wall=wall)
    if wall != "rigid":
        kw.update(S=g["S"], T=g["T"])
    r = simulate(proto, cells=cells, settling_levels=(target,), error_estimate=False, **kw)
    unit = time_scale(scene, E_s)
    key = _level_key(target)
    out = []
    for p, h in zip(sp, r.holds):
        st = h["settling_time"][key] * unit
        need = max(margin * st, scene.settle) + win
        out.append(dict(set_point_Pa=float(p), P=h["P"], settling_s=float(st),
                        hold_s=float(np.ceil(need)) if np.isfinite(st) else float("nan"),
                        settle_ok=bool(np.isfinite(st) and st <= scene.settle)))
    return out
