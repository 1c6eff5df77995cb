"""Time in the lab and in the model: the poroelastic time unit of a scene, step protocols for it, a step in
lab units, and the hold planner.

The time-dependent model (:mod:`beadflow.model.transient`) counts time in ``mu l0^2 / (k_bar E_s)``
(the paper's velocity scale ``k_bar E_s/(mu l0)`` over the length ``l0``). A scene knows ``mu``, ``l0``
and ``k_bar``; ``E_s`` comes from a fit or a prior. Times given as text go through the pint registry
(:func:`beadflow.units.to_si`), so ``"30 s"`` and ``"0.5 min"`` are the same hold.

* :func:`lab_step`: a controller step (set points in Pa) answered in seconds and mL/min (:class:`LabTransient`);
  :func:`lab_steps` the same for a step list (:func:`read_step_list`, the controller's format);
* :func:`plan`: the hold each step of a campaign needs, each step integrated until settled
  (:func:`settle_step`); :func:`load_scene` finds the set points (a scene file's ladder, a run's log);
  :func:`controller_lines` is the step list as the controller takes it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beadflow.errors import InputError
from beadflow.units import to_si


def time_scale(scene, E_s) -> float:
    """``mu l0^2 / (k_bar E_s)`` in seconds: the model's unit of time (:meth:`Scene.time_scale`)."""
    return scene.time_scale(E_s)


def seconds(value, *, key: str = "time") -> float:
    """A time as SI seconds: a number (already seconds) or a string with units (``"30 s"``)."""
    if isinstance(value, str):
        return to_si(value, "[time]", key=key)
    return float(value)


def to_model_time(scene, t, E_s):
    """Seconds (array or text with units) to the model's dimensionless time."""
    t = seconds(t) if isinstance(t, str) else np.asarray(t, dtype=float)
    return t / time_scale(scene, E_s)


def read_step_list(path, *, unit: str = "mbar") -> list:
    """``[(set point Pa, hold s)]`` from a controller step list: one ``set point<TAB>hold`` line per step
    (tabs, spaces or a comma between them; set point in ``unit``, hold in seconds), as :func:`controller_lines`
    writes it (``beadflow protocol --out`` writes it to ``steps.txt``). Blank lines and ``#`` comments are
    skipped; at most :data:`MAX_STEPS` steps. Errors name the line."""
    import re
    from pathlib import Path

    from beadflow.fileio import read_text
    from beadflow.units import unit_factor_to_si

    path = Path(path)
    text = read_text(path, "a step list", "the step list is not text; need lines 'set point<TAB>hold' (mbar, s)")
    f = unit_factor_to_si(unit, "[pressure]")
    steps = []
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c for c in re.split(r"[\s,;]+", line) if c]
        try:
            p, hold = (float(c) for c in cells) if len(cells) == 2 else (None, None)
        except ValueError:
            p = hold = None
        if p is None or not (np.isfinite(p) and p >= 0 and np.isfinite(hold) and hold > 0):
            raise InputError(f"expected 'set point<TAB>hold' ({unit} >= 0, seconds > 0), got {line[:80]!r}", path=path,
                             line=n)
        steps.append((p * f, hold))
        if len(steps) > MAX_STEPS:
            raise InputError(f"more than {MAX_STEPS} steps", path=path, line=n)
    if not steps:
        raise InputError("the step list has no steps; need lines 'set point<TAB>hold' (mbar, s)", path=path)
    return steps


def lab_steps(scene, E_s, Phi, steps, *, p_from: float = 0.0, wall: str | None = None, cells: int = 256,
              rtol: float = 1e-6, error_estimate: bool = True, progress=None) -> LabTransient:
    """The controller's step list ``steps`` (``[(set point Pa, hold s)]``, :func:`read_step_list`) from the
    steady state at set point ``p_from`` (Pa), in one integration, answered in lab units."""
    from beadflow.model.transient import Protocol, relaxation_time, simulate

    wall = wall or scene.model_wall
    kw = model_kwargs(scene, E_s, Phi, wall)
    unit = time_scale(scene, E_s)
    total = sum(h for _, h in steps) / unit
    if not total <= LONGEST * relaxation_time(Phi):
        raise InputError(f"the step list lasts {total * unit:.3g} s, beyond {LONGEST:g} relaxation times "
                         f"({LONGEST * relaxation_time(Phi) * unit:.3g} s)")
    P = lambda p: float(scene.P(inlet_pressure(scene, p), E_s))
    proto = Protocol.from_steps([(P(p), h / unit) for p, h in steps], P0=P(p_from))
    r = simulate(proto, cells=cells, rtol=rtol, error_estimate=error_estimate, progress=progress, **kw)
    return LabTransient(result=r, scene_id=scene.run_id, E_s=float(E_s), Phi=float(Phi), time_unit_s=float(unit),
                        flow_unit_m3_per_s=float(scene.flow_scale(E_s)),
                        set_points_Pa=(float(p_from), *(float(p) for p, _ in steps)),
                        head_Pa=float(scene.head_pressure(scene.level0)))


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


