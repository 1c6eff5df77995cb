import dataclasses

import numpy as np
import pandas as pd
import pytest

import beadflow
from beadflow.lab.effects import decide_effects
from beadflow.errors import InputError
from beadflow.lab.readers import read_balance, read_pressure
from beadflow.lab.readers.base import STABLE, UNSTABLE
from beadflow.lab.ingest import align_balance
from beadflow.lab.scene import Scene
from beadflow.lab.simulate import Artefacts, STREAMS, Simulation, run_physics, simulate
from beadflow.model.asymptotics import Q_rigid
from tests.lab.samples import REALISTIC, make_run, make_simulation, scene_tables


def logs(folder):
    scene = Scene.load(folder)
    p, b = read_pressure(scene), read_balance(scene)
    return scene, p, b, align_balance(b, scene)


def streams(seed=0):
    return {n: np.random.default_rng(s) for n, s in zip(STREAMS, np.random.SeedSequence(seed).spawn(len(STREAMS)))}


def test_all_artefacts_off_gives_ideal_logs(ideal_run):
    folder, truth = ideal_run
    scene, p, b, tb = logs(folder)
    assert truth["artefacts_on"] == [] and scene.balance_offset == 0.0
    assert np.all(p.read == p.target)
    assert np.all(b.status == STABLE) and np.all(np.diff(b.mass) >= 0)
    assert np.diff(tb) == pytest.approx(np.full(len(tb) - 1, 0.1), abs=1e-6)
    true = pd.DataFrame(truth["steps"])
    # without settling the window mean is the steady flow, up to the slow fall of the reservoir
    assert np.all(np.abs(true["q_window_mean_m3_per_s"] / true["q_steady_m3_per_s"] - 1) < 1e-3)


def test_steady_flow_is_the_model_at_the_true_inlet_pressure(ideal_run, generated):
    _, truth = ideal_run
    true = pd.DataFrame(truth["steps"])
    scene = Scene.load(ideal_run[0])
    E_s, Phi = truth["E_s_Pa"], truth["Phi"]
    P = true["p_inlet_Pa"].to_numpy() / E_s
    expected = scene.dimensional_flow(Q_rigid(P, scene.L(E_s), Phi), E_s)
    assert true["q_steady_m3_per_s"].to_numpy() == pytest.approx(expected, rel=1e-9)
    folder, flex = generated("flexible-sics")
    fs = Scene.load(folder)
    ft = pd.DataFrame(flex["steps"])
    # the generator simulates the effects its scene calls for (the auto rules at the true values) ...
    P = ft["p_inlet_Pa"].to_numpy() / E_s
    ledger = decide_effects(P, fs.L(E_s), fs.S(E_s), fs.T(), Phi)
    assert flex["model"]["wall"] == ledger.solve_options()["wall"] and flex["model"]["S"] == pytest.approx(8.4)
    assert flex["effects"]["solve_options"] == ledger.solve_options()
    # ... and its steady flow is that model at the true inlet pressure
    r = beadflow.solve(P, L=fs.L(E_s), S=fs.S(E_s), T=fs.T(), Phi=Phi, **ledger.solve_options())
    assert ft["q_steady_m3_per_s"].to_numpy() == pytest.approx(fs.dimensional_flow(r.Q, E_s), rel=1e-9)


def test_settling_time_is_the_slowest_poroelastic_mode():
    # no head and (nearly) weightless water, so the first step leaves the bed undeformed
    sim = make_simulation(artefacts={"settling": True}, pressures=["0.01 mbar", "1500 mbar"],
                          changes={"reservoir.initial_level_above_bed_top": "0 mm", "reservoir.refilled": True,
                                   "fluid.density": "1 kg/m^3"})
    tr = run_physics(sim, streams())
    s = sim.scene
    k = sim.Phi**3 / (1 - sim.Phi) ** 2
    M = 4 / (9 * sim.Phi)
    tau0 = s.mu * s.l0**2 / (np.pi**2 * k * M * sim.E_s * s.k_bar)
    assert tr.tau[1] == pytest.approx(tau0, rel=0.01)  # an undeformed bed
    assert 1.5 < tr.tau[2] / tau0 <= 4.0  # longer once the outlet has compacted
    step = (tr.t >= 30) & (tr.t < 60)
    q = tr.q_out[step]
    rise = q[: int(tr.tau[2] / (tr.t[1] - tr.t[0]))]
    assert q[-1] == pytest.approx(tr.coeffs[2, 0], rel=1e-3)
    assert rise.max() > 1.01 * q[-1]  # compaction expels water through the outlet first


def test_mass_balance_of_the_bed(generated):
    sim = make_simulation(artefacts={"settling": True})
    tr = run_physics(sim, streams())
    dt = tr.t[1] - tr.t[0]
    stored = tr.water[0] - tr.water[-1]
    assert np.sum(tr.q_out - tr.q_drawn) * dt == pytest.approx(stored, rel=1e-6)


