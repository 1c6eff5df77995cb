import json
import shutil

import numpy as np
import pandas as pd
import pytest

import beadflow
from beadflow.errors import InputError, OptionError
from beadflow.fileio import sha256_file
import beadflow.lab.ingest as ingest_module
from beadflow.lab.ingest import IngestSettings, analyse_run, ingest, load_steps
from beadflow.lab.scene import Scene
from tests.lab.conftest import RUNS
from tests.lab.samples import make_run, tables, toml_text, write_hand_logs

QUICK = IngestSettings(figure=False)


def steady_rows(run, settings=QUICK):
    folder, truth = run
    table = analyse_run(folder, settings).table
    true = pd.DataFrame(truth["steps"])
    return table, true


@pytest.mark.parametrize("name", sorted(RUNS))
def test_recovers_every_steady_step(generated, name):
    table, true = steady_rows(generated(name))
    steady = table["steady"].to_numpy()
    assert steady.mean() >= 0.8, table[["step", "flags"]]
    q, se = table["q_m3_per_s"][steady], table["q_stderr_m3_per_s"][steady]
    q_true = true["q_window_mean_m3_per_s"][steady]
    assert np.all(np.abs(q / q_true - 1) < 0.01)
    assert np.all(np.abs(q - q_true) < 3 * se)
    assert np.all(np.abs(q / true["q_steady_m3_per_s"][steady] - 1) < 0.01)
    assert np.all(np.abs(table["p_inlet_Pa"][steady] / true["p_inlet_Pa"][steady] - 1) < 0.005)
    assert np.all(table["t_start_s"] == true["t_start_s"]) and np.all(table["t_end_s"] == true["t_end_s"])


def test_stitching_keeps_windows_with_an_emptying_usable(generated):
    folder, truth = generated("flexible-sics")
    table = analyse_run(folder, QUICK).table
    emptied = table["flags"].str.contains("beaker-emptied")
    assert len(truth["emptyings"]) >= 2 and emptied.any()
    assert table["steady"][emptied].all()


def _hand_run(folder, level="150 mm", refilled=False, rate=2e-4):
    """Two 40 s steps (20 and 40 mbar) and a balance collecting ``rate`` kg/s exactly; water of 1000 kg/m^3."""
    write_hand_logs(folder, rate=rate)
    tab = tables(**{"pressure.read_column": "P(Read)", "fluid.density": "1000 kg/m^3",
                    "reservoir.initial_level_above_bed_top": level, "reservoir.refilled": refilled})
    (folder / "run.toml").write_text(toml_text(tab))
    return folder


def test_hydrostatic_correction_against_a_hand_calculation(tmp_path):
    folder = _hand_run(tmp_path / "run")
    table = analyse_run(folder, QUICK).table
    area = np.pi * 0.05**2
    rho_g = 1000.0 * 9.80665
    for row, t_mean, p_set in ((0, 24.95, 2000.0), (1, 64.95, 4000.0)):  # mean time of the window's samples
        collected = 2e-4 * t_mean / 1000.0  # m^3 collected since t = 0
        head = rho_g * (0.15 - collected / area)
        assert table["p_hydrostatic_Pa"][row] == pytest.approx(head, rel=1e-9)
        assert table["p_inlet_Pa"][row] == pytest.approx(p_set + head, rel=1e-9)
        assert table["q_m3_per_s"][row] == pytest.approx(2e-7, rel=1e-9)
    off = analyse_run(folder, IngestSettings(hydrostatic=False, figure=False)).table
    assert np.all(off["p_hydrostatic_Pa"] == 0) and np.all(off["p_inlet_Pa"] == off["p_controller_Pa"])
    assert (table["p_inlet_Pa"] - off["p_inlet_Pa"]).to_numpy() == pytest.approx(table["p_hydrostatic_Pa"].to_numpy())
    assert np.all(off["q_m3_per_s"] == table["q_m3_per_s"])


def test_a_refilled_reservoir_keeps_its_head(tmp_path):
    table = analyse_run(_hand_run(tmp_path / "run", level="80 mm", refilled=True), QUICK).table
    assert table["p_hydrostatic_Pa"].to_numpy() == pytest.approx(np.full(2, 1000.0 * 9.80665 * 0.08))


