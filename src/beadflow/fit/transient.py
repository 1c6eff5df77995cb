"""Were the holds long enough? Each ingested step against the time-dependent model.

Ingest averages the flow over a window that starts ``settle`` seconds after each pressure change and
takes it as the steady flow. :func:`hold_check` runs the time-dependent model
(:mod:`beadflow.model.transient`) through the run's measured inlet pressures at given ``E_s`` and ``Phi``
(fitted or prior values) and says, per step, how long the flow took to settle to 1% and 0.1% of the
new steady flow, whether that happened before the window opened, and by how much the model's
window-mean flow differs from its steady flow (the bias a steady fit inherits from a short hold).
"""
from __future__ import annotations

import numpy as np

from beadflow.errors import InputError

#: A step is flagged when its window-mean flow is off the steady flow by more than this fraction.
BIAS_LIMIT = 1e-3
NEEDED = ("t_change_s", "t_start_s", "t_end_s", "p_inlet_Pa")


def run_protocol(scene, steps, E_s, k_factor: float = 1.0):
    """The run's measured steps as a model :class:`~beadflow.model.transient.Protocol`.

    Each step holds its mean inlet pressure ``p_inlet_Pa`` from its ``t_change_s`` to the next step's (the
    last to its ``t_end_s``); the run starts from the steady state at the first step's hydrostatic head
    (``p_hydrostatic_Pa``, zero when the column is absent or empty). Time is in the model's unit
    ``mu l0^2 / (k_factor k_bar E_s)`` from the first change.

    Returns
    -------
    tuple
        ``(steps sorted by t_change_s, time unit in s, step starts, step ends, protocol)``.
    """
    from beadflow.lab.protocol import time_scale
    from beadflow.model.transient import Protocol

    missing = [c for c in NEEDED if c not in steps.columns]
    if missing:
        raise InputError(f"the steps table lacks the column(s) {', '.join(missing)} (ingest's steps.csv has them)")
    if len(steps) == 0:
        raise InputError("the steps table is empty")
    st = steps.sort_values("t_change_s").reset_index(drop=True)
    unit = time_scale(scene, E_s) / k_factor
    t0 = float(st["t_change_s"].iloc[0])
    starts = (st["t_change_s"].to_numpy(float) - t0) / unit
    ends = np.append(starts[1:], (float(st["t_end_s"].iloc[-1]) - t0) / unit)
    if np.any(ends <= starts):
        raise InputError("step changes must be increasing in time (t_change_s)")
    P = np.array([float(scene.P(p, E_s)) for p in st["p_inlet_Pa"]])
    head = float(st["p_hydrostatic_Pa"].iloc[0]) if "p_hydrostatic_Pa" in st else 0.0
    P0 = float(scene.P(head, E_s)) if np.isfinite(head) else 0.0
    return st, unit, starts, ends, Protocol(np.column_stack([starts, ends]).ravel(), np.repeat(P, 2), P0)


def model_groups(scene, E_s, Phi, wall, gravity: bool = True) -> dict:
    """Keyword arguments of :func:`beadflow.model.transient.simulate` for a scene at ``E_s`` and ``Phi``."""
    g = scene.groups(E_s)
    kw = dict(L=g["L"], Phi=Phi, wall=wall, gravity="on" if gravity else "off")
    if wall != "rigid":
        kw.update(S=g["S"], T=g["T"])
    return kw