@pytest.mark.parametrize("name", ["drops", "unstable", "resolution", "noise", "emptying", "controller_noise",
                                  "overshoot", "clock_offset", "jitter"])
def test_each_artefact_is_its_own_switch(tmp_path, ideal_run, name):
    on = {name: REALISTIC[name]}
    if name == "unstable":
        on["drops"] = REALISTIC["drops"]
    folder, truth = make_run(tmp_path / name, artefacts=on, seed=3)
    assert truth["artefacts_on"] == sorted(on, key=list(Artefacts.__dataclass_fields__).index)
    scene, p, b, tb = logs(folder)
    _, p0, b0, tb0 = logs(ideal_run[0])
    grams = b.mass * 1e3
    if name == "drops":
        assert np.mean(np.diff(grams) == 0) > 0.3 and np.all(b.status == STABLE)
    if name == "unstable":
        assert 0.05 < np.mean(b.status == UNSTABLE) < 0.9
    if name == "resolution":
        assert np.allclose(grams, np.round(grams, 3), atol=1e-9) and not np.allclose(grams, np.round(grams, 2))
    if name == "noise":
        assert np.std(np.diff(grams) - np.diff(b0.mass * 1e3)) == pytest.approx(np.sqrt(2) * 2.0e-3, rel=0.15)
    if name == "emptying":
        assert len(truth["emptyings"]) >= 1 and np.min(np.diff(grams)) < -30
    if name == "controller_noise":
        assert np.std(p.read - p.target) == pytest.approx(30.0, rel=0.3) and np.all(p.target == p0.target)
    if name == "overshoot":
        first = (p.t > 30) & (p.t < 31)
        jump = p.target[p.t > 30][0] - p.target[p.t < 30][-1]
        peak = p.read[first].max() - p.target[p.t < 30][-1]
        assert peak / jump == pytest.approx(1.05, abs=0.01)
    if name == "clock_offset":
        assert scene.balance_offset == -2.5 and (b.time[0] - b0.time[0]) == pytest.approx(2.5)
        assert tb == pytest.approx(tb0)
    if name == "jitter":
        assert 0 < np.std(np.diff(tb)) < 0.003
    if name not in ("controller_noise", "overshoot"):
        assert np.all(p.read == p.target)


