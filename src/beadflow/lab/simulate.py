"""``beadflow simulate``: a synthetic run folder with known truth, in the data contract's formats.

From a scene (``run.toml`` keys plus a ``[simulate]`` table: true ``Phi`` and ``E_s``, the pressure
protocol, the instruments, and the artefacts to switch on) the generator writes the pressure
export (ESI style), the balance log (kern, sics or csv), ``run.toml``, and ``truth.json``.

Physics. At each step the steady flow comes from :func:`beadflow.solve` with the effects the scene
calls for at the true ``Phi`` and ``E_s`` (the ``auto`` rules of :func:`beadflow.lab.effects.decide_effects`
over the protocol's pressures: a rigid tube, or the membrane or coupled wall with the scene's ``S`` and
``T``; gravity where it matters), at the true inlet pressure (controller + reservoir head); the ledger is
written to ``truth.json``. Within a step it follows the
inlet pressure through a local quadratic fitted to three solves. With ``settling`` on, the flow
relaxes to it with the time of the slowest linear poroelastic mode,
``tau = mu l0^2 / (pi^2 k_bar E_s) (int_0^1 dz / sqrt(k(phi) M(phi)))^2``, ``k = phi^3/(1-phi)^2``,
``M = 4/(9 phi)``, evaluated on the steady porosity profile (the WKB estimate: ``mu l0^2 / (pi^2 k(Phi)
M(Phi) E_s k_bar)`` for an undeformed bed, up to four times longer once the outlet has compacted); the
change of the bed's water content ``V_bed int (1-Phi) phi/(1-phi) dz`` between steps leaves through
the outlet when water is expelled and is drawn from the reservoir when it is taken up. The
reservoir level falls by the volume drawn over its area unless ``[reservoir] refilled``.

Artefacts (``[simulate.artefacts]``; a key left out or ``false`` is off, so an empty table gives
ideal logs): ``settling``, ``drops`` (outflow lands in drops of this mass), ``unstable`` (readings
within this time after a drop lands are unstable and read high), ``resolution`` and ``noise`` of the
balance, ``emptying`` (the beaker is emptied when it holds this mass; ``emptying_duration``),
``controller_noise`` (std of the real pressure, correlation time ``controller_noise_time``),
``overshoot`` (fraction of each step, time to peak ``overshoot_time``), ``clock_offset`` (the balance
PC's clock runs ahead by this; ``run.toml`` records the correction), ``jitter`` (of the PC time stamps).
"""
from __future__ import annotations

import copy
import dataclasses
import math
import os
import shutil
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import tomli_w
from scipy.signal import lfilter

from beadflow.errors import InputError, OptionError, SolverError
from beadflow.fileio import atomic_dir, write_bytes, write_json
from beadflow.lab.outputs import check_replaceable, jsonable
from beadflow.lab.readers.balance import DIALECTS as BALANCE_DIALECTS
from beadflow.lab.scene import Scene, reader
from beadflow.model.laws import parse_elastic, parse_permeability
from beadflow.tomlread import TomlReader, parse, read_toml_text

SIM_KEYS = {
    "simulate": {"seed": False, "Phi": True, "E_s": True, "pressures": False, "start": False, "stop": False,
                 "steps": False, "spacing": False, "hold": False, "lead": False, "pressure_rate": False,
                 "balance_rate": False, "balance_dialect": False, "channel": False, "beaker_mass": False,
                 "capacity": False, "transient": False, "permeability_factor": False,
                 "elastic_law": False, "permeability_law": False},
    "simulate.artefacts": {"settling": False, "drops": False, "unstable": False, "resolution": False,
                           "noise": False, "emptying": False, "emptying_duration": False, "controller_noise": False,
                           "controller_noise_time": False, "overshoot": False, "overshoot_time": False,
                           "clock_offset": False, "jitter": False},
}
SIM_DEFAULTS = {"simulate.seed": 0, "simulate.hold": "30 s", "simulate.lead": "0 s", "simulate.spacing": "log",
                "simulate.pressure_rate": "10 Hz", "simulate.balance_rate": "10 Hz", "simulate.balance_dialect": "kern",
                "simulate.channel": "Kenobi Ch.  1", "simulate.beaker_mass": "45 g", "simulate.capacity": "220 g",
                "simulate.artefacts.emptying_duration": "8 s", "simulate.artefacts.controller_noise_time": "0.1 s",
                "simulate.artefacts.overshoot_time": "0.3 s", "simulate.transient": "off"}
#: ``[clock] pressure_start`` of a generated run when the scene gives none.
DEFAULT_START = "2025-03-14T10:00:00"
#: Independent random streams, one per artefact, so that switching one off leaves the others' draws alone.
STREAMS = ("controller", "balance_noise", "impact", "handling", "jitter", "drops")
DROP_SPREAD = 0.1  # relative spread of drop masses (detachment is irregular)
HANDLING = 1.5  # s of unstable readings while the beaker is lifted or put back
RESIDUAL = 0.3e-3  # kg of water left wetting an emptied beaker
LEAD_IN = 2.0  # s of balance log before the pressure export starts (and after it ends)


@dataclass(frozen=True)
class Artefacts:
    """Instrument and physical artefacts; None (or False) is off. SI units (kg, s, Pa)."""

    settling: bool = False
    drops: float | None = None
    unstable: float | None = None
    resolution: float | None = None
    noise: float | None = None
    emptying: float | None = None
    emptying_duration: float = 8.0
    controller_noise: float | None = None
    controller_noise_time: float = 0.1
    overshoot: float | None = None
    overshoot_time: float = 0.3
    clock_offset: float | None = None
    jitter: float | None = None

    def active(self) -> list:
        return [k for k, v in asdict(self).items()
                if k not in ("emptying_duration", "controller_noise_time", "overshoot_time") and v not in (None, False)]


