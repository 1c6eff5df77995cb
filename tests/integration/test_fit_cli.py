"""beadflow fit and beadflow predict end to end: outputs, defaults, and one clear line (exit 2) for bad input."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from beadflow.cli import app

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "data" / "raw" / "example"
runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def one_line_error(result, *fragments):
    assert result.exit_code == 2, result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("beadflow: error: "), result.stderr
    for f in fragments:
        assert f in lines[0], lines[0]
    assert "Traceback" not in result.output


@pytest.fixture(scope="module")
def ingested(example):
    """The example's ingest outputs (the session's, as ``beadflow ingest --no-figure`` writes them)."""
    return example[0]["rigid"], example[0]["flexible"]


@pytest.fixture(scope="module")
def fit_dir(ingested, tmp_path_factory):
    target = tmp_path_factory.mktemp("cli") / "fit"
    result = invoke("fit", ingested[0], "--out", target)
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("Phi = 0.1") and f"wrote {target}" in result.stdout
    return target


def test_fit_writes_the_summary(fit_dir):
    s = json.loads((fit_dir / "fit.json").read_text())
    assert abs(s["Phi"] / 0.15 - 1) < 0.05 and abs(s["E_s_Pa"] / 2.5e4 - 1) < 0.05
    assert s["n_steps"] == 20 and s["Phi_stderr"] > 0 and s["E_s_Pa_stderr"] > 0 and -1 < s["correlation"] < 1
    assert s["chi_square"] > 0 and s["intervals"]["E_s_Pa"]["1sigma"][0] < s["E_s_Pa"]
    for name in ("modelresult.json", "fit_report.txt", "fit_steps.csv", "fit_curve.csv", "scan.csv", "fit.png"):
        assert (fit_dir / name).exists(), name


@pytest.mark.slow
def test_a_rerun_writes_the_same_bytes(ingested, tmp_path):
    """Two fits of the same data in two processes (different string hashing) write identical files, so a
    forced refit does not make what depends on it stale (issue 10: modelresult.json's key order and the
    timestamp in fit.json changed on every rerun)."""
    outs = []
    for seed in ("1", "2"):
        out = tmp_path / f"fit{seed}"
        env = {**os.environ, "PYTHONHASHSEED": seed}
        done = subprocess.run([sys.executable, "-m", "beadflow", "fit", str(ingested[0]), "--out", str(out)],
                              capture_output=True, text=True, env=env, timeout=300)
        assert done.returncode == 0, done.stderr
        outs.append(out)
    names = sorted(p.name for p in outs[0].iterdir())
    assert names == sorted(p.name for p in outs[1].iterdir()) and "modelresult.json" in names
    for name in names:
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name


def test_predict_flexible_and_rigid(fit_dir, ingested, tmp_path):
    result = invoke("predict", "--flexible", fit_dir, ingested[1], "--out", tmp_path / "flex", "--samples", 20)
    assert result.exit_code == 0, result.output
    assert "data 'no plateau', model 'no plateau'" in result.stdout
    assert "small-strain limit" in result.stderr  # a warning, on stderr
    t = pd.read_csv(tmp_path / "flex" / "prediction.csv")
    for c in ("p_inlet_Pa", "q_pred_m3_per_s", "q_lo_m3_per_s", "q_hi_m3_per_s", "q_meas_m3_per_s"):
        assert c in t.columns
    assert (t["point"] == "step").sum() == 18 and (t["point"] == "grid").sum() == 120
    result = invoke("predict", "--rigid", fit_dir, ingested[0], "--out", tmp_path / "rigid", "--samples", 20,
                    "--no-figure")
    assert result.exit_code == 0, result.output
    v = json.loads((tmp_path / "rigid" / "prediction.json").read_text())["verdicts"]
    assert v["data"]["verdict"] == "plateau" and v["model"]["verdict"] == "plateau"
    assert not (tmp_path / "rigid" / "prediction.png").exists()


def test_default_outputs_go_under_data_processed(ingested, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke("fit", ingested[0], "--no-figure", "--sigmas", "")
    assert result.exit_code == 0, result.output
    fit = tmp_path / "data" / "processed" / "fit" / "rigid-syringe"
    assert (fit / "fit.json").exists()
    result = invoke("predict", "--flexible", fit, ingested[1], "--samples", 0, "--no-figure")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "data" / "processed" / "predict" / "silicone-sleeve-flexible" / "prediction.csv").exists()


@pytest.mark.slow
def test_posterior_through_the_cli_is_reproducible(ingested, tmp_path):
    args = ["--posterior", "--seed", 11, "--walkers", 8, "--mcmc-steps", 120, "--burn", 40, "--thin", 4,
            "--sigmas", "", "--no-figure"]
    a = invoke("fit", ingested[0], "--out", tmp_path / "a", *args)
    b = invoke("fit", ingested[0], "--out", tmp_path / "b", *args)
    assert a.exit_code == 0 and b.exit_code == 0, a.output + b.output
    assert (tmp_path / "a" / "posterior.csv").read_bytes() == (tmp_path / "b" / "posterior.csv").read_bytes()
    s = json.loads((tmp_path / "a" / "fit.json").read_text())
    assert s["posterior"]["settings"]["seed"] == 11 and s["posterior"]["n_samples"] == 8 * 80 // 4
    result = invoke("predict", "--rigid", tmp_path / "a", ingested[0], "--out", tmp_path / "p", "--band",
                    "posterior", "--samples", 20, "--no-figure")
    assert result.exit_code == 0, result.output


# ------------------------------------------------------------------------------------------ bad input
def edited(src, dst, edit):
    shutil.copytree(src, dst)
    t = pd.read_csv(dst / "steps.csv")
    edit(t).to_csv(dst / "steps.csv", index=False)
    return dst


def test_fewer_steady_steps_than_parameters(ingested, tmp_path):
    out = edited(ingested[0], tmp_path / "o", lambda t: t.assign(steady=t["step"] == 1))
    one_line_error(invoke("fit", out, "--out", tmp_path / "f"), "1 usable step", "fewer than the 2 fitted parameters")


def test_all_steps_flagged(ingested, tmp_path):
    out = edited(ingested[0], tmp_path / "o", lambda t: t.assign(steady=False, flags="too-short"))
    one_line_error(invoke("fit", out, "--out", tmp_path / "f"), "all 20 steps are flagged", "too-short: 20")


@pytest.mark.parametrize("value, shown", [(0.0, "= 0;"), (-1e-7, "= -1e-07")])
def test_negative_or_zero_flow(ingested, tmp_path, value, shown):
    out = edited(ingested[0], tmp_path / "o", lambda t: t.assign(q_m3_per_s=t["q_m3_per_s"].where(t["step"] != 2, value)))
    one_line_error(invoke("fit", out, "--out", tmp_path / "f"), "steps.csv:3", "step 2", shown, "must be positive")


@pytest.mark.parametrize("option, value, shown", [
    ("--sigmas", "1,x", "--sigmas='1,x'; expected comma-separated numbers"),
    ("--scan-phi", "0.01", "--scan-phi='0.01'; expected LOW,HIGH"),
    ("--scan-E-s", "1 kPa, 2 kPa, 3 kPa", "--scan-E-s='1 kPa, 2 kPa, 3 kPa'; expected LOW,HIGH"),
])
def test_list_options_name_themselves(ingested, tmp_path, option, value, shown):
    one_line_error(invoke("fit", ingested[0], "--out", tmp_path / "f", option, value), shown)


def test_inconsistent_units(ingested, tmp_path):
    out = edited(ingested[0], tmp_path / "o", lambda t: t.rename(columns={"q_m3_per_s": "q_uL_per_min"}))
    one_line_error(invoke("fit", out, "--out", tmp_path / "f"), "q_uL_per_min", "q_m3_per_s")
    one_line_error(invoke("fit", ingested[0], "--out", tmp_path / "g", "--no-scan", "--guess-E-s", "25 mm"),
                   "--guess-E-s")
    bad = tmp_path / "bad"
    shutil.copytree(ingested[0], bad)
    text = (bad / "run.toml").read_text().replace('height = "91 mm"', 'height = "91 kPa"')
    (bad / "run.toml").write_text(text)
    one_line_error(invoke("fit", bad, "--out", tmp_path / "h"), "bed.height")


def test_a_flexible_scene_without_wall_properties(fit_dir, ingested, tmp_path):
    bare = tmp_path / "bare"
    shutil.copytree(ingested[1], bare)
    text = (bare / "run.toml").read_text()
    start = text.index("[wall]")
    (bare / "run.toml").write_text(text[:start] + text[text.index("[", start + 1):])
    one_line_error(invoke("predict", "--flexible", fit_dir, bare, "--out", tmp_path / "p"), "key 'wall'",
                   "youngs_modulus")


def test_wrong_kind_and_missing_choice(fit_dir, ingested, tmp_path):
    one_line_error(invoke("fit", ingested[1], "--out", tmp_path / "f"), "flexible run")
    one_line_error(invoke("predict", fit_dir, ingested[1], "--out", tmp_path / "p"), "--flexible or --rigid")
    one_line_error(invoke("predict", "--rigid", fit_dir, ingested[1], "--out", tmp_path / "p"), "--flexible")
    one_line_error(invoke("predict", "--flexible", ingested[0], ingested[1], "--out", tmp_path / "p"), "no fit.json")
    one_line_error(invoke("fit", ingested[0], "--wall", "soft", "--out", tmp_path / "f"), "wall", "allowed")


def test_outputs_never_under_data_raw_or_over_other_content(ingested, tmp_path):
    one_line_error(invoke("fit", ingested[0], "--out", tmp_path / "data" / "raw" / "fit"), "data/raw")
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    one_line_error(invoke("fit", ingested[0], "--out", other), "did not create it")
    assert (other / "notes.txt").read_text() == "keep me"


def test_a_refused_output_folder_is_found_before_any_work(fit_dir, ingested, tmp_path, monkeypatch):
    import importlib

    import beadflow.fit

    def never(*a, **k):
        raise AssertionError("the fit or prediction ran although its output folder would be refused")

    monkeypatch.setattr(beadflow.fit, "fit_rigid", never)
    monkeypatch.setattr(importlib.import_module("beadflow.fit.campaign"), "fit_campaign", never)
    monkeypatch.setattr(importlib.import_module("beadflow.fit.predict"), "predict", never)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.md").write_text("a user's folder")
    r = invoke("fit", str(ingested[0]), "--out", str(mine))
    one_line_error(r, str(mine))
    r = invoke("predict", "--flexible", str(fit_dir), str(ingested[1]), "--out", str(mine))
    one_line_error(r, str(mine))
    assert (mine / "notes.md").read_text() == "a user's folder" and sorted(p.name for p in mine.iterdir()) == ["notes.md"]


@pytest.fixture(scope="module")
def slow_bed(tmp_path_factory):
    """A generated three-step run of 0.5 mm beads (relaxations of seconds in 20 s holds), ingested."""
    from tests.fit.conftest import generated

    return generated(tmp_path_factory.mktemp("slowbed"), seed=2, artefacts={"settling": True, "noise": "2 mg"},
                     changes={"bed.bead_diameter": "0.5 mm"}, hold="20 s", transient="on", permeability_factor=1.5,
                     pressures=["50 mbar", "400 mbar", "2000 mbar"])[0]


@pytest.mark.slow
def test_fit_transient_writes_the_factor_and_its_verdict(slow_bed, tmp_path):
    from beadflow.fit.result import CampaignFit

    target = tmp_path / "fit"
    result = invoke("fit", slow_bed, "--all-steps", "--sigmas", "", "--out", target, "--transient")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[1].startswith("transient fit: Phi = ") and "k_bar factor = " in lines[1]
    assert lines[2].startswith("k_bar factor ") and "consistent with 1" in lines[2]
    s = json.loads((target / "fit.json").read_text())
    p = json.loads((target / "permeability.json").read_text())
    assert s["permeability"]["k_factor"] == p["values"]["k_factor"] and s["permeability"]["verdict"] == p["verdict"]
    assert p["n_bins"] == len(pd.read_csv(target / "permeability_bins.csv")) and p["dof"] == p["n_bins"] - 3
    assert (target / "permeability.png").read_bytes()[:4] == b"\x89PNG"
    assert "[[Transient fit]]" in (target / "fit_report.txt").read_text()
    back = CampaignFit.load(target)
    assert back.relaxation.k_factor == p["values"]["k_factor"] and back.relaxation.verdict() == p["verdict"]
    assert back.holds.effect["effect"] == "transient"
    assert back.summary() == s  # the folder reads back to the same summary


@pytest.mark.slow
def test_fit_transient_without_relaxation_rates_is_one_line(slow_bed, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(slow_bed, old)
    (old / "relaxation.csv").unlink()
    one_line_error(invoke("fit", old, "--all-steps", "--sigmas", "", "--out", tmp_path / "fit", "--transient"),
                   "relaxation.csv", "ingest the run again")


@pytest.mark.slow
def test_fit_transient_on_relaxations_too_fast_to_see_keeps_the_steady_fit(ingested, tmp_path):
    # the example's 1.5 mm beads relax in about 0.6 s, before the first bin opens (1 s after each change)
    target = tmp_path / "fit"
    result = invoke("fit", ingested[0], "--sigmas", "", "--out", target, "--transient")
    one_line_error(result, "do not resolve the relaxation", "not identified", f"steady fit was written to {target}")
    assert json.loads((target / "fit.json").read_text())["Phi"] > 0 and not (target / "permeability.json").exists()
