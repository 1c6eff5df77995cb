"""``auto`` effects: never leave out what changes Q by more than the tolerance, and leave out what does not."""
import numpy as np
import pytest

import beadflow
from beadflow.errors import OptionError
from beadflow.lab.effects import EFFECTS, SAFETY, Options, decide_effects

TOL = 1e-3
# (name, pressures P, L, S, T, Phi): a panel of scenes, dimensionless
PANEL = [
    ("rigid syringe (example)", np.geomspace(0.08, 1.6, 20), 0.0356, None, None, 0.15),
    ("silicone sleeve (example)", np.geomspace(0.08, 1.6, 12), 0.0356, 8.4, 1.6e-7, 0.15),
    ("stiff sleeve, high pressure", np.geomspace(1.0, 100.0, 12), 0.01, 1e6, 1e-4, 0.05),
    ("stiff sleeve, low pressure", np.geomspace(1e-4, 1e-2, 10), 1e-9, 1e6, 1e-4, 0.05),
    ("soft sleeve", np.geomspace(1e-3, 0.1, 10), 1e-4, 0.2, 1e-4, 0.05),
    ("heavy bed, moderate sleeve", np.geomspace(0.1, 10.0, 10), 5.0, 1e3, 1e-4, 0.05),
    ("thin-walled long bed", np.geomspace(1.0, 300.0, 10), 1e-3, 1e4, 1e-10, 0.05),
]


def influence(P, L, S, T, Phi, effect, opts):
    """Relative change of Q when `effect` alone is switched off, at every pressure, with the full model."""
    base = dict(L=L, Phi=Phi, rtol=1e-10, errors="flag", profiles=False)
    if effect == "wall_compliance":
        a = beadflow.solve(P, S=S, T=T, wall="membrane", **base)
        b = beadflow.solve(P, wall="rigid", **base)
    elif effect == "gravity":
        wkw = dict(S=S, T=T, wall=opts["wall"]) if opts["wall"] != "rigid" else dict(wall="rigid")
        a = beadflow.solve(P, **wkw, **base)
        b = beadflow.solve(P, gravity="off", **wkw, **base)
    elif effect == "bending":
        a = beadflow.solve(P, S=S, T=T, wall="membrane", **base)
        b = beadflow.solve(P, S=S, T=T, wall="membrane", bending="off", **base)
    else:
        a = beadflow.solve(P, S=S, T=T, wall="coupled", **base)
        b = beadflow.solve(P, S=S, T=T, wall="membrane", **base)
    ok = (a.status == "ok") & (b.status == "ok")
    return np.max(np.abs(a.Q[ok] - b.Q[ok]) / a.Q[ok])


#: the example sleeve's coupled solves at rtol 1e-10 take ~20 s: run with --slow (CI does)
SLOW_SCENES = ("silicone sleeve (example)",)


@pytest.mark.parametrize("scene", [pytest.param(s, id=s[0], marks=[pytest.mark.slow] if s[0] in SLOW_SCENES else [])
                                   for s in PANEL])
def test_auto_keeps_every_effect_that_matters_and_drops_those_that_do_not(scene):
    name, P, L, S, T, Phi = scene
    ledger = decide_effects(P, L, S, T, Phi, tolerance=TOL)
    opts = ledger.solve_options()
    for effect in EFFECTS:
        if effect == "transient":  # needs hold times: tests/model/test_effects_transient.py
            continue
        d = ledger[effect]
        if effect != "wall_compliance" and not ledger.used("wall_compliance") and effect in ("bending", "coupling"):
            assert not d.used
            continue
        if S is None and effect == "wall_compliance":
            assert not d.used and "no wall properties" in d.reason
            continue
        full = influence(P, L, S, T, Phi, effect, opts)
        if full > TOL:
            assert d.used, f"{name}: auto left out {effect} although it changes Q by {full:.2g}"
        if full <= SAFETY * TOL:
            assert not d.used, f"{name}: auto kept {effect} although it changes Q by only {full:.2g}"


def test_the_panel_exercises_both_decisions_for_every_effect():
    seen = {e: set() for e in EFFECTS if e != "transient"}
    for _, P, L, S, T, Phi in PANEL:
        led = decide_effects(P, L, S, T, Phi, tolerance=TOL)
        for e in seen:
            seen[e].add(led.used(e))
    assert all(v == {True, False} for v in seen.values()), seen


def test_ledger_records_rule_numbers_and_the_model_to_run():
    led = decide_effects(np.geomspace(0.08, 1.6, 12), 0.0356, 8.4, 1.6e-7, 0.15)
    d = led.to_dict()
    assert d["solve_options"]["wall"] in ("membrane", "coupled")
    for row in d["effects"]:
        assert row["rule"] and row["reason"] and row["tolerance"] == TOL
    assert "| wall_compliance |" in led.markdown()


def test_on_and_off_override_auto_and_impossible_requests_are_refused():
    P = np.geomspace(0.1, 1, 4)
    led = decide_effects(P, 0.0356, 8.4, 1.6e-7, 0.15, policy={"coupling": "off", "gravity": "on"})
    assert not led.used("coupling") and led.used("gravity")
    with pytest.raises(OptionError, match="needs the sleeve's properties"):
        decide_effects(P, 0.0356, None, None, 0.15, policy={"wall_compliance": "on"})
    with pytest.raises(OptionError, match="allowed: auto, on, off"):
        decide_effects(P, 0.0, 8.4, 1e-4, 0.15, policy={"gravity": "maybe"})
    with pytest.raises(OptionError, match="unknown effect"):
        decide_effects(P, 0.0, 8.4, 1e-4, 0.15, policy={"inertia": "on"})


def test_options_table_lists_allowed_values():
    with pytest.raises(OptionError, match="allowed: wall, method"):
        Options(walls="rigid")
    assert Options()["wall"] == "membrane"


def test_the_probes_are_solved_at_the_accuracy_the_decision_needs():
    """By default the probes' rtol is PROBE_RTOL_SHARE of the tolerance (each influence known to 2e-2 of it):
    the influences agree with probes at rtol 1e-9 to far inside the decision's margin, and a tolerance so
    small that the share would be below the solver's finest rtol still decides."""
    from beadflow.lab.effects import PROBE_RTOL_SHARE

    P, L, S, T, Phi = np.array([0.1, 1.0]), 0.0356, 8.4, 1.6e-7, 0.15
    pol = {"bending": "auto", "coupling": "off"}
    quick, fine = decide_effects(P, L, S, T, Phi, policy=pol), decide_effects(P, L, S, T, Phi, policy=pol, rtol=1e-9)
    for a, b in zip(quick.decisions, fine.decisions):
        assert a.used == b.used
        if a.influence is not None:
            assert abs(a.influence - b.influence) <= 2 * PROBE_RTOL_SHARE * a.tolerance
    assert decide_effects(P, L, None, None, Phi, tolerance=1e-11).used("gravity")