@dataclass(frozen=True)
class Simulation:
    """A synthetic experiment: the scene, the truth, the protocol, the instruments and the artefacts.

    Attributes
    ----------
    scene : Scene
        The run's description (also written as its ``run.toml``).
    Phi, E_s : float
        True reference porosity and skeleton modulus (Pa).
    pressures : tuple of float
        Controller set pressures, Pa, held ``hold`` seconds each after ``lead`` seconds at zero.
    pressure_rate, balance_rate : float
        Sampling rates of the two logs, Hz.
    balance_dialect : str
        ``kern``, ``sics`` or ``csv``.
    seed : int
        Seed of the random streams.
    permeability_factor : float
        The bed's true ``k_bar`` over the Kozeny-Carman value of ``run.toml`` (``[simulate]
        permeability_factor``; the physics runs with it, the written ``run.toml`` keeps the nominal
        constant), for testing ``beadflow fit --transient``.
    elastic_law, permeability_law : str
        The bed's true closure (``[simulate] elastic_law``, ``permeability_law``; the spelling of
        :func:`beadflow.model.laws.parse_elastic` and :func:`~beadflow.model.laws.parse_permeability`,
        default the paper's), for testing ``beadflow fit --law``.
    """

    scene: Scene
    Phi: float
    E_s: float
    pressures: tuple
    hold: float = 30.0
    lead: float = 0.0
    pressure_rate: float = 10.0
    balance_rate: float = 10.0
    balance_dialect: str = "kern"
    channel: str = "Kenobi Ch.  1"
    beaker_mass: float = 0.045
    capacity: float = 0.220
    seed: int = 0
    artefacts: Artefacts = field(default_factory=Artefacts)
    transient: str = "off"
    permeability_factor: float = 1.0
    elastic_law: str = "mackenzie"
    permeability_law: str = "kozeny-carman"
    tables: dict = field(default_factory=dict, compare=False, repr=False)
    cache: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def load(cls, path) -> "Simulation":
        """Read a scene file (``run.toml`` keys plus ``[simulate]``)."""
        path = Path(path)
        if not path.is_file():
            raise InputError("no such scene file", path=path)
        text = read_toml_text(path)
        return cls.from_dict(parse(text, path), source=path, text=text)

    @classmethod
    def from_dict(cls, data: dict, source=None, *, text: str | None = None) -> "Simulation":
        data = copy.deepcopy(data)
        sim = data.pop("simulate", None)
        if sim is None:
            raise InputError("missing table [simulate] (true Phi and E_s, the protocol, the artefacts)",
                             path=source, key="simulate")
        r = reader({"simulate": sim}, source, keys=SIM_KEYS, optional=("simulate.artefacts",), defaults=SIM_DEFAULTS,
                   text=text)
        Phi = r.quantity("simulate.Phi", "[dimensionless]")
        if not 0 < Phi < 1:
            raise InputError(f"Phi = {Phi:g}; need 0 < Phi < 1", path=source, key="simulate.Phi")
        dialect = r.text("simulate.balance_dialect")
        if dialect not in BALANCE_DIALECTS:
            raise InputError(f"balance_dialect = {dialect!r}; allowed: {', '.join(BALANCE_DIALECTS)}", path=source,
                             key="simulate.balance_dialect")
        seed = r.raw("simulate.seed")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {seed!r}", path=source, key="simulate.seed")
        artefacts = _artefacts(r)
        channel = r.text("simulate.channel")
        transient = r.text("simulate.transient")
        if transient not in ("auto", "on", "off"):
            raise InputError(f"transient = {transient!r}; allowed: auto, on, off", path=source, key="simulate.transient")
        scene = Scene.from_dict(_run_tables(data, channel, dialect, artefacts.clock_offset or 0.0), source=source,
                                text=text)
        factor = r.quantity("simulate.permeability_factor", "[dimensionless]", required=False)
        if factor is not None and not 0 < factor < math.inf:
            raise InputError(f"permeability_factor = {factor:g}; need > 0", path=source,
                             key="simulate.permeability_factor")
        if factor is not None:  # the bed's true k_bar; run.toml (written from the tables) keeps the nominal one
            scene = dataclasses.replace(scene, kozeny_carman=scene.kozeny_carman / factor)
        laws = {}
        for key, parse in (("elastic_law", parse_elastic), ("permeability_law", parse_permeability)):
            spec = r.raw(f"simulate.{key}", required=False)
            if spec is not None:
                try:
                    laws[key] = parse(str(spec)).name
                except OptionError as exc:
                    raise InputError(str(exc), path=source, key=f"simulate.{key}") from None
        return cls(scene=scene, permeability_factor=1.0 if factor is None else factor, Phi=Phi, **laws,
                   E_s=r.positive("simulate.E_s", "[pressure]"),
                   pressures=_ladder(r, source), hold=r.positive("simulate.hold", "[time]"),
                   lead=r.nonnegative("simulate.lead", "[time]"),
                   pressure_rate=r.positive("simulate.pressure_rate", "[frequency]"),
                   balance_rate=r.positive("simulate.balance_rate", "[frequency]"), balance_dialect=dialect,
                   channel=channel, beaker_mass=r.positive("simulate.beaker_mass", "[mass]"),
                   capacity=r.positive("simulate.capacity", "[mass]"), seed=seed, artefacts=artefacts,
                   transient=transient, tables=data)

    @property
    def t_change(self) -> np.ndarray:
        """Start of each step (s); with a lead, the first step is the lead at zero pressure."""
        n = len(self.pressures)
        if self.lead > 0:
            return np.concatenate([[0.0], self.lead + self.hold * np.arange(n)])
        return self.hold * np.arange(n)

    @property
    def p_set(self) -> np.ndarray:
        p = np.asarray(self.pressures, dtype=float)
        return np.concatenate([[0.0], p]) if self.lead > 0 else p

    @property
    def duration(self) -> float:
        return self.lead + self.hold * len(self.pressures)


