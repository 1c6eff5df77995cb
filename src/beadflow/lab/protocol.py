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
