"""How the generator's flow relaxes after each pressure step: swappable components with an ``off`` variant.

``beadflow simulate`` computes, on its fine time grid, the quasi-steady flow ``q_ss(t)`` (the steady model
at the instantaneous inlet pressure) and hands it to a relaxation component, which returns the flow out of
the bed ``q_out`` (what the balance collects) and the flow drawn from the reservoir ``q_drawn`` (m^3/s):

- :class:`Instant` (``off``; the ``settling`` artefact off): both are ``q_ss``.
- :class:`FirstOrder` (``settling`` on, the ``transient`` effect off): the flow through the bed follows
  ``q_ss`` with the slowest poroelastic time ``tau`` of each step, and the change of the bed's water
  content leaves through the outlet (or is drawn from the reservoir) with the same time.
- :class:`TimeDependent` (``settling`` on, the ``transient`` effect on): the time-dependent reduced model
  (:func:`beadflow.model.transient.simulate`) through the steps at their inlet pressures; its outflow and
  inflow in excess of the steady flow are added to ``q_ss``, so that the pressure's noise and the
  reservoir's fall still act through ``q_ss``. With a steady inlet pressure the generated outflow is the
  model's ``Q_out(t)``. The excess is taken from the model's cumulative volumes, as rates held over each
  grid interval, so the collected volume is exact at the grid times even where ``Q_out`` is unbounded
  (the instant of a step).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

#: Output times per hold of the time-dependent model (log-spaced after the step, plus uniform ones).
TIMES_PER_HOLD = 160
#: Cells of the time-dependent model in the generator.
CELLS = 96


class Instant:
    """No relaxation: the flow is the quasi-steady flow at every instant (the ``off`` variant)."""

    name = "off"

    def __call__(self, t, q_ss, sidx):
        return q_ss, q_ss


class FirstOrder:
    """First-order relaxation with the slowest linear poroelastic mode's time ``tau`` (s) per state.

    ``water`` (m^3) is the bed's water content per state (index 0: before recording, then one per step).
    """

    name = "first-order"

    def __init__(self, tau, water):
        self.tau = np.asarray(tau, dtype=float)
        self.water = np.asarray(water, dtype=float)

    def __call__(self, t, q_ss, sidx):
        tau, water = self.tau, self.water
        q_in = np.empty_like(q_ss)
        expel = np.zeros_like(q_ss)
        absorb = np.zeros_like(q_ss)
        dt_f = t[1] - t[0]
        bounds = np.flatnonzero(np.diff(sidx)) + 1
        starts = np.concatenate([[0], bounds])
        stops = np.concatenate([bounds, [len(t)]])
        y_prev = q_ss[0]
        for a_, b_ in zip(starts, stops):
            j = sidx[a_]
            decay = math.exp(-dt_f / tau[j])
            y, _ = lfilter([1 - decay], [1.0, -decay], q_ss[a_:b_], zi=[decay * y_prev])
            q_in[a_:b_] = y
            y_prev = y[-1]
            if j > 0:
                dw = water[j - 1] - water[j]
                end = min(len(t), a_ + int(60.0 * tau[j] / dt_f) + 1)  # e^-60: the rest is below rounding
                s = t[a_:end] - t[a_]
                pulse = abs(dw) * (1.0 - decay) / dt_f * np.exp(-s / tau[j])  # sums to |dw|
                (expel if dw > 0 else absorb)[a_:end] += pulse
        return q_in + expel, q_in + absorb


class TimeDependent:
    """The time-dependent reduced model's relaxation after each step.

    Parameters
    ----------
    scene : beadflow.lab.scene.Scene
    E_s, Phi : float
        True skeleton modulus (Pa) and reference porosity.
    t_change : ndarray
        Step times (s) on the generator's clock; the state before ``t_change[0]`` is steady.
    p_hat : ndarray
        Inlet pressure (Pa) per state: index 0 before the first step, then one per step.
    t_end : float
        End of the generator's grid (s); the last step is held to it.
    wall, gravity : str
        The steady model's wall (``rigid``, ``membrane``, ``coupled``) and gravity (``on``/``off``).
    """

    name = "transient"

    def __init__(self, scene, E_s, Phi, t_change, p_hat, t_end, *, wall="rigid", gravity="on", cells: int = CELLS):
        from beadflow.model.transient import Protocol, simulate

        self.t0 = float(t_change[0])
        self.unit = scene.time_scale(E_s)
        P = np.asarray(scene.P(np.asarray(p_hat, dtype=float), E_s), dtype=float)
        holds = np.diff(np.append(np.asarray(t_change, dtype=float), t_end)) / self.unit
        proto = Protocol.from_steps(list(zip(P[1:], holds)), P0=float(P[0]))
        start = np.concatenate([[0.0], np.cumsum(holds)[:-1]])
        times = [np.linspace(0.0, proto.t_end, 4 * TIMES_PER_HOLD + 1)]
        for a, h in zip(start, holds):
            times.append(a + np.geomspace(1e-6 * h, h, TIMES_PER_HOLD))
        times = np.unique(np.minimum(np.concatenate(times), proto.t_end))
        g = scene.groups(E_s)
        kw = dict(S=g["S"], T=g["T"]) if wall != "rigid" else {}
        self.result = r = simulate(proto, L=g["L"], Phi=Phi, wall=wall, gravity=gravity, times=times, cells=cells,
                                   error_estimate=False, **kw)
        # cumulative steady volume: the steady flow of the hold each time lies in
        q_st = np.array([h["Q_steady"] for h in r.holds])
        edges = np.concatenate([start, [proto.t_end]])
        cum_edges = np.concatenate([[0.0], np.cumsum(q_st * holds)])
        k = np.clip(np.searchsorted(edges, r.t, side="right") - 1, 0, len(holds) - 1)
        steady = cum_edges[k] + q_st[k] * (r.t - edges[k])
        self._t = r.t
        self._out = r.fluid_expelled - r.fluid_expelled[0] - steady
        self._in = r.fluid_in - r.fluid_in[0] - steady
        self.volume_scale = float(scene.dimensional_flow(1.0, E_s)) * self.unit  # m^3 per model volume

    def excess_volume(self, t):
        """Cumulative outflow and inflow in excess of the steady flow (m^3) at generator times ``t`` (s)."""
        tau = (np.asarray(t, dtype=float) - self.t0) / self.unit
        out = np.where(tau > 0, np.interp(tau, self._t, self._out), 0.0)
        inn = np.where(tau > 0, np.interp(tau, self._t, self._in), 0.0)
        return out * self.volume_scale, inn * self.volume_scale

    def __call__(self, t, q_ss, sidx):
        v_out, v_in = self.excess_volume(t)
        dt_f = t[1] - t[0]
        ex_out = np.append(np.diff(v_out) / dt_f, 0.0)
        ex_in = np.append(np.diff(v_in) / dt_f, 0.0)
        return q_ss + ex_out, q_ss + ex_in
