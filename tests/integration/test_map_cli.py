"""The map, curves and figures commands, run as a user would."""
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

import beadflow
from beadflow.cli import app
from beadflow.maps import GALLERY, read_table

from tests.conftest import DATA_RAW

runner = CliRunner()
REQUIRED = ("P", "L", "S", "Q", "Q_darcy", "regime", "max_strain", "contact_ok", "compacted", "status", "T", "Phi")
SMALL = ["--resolution", "6", "--executor", "serial"]


def test_map_writes_figure_and_table(tmp_path):
    res = runner.invoke(app, ["map", "--out", str(tmp_path), "--plane", "P-S", "--T", "1e-4", "--Phi", "0.05",
                              "--transects", "1,1e4", *SMALL])
    assert res.exit_code == 0, res.output
    for name in ("map.png", "map.svg", "map.csv", "map.json"):
        assert (tmp_path / name).stat().st_size > 0
    assert (tmp_path / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in (tmp_path / "map.svg").read_bytes()[:2000]
    df, settings = read_table(tmp_path / "map.csv")
    assert set(REQUIRED) <= set(df.columns) and len(df) == 36
    assert set(df.regime) <= {"darcy", "sub-darcy", "plateau", "super-darcy", "none"} and "none" in set(df.regime)
    # default ranges of the paper's map, log-spaced
    assert np.allclose(np.unique(df.P), np.logspace(-5, 6, 6)) and np.allclose(np.unique(df.S), np.logspace(-2, 7, 6))
    assert settings["plane"] == "P-S" and settings["L"] == 0.0 and settings["transect_S"] == [1.0, 1e4]
    # a row is what a direct solve gives
    row = df[(df.status == "ok")].iloc[7]
    r = beadflow.solve(row.P, S=row.S, T=1e-4, Phi=0.05)
    assert row.Q == pytest.approx(r.Q, rel=1e-5) and row.regime == r.regime
    assert "written:" in res.stdout and "points in" in res.stdout


def test_map_in_the_L_S_plane_at_fixed_P(tmp_path):
    res = runner.invoke(app, ["map", "--out", str(tmp_path), "--plane", "L-S", "--P", "0.5", "--range", "1e-3,1e3",
                              "--S-range", "1,1e6", *SMALL])
    assert res.exit_code == 0, res.output
    df, settings = read_table(tmp_path / "map.csv")
    assert (df.P == 0.5).all() and np.isclose(df.L.min(), 1e-3) and np.isclose(df.S.max(), 1e6)
    assert settings["vertical_axis"] == "L" and settings["P"] == 0.5


def test_map_marks_a_flexible_run(tmp_path):
    res = runner.invoke(app, ["map", "--out", str(tmp_path), "--mark-scene", str(DATA_RAW / "example" / "silicone-sleeve"),
                              "--E-s", "25 kPa", "--Phi", "0.15", *SMALL])
    assert res.exit_code == 0, res.output
    assert b"silicone-sleeve" in (tmp_path / "map.svg").read_bytes()


@pytest.mark.parametrize("args,message", [
    (["--plane", "P-L"], "allowed: P-S, L-S"),
    (["--plane", "P-S", "--P", "3"], "P is the vertical axis of the P-S plane"),
    (["--plane", "L-S", "--L", "3"], "L is the vertical axis of the L-S plane"),
    (["--resolution", "1"], "need at least 2"),
    (["--range", "1,2,3"], "expected LOW,HIGH"),
    (["--transects", "1,x"], "comma-separated numbers"),
    (["--executor", "threads"], "allowed: process, serial, dask"),
    (["--executor", "dask"], "needs the address of a running scheduler"),
    (["--mark-scene", str(DATA_RAW / "example" / "silicone-sleeve")], "needs --E-s"),
    (["--mark-scene", str(DATA_RAW / "example" / "rigid-syringe"), "--E-s", "2.5e4"], "no [wall] table"),
    (["--E-s", "2.5e4"], "only used with --mark-scene"),
])
def test_bad_options_exit_2_with_one_line(tmp_path, args, message):
    res = runner.invoke(app, ["map", "--out", str(tmp_path / "m"), *args])
    assert res.exit_code == 2, res.output
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("beadflow: error: ") and message in res.stderr
    assert not (tmp_path / "m").exists()


@pytest.mark.slow
def test_map_as_a_subprocess_with_local_worker_processes(tmp_path):
    # 45 x 45 points: two chunks, so two worker processes (a corner of the map without hard points, to be quick)
    grid = ["--resolution", "45", "--range", "1e-5,1e2", "--S-range", "1e3,1e7", "--workers", "2"]
    done = subprocess.run([sys.executable, "-m", "beadflow", "map", "--out", str(tmp_path), *grid],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # no progress bar when stderr is not a terminal
    df, _ = read_table(tmp_path / "map.csv")
    assert {"darcy", "sub-darcy", "plateau"} <= set(df.regime)
    serial = runner.invoke(app, ["map", "--out", str(tmp_path / "serial"), *grid, "--executor", "serial"])
    assert serial.exit_code == 0
    df2, _ = read_table(tmp_path / "serial" / "map.csv")
    pd.testing.assert_frame_equal(df, df2)


@pytest.mark.slow
def test_curves_command(tmp_path):
    res = runner.invoke(app, ["curves", "--out", str(tmp_path), "--points", "10", "--executor", "serial"])
    assert res.exit_code == 0, res.output
    for name in ("flow-rates.png", "soft-wall.png", "plateau-error.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    table = pd.read_csv(tmp_path / "curves.csv")
    assert {"pressure", "gravity", "pressure T=1e-07", "soft pressure", "soft gravity", "plateau error"} == set(table.family)
    bad = runner.invoke(app, ["curves", "--out", str(tmp_path / "c"), "--points", "3"])
    assert bad.exit_code == 2 and bad.stderr.count("\n") == 1


@pytest.mark.slow
def test_figures_command_writes_every_figure_and_the_readme(tmp_path):
    res = runner.invoke(app, ["figures", "--out", str(tmp_path), "--resolution", "6", "--points", "10", "--quick",
                              "--executor", "serial"])
    assert res.exit_code == 0, res.output
    readme = (tmp_path / "README.md").read_text()
    for entry in GALLERY:
        assert (tmp_path / entry.name).read_bytes()[:4] == b"\x89PNG"
        assert f"]({entry.name})" in readme and entry.caption in readme
    assert "beadflow figures --out" in readme and "--resolution 6" in readme


@pytest.mark.parametrize("argv", [["map", "--resolution", "4"], ["curves", "--points", "10"],
                                  ["figures", "--quick", "--resolution", "4", "--points", "10"], ["bench", "--quick"]])
def test_raw_data_outputs_are_refused_before_any_work(argv, tmp_path, monkeypatch):
    import beadflow.bench
    import beadflow.sweep

    def never(*a, **k):
        raise AssertionError("work started although the output folder is refused")

    monkeypatch.setattr(beadflow.sweep, "sweep", never)
    monkeypatch.setattr(beadflow.bench, "run", never)
    out = tmp_path / "data" / "raw" / "maps"
    r = runner.invoke(app, [*argv, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert "raw data are read-only" in r.stderr and "Traceback" not in r.output and not out.exists()