# ---------------------------------------------------------------------------------------------- model inputs
def model_kwargs(scene, E_s, Phi, wall: str) -> dict:
    """Keyword arguments of :func:`beadflow.model.transient.simulate` for ``scene`` at ``E_s`` (Pa) and ``Phi``
    on ``wall`` (``rigid``, ``membrane`` or ``coupled``): ``L, Phi, wall`` and, for a deformable wall, ``S, T``."""
    if not 0 < float(Phi) < 1:
        raise InputError(f"Phi = {float(Phi):g}: need 0 < Phi < 1")
    g = scene.groups(E_s) if wall != "rigid" else {"L": scene.L(E_s)}
    kw = dict(L=float(g["L"]), Phi=float(Phi), wall=wall)
    if wall != "rigid":
        kw.update(S=float(g["S"]), T=float(g["T"]))
    return kw


def inlet_pressure(scene, set_point):
    """Inlet pressure over the outlet (Pa) of a controller set point (Pa): plus the reservoir head at its
    initial level, as ingest adds it."""
    return np.asarray(set_point, dtype=float) + float(scene.head_pressure(scene.level0))


#: Flow unit of the lab-unit answers: 1 mL/min in m^3/s.
ML_PER_MIN = to_si("1 mL/min", "[flow]")
#: Set points per plan, at most (a longer list is almost surely a wrong column or unit).
MAX_STEPS = 500
#: Default bound on a step's integration, in small-step relaxation times ``1/(pi^2 D)``.
MAX_RELAXATION_TIMES = 1000.0
#: Output times per integration (log-spaced over the hold, for the settling times).
_TIMES_PER_RUN = 400


#: Longest run or bound, in small-step relaxation times (a longer one is a wrong unit, and unbounded work).
LONGEST = 1e6


def _bound(max_hold, tau, unit) -> float:
    """The bound on a step's integration (model time): ``max_hold`` (s or text) or the default."""
    if max_hold is None:
        return MAX_RELAXATION_TIMES * tau
    bound = seconds(max_hold, key="max_hold") / unit
    if not (np.isfinite(bound) and 0 < bound <= LONGEST * tau):
        raise InputError(f"the bound on each step's integration (--max-hold) must be positive and at most "
                         f"{LONGEST:g} relaxation times ({LONGEST * tau * unit:.3g} s), got {bound * unit:g} s")
    return bound


def _settling_time(t, q, target):
    """Time after which ``|q/q[-1] - 1|`` stays below ``target`` (interpolated in ``log`` of the deviation)."""
    ref = q[-1]
    scale = abs(ref) if ref != 0 else max(float(np.max(np.abs(q))), 1e-300)
    dev = np.abs(q - ref) / scale
    above = np.flatnonzero(dev > target)
    if above.size == 0:
        return 0.0, dev
    j = int(above[-1])
    d0, d1 = np.log(dev[j]), np.log(max(dev[j + 1], 1e-300))
    frac = (d0 - np.log(target)) / (d0 - d1) if d0 != d1 else 1.0
    return float(t[j] + frac * (t[j + 1] - t[j])), dev


