"""The effects a scene calls for: ``auto`` / ``on`` / ``off`` rules, decided from its groups and the
requested accuracy, with a ledger of the numbers behind each decision.

The options table itself (:data:`~beadflow.model.options.OPTIONS`, :class:`~beadflow.model.options.Options`,
:data:`~beadflow.model.options.EFFECTS`) lives in :mod:`beadflow.model.options`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from beadflow.errors import OptionError
from beadflow.model.options import DEFAULT_RTOL, EFFECTS, OPTIONS, SETTINGS, Options  # noqa: F401 (re-exported)

#: ``auto`` keeps an effect when it changes Q by more than ``SAFETY * tolerance`` at a probe pressure
#: (probes are a subset of the scene's pressures: the margin covers the pressures in between).
SAFETY = 0.5
#: The probes' solver accuracy, as a share of ``tolerance`` (when not given): each of the two flows of an
#: influence is then within ``PROBE_RTOL_SHARE * tolerance`` of its exact value, so an influence is known
#: to ``2e-2`` of the tolerance, far inside the margin ``SAFETY * tolerance`` of the decision. (At the
#: default tolerance, rtol 1e-5: the example sleeve's influences are then within 1.2e-11 relative of those at
#: 1e-6, and its ``T -> 0`` membrane of the bending rule, whose layer maps converge to ``1e-3 rtol``, costs
#: half as much.)
PROBE_RTOL_SHARE = 1e-2

_RULES = {
    "wall_compliance": "elastic sleeve (membrane model) instead of a rigid tube, where |Q_membrane - Q_rigid|/Q "
                       "exceeds the tolerance; off without wall properties",
    "gravity": "the bed's own weight L = rho g l0/E_s, where |Q(L) - Q(L=0)|/Q exceeds the tolerance",
    "bending": "membrane bending (clamped collars, finite T) instead of zero-width layers (T -> 0), where "
               "|Q(T) - Q(T->0)|/Q exceeds the tolerance",
    "coupling": "chi-phi coupling (the full membrane equation, wall='coupled') instead of the simplified "
                "membrane, where the O(Phi) forcing changes Q by more than the tolerance",
    "transient": "the time-dependent model's flow averaged over each step's window instead of the steady flow, "
                 "where a hold (or its settle window) is too short for the flow to settle: the window-mean flow "
                 "differs from the steady flow by more than the tolerance; off without hold times",
}


@dataclass
class EffectDecision:
    """One row of the effects ledger."""

    effect: str
    setting: str
    used: bool
    influence: float | None
    tolerance: float
    rule: str
    reason: str
    probes: list = field(default_factory=list)
    holds: list = field(default_factory=list)

    def to_dict(self) -> dict:
        d = {"effect": self.effect, "setting": self.setting, "used": self.used,
             "influence": self.influence, "tolerance": self.tolerance, "rule": self.rule,
             "reason": self.reason, "probes_P": list(self.probes)}
        if self.holds:
            d["holds"] = [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in h.items()}
                          for h in self.holds]
        return d


@dataclass
class Holds:
    """A run's pressure steps in model time, for the ``transient`` rule.

    Attributes
    ----------
    protocol : beadflow.model.transient.Protocol
        The pressure history (``P*/E_s``; time in ``mu l0^2/(k_bar E_s)``), one hold per step.
    window : ndarray, shape (n, 2)
        Per hold, the start and end of the window over which the flow is averaged (model time; the
        window opens ``settle`` after the step).
    time_unit : float
        Seconds per unit of model time (only for the ledger's numbers; 1 keeps them dimensionless).
    """

    protocol: object
    window: np.ndarray
    time_unit: float = 1.0

    def __post_init__(self):
        self.window = np.atleast_2d(np.asarray(self.window, dtype=float))

    @classmethod
    def from_steps(cls, P, hold, settle, *, P0: float = 0.0, time_unit: float = 1.0) -> "Holds":
        """Steps at ``P`` (one after the other from the steady state at ``P0``), each ``hold`` long, averaged
        from ``settle`` after the step to its end (model time; scalars or one per step)."""
        from beadflow.model.transient import Protocol

        P = np.atleast_1d(np.asarray(P, dtype=float))
        hold = np.broadcast_to(np.asarray(hold, dtype=float), P.shape)
        settle = np.broadcast_to(np.asarray(settle, dtype=float), P.shape)
        if np.any(settle >= hold):
            raise OptionError("settle", float(np.max(settle)), message="the settle time must be shorter than the hold")
        start = np.concatenate([[0.0], np.cumsum(hold)[:-1]])
        return cls(Protocol.from_steps(list(zip(P, hold)), P0=P0),
                   np.column_stack([start + settle, start + hold]), time_unit)


def hold_table(holds: Holds, L, S, T, Phi, *, wall="rigid", gravity="on", cells: int = 64, samples: int = 48) -> list:
    """Per hold of ``holds``: the time-dependent model's settling times (1% and 0.1%), the window, the
    window-mean flow and its bias from the steady flow ``Q_window/Q_steady - 1`` (times in ``holds.time_unit``).
    """
    from beadflow.model.transient import simulate

    proto = holds.protocol
    w = holds.window
    if w.shape != (len(proto.holds()), 2):
        raise OptionError("holds.window", w.shape, message=f"{w.shape[0]} windows for {len(proto.holds())} holds")
    w1 = np.nextafter(w[:, 1], -np.inf)  # at a step's end the next pressure already acts
    times = np.unique(np.concatenate([np.linspace(a, b, samples) for a, b in zip(w[:, 0], w1)]))
    kw = dict(S=S, T=T) if wall != "rigid" else {}
    r = simulate(proto, L=L, Phi=Phi, wall=wall, gravity=gravity, times=times, cells=cells,
                 error_estimate=False, **kw)
    u = holds.time_unit
    rows = []
    for k, h in enumerate(r.holds):
        inside = (r.t >= w[k, 0]) & (r.t <= w1[k])
        tw, qw = r.t[inside], r.Q_out[inside]
        q_win = float(np.trapezoid(qw, tw) / (tw[-1] - tw[0])) if tw.size > 1 else float(qw[0])
        rows.append(dict(step=k + 1, P=float(h["P"]), hold=float(h["t_end"] - h["t_start"]) * u,
                         settle=float(w[k, 0] - h["t_start"]) * u,
                         settling_1pct=float(h["settling_time"]["1%"]) * u,
                         settling_01pct=float(h["settling_time"]["0.1%"]) * u,
                         Q_steady=float(h["Q_steady"]), Q_window=q_win,
                         window_bias=q_win / float(h["Q_steady"]) - 1.0 if h["Q_steady"] else float("nan")))
    return rows


@dataclass
class Ledger:
    """The effects decided for a scene, with the numbers behind each decision."""

    decisions: list

    def __getitem__(self, effect) -> EffectDecision:
        for d in self.decisions:
            if d.effect == effect:
                return d
        raise KeyError(effect)

    def used(self, effect) -> bool:
        return self[effect].used

    def solve_options(self) -> dict:
        """Keyword arguments for :func:`beadflow.solve` that simulate exactly the effects used."""
        wall = "rigid"
        if self.used("wall_compliance"):
            wall = "coupled" if self.used("coupling") else "membrane"
        opts = {"wall": wall, "gravity": "on" if self.used("gravity") else "off"}
        if wall != "rigid":
            opts["bending"] = "on" if self.used("bending") else "off"
        return opts

    def to_dict(self) -> dict:
        return {"effects": [d.to_dict() for d in self.decisions], "solve_options": self.solve_options()}

    def markdown(self) -> str:
        rows = ["| effect | setting | used | influence on Q | tolerance | why |", "|---|---|---|---:|---:|---|"]
        for d in self.decisions:
            infl = "n/a" if d.influence is None else f"{d.influence:.2e}"
            rows.append(f"| {d.effect} | {d.setting} | {'yes' if d.used else 'no'} | {infl} | {d.tolerance:.1e} | {d.reason} |")
        return "\n".join(rows) + "\n"


def _probe_pressures(P, n):
    P = np.unique(np.asarray(P, dtype=float).ravel())
    P = P[P > 0] if np.any(P > 0) else P
    if P.size <= n:
        return P
    idx = np.unique(np.round(np.geomspace(1, P.size, n)).astype(int) - 1)
    return P[idx]


def _influence(a, b):
    """max |a - b| / |a| over the probes; None when either side has no converged solution somewhere."""
    qa, qb = np.asarray(a.Q, dtype=float), np.asarray(b.Q, dtype=float)
    if not (np.all(np.isfinite(qa)) and np.all(np.isfinite(qb))):
        return None
    return float(np.max(np.abs(qa - qb) / np.abs(qa)))


def transient_decision(rows, setting="auto", tolerance=1e-3, *, unit="s", probes=()) -> EffectDecision:
    """The ``transient`` ledger row from per-step numbers (the rows of :func:`hold_table`, or the fit's
    hold check): ``auto`` keeps the effect when some step's window-mean flow differs from its steady flow by
    more than ``SAFETY * tolerance``; the reason names the worst step's bias, settling time, settle and hold."""
    if setting not in SETTINGS:
        raise OptionError("effects.transient", setting, SETTINGS)
    limit = SAFETY * tolerance
    bias = np.array([abs(r["window_bias"]) for r in rows], dtype=float)
    if bias.size == 0 or not np.any(np.isfinite(bias)):
        used = setting == "on"
        reason = {"on": "on in the scene's policy", "off": "off in the scene's policy"}.get(
            setting, "no hold times given: each step taken as steady")
        return EffectDecision("transient", setting, used, None, tolerance, _RULES["transient"], reason, list(probes))
    k = int(np.nanargmax(bias))
    worst, infl = rows[k], float(bias[k])
    used = {"auto": infl > limit, "on": True, "off": False}[setting]
    st = worst["settling_01pct"]
    st = f"{st:.3g} {unit}" if np.isfinite(st) else "longer than the hold"
    head = {"auto": "keeps" if used else "leaves out", "on": "on in the scene's policy",
            "off": "off in the scene's policy"}[setting]
    reason = (f"{head}: window-mean flow off the steady flow by up to {infl:.2g} {'>' if infl > limit else '<='} "
              f"{limit:.2g} (step {worst['step']} at P = {worst['P']:.3g}: settling to 0.1% takes {st}, window opens "
              f"{worst['settle']:.3g} {unit} after the step, hold {worst['hold']:.3g} {unit})")
    return EffectDecision("transient", setting, used, infl, tolerance, _RULES["transient"], reason, list(probes),
                          [dict(r) for r in rows])


def decide_effects(P, L=0.0, S=None, T=None, Phi=0.05, *, policy=None, tolerance=1e-3, rtol=None, probes=5,
                   holds: Holds | None = None):
    """Decide which optional effects a scene needs, and record why.

    Parameters
    ----------
    P : array_like
        The scene's pressures over E_s (all steps); the rules evaluate the model at up to ``probes`` of them
        (smallest, largest and log-spaced between).
    L, S, T, Phi : float
        The scene's other groups; ``S = None`` (or infinite) means no wall properties: a rigid tube.
    policy : dict, optional
        ``{effect: "auto" | "on" | "off"}`` for the effects in :data:`EFFECTS` (default all ``auto``).
    tolerance : float
        Relative change of Q below which ``auto`` leaves an effect out.
    rtol : float, optional
        Solver tolerance for the probes; default :data:`PROBE_RTOL_SHARE` ``* tolerance`` (1e-5 at the
        default tolerance), the accuracy the decision needs (the ``bending`` rule's ``T -> 0`` membrane
        costs about twice as much at 1e-6 and five times at 1e-8).
    holds : Holds, optional
        The run's steps in model time with their averaging windows. The ``transient`` rule runs the
        time-dependent model through them (with the wall and gravity decided) and keeps the effect when
        some window-mean flow differs from the steady flow by more than ``SAFETY * tolerance``: the hold
        (or its settle window) is shorter than the few settling times the flow needs. Without holds
        ``auto`` leaves it out (each step taken as steady).

    Returns
    -------
    Ledger
        One :class:`EffectDecision` per effect; :meth:`Ledger.solve_options` gives the model to run.
    """
    from beadflow.model.solve import solve

    policy = dict(policy or {})
    for k, v in policy.items():
        if k not in EFFECTS:
            raise OptionError(k, v, list(EFFECTS), message=f"unknown effect '{k}'")
        if v not in SETTINGS:
            raise OptionError(f"effects.{k}", v, SETTINGS)
    setting = {e: policy.get(e, "auto") for e in EFFECTS}
    if not 0 < tolerance < 1:
        raise OptionError("tolerance", tolerance, message=f"tolerance={tolerance:g} must be in (0, 1)")
    rtol = max(PROBE_RTOL_SHARE * tolerance, 1e-13) if rtol is None else rtol  # the solver's finest is 1e-13
    Pp = _probe_pressures(P, probes)
    has_wall = S is not None and np.isfinite(S) and S > 0
    T = 1e-4 if T is None else T
    kw = dict(L=L, Phi=Phi, rtol=rtol, errors="flag", profiles=False)
    limit = SAFETY * tolerance
    decisions = []
    solved = {}

    def probe(wall, **opts):
        """The model at the probe pressures, each variant solved once (``S, T`` only for a deformable wall)."""
        key = (wall, tuple(sorted(opts.items())))
        if key not in solved:
            wkw = dict(S=S, T=T) if wall != "rigid" else {}
            solved[key] = solve(Pp, wall=wall, **wkw, **opts, **kw)
        return solved[key]

    def decide(effect, influence, forced_reason=None):
        s = setting[effect]
        if forced_reason is not None:
            used, reason = False, forced_reason
        elif s == "on":
            used, reason = True, "on in the scene's policy"
        elif s == "off":
            used, reason = False, "off in the scene's policy"
        elif influence is None:
            used, reason = True, "kept: some probe has no converged solution without it, so its size is unknown"
        else:
            used = influence > limit
            reason = (f"changes Q by up to {influence:.2g} > {limit:.2g} at the probes" if used
                      else f"changes Q by at most {influence:.2g} <= {limit:.2g} at the probes")
        decisions.append(EffectDecision(effect, s, used, influence, tolerance, _RULES[effect], reason, list(Pp)))
        return used

    # 1. wall compliance (all other effects on)
    if not has_wall:
        if setting["wall_compliance"] == "on":
            raise OptionError("effects.wall_compliance", "on",
                              message="wall_compliance 'on' needs the sleeve's properties ([wall] youngs_modulus, "
                                      "thickness, poisson_ratio in run.toml)")
        decide("wall_compliance", None, forced_reason="no wall properties: a rigid tube")
        compliant = False
    else:
        infl = None
        if setting["wall_compliance"] == "auto":
            infl = _influence(probe("membrane"), probe("rigid"))
        compliant = decide("wall_compliance", infl)
    wall = "membrane" if compliant else "rigid"

    # 2. gravity, with the wall decided
    if float(L) == 0.0:
        decide("gravity", 0.0, forced_reason="L = 0: no weight to account for")
    else:
        infl = None
        if setting["gravity"] == "auto":
            infl = _influence(probe(wall), probe(wall, gravity="off"))
        decide("gravity", infl)

    # 3./4. bending and chi-phi coupling only exist for a compliant wall
    for effect in ("bending", "coupling"):
        if not compliant:
            if setting[effect] == "on":
                raise OptionError(f"effects.{effect}", "on", message=f"{effect} 'on' needs wall compliance")
            decide(effect, None, forced_reason="n/a: rigid tube")
            continue
        infl = None
        if setting[effect] == "auto":
            with_it, without = ((probe("membrane"), probe("membrane", bending="off")) if effect == "bending"
                                else (probe("coupled"), probe("membrane")))
            infl = _influence(with_it, without)
        decide(effect, infl)

    # 5. the relaxation within each hold, with the steady model decided
    s = setting["transient"]
    if s != "auto":
        decide("transient", None)
    elif holds is None:
        decide("transient", None, forced_reason="no hold times given: each step taken as steady")
    else:
        o = Ledger(decisions).solve_options()
        rows = hold_table(holds, L, S, T, Phi, wall=o["wall"], gravity=o["gravity"])
        decisions.append(transient_decision(rows, s, tolerance, unit="s" if holds.time_unit != 1.0 else "(model time)",
                                            probes=Pp))
    return Ledger(decisions)
