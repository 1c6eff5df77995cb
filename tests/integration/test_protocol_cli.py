"""``beadflow protocol`` run as a user would: finite holds for the example sleeve and a softer one, strict JSON,
the step list for the controller, the fit's values, one-line errors."""
import json
import math
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from beadflow.cli import app
from tests.lab.test_protocol import latex_scene_file

runner = CliRunner()
EXAMPLE = Path(__file__).resolve().parents[2] / "data" / "raw" / "example"


def strict(text):
    """``json.loads`` that fails on NaN and infinity (as strict JSON readers do)."""
    def refuse(c):
        raise ValueError(f"{c} is not JSON")

    return json.loads(text, parse_constant=refuse)


def check_plan(d, n_steps):
    assert len(d["steps"]) == n_steps
    for s in d["steps"]:
        assert math.isfinite(s["settling_s"]) and s["settling_s"] > 0
        assert math.isfinite(s["hold_s"]) and s["hold_s"] >= s["settling_s"] * d["margin"] + d["window_s"]
    assert d["total_s"] == sum(s["hold_s"] for s in d["steps"])


@pytest.mark.slow
def test_example_sleeve_from_its_log(tmp_path):
    """Set points from the run's own pressure log (its 18 steps), on the wall predict uses (coupled)."""
    out = tmp_path / "plan"
    res = runner.invoke(app, ["protocol", str(EXAMPLE / "silicone-sleeve"), "--E-s", "25 kPa", "--Phi", "0.15",
                              "--cells", "32", "--json", "--out", str(out)])
    assert res.exit_code == 0, res.output
    d = strict(res.stdout)
    check_plan(d, 18)
    assert d["wall"] == "coupled" and "pressure.txt" in d["set_points_from"]
    truth = json.loads((EXAMPLE / "silicone-sleeve" / "truth.json").read_text())
    assert [s["set_point_Pa"] for s in d["steps"]] == pytest.approx([s["p_set_Pa"] for s in truth["steps"]], rel=1e-9)
    assert strict((out / "protocol.json").read_text()) == d
    table = pd.read_csv(out / "protocol.csv")
    assert list(table["hold_s"]) == [s["hold_s"] for s in d["steps"]]
    lines = (out / "steps.txt").read_text().splitlines()
    assert lines[0] == f"20\t{d['steps'][0]['hold_s']:.0f}" and len(lines) == 18


@pytest.mark.slow
def test_softer_sleeve_every_step_finite(tmp_path):
    """The issue's softer sleeve (latex, S = 10, 0.8 mm beads, E_s 8 kPa, Phi 0.25), set points from its scene
    file's ladder up to 335 mbar, where a fixed horizon gave nan from 236 mbar on."""
    scene = latex_scene_file(tmp_path, stop="335 mbar", steps=6)
    res = runner.invoke(app, ["protocol", str(scene), "--E-s", "8 kPa", "--Phi", "0.25", "--cells", "32", "--json"])
    assert res.exit_code == 0, res.output
    d = strict(res.stdout)
    check_plan(d, 6)
    assert "[simulate]" in d["set_points_from"] and d["steps"][-1]["set_point_Pa"] == pytest.approx(33500.0)
    # beyond the coupled wall's last steady state the plan is refused in one line, not filled with nan
    res = runner.invoke(app, ["protocol", str(scene), "--E-s", "8 kPa", "--Phi", "0.25", "--set-points", "20 mbar,400 mbar"])
    assert res.exit_code == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "no steady state on the coupled wall at set point(s) 400 mbar" in res.stderr


def test_printed_step_list_is_paste_ready():
    res = runner.invoke(app, ["protocol", str(EXAMPLE / "rigid-syringe"), "--E-s", "25 kPa", "--Phi", "0.15", "--cells", "32",
                              "--set-points", "20 mbar,0.1 bar"])
    assert res.exit_code == 0, res.output
    tail = res.stdout.strip().splitlines()[-2:]
    assert [line.split("\t")[0] for line in tail] == ["20", "100"]
    assert all(float(line.split("\t")[1]) >= 5 for line in tail)
    only = runner.invoke(app, ["protocol", str(EXAMPLE / "rigid-syringe"), "--E-s", "25 kPa", "--Phi", "0.15", "--cells",
                               "32", "--set-points", "20 mbar,0.1 bar", "--steps-only", "--unit", "kPa"])
    assert only.stdout.split() == ["2", tail[0].split("\t")[1], "10", tail[1].split("\t")[1]]


def test_values_from_a_fit(example_fit_dir):
    from beadflow.fit.result import RigidFit

    fit = RigidFit.load(example_fit_dir)
    res = runner.invoke(app, ["protocol", str(EXAMPLE / "rigid-syringe"), "--fit", str(example_fit_dir), "--cells", "32",
                              "--set-points", "50 mbar", "--json"])
    assert res.exit_code == 0, res.output
    d = strict(res.stdout)
    assert d["E_s_Pa"] == fit.E_s and d["Phi"] == fit.Phi and d["values_from"].startswith("fit ")
    res = runner.invoke(app, ["transient", str(EXAMPLE / "rigid-syringe"), "--fit", str(example_fit_dir), "--to", "50 mbar",
                              "--cells", "32", "--no-estimate", "--json"])
    assert res.exit_code == 0, res.output
    lab = strict(res.stdout)
    assert lab["E_s_Pa"] == fit.E_s and lab["Phi"] == fit.Phi and lab["wall"] == d["wall"]


@pytest.mark.parametrize("args, needle", [
    (["--E-s", "25 kPa"], "--Phi needed"),
    ([], "--E-s and --Phi needed"),
    (["--E-s", "25 kPa", "--Phi", "0"], "need 0 < Phi < 1"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--margin", "0"], "--margin"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--margin", "1e300"], "--margin"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--target", "0"], "--target"),
    (["--E-s", "25 kg", "--Phi", "0.15"], "--E-s"),
    (["--E-s", "0 kPa", "--Phi", "0.15"], "positive"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--cells", "100000"], "--cells"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--set-points", ",".join(["1 mbar"] * 501)], "at most 500"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--set-points", "-5 mbar"], ">= 0"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--fit", "nowhere"], "either --fit or --E-s/--Phi"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--wall", "stiff"], "allowed"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--unit", "kg"], "--unit"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--set-points", "20 mbar", "--max-hold", "0.2 s", "--cells", "32"],
     "has not settled"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--set-points", "20 mbar", "--max-hold", "1e300 s"], "--max-hold"),
    (["--E-s", "25 kPa", "--Phi", "0.15", "--set-points", "20 mbar", "--max-hold", "-1 s"], "--max-hold"),
])
def test_protocol_errors_are_one_line(args, needle):
    res = runner.invoke(app, ["protocol", str(EXAMPLE / "rigid-syringe")] + args)
    assert res.exit_code == 2, res.output
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_a_scene_without_set_points_asks_for_them(tmp_path):
    (tmp_path / "run.toml").write_bytes((EXAMPLE / "rigid-syringe" / "run.toml").read_bytes())
    res = runner.invoke(app, ["protocol", str(tmp_path), "--E-s", "25 kPa", "--Phi", "0.15"])
    assert res.exit_code == 2 and "give --set-points" in res.stderr


def test_set_points_from_an_ingest_output(example):
    from beadflow.lab.protocol import load_scene

    (out_dirs, truth) = example
    scene, sp, source = load_scene(out_dirs["flexible"])
    assert sp == pytest.approx([s["p_set_Pa"] for s in truth["flexible"]["steps"]], rel=1e-9)
    assert "steps.csv" in source and scene.run_id == "silicone-sleeve"