def _run_tables(data: dict, channel: str, dialect: str, clock_offset: float) -> dict:
    """The generated run's ``run.toml`` tables: the scene's, with the generator's files, columns and clock."""
    tables = copy.deepcopy(data)
    name = " ".join(channel.split())
    tables["files"] = {"pressure": "pressure.txt", "balance": "balance.csv" if dialect == "csv" else "balance.txt"}
    tables["pressure"] = {"read_column": f"{name}(Read)", "target_column": f"{name}(Target)"}
    clock = tables.setdefault("clock", {})
    clock.setdefault("pressure_start", DEFAULT_START)
    clock["balance_offset"] = f"{0.0 - clock_offset:g} s"
    return tables


def _ladder(r: TomlReader, source) -> tuple:
    explicit = r.raw("simulate.pressures", required=False)
    if explicit is not None:
        if not isinstance(explicit, list) or not explicit:
            raise InputError("pressures must be a non-empty list such as [\"20 mbar\", \"50 mbar\"]", path=source,
                             key="simulate.pressures")
        from beadflow.units import to_si

        values = [to_si(v, "[pressure]", key=f"simulate.pressures[{i}]", path=source) for i, v in enumerate(explicit)]
    else:
        start = r.positive("simulate.start", "[pressure]")
        stop = r.positive("simulate.stop", "[pressure]")
        n = r.raw("simulate.steps")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InputError(f"steps must be a positive integer, got {n!r}", path=source, key="simulate.steps")
        spacing = r.text("simulate.spacing")
        if spacing not in ("log", "linear"):
            raise InputError(f"spacing = {spacing!r}; allowed: log, linear", path=source, key="simulate.spacing")
        values = np.geomspace(start, stop, n) if spacing == "log" else np.linspace(start, stop, n)
        values = np.round(values / 10.0) * 10.0  # 0.1 mbar, as a person types them
    if any(v < 0 for v in values):
        raise InputError("pressures must not be negative", path=source, key="simulate.pressures")
    return tuple(float(v) for v in values)


def _artefacts(r: TomlReader) -> Artefacts:
    dims = {"drops": "[mass]", "unstable": "[time]", "resolution": "[mass]", "noise": "[mass]", "emptying": "[mass]",
            "emptying_duration": "[time]", "controller_noise": "[pressure]", "controller_noise_time": "[time]",
            "overshoot": "[dimensionless]", "overshoot_time": "[time]", "clock_offset": "[time]", "jitter": "[time]"}
    kw = {}
    for name, dim in dims.items():
        key = f"simulate.artefacts.{name}"
        raw = r.raw(key, required=False)
        if raw is False or raw is None:
            continue
        kw[name] = r.quantity(key, dim) if name == "clock_offset" else r.positive(key, dim)
    settling = r.raw("simulate.artefacts.settling", required=False)
    if settling is not None and not isinstance(settling, bool):
        raise InputError(f"expected true or false, got {settling!r}", path=r.source, key="simulate.artefacts.settling")
    kw["settling"] = bool(settling)
    if kw.get("unstable") and not kw.get("drops"):
        raise InputError("unstable readings come from landing drops; set drops too (e.g. \"50 mg\")",
                         path=r.source, key="simulate.artefacts.unstable")
    if kw.get("overshoot") is not None and not kw["overshoot"] < 1:
        raise InputError("overshoot is a fraction of the step, below 1", path=r.source, key="simulate.artefacts.overshoot")
    return Artefacts(**kw)


# ------------------------------------------------------------------------------------------ model
def _solve(sim: Simulation, p_inlet, profiles=False):
    """``beadflow.solve`` at inlet pressures ``p_inlet`` (Pa) for the true ``Phi`` and ``E_s``."""
    from beadflow.model.solve import solve
    scene = sim.scene
    kw = scene.model_inputs(sim.E_s, np.asarray(p_inlet, dtype=float))
    kw.update(model_effects(sim).solve_options())
    if kw["wall"] == "rigid":
        kw.pop("S", None), kw.pop("T", None)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return solve(Phi=sim.Phi, profiles=profiles, elastic_law=sim.elastic_law,
                         permeability_law=sim.permeability_law, **kw)
    except SolverError:
        raise
    except (ValueError, FloatingPointError, ArithmeticError) as exc:
        top = float(np.max(p_inlet))
        raise SolverError(f"the model failed for this scene up to P = {top / sim.E_s:.3g} ({top / 100:.4g} mbar): "
                          f"{exc}", regime="simulate", hint="a lower top pressure or a stiffer wall") from None


def model_effects(sim: Simulation):
    """The effects ledger of the simulated scene at the true values (``auto`` for every effect), cached."""
    if "effects" not in sim.cache:
        from beadflow.lab.effects import decide_effects

        p = np.asarray(sim.pressures, dtype=float)
        g = sim.scene.groups(sim.E_s, p[p > 0])
        holds = _holds(sim) if sim.transient == "auto" and sim.artefacts.settling else None
        sim.cache["effects"] = decide_effects(g["P"], g["L"], g.get("S"), g.get("T"), sim.Phi,
                                              policy={"transient": sim.transient}, holds=holds)
    return sim.cache["effects"]