def settle_step(P_before, P, kw, *, target: float = 1e-3, t_first: float, t_max: float, cells: int = 96,
                rtol: float = 1e-7):
    """Integrate a step from the steady state at ``P_before`` to ``P`` until its outflow has settled.

    The step is integrated for ``t_first``; then ``t_settle`` is the time after which the outflow stays
    within ``target`` of its value at the end, and the run counts as settled when, over the second half of
    the integration, the outflow stayed within ``target / 10`` of that value (it has stopped changing, so
    the end value is the step's own final flow: the reference is the model's discrete steady state, whose
    difference from the steady solver, a few 1e-4 at 96 cells, would otherwise hide a 0.1% settling). If
    not, the integration is doubled, up to ``t_max`` (the bound), and an :class:`InputError` says so.
    A sleeve's outflow first undershoots (the wall takes up water as it bulges) and settles later than
    a rigid bed's: the doubling finds that time rather than a fixed horizon.

    Returns
    -------
    dict
        ``t_settle`` and ``horizon`` (model time), ``Q_end`` (the step's final flow), ``runs``.
    """
    from beadflow.model.transient import Protocol, simulate

    H, runs = min(float(t_first), float(t_max)), 0
    while True:
        times = H * np.geomspace(1e-6, 1.0, _TIMES_PER_RUN)
        r = simulate(Protocol.step(P_before, P, H), times=times, cells=cells, rtol=rtol, error_estimate=False, **kw)
        runs += 1
        t_settle, dev = _settling_time(r.t, r.Q_out, target)
        if float(np.max(dev[r.t >= 0.5 * H])) <= 0.1 * target:
            return dict(t_settle=t_settle, horizon=H, Q_end=float(r.Q_out[-1]), runs=runs, result=r)
        if H >= t_max:
            raise InputError(f"the step P {P_before:.4g} -> {P:.4g} has not settled to {100 * target:g}% after "
                             f"{H:.4g} time units (the bound); its outflow still changes by "
                             f"{float(np.max(dev[r.t >= 0.5 * H])):.2g} over the last half; give a longer bound "
                             "(--max-hold) or a looser --target")
        H = min(2.0 * H, float(t_max))


def _steady_flows(P, kw):
    """The steady solver's flow at every ``P``; a pressure without a steady state stops with the solver's reason."""
    from beadflow.errors import SolverError
    from beadflow.model.solve import solve

    kw = {k: v for k, v in kw.items() if k in ("L", "S", "T", "Phi", "wall")}
    r = solve(np.asarray(P, dtype=float), **kw, rtol=1e-8, errors="flag", profiles=False)
    status = np.atleast_1d(r.status)
    bad = np.flatnonzero(status != "ok")
    if bad.size:
        try:
            solve(float(np.asarray(P)[bad[0]]), **kw, rtol=1e-8, profiles=False)
        except SolverError as exc:
            return bad, str(exc)
        return bad, f"the steady solver flags it '{status[bad[0]]}'"
    return bad, np.atleast_1d(np.asarray(r.Q, dtype=float))