def test_reruns_reproduce_and_streams_are_independent(tmp_path):
    a, _ = make_run(tmp_path / "a", seed=9)
    b, _ = make_run(tmp_path / "b", seed=9)
    c, _ = make_run(tmp_path / "c", seed=10)
    for name in ("pressure.txt", "balance.txt", "run.toml", "truth.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes()
    assert (a / "balance.txt").read_bytes() != (c / "balance.txt").read_bytes()
    quiet = {k: v for k, v in REALISTIC.items() if k != "controller_noise"}
    d, _ = make_run(tmp_path / "d", artefacts=quiet, seed=9)
    stamps = [ln[:23] for ln in (a / "balance.txt").read_text().splitlines()]
    assert stamps == [ln[:23] for ln in (d / "balance.txt").read_text().splitlines()]  # the jitter draws are unchanged


def test_scene_file_errors(tmp_path):
    t = scene_tables()
    t.pop("simulate")
    with pytest.raises(InputError, match=r"key 'simulate': missing table \[simulate\]"):
        Simulation.from_dict(t, source="scene.toml")
    with pytest.raises(InputError, match="key 'simulate.artefacts.unstable': unstable readings come from landing drops"):
        Simulation.from_dict(scene_tables(artefacts={"unstable": "0.1 s"}), source="scene.toml")
    with pytest.raises(InputError, match="key 'simulate.Phi'"):
        Simulation.from_dict(scene_tables(Phi=1.5), source="scene.toml")
    with pytest.raises(InputError, match="key 'simulate.artefacts.drop': unknown key; did you mean 'drops'"):
        Simulation.from_dict(scene_tables(artefacts={"drop": "50 mg"}), source="scene.toml")
    with pytest.raises(InputError, match="key 'simulate.hold'.*no unit"):
        Simulation.from_dict(scene_tables(hold=30), source="scene.toml")


def test_a_reservoir_that_runs_dry_is_refused(tmp_path):
    sim = make_simulation(artefacts={}, changes={"reservoir.initial_level_above_bed_top": "2 mm",
                                                 "reservoir.inner_diameter": "20 mm"})
    with pytest.raises(InputError, match="reservoir runs dry"):
        simulate(sim, tmp_path / "dry")
    assert not (tmp_path / "dry").exists()


def test_output_folder_rules(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "x").write_text("keep")
    with pytest.raises(InputError, match="not an earlier simulated run"):
        simulate(make_simulation(artefacts={}), mine)
    again = tmp_path / "again"
    simulate(make_simulation(artefacts={}), again)
    simulate(dataclasses.replace(make_simulation(artefacts={}), seed=2), again)  # an earlier run is replaced
    assert (mine / "x").read_text() == "keep"


# ------------------------------------------------------------------------------------------ issue 10: checks up front
def _no_physics(*args, **kwargs):
    raise AssertionError("the physics ran although the problem was knowable before starting")


def test_a_long_protocol_that_runs_dry_is_refused_before_any_work(tmp_path, monkeypatch):
    """The issue's case: 1200 steps from a reservoir that cannot feed them."""
    sim = make_simulation(artefacts={}, steps=1200, changes={"reservoir.inner_diameter": "40 mm",
                                                             "reservoir.initial_level_above_bed_top": "150 mm"})
    monkeypatch.setattr("beadflow.lab.simulate.run_physics", _no_physics)
    with pytest.raises(InputError, match=r"reservoir runs dry at about t = \d+ s \(step \d+ of 1200\)"):
        simulate(sim, tmp_path / "dry")
    assert not (tmp_path / "dry").exists()


def test_the_dry_time_predicted_up_front_matches_the_physics(tmp_path):
    from beadflow.lab.simulate import plan

    sim = make_simulation(artefacts={}, changes={"reservoir.initial_level_above_bed_top": "30 mm",
                                                 "reservoir.inner_diameter": "30 mm"})
    predicted = plan(sim).dry_at_s
    assert predicted is not None
    import re

    with pytest.raises(InputError) as err:  # the physics itself (the late check) agrees
        run_physics(sim, streams())
    actual = float(re.search(r"t = (\d+) s", str(err.value)).group(1))
    assert abs(predicted - actual) < 0.05 * actual + 2.0


def test_a_run_that_fits_is_planned_and_not_refused(tmp_path):
    from beadflow.lab.simulate import plan

    sim = make_simulation(artefacts={}, steps=4)
    p = plan(sim)
    assert p.dry_at_s is None and p.duration_s == pytest.approx(120.0)
    truth = simulate(sim, tmp_path / "run")
    written = sum(f.stat().st_size for f in (tmp_path / "run").iterdir())
    assert 0.7 * written < p.bytes < 1.5 * written
    assert len(truth["steps"]) == 4


def test_not_enough_disk_space_is_refused_up_front(tmp_path, monkeypatch):
    import collections

    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr("beadflow.lab.simulate.shutil.disk_usage", lambda path: usage(10**9, 10**9 - 1000, 1000))
    monkeypatch.setattr("beadflow.lab.simulate.run_physics", _no_physics)
    with pytest.raises(InputError, match=r"needs about .* MB .* free"):
        simulate(make_simulation(artefacts={}, steps=4), tmp_path / "run")


def test_a_run_too_long_for_memory_is_refused_up_front(tmp_path, monkeypatch):
    monkeypatch.setattr("beadflow.lab.simulate.run_physics", _no_physics)
    sim = dataclasses.replace(make_simulation(artefacts={}, steps=1200), pressure_rate=1000.0)
    monkeypatch.setattr("beadflow.lab.simulate.MEMORY_LIMIT", 2 * 1024**3)
    with pytest.raises(InputError, match=r"would need about \d+(\.\d+)? GB of memory.*pressure_rate"):
        simulate(sim, tmp_path / "run")


def test_the_bed_s_law_is_taken_and_recorded(tmp_path):
    """[simulate] elastic_law: every steady flow of the truth is the rigid closed form of that law (scipy
    quad of a = pi lam sigma', written out here), and truth.json names it."""
    from scipy.integrate import quad
    from scipy.optimize import brentq

    sim = make_simulation(artefacts={}, elastic_law="power:n=1.50", steps=3)
    assert sim.elastic_law == "power:n=1.5" and sim.permeability_law == "kozeny-carman"
    truth = simulate(sim, tmp_path / "run")
    assert truth["elastic_law"] == "power:n=1.5"
    Phi, n = sim.Phi, 1.5
    for row in truth["steps"]:
        load = row["P"] + truth["model"]["L"]
        varphi = brentq(lambda x: load + 4 / 9 * x**-n * (x - Phi) / (1 - Phi), 1e-12, Phi, xtol=1e-15)
        a = lambda x: (np.pi * x**3 / (1 - x) ** 2 * (1 - x) / (1 - Phi)
                       * (-n * 4 / 9 * x ** (-n - 1) * (x - Phi) + 4 / 9 * x**-n) / (1 - Phi))
        assert row["Q"] == pytest.approx(quad(a, varphi, Phi, epsrel=1e-12, limit=200)[0], rel=1e-8)


def test_a_bad_law_is_one_line_naming_the_key():
    with pytest.raises(InputError, match="simulate.elastic_law") as e:
        make_simulation(artefacts={}, elastic_law="hooke")
    assert "mackenzie" in str(e.value) and "\n" not in str(e.value)
