"""The bundled SYNTHETIC example: ingest recovers its truth, and its generator reproduces it."""
import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from beadflow.lab.ingest import IngestSettings, analyse_run
from beadflow.lab.simulate import Simulation, simulate

EXAMPLE = Path(__file__).resolve().parents[2] / "data" / "raw" / "example"
RUNS = ["rigid-syringe", "silicone-sleeve"]


def test_marked_synthetic_and_small():
    assert "SYNTHETIC" in (EXAMPLE / "README.md").read_text()
    assert sum(p.stat().st_size for p in EXAMPLE.rglob("*") if p.is_file()) < 5e6
    for run in RUNS:
        notes = tomllib.loads((EXAMPLE / run / "run.toml").read_text())["run"]["notes"]
        assert "SYNTHETIC" in notes


@pytest.mark.parametrize("run", RUNS)
def test_ingest_recovers_the_truth(run):
    truth = json.loads((EXAMPLE / run / "truth.json").read_text())
    assert truth["synthetic"] and truth["Phi"] == 0.15 and truth["E_s_Pa"] == 2.5e4
    table = analyse_run(EXAMPLE / run, IngestSettings(figure=False)).table
    true = pd.DataFrame(truth["steps"])
    assert table["steady"].all()
    q, q_true = table["q_m3_per_s"], true["q_window_mean_m3_per_s"]
    assert np.all(np.abs(q / q_true - 1) < 0.01) and np.all(np.abs(q - q_true) < 3 * table["q_stderr_m3_per_s"])
    assert np.all(np.abs(table["p_inlet_Pa"] / true["p_inlet_Pa"] - 1) < 0.005)


def test_the_rigid_run_plateaus_and_the_flexible_run_does_not():
    rigid = pd.DataFrame(json.loads((EXAMPLE / "rigid-syringe" / "truth.json").read_text())["steps"])
    flexible = pd.DataFrame(json.loads((EXAMPLE / "silicone-sleeve" / "truth.json").read_text())["steps"])
    assert rigid["P"].max() > 5 and flexible["P"].max() > 1
    top = rigid["q_steady_m3_per_s"].to_numpy()[-5:]
    assert top.max() / top.min() < 1.02  # a plateau over the last five steps (P from about 2 to 8)
    assert np.all(np.diff(flexible["q_steady_m3_per_s"]) > 0)
    assert flexible["q_steady_m3_per_s"].iloc[-1] > 3 * rigid["q_steady_m3_per_s"].max()


@pytest.mark.parametrize("run", RUNS)
def test_regenerating_reproduces_the_files(run, tmp_path):
    out = tmp_path / run
    simulate(Simulation.load(EXAMPLE / f"{run}.scene.toml"), out)
    stored = json.loads((EXAMPLE / run / "truth.json").read_text())
    fresh = json.loads((out / "truth.json").read_text())
    q = [s["q_steady_m3_per_s"] for s in fresh["steps"]]
    # the truth comes from the model: if it moved, regenerate the example (see its README)
    assert q == pytest.approx([s["q_steady_m3_per_s"] for s in stored["steps"]], rel=1e-6)
    assert (out / "run.toml").read_bytes() == (EXAMPLE / run / "run.toml").read_bytes()
    if run == "rigid-syringe":  # closed-form model: the logs are byte-identical
        for name in ("pressure.txt", "balance.txt"):
            assert (out / name).read_bytes() == (EXAMPLE / run / name).read_bytes()