def _holds(sim: Simulation):
    """The protocol's steps in model time with ingest's windows (from ``settle`` after each step), for the
    ``transient`` rule; inlet pressures at the reservoir's initial level."""
    from beadflow.lab.effects import Holds

    scene = sim.scene
    unit = scene.time_scale(sim.E_s)
    head = float(scene.head_pressure(scene.level0))
    hold = np.diff(np.append(sim.t_change, sim.duration))
    return Holds.from_steps(scene.P(sim.p_set + head, sim.E_s), hold / unit, np.minimum(scene.settle, 0.9 * hold) / unit,
                            P0=float(scene.P(head, sim.E_s)), time_unit=unit)


def relaxation(sim: Simulation, p_hat, tau, water, t_end):
    """The relaxation component of the run: :class:`~beadflow.lab.relaxation.Instant` without the
    ``settling`` artefact, else the time-dependent model when the ``transient`` effect is used and the
    first-order relaxation when it is not."""
    from beadflow.lab import relaxation as rx

    if not sim.artefacts.settling:
        return rx.Instant()
    led = model_effects(sim)
    if not led.used("transient"):
        return rx.FirstOrder(tau, water)
    o = led.solve_options()
    return rx.TimeDependent(sim.scene, sim.E_s, sim.Phi, sim.t_change, p_hat, t_end, wall=o["wall"],
                            gravity=o["gravity"])


def _step_model(sim: Simulation, p_hat):
    """Per step: quadratic coefficients of ``q_ss(p)`` (m^3/s) about ``p_hat``, ``tau`` (s) and water content (m^3)."""
    scene = sim.scene
    p_hat = np.asarray(p_hat, dtype=float)
    h = np.maximum(0.1 * p_hat, 1.0)
    pts = np.stack([np.maximum(p_hat - h, 0.0), p_hat, p_hat + h], axis=1)
    r = _solve(sim, pts.ravel())
    q = scene.dimensional_flow(np.asarray(r.Q).reshape(pts.shape), sim.E_s)
    coeffs = np.array([np.polyfit(x - x[1], y, 2)[::-1] for x, y in zip(pts, q)])
    rp = _solve(sim, p_hat, profiles=True)
    z = np.asarray(rp.z)
    phi = np.atleast_2d(rp.profiles["phi"])
    kM = phi**3 / (1 - phi) ** 2 * 4.0 / (9.0 * phi)
    integral = np.trapezoid(1.0 / np.sqrt(kM), z, axis=-1)
    tau = scene.mu * scene.l0**2 * integral**2 / (np.pi**2 * scene.k_bar * sim.E_s)
    water = scene.bed_volume * np.trapezoid((1 - sim.Phi) * phi / (1 - phi), z, axis=-1)
    return coeffs, tau, water


@dataclass
class Trace:
    """The simulated experiment on a fine time grid (pressure clock, s; SI units).

    Per grid point: ``step`` (-1 before recording), target and real controller pressure, reservoir
    ``level`` above the bed top, true ``p_inlet``, the flow out of the bed ``q_out`` and drawn from the
    reservoir ``q_drawn`` (m^3/s) and the cumulative ``outflow`` (m^3). Per state (0: before
    recording, then one per step): settling time ``tau``, stored ``water`` (m^3), the quadratic
    ``coeffs`` of the steady flow about ``p_hat``.
    """

    t: np.ndarray
    step: np.ndarray
    p_target: np.ndarray
    p_controller: np.ndarray
    level: np.ndarray
    p_inlet: np.ndarray
    q_out: np.ndarray
    q_drawn: np.ndarray
    outflow: np.ndarray  # cumulative volume out of the bed, m^3
    tau: np.ndarray
    water: np.ndarray
    coeffs: np.ndarray
    p_hat: np.ndarray


