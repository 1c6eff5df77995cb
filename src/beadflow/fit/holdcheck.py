"""The hold check: were the holds long enough? Each ingested step against the time-dependent model.

Ingest takes each step's flow as the least-squares slope of the collected mass over a window that opens
``settle`` seconds after the pressure change, and calls it the steady flow. :func:`hold_check` runs the
time-dependent model (:mod:`beadflow.model.transient`) through the run's measured inlet pressures at given
``E_s`` and ``Phi`` (fitted or prior values) and says, per step, how long the flow took to settle to 1% and
0.1% of the new steady flow, whether that happened before the window opened, and by how much the model's
window flow differs from its steady flow (the bias a steady fit inherits from a short hold). The model's
window flow is taken with the estimator ingest uses on the data: the least-squares slope of the collected
volume over the window (:func:`window_rates`, :func:`beadflow.lab.bins.ls_slope`); the relaxation fit's
bins (:mod:`beadflow.fit.relaxation`) use the same function.

:func:`check_holds` runs the check on every run of a steady fit; :class:`HoldCheck` is its record in a
fit folder (``fit.json``'s ``holds``, ``holds.csv``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from beadflow.errors import InputError

#: A step is flagged when its window flow is off the steady flow by more than this fraction.
BIAS_LIMIT = 1e-3
NEEDED = ("t_change_s", "t_start_s", "t_end_s", "p_inlet_Pa")
#: Samples of the model's collected volume per window (hold check) for its least-squares slope.
WINDOW_SAMPLES = 64
#: Time-integration tolerance of the hold check. A window's flow is the slope of the collected volume, so
#: the volume's integration error over the run shows in it: on the example sleeve's coupled wall the
#: transient model's default (1e-6) puts the window flows up to 2e-3 off, random in sign from step to step
#: (above :data:`BIAS_LIMIT`: 5 of its 18 steps were flagged for it); at 1e-8 they vary smoothly and what is
#: left is the cells' error (up to 6e-4 at 64 cells, 1.5e-4 at 128), at the same cost there. A rigid run's
#: window flows are within 2e-7 of the steady flow either way (1e-8 costs it about 0.2 s more).
HOLD_RTOL = 1e-8
#: Log-spaced times of the model's outflow between each change and its window in a fit's hold check (the
#: same simulation; the report draws this trace).
FLOW_SAMPLES = 40
#: The columns of :func:`hold_check`'s table, in order.
COLUMNS = ("step", "p_inlet_Pa", "hold_s", "settle_s", "settling_1pct_s", "settling_01pct_s", "Q_steady", "Q_window",
           "window_bias", "end_bias", "settled", "unloading", "flag")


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


def model_groups(scene, E_s, Phi, wall, gravity: bool = True, laws: dict | None = None) -> dict:
    """Keyword arguments of :func:`beadflow.model.transient.simulate` for a scene at ``E_s`` and ``Phi``
    (and the closure ``laws``, ``{"elastic_law": ..., "permeability_law": ...}``; default the paper's)."""
    g = scene.groups(E_s)
    kw = dict(L=g["L"], Phi=Phi, wall=wall, gravity="on" if gravity else "off", **(laws or {}))
    if wall != "rigid":
        kw.update(S=g["S"], T=g["T"])
    return kw


def window_rates(proto, a, b, samples: int, extra_times=(), **simulate_kw):
    """The model's flow over windows ``[a, b]`` as ingest measures it: the least-squares slope of the collected volume.

    Parameters
    ----------
    proto : beadflow.model.transient.Protocol
    a, b : ndarray
        Window starts and ends (model time), one window per entry.
    samples : int
        Equally spaced samples of the collected volume per window.
    extra_times : array_like
        Further output times of the same model run (for a figure); the slopes use the window samples only.
    **simulate_kw
        Passed to :func:`beadflow.model.transient.simulate` (groups, wall, cells, rtol, ...).

    Returns
    -------
    (ndarray, TransientResult)
        The slope per window (model units) and the model run (its output times are the samples).
    """
    from beadflow.lab.bins import ls_slope
    from beadflow.model.transient import simulate

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    grid = a[:, None] + (b - a)[:, None] * np.linspace(0.0, 1.0, samples)[None, :]
    times, where = np.unique(np.concatenate([grid.ravel(), np.asarray(extra_times, dtype=float)]),
                             return_inverse=True)
    r = simulate(proto, times=times, error_estimate=False, **simulate_kw)
    return ls_slope(grid.ravel(), r.fluid_expelled[where[:grid.size]], len(a)), r


def hold_check(scene, steps, E_s, Phi, *, wall=None, gravity: bool = True, cells: int = 96,
               samples: int = WINDOW_SAMPLES, bias_limit: float = BIAS_LIMIT, flow_samples: int = 0,
               laws: dict | None = None, rtol: float = HOLD_RTOL):
    """Settling time, settle window and window bias of every step of an ingested run.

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
        Samples of the collected volume per window for its least-squares slope (:func:`window_rates`).
    flow_samples : int
        If positive, also return the model's outflow against time: at the window samples and at
        ``flow_samples`` log-spaced times between each change and its window (the same simulation; for a figure).
    laws : dict, optional
        The closure, ``{"elastic_law": ..., "permeability_law": ...}`` in the solver's spelling (a power-law
        fit's :attr:`~beadflow.fit.result.RigidFit.laws`); default the paper's.
    rtol : float
        Tolerance of the time integration (:data:`HOLD_RTOL`: the window flows are slopes of the
        collected volume, which needs it).

    Returns
    -------
    pandas.DataFrame
        Per step: ``step, p_inlet_Pa, hold_s, settle_s`` (window start after the change), ``settling_1pct_s``,
        ``settling_01pct_s`` (NaN: not within the hold), ``Q_steady``, ``Q_window`` (model, dimensionless: the
        least-squares slope of the collected volume over the window, as ingest measures the data),
        ``window_bias`` (``Q_window/Q_steady - 1``), ``end_bias``, ``settled`` (0.1% reached before the
        window opened), ``unloading`` (the model's outflow turns negative in the hold: the decompacting bed
        draws water back in through the outlet, which a free-draining outlet cannot supply) and ``flag`` (``"short hold"`` when the window bias exceeds ``bias_limit``).
        With ``flow_samples``: ``(that table, (t, q))``, the outflow ``q`` (m^3/s) at the times ``t`` (s on
        the pressure clock).
    """
    import pandas as pd

    st, unit, starts, ends, proto = run_protocol(scene, steps, E_s)
    t0 = float(st["t_change_s"].iloc[0])
    w0 = (st["t_start_s"].to_numpy(float) - t0) / unit
    # a window ends before the next change (at that instant the pressure, and the outflow, jump)
    w1 = np.minimum((st["t_end_s"].to_numpy(float) - t0) / unit, np.nextafter(ends, -np.inf))
    if np.any(w1 <= w0):
        raise InputError("every step needs a window that ends after it starts (t_start_s < t_end_s)")
    extra = [a + np.geomspace(1e-4 * (b - a), b - a, flow_samples)[:-1] for a, b in zip(starts, w0)] \
        if flow_samples > 0 else []
    q_win, r = window_rates(proto, w0, w1, samples, np.concatenate(extra) if extra else (), cells=cells, rtol=rtol,
                            **model_groups(scene, E_s, Phi, wall or scene.model_wall, gravity, laws))
    rows = []
    for k, h in enumerate(r.holds):
        s01 = h["settling_time"]["0.1%"] * unit
        rows.append(dict(step=int(st["step"].iloc[k]) if "step" in st else k + 1, p_inlet_Pa=float(st["p_inlet_Pa"].iloc[k]),
                         hold_s=(ends[k] - starts[k]) * unit, settle_s=(w0[k] - starts[k]) * unit,
                         settling_1pct_s=h["settling_time"]["1%"] * unit, settling_01pct_s=s01,
                         Q_steady=h["Q_steady"], Q_window=float(q_win[k]), window_bias=float(q_win[k]) / h["Q_steady"] - 1.0,
                         end_bias=h["bias"], settled=bool(np.isfinite(s01) and s01 <= (w0[k] - starts[k]) * unit),
                         unloading=bool(h["unloading"])))
    out = pd.DataFrame(rows)
    out["flag"] = np.where(np.abs(out["window_bias"]) > bias_limit, "short hold", "")
    if flow_samples > 0:
        return out, (t0 + r.t * unit, np.asarray(scene.dimensional_flow(r.Q_out, E_s), dtype=float))
    return out


class CheckedRun(tuple):
    """``(run, scene, table)`` of one run's hold check, with ``model`` (how it was made: ``wall``, ``gravity``,
    ``law``, ``laws``, ``cells``, ``rtol``, ``Phi``, ``E_s_Pa``) and ``flow``, the model's outflow ``(t, q)`` (s
    on the pressure clock, m^3/s) from the same simulation, or None."""

    def __new__(cls, run, scene, table, model=None, flow=None):
        self = super().__new__(cls, (run, scene, table))
        self.model, self.flow = model, flow
        return self

    def __reduce__(self):
        return CheckedRun, (*self, self.model, self.flow)


def check_holds(fit, *, cells: int = 96, flow_samples: int = FLOW_SAMPLES) -> list:
    """:func:`hold_check` on every run of the steady fit ``fit`` at its ``Phi`` and ``E_s`` (and its law),
    with the model's outflow at ``flow_samples`` log-spaced times between each change and its window.

    Returns
    -------
    list of CheckedRun
        ``(RunData, Scene, pandas.DataFrame)`` per run, with its ``model`` and ``flow``.
    """
    from beadflow.lab.ingest import load_steps

    out = []
    for r in fit.runs:
        scene, steps = load_steps(r.folder)
        model = dict(wall=r.constants.wall, gravity=bool(fit.settings.gravity), law=fit.law, laws=dict(fit.laws),
                     cells=int(cells), rtol=HOLD_RTOL, Phi=float(fit.Phi), E_s_Pa=float(fit.E_s))
        held = hold_check(scene, steps, fit.E_s, fit.Phi, wall=model["wall"], gravity=model["gravity"], cells=cells,
                          laws=fit.laws, flow_samples=flow_samples)
        table, flow = held if flow_samples > 0 else (held, None)
        out.append(CheckedRun(r, scene, table, model, flow))
    return out


def decision_rows(checked, E_s) -> list:
    """The checked tables as the rows of :func:`beadflow.lab.effects.transient_decision` (seconds)."""
    return [dict(step=int(r.step), P=float(scene.P(r.p_inlet_Pa, E_s)), hold=float(r.hold_s), settle=float(r.settle_s),
                 settling_1pct=float(r.settling_1pct_s), settling_01pct=float(r.settling_01pct_s),
                 window_bias=float(r.window_bias))
            for _, scene, table in checked for r in table.itertuples()]


def window_factors(checked) -> np.ndarray:
    """Per used step of every run (stacked as the fit stacks them), the model's window flow over its steady flow."""
    f = []
    for r, _, table in checked:
        by_step = dict(zip(table["step"].astype(int), 1.0 + table["window_bias"].to_numpy(float)))
        f.append([by_step[int(s)] for s in r.steps["step"]])
    return np.concatenate(f)


def short_hold_warnings(checked, fit) -> list:
    """One warning per run whose steps' windows opened before the flow had settled (the effect off): the
    steady values of ``fit`` are biased by them, and predict uses those values."""
    out = []
    for r, _, table in checked:
        short = table.loc[table["flag"] == "short hold"]
        if not len(short):
            continue
        w = short.iloc[int(np.argmax(np.abs(short["window_bias"].to_numpy())))]
        st = f"{w.settling_01pct_s:.3g} s" if np.isfinite(w.settling_01pct_s) else "longer than the hold"
        out.append(f"the holds were short in run {r.name}: {len(short)} step(s) had not settled when the "
                   f"averaging window opened (window-mean flow off the steady flow by up to "
                   f"{abs(w.window_bias):.2g} > {BIAS_LIMIT:g}; step {int(w.step)}: settling to 0.1% {st}, window "
                   f"opens {w.settle_s:.3g} s after the step, hold {w.hold_s:.3g} s); the fit takes them as "
                   f"steady (the transient effect is off), so its values are biased, and predict uses them (Phi = "
                   f"{fit.Phi:.5g}, E_s = {fit.E_s:.5g} Pa); the transient effect on (beadflow fit --holds on, "
                   f"[effects] transient = \"on\") fits the model's window flow instead")
    return out


@dataclass(frozen=True)
class HoldCheck:
    """Every hold of a fit checked against the time-dependent model, and the ``transient`` effect's decision.

    Attributes
    ----------
    effect : dict
        The effects ledger's row (:func:`beadflow.lab.effects.transient_decision`), decided at the first
        steady fit's values; ``effect["used"]``: the fit compared the data with the model's window flow.
    iterations : int
        Refits of the fixed point on the window factors (0 with the effect off).
    max_factor_change : float
        The last iteration's largest change of a factor.
    method : str
        ``"fixed point on the window-mean factors"`` or ``"steady"``.
    steps : tuple of dict
        Per run and step: :func:`hold_check`'s columns, ``factor`` (the model's window flow over its steady
        flow, in the fit; 1 with the effect off) and ``used_in_fit``.
    models : dict
        Per run, how its check was made (:func:`check_holds`: wall, gravity, law, laws, cells, rtol, Phi,
        E_s_Pa).
    flows : dict
        Per run, the model's outflow ``(t, q)`` (s on the pressure clock, m^3/s) of that check
        (``holds_flow.csv``); the report draws it instead of running the check again.
    """

    effect: dict
    iterations: int
    max_factor_change: float
    method: str
    steps: tuple
    models: dict = field(default_factory=dict)
    flows: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def used(self) -> bool:
        return bool(self.effect.get("used"))

    @classmethod
    def from_tables(cls, checked, decision, iterations: int, change: float) -> "HoldCheck":
        steps, models, flows = [], {}, {}
        for item in checked:
            r, _, table = item
            if getattr(item, "model", None) is not None:
                models[r.name] = dict(item.model)
            if getattr(item, "flow", None) is not None:
                flows[r.name] = tuple(np.asarray(x, dtype=float) for x in item.flow)
            used = set(int(s) for s in r.steps["step"])
            for row in table.to_dict("records"):
                row = {"run": r.name, **row, "factor": 1.0 + row["window_bias"] if decision.used else 1.0,
                       "used_in_fit": int(row["step"]) in used}
                steps.append({k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in row.items()})
        return cls(effect=decision.to_dict(), iterations=iterations, max_factor_change=change,
                   method="fixed point on the window-mean factors" if decision.used else "steady", steps=tuple(steps),
                   models=models, flows=flows)

    def to_dict(self) -> dict:
        """``fit.json``'s ``holds`` (the flows are in :meth:`flow_table`)."""
        return {"effect": self.effect, "iterations": self.iterations, "max_factor_change": self.max_factor_change,
                "method": self.method, "steps": list(self.steps), "models": dict(self.models)}

    @classmethod
    def from_dict(cls, d: dict, flows=None) -> "HoldCheck":
        """From ``fit.json``'s ``holds`` and, if given, the :meth:`flow_table` (``holds_flow.csv``)."""
        got = {}
        if flows is not None:
            for run, part in flows.groupby("run", sort=False):
                got[run] = (part["t_s"].to_numpy(float), part["q_out_m3_per_s"].to_numpy(float))
        return cls(effect=d["effect"], iterations=d["iterations"], max_factor_change=d["max_factor_change"],
                   method=d["method"], steps=tuple(d["steps"]), models=dict(d.get("models") or {}), flows=got)

    def table(self):
        """The steps as a table (``holds.csv``)."""
        import pandas as pd

        return pd.DataFrame(list(self.steps))

    def flow_table(self):
        """The model's outflow of every run's check, ``run, t_s, q_out_m3_per_s`` (``holds_flow.csv``), or
        None without them."""
        import pandas as pd

        if not self.flows:
            return None
        return pd.concat([pd.DataFrame({"run": run, "t_s": t, "q_out_m3_per_s": q}) for run, (t, q) in self.flows.items()],
                         ignore_index=True)

    def run_table(self, run: str):
        """Run ``run``'s steps as :func:`hold_check` returned them (its columns, NaN where not within the hold)."""
        import pandas as pd

        rows = [{k: r.get(k) for k in COLUMNS} for r in self.steps if r.get("run") == run]
        out = pd.DataFrame(rows, columns=list(COLUMNS))
        for k in COLUMNS:
            if k not in ("step", "settled", "unloading", "flag"):
                out[k] = out[k].astype(float)
        return out


__all__ = ["BIAS_LIMIT", "WINDOW_SAMPLES", "HOLD_RTOL", "FLOW_SAMPLES", "COLUMNS", "run_protocol", "model_groups",
           "window_rates", "hold_check", "CheckedRun", "check_holds", "decision_rows", "window_factors",
           "short_hold_warnings", "HoldCheck"]
