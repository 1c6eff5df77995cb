"""The scene's poroelastic time unit, step protocols in lab units, set points, and the hold planner."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from beadflow.errors import InputError
from beadflow.lab.protocol import (controller_lines, lab_step, lab_steps, load_scene, model_kwargs, plan,
                                   read_step_list, settle_step, step_protocol, time_scale, to_model_time, to_seconds)
from beadflow.lab.scene import Scene
from beadflow.model.transient import Protocol, relaxation_time, simulate

EXAMPLE = Path(__file__).resolve().parents[2] / "data" / "raw" / "example"


@pytest.fixture(scope="module")
def rigid():
    return Scene.load(EXAMPLE / "rigid-syringe" / "run.toml")


def latex_scene_file(folder: Path, stop: str = "335 mbar", steps: int = 6) -> Path:
    """The softer sleeve of the issue: latex (1 MPa, 0.8 mm: S = 10 at E_s = 8 kPa), 0.8 mm beads, as a
    scene file whose [simulate] ladder runs from 20 mbar to ``stop``."""
    text = (EXAMPLE / "silicone-sleeve.scene.toml").read_text()
    for a, b in (('bead_diameter = "1.5 mm"', 'bead_diameter = "0.8 mm"'), ('youngs_modulus = "2.1 MPa"', 'youngs_modulus = "1 MPa"'),
                 ('thickness = "1 mm"', 'thickness = "0.8 mm"'), ('stop = "400 mbar"', f'stop = "{stop}"'),
                 ("steps = 18", f"steps = {steps}"), ('Phi = 0.15', 'Phi = 0.25'), ('E_s = "2.5e4 Pa"', 'E_s = "8 kPa"')):
        assert a in text
        text = text.replace(a, b)
    path = folder / "latex-sleeve.scene.toml"
    path.write_text(text)
    return path


def test_time_scale_is_mu_l0_squared_over_kbar_E_s(rigid):
    E_s = 25e3
    assert time_scale(rigid, E_s) == pytest.approx(rigid.mu * rigid.l0**2 / ((rigid.r_b**2 / 150.0) * E_s), rel=1e-12)
    assert to_seconds(rigid, to_model_time(rigid, "2 min", E_s), E_s) == pytest.approx(120.0, rel=1e-12)
    with pytest.raises(InputError):
        time_scale(rigid, -1.0)


def test_step_protocol_in_lab_units(rigid):
    a = step_protocol(rigid, 25e3, [2000.0, 4000.0], "30 s")
    b = step_protocol(rigid, 25e3, [2000.0, 4000.0], ["0.5 min", "30 s"])
    np.testing.assert_allclose(a.t, b.t, rtol=1e-14)
    assert a.t[-1] == pytest.approx(60.0 / time_scale(rigid, 25e3), rel=1e-12)
    np.testing.assert_allclose(a.P[::2], [rigid.P(2000.0, 25e3), rigid.P(4000.0, 25e3)])
    with pytest.raises(InputError):
        step_protocol(rigid, 25e3, [1.0, 2.0], ["1 s"])


def test_small_step_settles_in_ln_2000_relaxation_times(rigid):
    # no gravity and no head: a small step from rest is linear consolidation, Q/Q_ss - 1 = 2 sum exp(-n^2 pi^2 D t),
    # so the flow is within 0.1% of its final value from ln(2000)/(pi^2 D) on (the n = 2 term is e^-30 there)
    flat = dataclasses.replace(rigid, g=0.0)
    E_s, Phi = 1e8, 0.15
    d = plan(flat, E_s, Phi, [100.0], wall="rigid", target=1e-3, cells=128)
    tau_s = relaxation_time(Phi) * time_scale(flat, E_s)
    assert d["steps"][0]["settling_s"] == pytest.approx(np.log(2000.0) * tau_s, rel=2e-2)
    assert d["relaxation_time_s"] == pytest.approx(tau_s, rel=1e-12)
    looser = plan(flat, E_s, Phi, [100.0], wall="rigid", target=1e-2, cells=128)
    assert looser["steps"][0]["settling_s"] == pytest.approx(np.log(200.0) * tau_s, rel=2e-2)


def test_plan_holds_cover_the_settling_and_the_window(rigid):
    d = plan(rigid, 25e3, 0.15, [2000.0, 10000.0], wall="rigid", target=1e-3, cells=64)
    for s in d["steps"]:
        assert s["hold_s"] >= 1.25 * s["settling_s"] + rigid.min_window
        assert s["hold_s"] == np.ceil(max(1.25 * s["settling_s"], rigid.settle) + rigid.min_window)
        assert s["settle_ok"] == (1.25 * s["settling_s"] <= rigid.settle)
        assert abs(s["model_vs_steady"]) < 1e-3  # the model's own final flow is the steady solver's
    assert d["total_s"] == sum(s["hold_s"] for s in d["steps"])


@pytest.fixture(scope="module")
def latex(tmp_path_factory):
    path = latex_scene_file(tmp_path_factory.mktemp("latex"))
    scene, sp, _ = load_scene(path)
    return scene, sp


def test_softer_sleeve_every_step_settles_and_the_holds_are_long_enough(latex):
    """The softer sleeve of the issue (S = 10, 0.8 mm beads, E_s 8 kPa, Phi 0.25), where a fixed horizon measured
    against the steady solver left the steps from 236 mbar 'not settled' (nan): integrated until settled every
    step has a finite settling time, and the whole protocol run with the suggested holds (one integration, an
    independent check) is within the target of each hold's final flow from margin x settling on."""
    scene, sp = latex
    E_s, Phi, target = 8e3, 0.25, 1e-3
    assert scene.S(E_s) == pytest.approx(10.0)
    sp = [sp[0], 23600.0, sp[-1]]
    d = plan(scene, E_s, Phi, sp, wall="membrane", target=target, cells=64)
    assert all(np.isfinite(s["settling_s"]) and np.isfinite(s["hold_s"]) for s in d["steps"])
    json.loads(json.dumps(d, allow_nan=False), parse_constant=lambda c: pytest.fail(f"{c} in the plan"))
    kw = model_kwargs(scene, E_s, Phi, "membrane")
    head = scene.head_pressure(scene.level0)
    unit = time_scale(scene, E_s)
    proto = Protocol.from_steps([(s["P"], s["hold_s"] / unit) for s in d["steps"]], P0=float(scene.P(head, E_s)))
    r = simulate(proto, cells=64, error_estimate=False, **kw)
    for s, h in zip(d["steps"], r.holds):
        late = (r.t >= h["t_start"] + 1.25 * s["settling_s"] / unit) & (r.t <= h["t_end"])
        assert late.sum() > 5
        assert np.max(np.abs(r.Q_out[late] / h["Q_end"] - 1)) <= target * 1.05
        assert s["settling_s"] * 1.25 < s["hold_s"]