def hold_check(scene, steps, E_s, Phi, *, wall=None, gravity: bool = True, cells: int = 96, samples: int = 64,
               bias_limit: float = BIAS_LIMIT, flow_samples: int = 0):
    """Settling time, settle window and window-mean bias of every step of an ingested run.

    Parameters
    ----------
    scene : beadflow.lab.scene.Scene
        The run's scene (geometry, fluid, wall).
    steps : pandas.DataFrame
        Ingest's ``steps.csv`` (columns ``t_change_s``, ``t_start_s``, ``t_end_s``, ``p_inlet_Pa``); a step
        holds from its ``t_change_s`` to the next step's (the last to its ``t_end_s``).
    E_s, Phi : float
        Skeleton modulus (Pa) and reference porosity at which to run the model.
    wall : str, optional
        Model wall; default the scene's (``rigid`` or ``membrane``).
    gravity : bool
        Gravity in the model (the fit's ``gravity`` setting).
    samples : int
        Output times per window for the window mean (trapezoid).
    flow_samples : int
        If positive, also return the model's outflow against time: at the window samples and at
        ``flow_samples`` log-spaced times between each change and its window (the same simulation; for a figure).

    Returns
    -------
    pandas.DataFrame
        Per step: ``step, p_inlet_Pa, hold_s, settle_s`` (window start after the change), ``settling_1pct_s``,
        ``settling_01pct_s`` (NaN: not within the hold), ``Q_steady``, ``Q_window`` (model, dimensionless),
        ``window_bias`` (``Q_window/Q_steady - 1``), ``end_bias``, ``settled`` (0.1% reached before the
        window opened) and ``flag`` (``"short hold"`` when the window bias exceeds ``bias_limit``).
        With ``flow_samples``: ``(that table, (t, q))``, the outflow ``q`` (m^3/s) at the times ``t`` (s on
        the pressure clock).
    """
    import pandas as pd

    from beadflow.model.transient import simulate

    st, unit, starts, ends, proto = run_protocol(scene, steps, E_s)
    t0 = float(st["t_change_s"].iloc[0])
    w0 = (st["t_start_s"].to_numpy(float) - t0) / unit
    # a window ends before the next change (at that instant the pressure, and the outflow, jump)
    w1 = np.minimum((st["t_end_s"].to_numpy(float) - t0) / unit, np.nextafter(ends, -np.inf))
    if np.any(w1 <= w0):
        raise InputError("every step needs a window that ends after it starts (t_start_s < t_end_s)")
    times = np.concatenate([np.linspace(a, b, samples) for a, b in zip(w0, w1)])
    if flow_samples > 0:
        # before each window opens (the window's own samples draw the rest): the window means do not change
        times = np.concatenate([times] + [a + np.geomspace(1e-4 * (b - a), b - a, flow_samples)[:-1]
                                          for a, b in zip(starts, w0)])
    times = np.unique(times)
    kw = model_groups(scene, E_s, Phi, wall or scene.model_wall, gravity)
    r = simulate(proto, times=times, cells=cells, error_estimate=False, **kw)
    rows = []
    for k, h in enumerate(r.holds):
        inside = (r.t >= w0[k]) & (r.t <= w1[k])
        tw, qw = r.t[inside], r.Q_out[inside]
        q_win = float(np.trapezoid(qw, tw) / (tw[-1] - tw[0])) if tw.size > 1 else float(qw[0])
        s01 = h["settling_time"]["0.1%"] * unit
        rows.append(dict(step=int(st["step"].iloc[k]) if "step" in st else k + 1, p_inlet_Pa=float(st["p_inlet_Pa"].iloc[k]),
                         hold_s=(ends[k] - starts[k]) * unit, settle_s=(w0[k] - starts[k]) * unit,
                         settling_1pct_s=h["settling_time"]["1%"] * unit, settling_01pct_s=s01,
                         Q_steady=h["Q_steady"], Q_window=q_win, window_bias=q_win / h["Q_steady"] - 1.0,
                         end_bias=h["bias"], settled=bool(np.isfinite(s01) and s01 <= (w0[k] - starts[k]) * unit)))
    out = pd.DataFrame(rows)
    out["flag"] = np.where(np.abs(out["window_bias"]) > bias_limit, "short hold", "")
    if flow_samples > 0:
        return out, (t0 + r.t * unit, np.asarray(scene.dimensional_flow(r.Q_out, E_s), dtype=float))
    return out