def test_hydrostatic_head_and_its_removal_on_a_generated_run(generated):
    folder, truth = generated("rigid-kern")
    on, true = steady_rows((folder, truth))
    off = analyse_run(folder, IngestSettings(hydrostatic=False, figure=False)).table
    assert on["p_hydrostatic_Pa"].to_numpy() == pytest.approx(true["p_hydrostatic_Pa"].to_numpy(), abs=3.0)
    assert (on["p_inlet_Pa"] - off["p_inlet_Pa"]).to_numpy() == pytest.approx(on["p_hydrostatic_Pa"].to_numpy())
    low = on["step"] == 1  # about 15 mbar of head on a 20 mbar step: leaving it out is far outside 0.5 %
    assert (off["p_inlet_Pa"][low] / true["p_inlet_Pa"][low] - 1).abs().min() > 0.3


def test_clock_alignment_comes_from_the_clock_table(tmp_path):
    folder, truth = make_run(tmp_path / "late", artefacts={"clock_offset": "20 s"}, seed=4)
    table, true = steady_rows((folder, truth))
    assert np.all(np.abs(table["q_m3_per_s"] / true["q_window_mean_m3_per_s"] - 1) < 1e-3)
    text = (folder / "run.toml").read_text()
    assert 'balance_offset = "-20 s"' in text
    (folder / "run.toml").write_text(text.replace('balance_offset = "-20 s"', 'balance_offset = "0 s"'))
    wrong = analyse_run(folder, QUICK).table
    assert np.max(np.abs(wrong["q_m3_per_s"] / true["q_window_mean_m3_per_s"] - 1)) > 0.05


def test_clocks_that_do_not_overlap(ideal_run, tmp_path):
    folder = tmp_path / "run"
    shutil.copytree(ideal_run[0], folder)
    text = (folder / "run.toml").read_text().replace("2025-03-14T10:00:00", "2025-03-15T10:00:00")
    (folder / "run.toml").write_text(text)
    with pytest.raises(InputError, match=r"run.toml, key 'clock.pressure_start': the balance log .* do not overlap"):
        analyse_run(folder, QUICK)


def test_too_short_and_settle_override(tmp_path):
    folder, truth = make_run(tmp_path / "lead", artefacts={}, seed=5, lead="4 s")
    a = analyse_run(folder, QUICK)
    table = a.table
    assert table["flags"][0] == "too-short;no-balance-data" and not table["steady"][0]
    assert table["steady"][1:].all()
    # one line for the one dropped step: which, why, and what to change (issue 20)
    dropped = [w for w in a.warnings if "is not steady" in w]
    assert len(dropped) == 1 and dropped[0].startswith("step 1 ")
    assert "too short" in dropped[0] and "no stable balance readings" in dropped[0] and "To keep it: hold the step longer" in dropped[0]
    longer = analyse_run(folder, IngestSettings(settle=15.0, figure=False)).table
    assert (longer["t_start_s"] - longer["t_change_s"]).to_numpy() == pytest.approx(np.full(len(longer), 15.0))
    with pytest.raises(InputError, match="no balance readings fall in any step window"):
        analyse_run(folder, IngestSettings(settle=40.0, figure=False))


def test_slow_settling_is_flagged_as_drifting(tmp_path):
    folder, truth = make_run(tmp_path / "slow", artefacts={"settling": True}, seed=6,
                             pressures=["20 mbar", "60 mbar", "200 mbar"], changes={"bed.bead_diameter": "0.3 mm"})
    true = pd.DataFrame(truth["steps"])
    assert true["tau_s"].min() > 15.0  # small beads: slow poroelastic relaxation
    table = analyse_run(folder, IngestSettings(settle=1.0, figure=False)).table
    drifting = table["flags"].str.contains("drifting")
    assert drifting[1:].all() and not table["steady"][drifting].any()
    error = np.abs(table["q_m3_per_s"] / true["q_steady_m3_per_s"] - 1)
    assert np.all(error[drifting] > 0.01)  # the flag catches steps that are really off
    settled = analyse_run(folder, QUICK).table  # the default 10 s settle is still too short here
    assert settled["flags"].str.contains("drifting")[1:].all()


def test_steps_from_the_read_pressure_agree_with_the_target(generated):
    folder, _ = generated("rigid-kern")
    by_target = analyse_run(folder, QUICK).table
    by_read = analyse_run(folder, IngestSettings(steps_from="read", figure=False)).table
    assert len(by_read) == len(by_target)
    assert np.abs(by_read["t_change_s"] - by_target["t_change_s"]).max() <= 0.11
    assert by_read["q_m3_per_s"].to_numpy() == pytest.approx(by_target["q_m3_per_s"].to_numpy(), rel=2e-3)