def plan(scene, E_s, Phi, set_points_Pa, *, wall: str | None = None, target: float = 1e-3, window=None,
         margin: float = 1.25, cells: int = 96, max_hold=None, p_start: float = 0.0, progress=None) -> dict:
    """Hold time each step needs for its flow to settle to ``target``, and a step list for the controller.

    Each step is integrated by :func:`settle_step` from the steady state at the previous set point (the
    first from ``p_start``, default 0: the reservoir head alone) until its outflow has settled; since
    every suggested hold is longer than its settling time, the next step starts within ``target`` of
    that steady state. The model is the scene's (the groups at ``E_s`` in Pa and ``Phi``, the inlet
    pressure the set point plus the reservoir head at its initial level) on ``wall`` (default the
    scene's; the CLI passes the wall ``beadflow predict`` would use). Ingest drops the scene's
    ``[protocol] settle`` seconds after each step and averages the rest of the hold (at least
    ``min_window``); so the suggested hold is ``max(margin * settling, settle)`` plus the averaging
    ``window`` (default the scene's ``min_window``), rounded up to whole seconds, and ``settle_ok`` says
    whether the scene's ``settle`` already covers ``margin`` times the settling time (if not, raise it
    to ``settle_needed_s``).

    Parameters
    ----------
    set_points_Pa : sequence of float
        Controller set points (Pa), in the order they are run; at most :data:`MAX_STEPS`.
    max_hold : float or str, optional
        Bound on each step's integration (seconds, or text with units); default
        :data:`MAX_RELAXATION_TIMES` small-step relaxation times.
    progress : callable, optional
        ``progress(steps_done, steps_total)``.

    Returns
    -------
    dict
        JSON-ready (no NaN or infinity): the inputs, ``time_unit_s``, ``bound_s``, ``steps`` (per step
        ``set_point_Pa, p_inlet_Pa, P, settling_s, hold_s, settle_ok, settle_needed_s,
        q_steady_m3_per_s, q_steady_mL_per_min, model_vs_steady, integrated_s``) and ``total_s``.

    Raises
    ------
    InputError
        Bad inputs; a set point without a steady state on this wall (the solver's reason); a step not
        settled within the bound.
    """
    from beadflow.model.transient import relaxation_time

    if not (0 < target < 1):
        raise InputError(f"the target steadiness must be a fraction in (0, 1), got {target:g}")
    if not (1.0 <= margin <= 10.0):
        raise InputError(f"the margin is a safety factor on the settling time, 1 to 10; got {margin:g}")
    sp = np.asarray(set_points_Pa, dtype=float).ravel()
    if sp.size == 0:
        raise InputError("no set points: give at least one")
    if sp.size > MAX_STEPS:
        raise InputError(f"{sp.size} set points; a plan takes at most {MAX_STEPS}")
    if not np.all(np.isfinite(sp)) or np.any(sp < 0):
        raise InputError("set points must be finite and >= 0 Pa")
    wall = wall or scene.model_wall
    kw = model_kwargs(scene, E_s, Phi, wall)
    win = seconds(window) if window is not None else float(scene.min_window)
    unit = time_scale(scene, E_s)
    tau = relaxation_time(Phi)
    bound = _bound(max_hold, tau, unit)
    p_in = inlet_pressure(scene, sp)
    P = np.asarray(scene.P(p_in, E_s), dtype=float).ravel()
    P_start = float(scene.P(inlet_pressure(scene, p_start), E_s))
    bad, flows = _steady_flows(P, kw)
    if len(bad):
        listed = ", ".join(f"{sp[i] / 100.0:.4g}" for i in bad[:5]) + (" ..." if len(bad) > 5 else "")
        raise InputError(f"no steady state on the {wall} wall at set point(s) {listed} mbar (E_s = {E_s:g} Pa, "
                         f"Phi = {Phi:g}): {flows}")
    q_ss = np.asarray(scene.dimensional_flow(flows, E_s), dtype=float)
    t_first = 3.0 * np.log(2.0 / target) * tau
    steps = []
    before = P_start
    for k, (p, Pk) in enumerate(zip(sp, P)):
        s = settle_step(before, float(Pk), kw, target=target, t_first=t_first, t_max=bound, cells=cells)
        st = s["t_settle"] * unit
        need = max(margin * st, scene.settle) + win
        steps.append(dict(set_point_Pa=float(p), p_inlet_Pa=float(p_in[k]), P=float(Pk), settling_s=st,
                          hold_s=float(np.ceil(need)), settle_ok=bool(margin * st <= scene.settle),
                          settle_needed_s=float(np.ceil(margin * st)), q_steady_m3_per_s=float(q_ss[k]),
                          q_steady_mL_per_min=float(q_ss[k] / ML_PER_MIN),
                          model_vs_steady=float(s["Q_end"] / flows[k] - 1.0) if flows[k] != 0 else 0.0,
                          integrated_s=float(s["horizon"] * unit)))
        before = float(Pk)
        if progress is not None:
            progress(k + 1, sp.size)
    return dict(scene=scene.run_id, wall=wall, E_s_Pa=float(E_s), Phi=float(Phi), target=float(target),
                margin=float(margin), window_s=win, settle_s=float(scene.settle), min_window_s=float(scene.min_window),
                time_unit_s=float(unit), relaxation_time_s=float(tau * unit), bound_s=float(bound * unit),
                cells=int(cells), steps=steps, total_s=float(sum(s["hold_s"] for s in steps)))