def run_physics(sim: Simulation, streams) -> Trace:
    """Simulate controller, reservoir and bed on a fine grid (no instrument effects)."""
    a = sim.artefacts
    scene = sim.scene
    dt_f = 1.0 / (sim.pressure_rate * 4)
    t0 = -LEAD_IN - 1.0
    n = int(round((sim.duration + LEAD_IN + 1.0 - t0) / dt_f)) + 1
    t = t0 + dt_f * np.arange(n)
    t_change = sim.t_change
    step = np.searchsorted(t_change, t + 1e-9, side="right") - 1  # -1 before the recording starts
    p_set = sim.p_set
    p_target = np.where(step >= 0, p_set[np.maximum(step, 0)], 0.0)
    p_c = _controller(t, t_change, p_set, a, streams["controller"], dt_f)
    rho_g = scene.rho * scene.g
    level0 = scene.level0
    nk = len(p_set)
    pre = step < 0
    p_hat = np.concatenate([[0.0], p_set]) + rho_g * level0  # index 0: the state before recording
    sidx = np.where(pre, 0, step + 1)
    level = np.full(n, level0)
    for _outer in range(3):
        coeffs, tau, water = _step_model(sim, p_hat)
        relax = relaxation(sim, p_hat, tau, water, t[-1])
        for _ in range(60):
            p_in = p_c + rho_g * level
            dp = p_in - p_hat[sidx]
            c = coeffs[sidx]
            q_ss = np.maximum(c[:, 0] + c[:, 1] * dp + c[:, 2] * dp * dp, 0.0)
            q_out, q_drawn = relax(t, q_ss, sidx)
            drawn = _cumulative(q_drawn, dt_f)
            drawn -= np.interp(0.0, t, drawn)
            new_level = np.full(n, level0) if scene.refilled else level0 - drawn / scene.reservoir_area
            change = np.max(np.abs(new_level - level))
            level = new_level
            if change < 1e-12:
                break
        if np.min(level) < 0:
            raise InputError(f"the reservoir runs dry at t = {t[np.argmax(level < 0)]:.0f} s; use a wider reservoir, "
                             f"a higher initial level, fewer steps or refilled = true", path=scene.source,
                             key="reservoir.inner_diameter")
        first = np.searchsorted(sidx, np.arange(nk + 1), side="left")
        last = np.searchsorted(sidx, np.arange(nk + 1), side="right")
        means = np.array([np.mean(p_in[(a_ + b_) // 2:b_]) for a_, b_ in zip(first, last)])
        if np.max(np.abs(means - p_hat) / np.maximum(p_hat, 1.0)) < 0.02:
            break
        p_hat = means
    return Trace(t=t, step=step, p_target=p_target, p_controller=p_c, level=level, p_inlet=p_in, q_out=q_out,
                 q_drawn=q_drawn, outflow=_cumulative(q_out, dt_f), tau=tau, water=water, coeffs=coeffs, p_hat=p_hat)


def _controller(t, t_change, p_set, a: Artefacts, rng, dt_f):
    """The real pressure: steps (second-order response with overshoot) plus correlated noise."""
    p = np.zeros_like(t)
    previous = 0.0
    for tk, pk in zip(t_change, p_set):
        s = t - tk
        on = s >= 0
        jump = pk - previous
        previous = pk
        if a.overshoot:
            zeta = -math.log(a.overshoot) / math.sqrt(math.pi**2 + math.log(a.overshoot) ** 2)
            wd = math.pi / a.overshoot_time
            wn = wd / math.sqrt(1 - zeta**2)
            ss = s[on]
            resp = 1 - np.exp(-zeta * wn * ss) * (np.cos(wd * ss) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * ss))
            p[on] += jump * resp
        else:
            p[on] += jump
    if a.controller_noise:
        phi = math.exp(-dt_f / a.controller_noise_time)
        white = rng.standard_normal(len(t)) * a.controller_noise * math.sqrt(1 - phi**2)
        p += lfilter([1.0], [1.0, -phi], white, zi=[phi * rng.standard_normal() * a.controller_noise])[0]
    return p


def _cumulative(q, dt_f):
    """Integral of a rate held constant over each grid interval (so a step at a grid time stays a step)."""
    out = np.empty_like(q)
    out[0] = 0.0
    np.cumsum(q[:-1] * dt_f, out=out[1:])
    return out


# ------------------------------------------------------------------------------------------ instruments
@dataclass
class Logs:
    """What the instruments recorded (before formatting)."""

    t_pressure: np.ndarray
    target: np.ndarray
    read: np.ndarray
    flow_sensor: np.ndarray
    t_balance: np.ndarray  # true times of the balance readings (pressure clock)
    reading: np.ndarray  # kg
    status: np.ndarray  # "stable", "unstable", "overload"
    emptyings: list


def record(sim: Simulation, tr: Trace, streams) -> Logs:
    """Sample the trace with the instruments the scene describes."""
    a = sim.artefacts
    scene = sim.scene
    n_p = int(math.floor(sim.duration * sim.pressure_rate + 1e-9)) + 1
    t_p = np.arange(n_p) / sim.pressure_rate
    target = sim.p_set[np.searchsorted(sim.t_change, t_p + 1e-9, side="right") - 1]
    read = np.interp(t_p, tr.t, tr.p_controller)
    flow = np.interp(t_p, tr.t, tr.q_drawn)
    n_b = int(math.floor((sim.duration + 2 * LEAD_IN) * sim.balance_rate)) + 1
    t_b = -LEAD_IN + np.arange(n_b) / sim.balance_rate
    if a.jitter:
        t_b = t_b + streams["jitter"].uniform(-a.jitter, a.jitter, n_b)
    mass_out = scene.rho * tr.outflow
    mass_out = mass_out - np.interp(t_b[0], tr.t, mass_out)
    if a.drops:
        n_max = int(mass_out[-1] / (a.drops * (1 - 3 * DROP_SPREAD))) + 2
        sizes = a.drops * np.clip(1 + DROP_SPREAD * streams["drops"].standard_normal(n_max), 0.5, 1.5)
        landed = np.cumsum(sizes)
        landed = landed[landed <= mass_out[-1]]
        t_drop = np.interp(landed, mass_out, tr.t)
        count = np.searchsorted(t_drop, t_b, side="right")
        collected = np.concatenate([[0.0], landed])[count]
    else:
        t_drop = np.zeros(0)
        collected = np.maximum(np.interp(t_b, tr.t, mass_out), 0.0)
    content = collected.copy()
    status = np.full(n_b, "stable", dtype=object)
    emptyings = []
    if a.emptying:
        base = 0.0
        i = 0
        while True:
            over = np.flatnonzero((collected[i:] - base) >= a.emptying)
            if not over.size:
                break
            j = i + int(over[0])
            t_off, t_on = t_b[j], t_b[j] + a.emptying_duration
            k = int(np.searchsorted(t_b, t_on, side="left"))
            if k >= n_b:
                break
            after = collected[k] - RESIDUAL
            content[j:k] = -sim.beaker_mass
            handling = ((t_b >= t_off) & (t_b < t_off + HANDLING)) | ((t_b >= t_on - HANDLING) & (t_b < t_on))
            status[handling] = "unstable"
            content[handling] = streams["handling"].uniform(-sim.beaker_mass, a.emptying, int(handling.sum()))
            content[k:] = collected[k:] - after
            emptyings.append(dict(t_off=float(t_off), t_on=float(t_b[k]), mass_removed=float(collected[j] - base)))
            base, i = after, k
    reading = content.copy()
    if a.unstable and t_drop.size:
        last = np.searchsorted(t_drop, t_b, side="right") - 1
        since = t_b - t_drop[np.maximum(last, 0)]
        shaken = (last >= 0) & (since < a.unstable) & (status == "stable")
        status[shaken] = "unstable"
        reading[shaken] += a.drops * streams["impact"].uniform(0.0, 4.0, int(shaken.sum()))
    if a.noise:
        reading += streams["balance_noise"].normal(0.0, a.noise, n_b)
    if a.resolution:
        reading = np.round(reading / a.resolution) * a.resolution
    status[reading > sim.capacity] = "overload"
    return Logs(t_pressure=t_p, target=target, read=read, flow_sensor=flow, t_balance=t_b, reading=reading,
                status=status, emptyings=emptyings)


# ------------------------------------------------------------------------------------------ truth
def truth(sim: Simulation, tr: Trace, logs: Logs) -> dict:
    """Ground truth: per step, the steady flow at the window's mean true inlet pressure, window means."""
    scene = sim.scene
    settle = scene.settle
    t_change = sim.t_change
    t_stop = np.concatenate([t_change[1:], [sim.duration]])
    rows = []
    for k, (tk, te) in enumerate(zip(t_change, t_stop)):
        ws = tk + settle
        w = (tr.t >= ws - 1e-9) & (tr.t < te - 1e-9)
        if ws >= te or w.sum() < 2:
            p_in = p_c = lvl = q_mean = np.nan
        else:
            p_in, p_c, lvl = (float(np.mean(x[w])) for x in (tr.p_inlet, tr.p_controller, tr.level))
            q_mean = float((np.interp(te, tr.t, tr.outflow) - np.interp(ws, tr.t, tr.outflow)) / (te - ws))
        rows.append(dict(step=k + 1, t_change_s=float(tk), t_start_s=float(ws), t_end_s=float(te),
                         p_set_Pa=float(sim.p_set[k]), p_controller_Pa=p_c, p_hydrostatic_Pa=scene.head_pressure(lvl),
                         p_inlet_Pa=p_in, level_m=lvl, q_window_mean_m3_per_s=q_mean, tau_s=float(tr.tau[k + 1])))
    p_in = np.array([r["p_inlet_Pa"] for r in rows])
    ok = np.isfinite(p_in)
    r = _solve(sim, p_in[ok])
    q = np.full(len(rows), np.nan)
    q[ok] = scene.dimensional_flow(r.Q, sim.E_s)
    P = np.full(len(rows), np.nan)
    P[ok] = scene.P(p_in[ok], sim.E_s)
    regime = np.full(len(rows), None, dtype=object)
    regime[ok] = np.atleast_1d(r.regime)
    for row, qk, Pk, rk in zip(rows, q, P, regime):
        row.update(q_steady_m3_per_s=float(qk), P=float(Pk), Q=float(scene.dimensionless_flow(qk, sim.E_s)),
                   regime=rk)
    groups = scene.groups(sim.E_s)
    return {
        "synthetic": True,
        "Phi": sim.Phi, "E_s_Pa": sim.E_s, "seed": sim.seed,
        "model": {**model_effects(sim).solve_options(), **{k: float(v) for k, v in groups.items()}},
        "effects": model_effects(sim).to_dict(),
        "k_bar_m2": scene.k_bar, "permeability_factor": sim.permeability_factor,
        "elastic_law": sim.elastic_law, "permeability_law": sim.permeability_law,
        "flow_scale_m3_per_s": float(scene.flow_scale(sim.E_s)),
        "settle_s": settle, "hold_s": sim.hold, "lead_s": sim.lead,
        "pressure_rate_Hz": sim.pressure_rate, "balance_rate_Hz": sim.balance_rate,
        "balance_dialect": sim.balance_dialect,
        "artefacts": {k: v for k, v in asdict(sim.artefacts).items()}, "artefacts_on": sim.artefacts.active(),
        "clock_offset_s": sim.artefacts.clock_offset or 0.0,
        "emptyings": logs.emptyings,
        "steps": rows,
    }


# ------------------------------------------------------------------------------------------ plan
#: Working memory of the generator per point of the physics grid (4 per pressure sample), bytes: peak RSS
#: growth measured at 225 bytes per grid point (lines included) for 100 and 300 steps with every artefact
#: on; with a margin.
BYTES_PER_GRID_POINT = 300
#: Working memory per line written (the text of both logs is built in memory), bytes.
BYTES_PER_LINE = 100


def _memory_limit() -> int:
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") * 0.5)
    except (ValueError, OSError, AttributeError):
        return 8 * 1024**3


#: Largest working memory :func:`check` lets a simulation plan for, bytes (half of the machine's RAM).
MEMORY_LIMIT = _memory_limit()


@dataclass(frozen=True)
class Plan:
    """What a simulation will do, known before it starts (:func:`plan`).

    Attributes
    ----------
    duration_s : float
        Length of the pressure log, s.
    pressure_lines, balance_lines, grid_points : int
        Lines of each log and points of the physics grid.
    bytes : int
        Estimated size of the files written.
    memory_bytes : int
        Estimated peak working memory.
    dry_at_s : float or None
        Time at which the reservoir level reaches the bed top (None: it does not).
    dry_step : int or None
        The step (1-based, of the pressures) running at ``dry_at_s``.
    """

    duration_s: float
    pressure_lines: int
    balance_lines: int
    grid_points: int
    bytes: int
    memory_bytes: int
    dry_at_s: float | None
    dry_step: int | None


def plan(sim: Simulation) -> Plan:
    """Sizes of the run and the reservoir budget, from the protocol and a few model solves (no time series).

    The reservoir level is marched step by step, ``dh/dt = -q(p_set + rho g h) / A``, with the steady
    flow ``q`` interpolated in solves over the protocol's range of inlet pressures (the bed's water
    exchange after each step, at most the bed's pore volume, is left out).
    """
    scene = sim.scene
    n_p = int(math.floor(sim.duration * sim.pressure_rate + 1e-9)) + 1
    n_b = int(math.floor((sim.duration + 2 * LEAD_IN) * sim.balance_rate)) + 1
    grid = int(round((sim.duration + 2 * LEAD_IN + 2.0) * sim.pressure_rate * 4)) + 1
    rho_g = scene.rho * scene.g
    p_set = sim.p_set
    top = float(np.max(p_set)) + rho_g * max(scene.level0, 0.0)
    q_top = 0.0
    dry_at = dry_step = None
    if top > 0:
        p_grid = np.linspace(0.0, top, 65)
        q_grid = np.maximum(np.asarray(scene.dimensional_flow(_solve(sim, p_grid).Q, sim.E_s), dtype=float), 0.0)
        q_top = float(q_grid[-1])
        if not scene.refilled:
            dry_at, dry_step = _dry_time(sim, p_grid, q_grid)
    lines = _sample_lines(sim, q_top)
    size = int(lines[0] * (n_p + 1) + lines[1] * (n_b + 1) + 4096)
    memory = int(BYTES_PER_GRID_POINT * grid + BYTES_PER_LINE * (n_p + n_b))
    return Plan(duration_s=sim.duration, pressure_lines=n_p, balance_lines=n_b, grid_points=grid, bytes=size,
                memory_bytes=memory, dry_at_s=dry_at, dry_step=dry_step)


def _dry_time(sim: Simulation, p_grid, q_grid):
    scene = sim.scene
    rho_g = scene.rho * scene.g
    area = scene.reservoir_area
    t_change = sim.t_change
    t_stop = np.concatenate([t_change[1:], [sim.duration]])
    level = scene.level0
    first = 1 if sim.lead > 0 else 0  # the lead (state 0) is no step of the pressures

    def rate(p, h):
        return np.interp(p + rho_g * max(h, 0.0), p_grid, q_grid) / area

    for k, (ta, tb, p) in enumerate(zip(t_change, t_stop, sim.p_set)):
        n_sub = 8
        dt_sub = (tb - ta) / n_sub
        for j in range(n_sub):
            mid = level - 0.5 * dt_sub * rate(p, level)
            new = level - dt_sub * rate(p, mid)
            if new < 0:
                t = ta + j * dt_sub + dt_sub * level / (level - new)
                return float(t), int(max(k - first, 0) + 1)
            level = new
    return None, None


def _sample_lines(sim: Simulation, q_top: float):
    """Bytes per line of each log, from formatting two lines at the run's largest values."""
    big = np.array([sim.duration, sim.duration])
    p = np.full(2, float(np.max(sim.p_set)) * 1.5)
    mass = np.full(2, max(sim.capacity, sim.beaker_mass) + 1.0)
    logs = Logs(t_pressure=big, target=p, read=p, flow_sensor=np.full(2, max(q_top, 0.0) * 1.5), t_balance=big,
                reading=mass, status=np.array(["stable", "stable"], dtype=object), emptyings=[])
    esi = esi_text(sim, logs).encode("latin-1")
    bal = balance_text(sim, logs).encode("ascii")
    header = esi.split(b"\r\n", 1)[0]
    per_p = (len(esi) - len(header) - 2) / 2
    per_b = len(bal) / 2 if sim.balance_dialect != "csv" else (len(bal) - len(bal.split(b"\r\n", 1)[0]) - 2) / 2
    return per_p, per_b


def check(sim: Simulation, out_dir=None) -> Plan:
    """Refuse, before any work, a run that cannot finish: a reservoir that runs dry, more memory than
    :data:`MEMORY_LIMIT`, or files larger than the free space where ``out_dir`` goes.

    Raises
    ------
    InputError
        One line saying what would fail and what to change.
    """
    p = plan(sim)
    scene = sim.scene
    steps = len(sim.pressures)
    if p.memory_bytes > MEMORY_LIMIT:
        raise InputError(f"the simulation would need about {p.memory_bytes / 1024**3:.1f} GB of memory (limit "
                         f"{MEMORY_LIMIT / 1024**3:.1f} GB) for {p.duration_s:.0f} s of logs at pressure_rate "
                         f"{sim.pressure_rate:g} Hz and balance_rate {sim.balance_rate:g} Hz; lower [simulate] "
                         f"pressure_rate or balance_rate, or use fewer or shorter steps", path=scene.source,
                         key="simulate.pressure_rate")
    if p.dry_at_s is not None:
        raise InputError(f"the reservoir runs dry at about t = {p.dry_at_s:.0f} s (step {p.dry_step} of {steps}) of "
                         f"a {p.duration_s:.0f} s protocol; use a wider reservoir, a higher initial level, fewer or "
                         f"lower steps, or refilled = true", path=scene.source, key="reservoir.inner_diameter")
    if out_dir is not None:
        where = Path(out_dir).absolute()
        while not where.exists() and where != where.parent:
            where = where.parent
        free = shutil.disk_usage(where).free
        if p.bytes * 1.1 + 16 * 1024**2 > free:
            raise InputError(f"the run needs about {p.bytes / 1024**2:.0f} MB ({p.pressure_lines} pressure and "
                             f"{p.balance_lines} balance lines) but only {free / 1024**2:.0f} MB are free there; "
                             f"free some space or choose another --out", path=out_dir)
    return p


# ------------------------------------------------------------------------------------------ files
def simulate(sim: Simulation, out_dir, *, command: str | None = None) -> dict:
    """Generate the run and write it to ``out_dir`` (a folder that appears whole); return the truth.

    Before any work, :func:`check` refuses a run whose reservoir would run dry, that would not fit in
    memory, or whose files would not fit on the disk.

    Raises
    ------
    InputError
        ``out_dir`` exists and is neither empty nor an earlier simulated run, the reservoir runs dry,
        or the run is too large for this machine's memory or disk.
    SolverError
        The model has no solution at some step (e.g. a flexible wall at too high a pressure).
    """
    out_dir = Path(out_dir)
    check_replaceable(out_dir, "truth.json", "simulated run")
    check(sim, out_dir)
    seeds = np.random.SeedSequence(sim.seed).spawn(len(STREAMS))
    streams = {name: np.random.default_rng(s) for name, s in zip(STREAMS, seeds)}
    tr = run_physics(sim, streams)
    logs = record(sim, tr, streams)
    result = truth(sim, tr, logs)
    if command:
        result["command"] = command
    files = _run_tables(sim.tables, sim.channel, sim.balance_dialect, 0.0)["files"]
    with atomic_dir(out_dir) as tmp:
        write_bytes(tmp / files["pressure"], esi_text(sim, logs).encode("latin-1"))
        write_bytes(tmp / files["balance"], balance_text(sim, logs).encode("ascii"))
        write_bytes(tmp / "run.toml", run_toml(sim).encode("utf-8"))
        write_json(tmp / "truth.json", jsonable(result))
    return result


def esi_text(sim: Simulation, logs: Logs) -> str:
    """The pressure export: ESI style, two controller channels and a flow sensor, every line ending in a tab."""
    ch2 = sim.channel.replace("1", "2") if "1" in sim.channel else sim.channel + " 2"
    header = ["Time [s]", f"{sim.channel}(Target)[mbar]", f"{sim.channel}(Read)[mbar]", f"{ch2}(Target)[mbar]",
              f"{ch2}(Read)[mbar]", "Flow 1(Read)[µl/min]"]
    cols = np.column_stack([logs.t_pressure, logs.target / 100.0, logs.read / 100.0, np.zeros_like(logs.read),
                            np.zeros_like(logs.read), logs.flow_sensor * 6e10])
    lines = ["\t".join(header) + "\t"]
    lines += ["\t".join(f"{v:.4f}" for v in row) + "\t" for row in cols]
    return "\r\n".join(lines) + "\r\n"


def balance_text(sim: Simulation, logs: Logs) -> str:
    """The balance log in the scene's dialect, time-stamped by the (possibly offset) PC clock."""
    a = sim.artefacts
    start = np.datetime64(sim.scene.pressure_start.isoformat(timespec="microseconds"))
    shift = logs.t_balance + (a.clock_offset or 0.0)
    stamps = np.datetime_as_string(start + np.round(shift * 1e3).astype("timedelta64[ms]"), unit="ms")
    stamps = [s.replace("T", " ") for s in stamps]
    decimals = _decimals(a.resolution)
    grams = logs.reading * 1e3
    out = []
    if sim.balance_dialect == "csv":
        out.append("timestamp,mass [g],status")
        code = {"stable": "S", "unstable": "D", "overload": "overload"}
        for s, g, st in zip(stamps, grams, logs.status):
            out.append(f"{s},{'' if st == 'overload' else f'{g:.{decimals}f}'},{code[st]}")
    elif sim.balance_dialect == "sics":
        for s, g, st in zip(stamps, grams, logs.status):
            out.append(f"{s} S +" if st == "overload" else f"{s} S {'S' if st == 'stable' else 'D'} {g:>10.{decimals}f} g")
    else:
        for s, g, st in zip(stamps, grams, logs.status):
            if st == "overload":
                out.append(f"{s}     =Overload=   ")
            else:
                sign = "-" if g < 0 else "+"
                out.append(f"{s} {sign:>4}{abs(g):>9.{decimals}f} {'g' if st == 'stable' else ' '}")
    return "\r\n".join(out) + "\r\n"


def _decimals(resolution):
    if not resolution:
        return 6
    return max(0, int(round(-math.log10(resolution * 1e3))))


def run_toml(sim: Simulation) -> str:
    """The generated run's ``run.toml`` (:attr:`Simulation.tables`, with a note that it is synthetic)."""
    t = _run_tables(sim.tables, sim.channel, sim.balance_dialect, sim.artefacts.clock_offset or 0.0)
    run = t.setdefault("run", {})
    note = ("SYNTHETIC run made by beadflow simulate (seed %d; true Phi = %g, E_s = %g Pa); see truth.json"
            % (sim.seed, sim.Phi, sim.E_s))
    run["notes"] = f"{run['notes']} | {note}" if run.get("notes") else note
    order = ["run", "files", "clock", "pressure", "bed", "wall", "reservoir", "fluid", "protocol", "dialect"]
    names = [n for n in order if n in t] + [n for n in t if n not in order]
    try:
        return tomli_w.dumps({n: t[n] for n in names})
    except TypeError as exc:
        raise OptionError("run.toml value", None, message=f"cannot write run.toml: {exc}") from None


__all__ = ["Simulation", "Artefacts", "Plan", "plan", "check", "simulate", "run_physics", "record", "truth"]