def test_outputs_are_complete_deterministic_and_leave_the_run_alone(generated, tmp_path):
    folder, truth = generated("rigid-kern")
    before = {p.name: sha256_file(p) for p in folder.iterdir()}
    out1, out2 = tmp_path / "a", tmp_path / "b"
    ingest(folder, out1)
    ingest(folder, out2)
    names = ["ingest.json", "qc.png", "relaxation.csv", "run.toml", "steps.csv"]
    assert sorted(p.name for p in out1.iterdir() if not p.name.startswith(".")) == names
    for name in ("steps.csv", "relaxation.csv"):
        assert (out1 / name).read_bytes() == (out2 / name).read_bytes()
    assert (out1 / "run.toml").read_bytes() == (folder / "run.toml").read_bytes()
    assert (out1 / "qc.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    j1, j2 = (json.loads((o / "ingest.json").read_text()) for o in (out1, out2))
    j1.pop("created_utc"), j2.pop("created_utc")
    assert j1 == j2
    assert j1["inputs"]["balance"]["sha256"] == before["balance.txt"]
    assert j1["inputs"]["pressure"]["dialect"] == "esi" and j1["inputs"]["balance"]["dialect"] == "kern"
    assert j1["beadflow_version"] == beadflow.__version__ and len(j1["steps"]) == len(truth["steps"])
    assert {p.name: sha256_file(p) for p in folder.iterdir()} == before
    table = pd.read_csv(out1 / "steps.csv")
    assert list(table.columns[:13]) == list(ingest_module.COLUMNS[:13])


def test_an_interrupted_ingest_leaves_nothing_half_written(generated, tmp_path, monkeypatch):
    folder, _ = generated("rigid-kern")
    out = tmp_path / "out"
    ingest(folder, out, QUICK)
    old = (out / "steps.csv").read_bytes()

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("beadflow.lab.qc.qc_figure", boom)
    with pytest.raises(KeyboardInterrupt):
        ingest(folder, out)
    assert (out / "steps.csv").read_bytes() == old and not (out / "qc.png").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with pytest.raises(KeyboardInterrupt):
        ingest(folder, tmp_path / "new")
    assert not (tmp_path / "new").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_output_folder_rules(generated, tmp_path):
    folder, _ = generated("rigid-kern")
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not an earlier ingest output"):
        ingest(folder, foreign, QUICK)
    raw = tmp_path / "data" / "raw" / "x"
    with pytest.raises(InputError, match="refusing to write under data/raw"):
        ingest(folder, raw, QUICK)
    with pytest.raises(InputError, match="overlaps the run folder"):
        ingest(folder, folder / "out", QUICK)
    assert (foreign / "notes.txt").read_text() == "keep me" and not raw.exists()


def test_several_runs_go_into_one_folder_each(generated, tmp_path):
    runs = [generated("rigid-kern")[0], generated("flexible-sics")[0]]
    calls = []
    written = ingest(runs, tmp_path / "out", QUICK, progress=calls.append)
    assert [p.name for p in written] == ["rigid-test", "flexible-test"] and calls == runs
    same = tmp_path / "same"
    shutil.copytree(runs[0], same)
    with pytest.raises(InputError, match="several runs have the id 'rigid-test'"):
        ingest([runs[0], same], tmp_path / "dup", QUICK)
    assert not (tmp_path / "dup").exists()


def test_the_output_folder_is_enough_for_the_model(generated, tmp_path):
    folder, truth = generated("flexible-sics")
    ingest(folder, tmp_path / "out", QUICK)
    scene, table = load_steps(tmp_path / "out")
    assert isinstance(scene, Scene) and all(isinstance(f, str) for f in table["flags"])
    E_s, Phi = truth["E_s_Pa"], truth["Phi"]
    steady = table[table["steady"]]
    # the model with the effects the generator's rules chose for this scene (truth.json records them)
    kw = scene.model_inputs(E_s, steady["p_inlet_Pa"].to_numpy())
    kw.update(wall=truth["model"]["wall"], gravity=truth["model"]["gravity"], bending=truth["model"]["bending"])
    r = beadflow.solve(**kw, Phi=Phi)
    q_model = scene.dimensional_flow(r.Q, E_s)
    assert np.all(np.abs(q_model / steady["q_m3_per_s"] - 1) < 0.01)
    assert scene.groups(E_s)["S"] == pytest.approx(truth["model"]["S"])


def test_bad_settings():
    with pytest.raises(OptionError, match="steps_from"):
        IngestSettings(steps_from="guess")
    with pytest.raises(OptionError, match="settle"):
        IngestSettings(settle=-1.0)