# ---------------------------------------------------------------------------------------------- set points
def load_scene(path):
    """The scene of ``path`` and its controller set points: ``(scene, set_points_Pa or None, source)``.

    ``path`` is a run folder (raw, or an ingest output), its ``run.toml``, or a scene file with a
    ``[simulate]`` table (the input of ``beadflow simulate``). The set points are the scene's
    ``[simulate]`` ladder; else, when the run's pressure log is there, its steps (from the target column
    where it has one, else the read pressure; the same step finder as ingest); else, in an ingest output,
    the ``p_set_Pa`` of its ``steps.csv``; else None. ``source`` says which, for the output.
    """
    from pathlib import Path

    from beadflow.lab.scene import Scene
    from beadflow.tomlread import parse, read_toml_text

    path = Path(path)
    if path.is_dir():
        path = path / "run.toml"
    if not path.is_file():
        raise InputError("no such scene file or run folder", path=path)
    if "simulate" in parse(read_toml_text(path), path):
        from beadflow.lab.simulate import Simulation

        sim = Simulation.load(path)
        return sim.scene, [float(p) for p in sim.pressures], f"the [simulate] ladder of {path.name}"
    scene = Scene.load(path)
    log = scene.pressure_path
    if not log.is_file():
        steps_csv = path.parent / "steps.csv"
        if steps_csv.is_file() and (path.parent / "ingest.json").is_file():
            return scene, _ingested_set_points(steps_csv), f"the {steps_csv.name} of the ingested run"
        return scene, None, None
    from beadflow.lab.readers import read_pressure
    from beadflow.lab.steps import find_steps

    p = read_pressure(scene)
    steps = find_steps(p.t, p.read, p.target, min_step=scene.min_step, path=log)
    return scene, [float(x) for x in steps.p_set], f"the {len(steps)} steps of {log.name} ({steps.source} column)"


def _ingested_set_points(path) -> list:
    """``p_set_Pa`` of every step of an ingest output's ``steps.csv``, in order."""
    import pandas as pd

    try:
        table = pd.read_csv(path, usecols=["p_set_Pa"], nrows=MAX_STEPS + 1)
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise InputError(f"cannot read the steps' set points (column p_set_Pa): {' '.join(str(exc).split())[:120]}",
                         path=path) from None
    return [float(x) for x in pd.to_numeric(table["p_set_Pa"], errors="coerce")]


def controller_lines(plan_dict, *, unit: str = "mbar") -> list:
    """The plan's step list as the controller takes it: one ``set point<TAB>hold`` line per step, set point
    in ``unit`` (the controller's, as its export writes it) and hold in whole seconds, ``.`` decimals."""
    from beadflow.units import unit_factor_to_si

    f = unit_factor_to_si(unit, "[pressure]")
    return [f"{s['set_point_Pa'] / f:.6g}\t{s['hold_s']:.0f}" for s in plan_dict["steps"]]


