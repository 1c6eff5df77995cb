"""Pressure histories ``P(t)`` for the time-dependent model: steps, ramps and measured logs."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beadflow.errors import InputError


#: Largest pressure ``P*/E_s`` a history may hold: beyond it the outlet porosity (Mackenzie: ``Phi/(1 + 9P(1-Phi)/4)``)
#: is below ``Phi/20000``, a compaction far outside the reduced model's small strains.
P_MAX = 1e4
#: Longest history, in the time unit ``mu l0^2/(k_bar E_s)`` (a lab's unit is 0.01-1 s: years).
T_MAX = 1e9
#: Most knots in a history (the integrator restarts at each) and most samples a measured log may have.
MAX_KNOTS = 20_000
MAX_SAMPLES = 5_000_000


def _check_samples(t, P, where):
    """Finite, non-decreasing times within ``[0, T_MAX]`` after the first; pressures in ``[0, P_MAX]``; errors name
    the first bad sample (``where`` formats its index)."""
    bad = ~(np.isfinite(t) & np.isfinite(P))
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"the pressure history holds a non-finite time or pressure at {where.format(i=i)} "
                         f"(t = {t[i]:g}, P = {P[i]:g})")
    back = np.diff(t) < 0
    if np.any(back):
        i = int(np.flatnonzero(back)[0])
        raise InputError(f"pressure history times must not decrease: {where.format(i=i + 1)} has t = {t[i + 1]:g} "
                         f"< {t[i]:g} before it")
    if t[-1] - t[0] > T_MAX:
        raise InputError(f"the pressure history lasts {t[-1] - t[0]:g} time units; need <= {T_MAX:g} (mu l0^2/(k_bar E_s))")
    out = (P < 0) | (P > P_MAX)
    if np.any(out):
        i = int(np.flatnonzero(out)[0])
        raise InputError(f"pressure P = {P[i]:g} at {where.format(i=i)} is out of range; need 0 <= P <= {P_MAX:g} "
                         "(P*/E_s, the imposed drop)")


@dataclass
class Protocol:
    """A pressure history ``P(t)``: piecewise linear between knots (a step is two knots at one time).

    Attributes
    ----------
    t : ndarray
        Knot times (dimensionless, non-decreasing; equal times make a jump).
    P : ndarray
        Pressure ``P*/E_s`` at the knots.
    P0 : float
        Pressure of the steady state the run starts from (before ``t[0]``).
    """

    t: np.ndarray
    P: np.ndarray
    P0: float

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float).ravel()
        self.P = np.asarray(self.P, dtype=float).ravel()
        self.P0 = float(self.P0)
        if self.t.size < 1 or self.t.size != self.P.size:
            raise InputError("a pressure history needs as many times as pressures, at least one")
        if self.t.size > MAX_KNOTS:
            raise InputError(f"a pressure history of {self.t.size} knots is more than the {MAX_KNOTS} the model integrates "
                             "(it restarts at every knot); simplify it (Protocol.from_samples with a larger tol) or split the run")
        _check_samples(self.t, self.P, "t[{i}]")
        if not np.isfinite(self.P0) or not 0 <= self.P0 <= P_MAX:
            raise InputError(f"the starting pressure P0 = {self.P0:g} is out of range; need 0 <= P0 <= {P_MAX:g} (P*/E_s)")

    @classmethod
    def step(cls, P0: float, P1: float, t_end: float) -> "Protocol":
        """From the steady state at ``P0``, ``P1`` from ``t = 0`` to ``t_end``."""
        if not t_end > 0:
            raise InputError(f"the hold must be positive, got t_end={t_end:g}")
        return cls([0.0, t_end], [P1, P1], P0)

    @classmethod
    def from_steps(cls, steps, P0: float | None = None) -> "Protocol":
        """Holds ``[(P_1, hold_1), (P_2, hold_2), ...]`` one after the other from ``t = 0``.

        The run starts from the steady state at ``P0`` (default: rest for the first step, ``P0 = 0``).
        """
        steps = [(float(p), float(h)) for p, h in steps]
        if not steps:
            raise InputError("a step protocol needs at least one (P, hold) pair")
        t, P, now = [], [], 0.0
        for k, (p, h) in enumerate(steps):
            if not h > 0:
                raise InputError(f"step {k + 1}: the hold must be positive, got {h:g}")
            t += [now, now + h]
            P += [p, p]
            now += h
        return cls(t, P, 0.0 if P0 is None else P0)

    @classmethod
    def from_samples(cls, t, P, *, tol: float = 1e-3, P0: float | None = None) -> "Protocol":
        """A measured pressure log ``(t, P)`` as a piecewise-linear history.

        Knots are kept where linear interpolation between the kept ones would miss a sample by more than
        ``tol`` times the pressure range (Douglas-Peucker), so that a logged step of a few samples stays a
        steep ramp and the noise of a hold does not force the integrator to restart at every sample.
        Time is shifted to start at 0; the run starts from the steady state at ``P0`` (default ``P[0]``).
        Samples must be finite, in time order (equal times make a jump) and within ``0 <= P <= P_MAX``: a
        bad one is refused, naming it, rather than sorted or clipped.
        """
        t = np.asarray(t, dtype=float).ravel()
        P = np.asarray(P, dtype=float).ravel()
        if t.size < 2 or t.size != P.size:
            raise InputError("a pressure log needs at least two (t, P) samples of equal count")
        if t.size > MAX_SAMPLES:
            raise InputError(f"a pressure log of {t.size} samples is more than {MAX_SAMPLES}; average or thin it first")
        _check_samples(t, P, "sample {i}")
        t = t - t[0]
        scale = max(float(np.ptp(P)), 1e-300)
        keep = np.zeros(t.size, dtype=bool)
        keep[[0, -1]] = True
        stack = [(0, t.size - 1)]
        while stack:
            i, j = stack.pop()
            if j <= i + 1:
                continue
            seg = slice(i + 1, j)
            if t[j] > t[i]:
                line = P[i] + (P[j] - P[i]) * (t[seg] - t[i]) / (t[j] - t[i])
            else:
                line = np.full(j - i - 1, P[j])
            dev = np.abs(P[seg] - line)
            k = int(np.argmax(dev))
            if dev[k] > tol * scale:
                m = i + 1 + k
                keep[m] = True
                stack += [(i, m), (m, j)]
        return cls(t[keep], P[keep], P[0] if P0 is None else P0)

    def jump_times(self) -> np.ndarray:
        """Times where the pressure jumps (there the outflow is unbounded in the continuum model)."""
        prev = np.concatenate([[self.P0], self.P[:-1]])
        tprev = np.concatenate([[self.t[0]], self.t[:-1]])
        return np.unique(self.t[(self.P != prev) & (self.t == tprev)])

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def pressure(self, t):
        """``P(t)`` (right-continuous at jumps; ``P0`` before ``t[0]``)."""
        t = np.asarray(t, dtype=float)
        out = np.interp(t, self.t, self.P)
        # right-continuous at jumps: the last knot of equal time wins
        idx = np.searchsorted(self.t, t, side="right") - 1
        jump = (idx >= 0) & (idx < self.t.size) & np.isin(t, self.t)
        out = np.where(jump, self.P[np.clip(idx, 0, None)], out)
        return np.where(t < self.t[0], self.P0, out)

    def segments(self):
        """``(t_a, t_b, P_a, P_b)`` for every interval of positive length."""
        out = []
        if self.t[0] > 0:
            out.append((0.0, float(self.t[0]), self.P0, self.P0))
        for k in range(self.t.size - 1):
            if self.t[k + 1] > self.t[k]:
                out.append((float(self.t[k]), float(self.t[k + 1]), float(self.P[k]), float(self.P[k + 1])))
        return out

    def holds(self, tol: float = 2e-3):
        """Holds at (nearly) constant pressure: ``(t_start, t_end, P_end, P_before)``.

        A hold is a maximal run of consecutive segments whose pressure stays within ``tol`` times the
        pressure range of the history (exactly constant for a step list; a measured log's holds carry
        its noise); ``P_before`` is the pressure just before it.
        """
        span = max(float(np.ptp(np.concatenate([[self.P0], self.P]))), 1e-300)
        out, cur = [], None
        prev_P = self.P0
        for ta, tb, Pa, Pb in self.segments():
            flat = abs(Pb - Pa) <= tol * span
            if flat and cur is not None and cur[1] == ta and abs(Pb - cur[4]) <= tol * span:
                cur[1], cur[2] = tb, Pb
            else:
                if cur is not None:
                    out.append(tuple(cur[:4]))
                cur = [ta, tb, Pb, prev_P, Pa] if flat else None
            prev_P = Pb
        if cur is not None:
            out.append(tuple(cur[:4]))
        return out

    def to_dict(self) -> dict:
        return {"t": self.t.tolist(), "P": self.P.tolist(), "P0": self.P0}

    @classmethod
    def from_dict(cls, d) -> "Protocol":
        return cls(d["t"], d["P"], d["P0"])