def test_settling_times_converge_with_the_cells(latex):
    scene, _ = latex
    kw = model_kwargs(scene, 8e3, 0.25, "membrane")
    head = scene.head_pressure(scene.level0)
    P0, P1 = (float(scene.P(p + head, 8e3)) for p in (19800.0, 23600.0))
    tau = relaxation_time(0.25)
    st = [settle_step(P0, P1, kw, t_first=23 * tau, t_max=1000 * tau, cells=n)["t_settle"] for n in (48, 96)]
    assert st[0] == pytest.approx(st[1], rel=0.03)


def test_a_set_point_without_a_steady_state_is_refused_with_the_solvers_reason(latex):
    scene, _ = latex
    with pytest.raises(InputError, match="no steady state on the coupled wall at set point.*400 mbar.*steady states end"):
        plan(scene, 8e3, 0.25, [2000.0, 40000.0], wall="coupled", cells=32)


def test_a_step_that_does_not_settle_within_the_bound_says_so(rigid):
    with pytest.raises(InputError, match="has not settled.*--max-hold"):
        plan(rigid, 25e3, 0.15, [5000.0], wall="rigid", cells=32, max_hold="0.5 s")


@pytest.mark.parametrize("kw, needle", [
    (dict(margin=0.0), "margin"), (dict(margin=1e300), "margin"), (dict(target=0.0), "target"),
    (dict(set_points_Pa=[]), "no set points"), (dict(set_points_Pa=[np.nan]), "finite"),
    (dict(set_points_Pa=[-1.0]), ">= 0"), (dict(set_points_Pa=np.ones(501)), "at most 500"), (dict(Phi=0.0), "Phi"),
])
def test_plan_refuses_bad_inputs(rigid, kw, needle):
    args = dict(E_s=25e3, Phi=0.15, set_points_Pa=[2000.0])
    args.update(kw)
    with pytest.raises(InputError, match=needle):
        plan(rigid, args.pop("E_s"), args.pop("Phi"), args.pop("set_points_Pa"), wall="rigid", **args)


def test_set_points_come_from_the_scene_ladder_or_the_runs_log(tmp_path):
    sim_scene, sp, source = load_scene(EXAMPLE / "silicone-sleeve.scene.toml")
    truth = json.loads((EXAMPLE / "silicone-sleeve" / "truth.json").read_text())
    logged = [s["p_set_Pa"] for s in truth["steps"]]
    assert sp == pytest.approx(logged, rel=1e-12) and "[simulate]" in source
    scene, from_log, source = load_scene(EXAMPLE / "silicone-sleeve")
    assert from_log == pytest.approx(logged, rel=1e-9) and "pressure.txt" in source and "target" in source
    assert scene.run_id == sim_scene.run_id
    (tmp_path / "run.toml").write_bytes((EXAMPLE / "silicone-sleeve" / "run.toml").read_bytes())
    assert load_scene(tmp_path)[1] is None  # no log beside it: no set points


def test_controller_lines_are_set_point_tab_hold():
    d = dict(steps=[dict(set_point_Pa=2000.0, hold_s=15.0), dict(set_point_Pa=2390.0, hold_s=21.0)])
    assert controller_lines(d) == ["20\t15", "23.9\t21"]
    assert controller_lines(d, unit="kPa") == ["2\t15", "2.39\t21"]