def plan_frame(plan_dict):
    """The plan's steps as a table (one row per step, SI and lab units in the column names)."""
    import pandas as pd

    rows = [dict(step=k + 1, set_point_mbar=s["set_point_Pa"] / 100.0, hold_s=s["hold_s"], settling_s=s["settling_s"],
                 settle_ok=s["settle_ok"], settle_needed_s=s["settle_needed_s"], set_point_Pa=s["set_point_Pa"],
                 p_inlet_Pa=s["p_inlet_Pa"], P=s["P"], q_steady_mL_per_min=s["q_steady_mL_per_min"],
                 model_vs_steady=s["model_vs_steady"], integrated_s=s["integrated_s"])
            for k, s in enumerate(plan_dict["steps"])]
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------------------------- one step in lab units
@dataclass
class LabTransient:
    """A step of the time-dependent model in lab units: the dimensionless result and its two scales.

    Attributes
    ----------
    result : TransientResult
        Time in ``time_unit_s``, flow in ``flow_unit_m3_per_s``.
    time_unit_s : float
        ``mu l0^2 / (k_bar E_s)`` (s).
    flow_unit_m3_per_s : float
        ``k_bar E_s r0^2 / (mu l0)`` (m^3/s): the flow of ``Q = 1``.
    set_points_Pa : tuple
        Controller pressure before and after the step (Pa); the inlet adds ``head_Pa``.
    """

    result: object
    scene_id: str
    E_s: float
    Phi: float
    time_unit_s: float
    flow_unit_m3_per_s: float
    set_points_Pa: tuple
    head_Pa: float

    @property
    def t_s(self):
        return self.result.t * self.time_unit_s

    def flow_mL_per_min(self, Q):
        """Dimensionless flow(s) ``Q`` in mL/min."""
        return np.asarray(Q, dtype=float) * self.flow_unit_m3_per_s / ML_PER_MIN

    @property
    def hold(self) -> dict:
        return self.result.holds[-1]

    def settling_s(self) -> dict:
        return {k: float(v) * self.time_unit_s for k, v in self.hold["settling_time"].items()}

    def steps(self) -> list:
        """Each hold in lab units: set points before and after (Pa), hold (s), steady and end flows (mL/min),
        bias, settling times (s; None where not settled within the hold)."""
        u = self.time_unit_s
        fin = lambda v: float(v) * u if np.isfinite(v) else None
        return [dict(set_point_before_Pa=float(a), set_point_Pa=float(b), hold_s=(h["t_end"] - h["t_start"]) * u,
                     q_steady_mL_per_min=float(self.flow_mL_per_min(h["Q_steady"])),
                     q_end_mL_per_min=float(self.flow_mL_per_min(h["Q_end"])),
                     bias=float(h["bias"]) if np.isfinite(h["bias"]) else None,
                     settling_s={k: fin(v) for k, v in h["settling_time"].items()})
                for a, b, h in zip(self.set_points_Pa[:-1], self.set_points_Pa[1:], self.result.holds)]

    def summary(self) -> str:
        if len(self.result.holds) > 1:
            return self._history_summary()
        h, r = self.hold, self.result
        a, b = (p / 100.0 for p in self.set_points_Pa)
        fmt = lambda v: "not settled" if not np.isfinite(v) else f"{v:.3g} s"
        st = self.settling_s()
        err = r.estimated_rel_error
        return "\n".join([
            f"{self.scene_id}: wall {r.wall}, E_s = {self.E_s:g} Pa, Phi = {self.Phi:g}; step {a:g} -> {b:g} mbar "
            f"(inlet {a + self.head_Pa / 100:.4g} -> {b + self.head_Pa / 100:.4g} mbar with the reservoir head), "
            f"time unit {self.time_unit_s:.3g} s",
            f"  steady flow {float(self.flow_mL_per_min(h['Q_steady'])):.4g} mL/min; at the end of the hold "
            f"({(h['t_end'] - h['t_start']) * self.time_unit_s:.4g} s) {float(self.flow_mL_per_min(h['Q_end'])):.4g} "
            f"mL/min (bias {h['bias']:+.1e})",
            f"  settling to 1%: {fmt(st['1%'])}, to 0.1%: {fmt(st['0.1%'])}; "
            f"est. rel. error {'not estimated' if not np.isfinite(err) else f'{err:.1g}'}"])

    def _history_summary(self) -> str:
        r = self.result
        fmt = lambda v: "not settled" if v is None else f"{v:.3g} s"
        err = r.estimated_rel_error
        lines = [f"{self.scene_id}: wall {r.wall}, E_s = {self.E_s:g} Pa, Phi = {self.Phi:g}; {len(r.holds)} steps from "
                 f"{self.set_points_Pa[0] / 100:g} mbar (inlet pressures add the reservoir head, "
                 f"{self.head_Pa / 100:.4g} mbar), time unit {self.time_unit_s:.3g} s; "
                 f"est. rel. error {'not estimated' if not np.isfinite(err) else f'{err:.1g}'}"]
        for k, st in enumerate(self.steps(), 1):
            lines.append(f"  step {k}: {st['set_point_before_Pa'] / 100:g} -> {st['set_point_Pa'] / 100:g} mbar, hold "
                         f"{st['hold_s']:.4g} s: steady {st['q_steady_mL_per_min']:.4g} mL/min, at the end "
                         f"{st['q_end_mL_per_min']:.4g} mL/min; settling to 1%: {fmt(st['settling_s']['1%'])}, "
                         f"to 0.1%: {fmt(st['settling_s']['0.1%'])}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-ready, strict (NaN as None): times in s, flows in mL/min, and the scales; the keys of a single
        step are those of the last hold, ``steps`` has every hold."""
        from beadflow.serialize import jsonable

        r, h = self.result, self.hold
        fin = lambda v: float(v) if np.isfinite(v) else None
        return jsonable(dict(
            scene=self.scene_id, wall=r.wall, E_s_Pa=self.E_s, Phi=self.Phi, time_unit_s=self.time_unit_s,
            flow_unit_mL_per_min=self.flow_unit_m3_per_s / ML_PER_MIN, set_points_Pa=list(self.set_points_Pa),
            head_Pa=self.head_Pa, t_s=self.t_s.tolist(), q_out_mL_per_min=self.flow_mL_per_min(r.Q_out).tolist(),
            q_in_mL_per_min=self.flow_mL_per_min(r.Q_in).tolist(),
            q_steady_mL_per_min=float(self.flow_mL_per_min(h["Q_steady"])),
            q_end_mL_per_min=float(self.flow_mL_per_min(h["Q_end"])), bias=fin(h["bias"]),
            settling_s={k: fin(v) for k, v in self.settling_s().items()}, hold_s=(h["t_end"] - h["t_start"]) * self.time_unit_s,
            length_change=r.length_change.tolist(), estimated_rel_error=fin(r.estimated_rel_error), status=r.status,
            cells=r.cells, groups=r.groups, P=[h["P_before"], h["P"]], steps=self.steps()))

    def history_frame(self):
        """``t_s, p_inlet_Pa, q_out_mL_per_min, q_in_mL_per_min, length_change`` at the output times."""
        import pandas as pd

        r = self.result
        return pd.DataFrame({"t_s": self.t_s, "p_inlet_Pa": r.P * self.E_s, "q_out_mL_per_min": self.flow_mL_per_min(r.Q_out),
                             "q_in_mL_per_min": self.flow_mL_per_min(r.Q_in), "length_change": r.length_change})

    def scaled(self):
        """A copy of the result with times in seconds and flows in mL/min (for drawing it in lab units)."""
        import dataclasses

        r, u = self.result, self.time_unit_s
        q = lambda v: float(self.flow_mL_per_min(v))
        holds = [{**h, "t_start": h["t_start"] * u, "t_end": h["t_end"] * u, "Q_steady": q(h["Q_steady"]),
                  "Q_end": q(h["Q_end"])} for h in r.holds]
        return dataclasses.replace(r, t=r.t * u, Q_out=self.flow_mL_per_min(r.Q_out), Q_in=self.flow_mL_per_min(r.Q_in),
                                   holds=holds)


def lab_step(scene, E_s, Phi, p_from, p_to, *, wall: str | None = None, hold=None, times_s=None, cells: int = 256,
             rtol: float = 1e-6, error_estimate: bool = True, max_hold=None, progress=None) -> LabTransient:
    """A step of the controller from ``p_from`` to ``p_to`` (Pa, set points; the inlet adds the reservoir
    head) from the steady state at ``p_from``, in lab units.

    ``hold`` (seconds or text with units) ends the run; by default the step is held until its outflow
    has settled to 0.1% (:func:`settle_step`, bounded by ``max_hold``, default
    :data:`MAX_RELAXATION_TIMES` relaxation times), so that both settling times are finite.
    ``times_s`` are output times in seconds (default log-spaced).
    """
    from beadflow.model.transient import Protocol, relaxation_time, simulate

    wall = wall or scene.model_wall
    kw = model_kwargs(scene, E_s, Phi, wall)
    unit = time_scale(scene, E_s)
    head = float(scene.head_pressure(scene.level0))
    for name, p in (("--from", p_from), ("--to", p_to)):
        if not (np.isfinite(p) and p >= 0):
            raise InputError(f"{name} must be a finite set point >= 0, got {p:g} Pa")
    P0, P1 = (float(scene.P(inlet_pressure(scene, p), E_s)) for p in (p_from, p_to))
    times = None if times_s is None else np.asarray(times_s, dtype=float) / unit
    tau = relaxation_time(Phi)
    if hold is not None or times is not None:
        H = seconds(hold, key="hold") / unit if hold is not None else float(times[-1])
        if not (np.isfinite(H) and 0 < H <= LONGEST * tau):
            raise InputError(f"the hold must be positive and at most {LONGEST:g} relaxation times "
                             f"({LONGEST * tau * unit:.3g} s), got {H * unit:g} s")
    else:
        H = settle_step(P0, P1, kw, target=1e-3, t_first=3.0 * np.log(2000.0) * tau, t_max=_bound(max_hold, tau, unit),
                        cells=min(cells, 96))["horizon"]
    r = simulate(Protocol.step(P0, P1, H), times=times, cells=cells, rtol=rtol, error_estimate=error_estimate,
                 progress=progress, **kw)
    return LabTransient(result=r, scene_id=scene.run_id, E_s=float(E_s), Phi=float(Phi), time_unit_s=float(unit),
                        flow_unit_m3_per_s=float(scene.flow_scale(E_s)), set_points_Pa=(float(p_from), float(p_to)),
                        head_Pa=head)
