"""The ingest and simulate commands end to end: outputs, and one clear line for every bad input."""
import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from beadflow.cli import app
from tests.lab.samples import REALISTIC, scene_tables, toml_text

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    """A campaign folder data/raw/demo/ with one small generated run, made by the CLI itself."""
    base = tmp_path_factory.mktemp("lab")
    scene = base / "scene.toml"
    scene.write_text(toml_text(scene_tables(artefacts=REALISTIC, steps=6)))
    run = base / "data" / "raw" / "demo" / "run-1"
    result = runner.invoke(app, ["simulate", str(scene), "--out", str(run), "--seed", "4"])
    assert result.exit_code == 0, result.output
    assert "6 steps" in result.stdout
    return run


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_ingest_writes_the_contract_outputs(raw, tmp_path):
    before = snapshot(raw.parent)
    result = runner.invoke(app, ["ingest", str(raw), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert "6 steps, 6 steady" in result.stdout
    names = ["ingest.json", "qc.png", "relaxation.csv", "run.toml", "steps.csv"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir() if not p.name.startswith(".")) == names
    table = pd.read_csv(tmp_path / "out" / "steps.csv")
    assert table["steady"].all() and (table["q_m3_per_s"] > 0).all()
    assert snapshot(raw.parent) == before


def test_ingest_options(raw, tmp_path):
    result = runner.invoke(app, ["ingest", str(raw), "-o", str(tmp_path / "o"), "--settle", "12 s", "--no-hydrostatic",
                                 "--steps-from", "read", "--balance-dialect", "kern", "--no-figure"])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(tmp_path / "o" / "steps.csv")
    assert ((table["t_start_s"] - table["t_change_s"]).round(6) == 12.0).all()
    assert (table["p_hydrostatic_Pa"] == 0).all() and not (tmp_path / "o" / "qc.png").exists()


@pytest.mark.slow
def test_several_runs_and_a_subprocess(raw, tmp_path):
    second = tmp_path / "run-2"
    shutil.copytree(raw, second)
    text = (second / "run.toml").read_text().replace('id = "rigid-test"', 'id = "rigid-test-2"')
    (second / "run.toml").write_text(text)
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "beadflow", "ingest", str(raw), str(second), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["rigid-test", "rigid-test-2"]
    bad = subprocess.run([sys.executable, "-m", "beadflow", "ingest", str(tmp_path / "nope"), "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr


def _edit(path: Path, old: str, new: str):
    data = path.read_bytes()
    assert old.encode("latin-1") in data, old
    path.write_bytes(data.replace(old.encode("latin-1"), new.encode("latin-1"), 1))


def _pressure_lines(path: Path, keep):
    lines = path.read_bytes().split(b"\r\n")
    path.write_bytes(b"\r\n".join(keep(lines)))


BAD = {
    "unknown unit": (lambda r: _edit(r / "run.toml", 'height = "91 mm"', 'height = "91 mmm"'),
                     r"run.toml:\d+, key 'bed.height': unknown unit"),
    "missing key": (lambda r: _edit(r / "run.toml", 'inner_diameter = "100 mm"\n', ""),
                    r"run.toml, key 'reservoir.inner_diameter': missing required key"),
    "no steps": (lambda r: _pressure_lines(r / "pressure.txt", lambda ls: [ls[0]] + [
        b"\t".join([f.split(b"\t")[0], b"20.0000", b"20.0000", *f.split(b"\t")[3:]]) for f in ls[1:-1]] + [b""]),
                 r"pressure.txt: no pressure steps"),
    "truncated line": (lambda r: _pressure_lines(r / "pressure.txt", lambda ls: ls[:100] + [ls[100][:9]] + ls[101:]),
                       r"pressure.txt:101: truncated line"),
    "corrupt line": (lambda r: _edit(r / "balance.txt", " g\r\n", " g\r\n\x00\x13?\r\n"),
                     r"balance.txt:2: unreadable line"),
    "clocks do not overlap": (lambda r: _edit(r / "run.toml", "2025-03-14T10:00:00", "2025-03-14T18:00:00"),
                              r"key 'clock.pressure_start': the balance log .* do not overlap"),
    "empty balance": (lambda r: (r / "balance.txt").write_bytes(b""), r"balance.txt: the file is empty"),
    "empty pressure": (lambda r: (r / "pressure.txt").write_bytes(b""), r"pressure.txt: the file is empty"),
    "no such folder": (lambda r: shutil.rmtree(r), r"run-x: no such run folder"),
    "no run.toml": (lambda r: (r / "run.toml").unlink(), r"run.toml: no such file or folder"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_clear_line_and_exit_code_2(raw, tmp_path, case):
    campaign = tmp_path / "data" / "raw" / "demo"
    run = campaign / "run-x"
    shutil.copytree(raw, run)
    spoil, message = BAD[case]
    spoil(run)
    before = snapshot(tmp_path / "data")
    out = tmp_path / "results" / "out"
    result = runner.invoke(app, ["ingest", str(run), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stdout == ""
    err = result.stderr
    assert err.startswith("beadflow: error: ") and err.count("\n") == 1 and "Traceback" not in err
    assert pd.Series([err]).str.contains(message, regex=True)[0], err
    assert snapshot(tmp_path / "data") == before  # nothing under data/raw was touched
    assert not out.exists() and (not out.parent.exists() or not [p for p in out.parent.iterdir() if not p.name.startswith(".")])  # no half outputs


def test_refuses_to_write_under_data_raw_and_bad_options(raw, tmp_path):
    result = runner.invoke(app, ["ingest", str(raw), "--out", str(raw.parent / "out")])
    assert result.exit_code == 2 and "refusing to write under data/raw" in result.stderr
    assert not (raw.parent / "out").exists()
    result = runner.invoke(app, ["ingest", str(raw), "--out", str(tmp_path / "o"), "--settle", "10 furlongz"])
    assert result.exit_code == 2 and "key '--settle'" in result.stderr
    result = runner.invoke(app, ["ingest", str(raw), "--out", str(tmp_path / "o"), "--steps-from", "guess"])
    assert result.exit_code == 2 and "allowed: auto, target, read" in result.stderr


@pytest.mark.slow
def test_simulate_command_through_a_subprocess(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(toml_text(scene_tables(artefacts=REALISTIC, steps=3)))
    done = subprocess.run([sys.executable, "-m", "beadflow", "simulate", str(scene), "--out", str(tmp_path / "run"),
                           "--ideal", "--balance-dialect", "csv", "--pressures", "30 mbar, 60 mbar", "--hold", "20 s"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "2 steps, artefacts: none" in done.stdout
    assert (tmp_path / "run" / "balance.csv").exists()
    bad = runner.invoke(app, ["simulate", str(scene), "--out", str(tmp_path / "r2"), "--E-s", "25 kPa/m"])
    assert bad.exit_code == 2 and "key '--E-s'" in bad.stderr and not (tmp_path / "r2").exists()


def test_duplicated_balance_lines_are_warned_about_on_stderr(raw, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(raw, run)
    lines = (run / "balance.txt").read_bytes().split(b"\r\n")
    (run / "balance.txt").write_bytes(b"\r\n".join(lines[:50] + [lines[49]] + lines[50:]))
    result = runner.invoke(app, ["ingest", str(run), "--out", str(tmp_path / "out"), "--no-figure"])
    assert result.exit_code == 0, result.output
    assert "6 steps, 6 steady" in result.stdout
    (warning,) = [w for w in result.stderr.splitlines() if "duplicated" in w]
    assert warning.startswith("beadflow: warning: ") and "balance.txt" in warning and "line 51" in warning


@pytest.mark.parametrize("value", ["../../../../etc/passwd", "/etc/passwd"])
def test_files_outside_the_run_folder_are_refused(raw, tmp_path, value):
    run = tmp_path / "run"
    shutil.copytree(raw, run)
    _edit(run / "run.toml", 'pressure = "pressure.txt"', f'pressure = "{value}"')
    result = runner.invoke(app, ["ingest", str(run), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and result.stderr.count("\n") == 1
    assert "run.toml:" in result.stderr and "key 'files.pressure'" in result.stderr
    assert "inside the run folder" in result.stderr and not (tmp_path / "out").exists()


def test_simulate_refuses_a_reservoir_that_runs_dry_up_front(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(toml_text(scene_tables(artefacts={}, steps=1200, changes={"reservoir.inner_diameter": "40 mm"})))
    result = runner.invoke(app, ["simulate", str(scene), "--out", str(tmp_path / "run")])
    assert result.exit_code == 2 and result.stderr.count("\n") == 1, result.output
    assert "reservoir runs dry at about t = " in result.stderr and "of 1200" in result.stderr
    assert not (tmp_path / "run").exists()