def test_the_controller_step_list_reads_back_as_the_plan(tmp_path):
    """What ``protocol --out`` writes to steps.txt is what ``transient SCENE --protocol`` reads."""
    d = dict(steps=[dict(set_point_Pa=2000.0, hold_s=15.0), dict(set_point_Pa=2390.0, hold_s=21.0)])
    (tmp_path / "steps.txt").write_text("\n".join(controller_lines(d)) + "\n")
    assert read_step_list(tmp_path / "steps.txt") == [(s["set_point_Pa"], s["hold_s"]) for s in d["steps"]]


def test_lab_step_is_the_dimensionless_step_scaled(rigid):
    E_s, Phi = 25e3, 0.15
    lab = lab_step(rigid, E_s, Phi, 2000.0, 5000.0, wall="rigid", times_s=[0.5, 1.0, 5.0], cells=48, error_estimate=False)
    k_bar = rigid.r_b**2 / 150.0
    unit = rigid.mu * rigid.l0**2 / (k_bar * E_s)
    flow = k_bar * E_s * rigid.r0**2 / (rigid.mu * rigid.l0) * 60e6  # mL/min of Q = 1
    head = rigid.rho * rigid.g * rigid.level0
    ref = simulate(Protocol.step((2000.0 + head) / E_s, (5000.0 + head) / E_s, 5.0 / unit), L=rigid.rho * rigid.g * rigid.l0 / E_s,
                   Phi=Phi, wall="rigid", times=np.array([0.5, 1.0, 5.0]) / unit, cells=48, error_estimate=False)
    np.testing.assert_allclose(lab.t_s, [0.5, 1.0, 5.0], rtol=1e-12)
    d = lab.to_dict()
    np.testing.assert_allclose(d["q_out_mL_per_min"], ref.Q_out * flow, rtol=1e-9)
    assert d["q_steady_mL_per_min"] == pytest.approx(ref.holds[0]["Q_steady"] * flow, rel=1e-9)


def test_a_step_list_is_the_dimensionless_protocol_scaled(rigid, tmp_path):
    """``lab_steps`` on the controller's step list (mbar, s) against the dimensionless steps computed here from
    run.toml's values: set points plus the reservoir head over E_s, holds over mu l0^2/(k_bar E_s)."""
    E_s, Phi = 25e3, 0.15
    path = tmp_path / "steps.txt"
    path.write_text("# set point [mbar]\thold [s]\n20\t4\n\n50, 6\n35 5\n")
    steps = read_step_list(path)
    assert steps == [(2000.0, 4.0), (5000.0, 6.0), (3500.0, 5.0)]
    lab = lab_steps(rigid, E_s, Phi, steps, p_from=1000.0, wall="rigid", cells=48, error_estimate=False)
    k_bar = rigid.r_b**2 / 150.0
    unit = rigid.mu * rigid.l0**2 / (k_bar * E_s)
    flow = k_bar * E_s * rigid.r0**2 / (rigid.mu * rigid.l0) * 60e6  # mL/min of Q = 1
    head = rigid.rho * rigid.g * rigid.level0
    ref = simulate(Protocol.from_steps([((p + head) / E_s, h / unit) for p, h in steps], P0=(1000.0 + head) / E_s),
                   L=rigid.rho * rigid.g * rigid.l0 / E_s, Phi=Phi, wall="rigid", cells=48, error_estimate=False)
    np.testing.assert_allclose(lab.t_s, ref.t * unit, rtol=1e-12)
    d = json.loads(json.dumps(lab.to_dict(), allow_nan=False))
    np.testing.assert_allclose(d["q_out_mL_per_min"], ref.Q_out * flow, rtol=1e-9)
    assert [s["set_point_Pa"] for s in d["steps"]] == [2000.0, 5000.0, 3500.0]
    assert [s["set_point_before_Pa"] for s in d["steps"]] == [1000.0, 2000.0, 5000.0]
    for st, h in zip(d["steps"], ref.holds):
        assert st["hold_s"] == pytest.approx((h["t_end"] - h["t_start"]) * unit, rel=1e-12)
        assert st["q_steady_mL_per_min"] == pytest.approx(h["Q_steady"] * flow, rel=1e-9)
        assert st["settling_s"]["1%"] == pytest.approx(h["settling_time"]["1%"] * unit, rel=1e-9)
    assert "step 3: 50 -> 35 mbar, hold 5 s" in lab.summary()


@pytest.mark.parametrize("text, needle", [
    ("", "no steps"), ("50\n", "txt:1: "), ("50\t-3\n", "txt:1: "), ("20\t5\nabc\t5\n", "txt:2: "),
    ("nan\t5\n", "txt:1: "), ("50\t5\t7\n", "txt:1: "),
])
def test_a_bad_step_list_is_refused_naming_the_line(tmp_path, text, needle):
    path = tmp_path / "steps.txt"
    path.write_text(text)
    with pytest.raises(InputError, match=needle):
        read_step_list(path)
