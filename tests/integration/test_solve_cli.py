"""The solve and bench commands, run as a user would."""
import json
import subprocess
import sys

import pandas as pd
import pytest
from click.testing import CliRunner

from beadflow.cli import app

runner = CliRunner()
KEYS = ("Q", "Q_darcy", "Q_plateau", "max_strain", "contact_margin", "compacted", "valid_small_strain", "regime",
        "wall", "method", "nodes", "iterations", "estimated_rel_error", "elapsed_s")


def test_solve_json_contract():
    res = runner.invoke(app, ["solve", "--P", "890", "--S", "1e4", "--T", "1e-4", "--L", "0", "--Phi", "0.05", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    for k in KEYS:
        assert k in d
    assert d["regime"] == "sub-darcy" and d["wall"] == "membrane" and d["method"] == "kirchhoff"
    assert d["estimated_rel_error"] <= 1e-8


@pytest.mark.parametrize("wall,method", [("rigid", "kirchhoff"), ("coupled", "newton-fd"), ("membrane", "newton-fd")])
def test_solve_walls_and_methods(wall, method):
    res = runner.invoke(app, ["solve", "--P", "100", "--S", "1e4", "--wall", wall, "--method", method, "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["wall"] == wall and d["method"] == method and d["status"] == "ok"


def test_solve_writes_a_profile_csv(tmp_path):
    out = tmp_path / "prof.csv"
    res = runner.invoke(app, ["solve", "--P", "890", "--S", "1e4", "--profile", str(out)])
    assert res.exit_code == 0 and "Q = " in res.stdout
    df = pd.read_csv(out)
    assert list(df.columns) == ["z", "phi", "chi", "p", "D_z", "u_z", "eps_zz"]
    assert df.z.iloc[0] == 0 and df.z.iloc[-1] == 1 and df.phi.iloc[-1] == pytest.approx(0.05)


@pytest.mark.parametrize("args,needle", [
    (["--P", "5", "--S", "0.01"], "no steady state"),
    (["--P", "1", "--S", "-3"], "S=-3 is out of range"),
    (["--P", "1", "--S", "1", "--wall", "elastic"], "allowed: rigid, membrane, coupled"),
    (["--P", "1"], "S is required"),
])
def test_a_solve_that_cannot_be_done_exits_2_with_one_line(args, needle):
    proc = subprocess.run([sys.executable, "-m", "beadflow", "solve", *args], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("beadflow: error:") and needle in lines[0]
    assert "Traceback" not in proc.stderr


def test_bench_quick_writes_its_three_outputs(tmp_path):
    res = runner.invoke(app, ["bench", "--quick", "--repeats", "1", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    df = pd.read_csv(tmp_path / "bench.csv")
    assert set(df.method) == {"kirchhoff", "newton-fd"} and df.case.nunique() == 8
    assert (df.time_s > 0).all()
    beyond = df[df.case == "beyond the edge"]
    assert set(beyond.method) == {"kirchhoff"} and set(beyond.status) == {"no-steady-state"}
    edge = df[(df.case == "edge (P = 0.995 P*)") & (df.method == "kirchhoff")]
    assert set(edge.status) == {"ok"} and (edge.rel_error <= 10 * edge.estimated_rel_error + 1e-13).all()
    k_rows = df[df.method == "kirchhoff"]
    assert (k_rows.batch_time_per_point_s > 0).all()
    df = df[~df.case.isin(["beyond the edge", "edge (P = 0.995 P*)"])]
    assert (df.rel_error >= 0).all()
    assert (tmp_path / "bench.png").stat().st_size > 10_000
    md = (tmp_path / "bench.md").read_text()
    assert "accuracy gain" in md and "| breakthrough |" in md
    # accuracy (not speed): the default method at its usual tolerance beats the paper's scheme by far
    k = df[(df.method == "kirchhoff") & (df.value == 1e-8)].set_index("case").rel_error
    f = df[(df.method == "newton-fd") & (df.value == 2500)].set_index("case").rel_error
    assert (f / k.clip(lower=1e-16) > 100).all()


def test_map_with_a_bad_group_value_is_the_one_line_message_not_a_broken_pool(tmp_path):
    # at resolution >= 60 the map runs on worker processes: the error must still be the solver's own
    proc = subprocess.run([sys.executable, "-m", "beadflow", "map", "--Phi", "2", "--resolution", "60",
                           "--out", str(tmp_path / "m")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "beadflow: error: Phi=2 is out of range; need 0 < Phi < 1 (the reference porosity)"


def test_no_pressure_gives_no_flow_without_a_sign():
    r = runner.invoke(app, ["solve", "--P", "0", "--S", "1e4"])
    assert r.exit_code == 0, r.output
    assert "Q = 0 " in r.stdout and "-0" not in r.stdout
    r = runner.invoke(app, ["solve", "--P", "0", "--S", "1e4", "--json"])
    assert json.loads(r.stdout)["Q"] == 0.0 and '"Q": -0' not in r.stdout


def test_solve_reports_the_coupled_walls_own_edge():
    """``--wall coupled`` says how far the point is from the coupled wall's edge (not the membrane's)."""
    from beadflow import existence_limit

    res = runner.invoke(app, ["solve", "--P", "1.0", "--S", "1", "--wall", "coupled", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    coupled, membrane = existence_limit(1.0, wall="coupled", rtol=1e-8), existence_limit(1.0, rtol=1e-8)
    assert d["P_edge"] == pytest.approx(float(coupled.P), rel=1e-12) and d["P_edge"] < 0.9 * float(membrane.P)
    assert d["P_over_edge"] == pytest.approx(1.0 / float(coupled.P), rel=1e-12)


def _solve_json(*args):
    res = runner.invoke(app, ["solve", *args, "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


@pytest.mark.parametrize("wall,P,S", [("membrane", 890, 1e4), ("membrane", 0.1, 1.0), ("coupled", 0.2, 1.0)])
def test_far_from_the_edge_solve_gives_a_true_bound_instead_of_locating_it(wall, P, S):
    from beadflow.model.existence import existence_limit

    d = _solve_json("--P", str(P), "--S", str(S), "--wall", wall)
    assert "P_edge" not in d and "P_over_edge" not in d
    edge = existence_limit(S, 1e-4, 0.05, L=0.0, wall=wall, rtol=1e-8)
    assert P / edge.P < d["P_over_edge_max"] < 0.5
    res = runner.invoke(app, ["solve", "--P", str(P), "--S", str(S), "--wall", wall])
    assert "edge of existence: not located" in res.stdout and "P/P* <" in res.stdout


@pytest.mark.parametrize("args", [("--P", "0.9", "--S", "1"), ("--P", "890", "--S", "1e4", "--edge")])
def test_near_the_edge_or_when_asked_solve_locates_it(args):
    from beadflow.model.existence import existence_limit

    d = _solve_json(*args)
    P, S = float(args[1]), float(args[3])
    edge = existence_limit(S, 1e-4, 0.05, L=0.0, rtol=1e-8)
    assert d["P_edge"] == pytest.approx(float(edge.P), rel=1e-8) and d["P_over_edge"] == pytest.approx(P / edge.P)
    assert "P_over_edge_max" not in d
