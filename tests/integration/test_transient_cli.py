"""``beadflow transient`` run as a user would: the JSON contract, the outputs and one-line errors."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from beadflow.cli import app
from beadflow.model.solve import solve

runner = CliRunner()
KEYS = ("t", "Q_out", "Q_in", "Q_steady", "settling_time", "length_change", "estimated_rel_error", "elapsed_s", "status")


def test_transient_json_contract():
    res = runner.invoke(app, ["transient", "--P0", "0.5", "--P", "2", "--S", "100", "--Phi", "0.12", "--cells", "64",
                              "--times", "1,10,100,400", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    for k in KEYS:
        assert k in d
    assert d["t"] == [1.0, 10.0, 100.0, 400.0]
    assert len(d["Q_out"]) == len(d["Q_in"]) == len(d["length_change"]) == 4
    assert set(d["settling_time"]) == {"1%", "0.1%"}
    Q_ss = solve(2.0, S=100.0, Phi=0.12).Q
    assert d["Q_steady"] == np.float64(Q_ss).item()
    assert abs(d["Q_out"][-1] / Q_ss - 1) < 1e-5 and d["Q_out"][0] > Q_ss > d["Q_in"][0]
    assert 0 < d["settling_time"]["1%"] < d["settling_time"]["0.1%"] < 400
    assert d["status"] == "ok" and d["estimated_rel_error"] < 1e-2
    assert d["length_change"][-1] < d["length_change"][0] < 0  # the bed shortens as it compacts


def test_transient_protocol_csv_and_outputs(tmp_path):
    proto = tmp_path / "p.csv"
    proto.write_text("t,P\n0,0.5\n50,0.5\n50,1.0\n100,1.0\n100,1.5\n150,1.5\n")
    out = tmp_path / "out"
    res = runner.invoke(app, ["transient", "--protocol", str(proto), "--wall", "rigid", "--Phi", "0.12", "--cells", "64",
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    for name in ("histories.csv", "profiles.csv", "holds.csv", "transient.json", "transient.png"):
        assert (out / name).stat().st_size > 0
    holds = pd.read_csv(out / "holds.csv")
    assert list(holds["P"]) == [0.5, 1.0, 1.5] and list(holds["P_before"]) == [0.5, 0.5, 1.0]
    assert abs(holds["Q_end"].iloc[0] / holds["Q_steady"].iloc[0] - 1) < 1e-9  # it starts steady at 0.5
    hist = pd.read_csv(out / "histories.csv")
    assert hist["t"].is_monotonic_increasing and hist["t"].iloc[-1] == 150.0
    first = (out / "transient.json").read_bytes()
    res = runner.invoke(app, ["transient", "--protocol", str(proto), "--wall", "rigid", "--Phi", "0.12", "--cells", "64",
                              "--out", str(out)])
    assert res.exit_code == 0 and (out / "transient.json").read_bytes() == first  # reruns are byte-identical


def test_transient_errors_are_one_line():
    for args, needle in ((["transient", "--P", "1"], "S is required"),
                         (["transient", "--P", "1", "--wall", "stiff"], "allowed"),
                         (["transient", "--P", "1", "--wall", "rigid", "--times", "3,2"], "increasing"),
                         (["transient", "--wall", "rigid"], "--P is required")):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, res.output
        assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_transient_bad_protocol_names_the_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,P\n0,1\n1,x\n")
    res = runner.invoke(app, ["transient", "--protocol", str(bad), "--wall", "rigid"])
    assert res.exit_code == 2 and "bad.csv:3" in res.stderr


def test_transient_protocol_from_a_given_initial_state(tmp_path):
    proto = tmp_path / "p.csv"
    proto.write_text("t,P\n0,1.0\n30,1.0\n")
    res = runner.invoke(app, ["transient", "--protocol", str(proto), "--P0", "0.5", "--wall", "rigid", "--Phi", "0.12",
                              "--cells", "48", "--json", "--no-estimate"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["P0"] == 0.5 and d["holds"][0]["P_before"] == 0.5 and d["Q_out"][0] > d["Q_steady"]


EXAMPLE = Path(__file__).resolve().parents[2] / "data" / "raw" / "example"


def test_transient_in_lab_units_is_the_dimensionless_answer_scaled():
    """``transient SCENE --from --to`` against the dimensionless command with the groups computed here from
    run.toml's values: time in mu l0^2/(k_bar E_s), flow in k_bar E_s r0^2/(mu l0)."""
    from beadflow.lab.scene import Scene

    sc = Scene.load(EXAMPLE / "silicone-sleeve")
    E_s, Phi = 8e3, 0.25
    k_bar = sc.r_b**2 / 150.0
    unit = sc.mu * sc.l0**2 / (k_bar * E_s)
    flow = k_bar * E_s * sc.r0**2 / (sc.mu * sc.l0) * 60e6  # mL/min
    head = sc.rho * sc.g * sc.level0
    groups = dict(P0=(5000.0 + head) / E_s, P=(10000.0 + head) / E_s, L=sc.rho * sc.g * sc.l0 / E_s,
                  S=sc.E_b * sc.t_w / (E_s * sc.r0), T=(sc.r0 / sc.l0) ** 4 * (sc.t_w / sc.r0) ** 2 / (12 * (1 - sc.nu_b**2)))
    t_s = [0.5, 2.0, 8.0, 30.0]
    common = ["--Phi", str(Phi), "--wall", "membrane", "--cells", "48", "--no-estimate", "--json"]
    lab = runner.invoke(app, ["transient", str(EXAMPLE / "silicone-sleeve"), "--E-s", "8 kPa", "--from", "50 mbar",
                              "--to", "100 mbar", "--times", ",".join(map(str, t_s))] + common)
    assert lab.exit_code == 0, lab.output
    dim = runner.invoke(app, ["transient", "--times", ",".join(repr(t / unit) for t in t_s)]
                        + [x for k, v in groups.items() for x in (f"--{k}", repr(v))] + common)
    assert dim.exit_code == 0, dim.output
    a, b = json.loads(lab.stdout), json.loads(dim.stdout)
    np.testing.assert_allclose(a["t_s"], t_s, rtol=1e-12)
    np.testing.assert_allclose(a["time_unit_s"], unit, rtol=1e-12)
    np.testing.assert_allclose(a["q_out_mL_per_min"], np.array(b["Q_out"]) * flow, rtol=1e-8)
    np.testing.assert_allclose(a["q_in_mL_per_min"], np.array(b["Q_in"]) * flow, rtol=1e-8)
    assert a["q_steady_mL_per_min"] == pytest.approx(b["Q_steady"] * flow, rel=1e-8)
    for k in ("1%", "0.1%"):
        assert (a["settling_s"][k] is None) == (b["settling_time"][k] is None)
        if a["settling_s"][k] is not None:
            assert a["settling_s"][k] == pytest.approx(b["settling_time"][k] * unit, rel=1e-8)


def test_transient_in_lab_units_holds_until_settled_and_draws_in_seconds(tmp_path):
    out = tmp_path / "lab"
    res = runner.invoke(app, ["transient", str(EXAMPLE / "rigid-syringe"), "--E-s", "25 kPa", "--Phi", "0.15", "--to",
                              "100 mbar", "--cells", "48", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "mL/min" in res.stdout and "settling to 1%:" in res.stdout and "not settled" not in res.stdout
    d = json.loads((out / "transient.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert d["lab"]["settling_s"]["0.1%"] < d["lab"]["hold_s"]
    hist = pd.read_csv(out / "histories_lab.csv")
    assert hist["t_s"].iloc[-1] == pytest.approx(d["lab"]["hold_s"])
    assert hist["q_out_mL_per_min"].iloc[-1] == pytest.approx(d["lab"]["q_steady_mL_per_min"], rel=1e-3)
    assert (out / "transient.png").stat().st_size > 0


def _one_line_error(args, needle):
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr


@pytest.mark.parametrize("args, needle", [
    (["--P", "1e300", "--S", "10"], "--P 1e+300 is out of range"),
    (["--P", "nan", "--S", "10"], "out of range"),
    (["--P", "1", "--S", "10", "--Phi", "0"], "need 0 < Phi < 1"),
    (["--P", "1", "--wall", "rigid", "--cells", "100000"], "--cells 100000: need 16 to 2048"),
    (["--P", "1", "--wall", "rigid", "--t-end", "1e300"], "--t-end"),
    (["--P", "1", "--S", "-3"], "--S"),
    (["--P", "1", "--E-s", "8 kPa"], "needs a SCENE"),
    ([str(EXAMPLE / "rigid-syringe"), "--to", "100 mbar", "--E-s", "25 kPa"], "--Phi needed"),
    ([str(EXAMPLE / "rigid-syringe"), "--Phi", "0.15", "--E-s", "25 kPa"], "--to is required"),
    ([str(EXAMPLE / "rigid-syringe"), "--P", "1", "--to", "1 mbar", "--Phi", "0.15", "--E-s", "25 kPa"], "--from/--to"),
    ([str(EXAMPLE / "rigid-syringe"), "--to", "1e300 mbar", "--Phi", "0.15", "--E-s", "25 kPa"], "--to must be a set point"),
    ([str(EXAMPLE / "rigid-syringe"), "--to", "1 mbar", "--hold", "1e300 s", "--Phi", "0.15", "--E-s", "25 kPa"],
     "the hold must be positive"),
    ([str(EXAMPLE / "rigid-syringe"), "--to", "1 mbar", "--times", "1,1e300", "--Phi", "0.15", "--E-s", "25 kPa"],
     "the hold must be positive"),
])
def test_transient_bad_values_are_one_line(args, needle):
    _one_line_error(["transient"] + args, needle)


@pytest.mark.parametrize("content, needle", [
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "not a text CSV"),
    (b"t,P\n0,1\n1,nan\n", "p.csv:3: t and P must be finite"),
    (b"t,P\n0,1\n2,1\n1,1\n", "p.csv:4: time goes backwards"),
    (b"t,P\n0,1\n1,-1\n", "p.csv:3: P = -1 is outside"),
    (b"t,P\n0,1\n1,1e300\n", "outside"),
])
def test_transient_bad_protocol_files_are_one_line(tmp_path, content, needle):
    path = tmp_path / "p.csv"
    path.write_bytes(content)
    _one_line_error(["transient", "--protocol", str(path), "--wall", "rigid"], needle)


def test_transient_refuses_a_million_row_protocol_before_parsing_it(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("t,P\n" + "".join(f"{k},1\n" for k in range(1_000_000)))
    _one_line_error(["transient", "--protocol", str(path), "--wall", "rigid"], "1000000 rows; at most 200000")


def test_transient_in_lab_units_runs_a_step_list_and_draws_it_in_seconds(tmp_path):
    """``transient SCENE --protocol steps.txt``: the controller's step list (mbar, s), as `protocol --out` writes
    it, answered per step in seconds and mL/min; its JSON strict, each step's hold the list's."""
    steps = tmp_path / "steps.txt"
    steps.write_text("50\t4\n100\t5\n")
    out = tmp_path / "lab"
    res = runner.invoke(app, ["transient", str(EXAMPLE / "rigid-syringe"), "--E-s", "25 kPa", "--Phi", "0.15",
                              "--protocol", str(steps), "--cells", "48", "--no-estimate", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "step 2: 50 -> 100 mbar, hold 5 s" in res.stdout and "mL/min" in res.stdout
    d = json.loads((out / "transient.json").read_text(), parse_constant=lambda c: pytest.fail(c))["lab"]
    assert [s["hold_s"] for s in d["steps"]] == pytest.approx([4.0, 5.0], rel=1e-12)
    assert d["t_s"][-1] == pytest.approx(9.0, rel=1e-12)
    assert d["steps"][1]["q_steady_mL_per_min"] > d["steps"][0]["q_steady_mL_per_min"] > 0
    assert (out / "transient.png").stat().st_size > 0
    _one_line_error(["transient", str(EXAMPLE / "rigid-syringe"), "--E-s", "25 kPa", "--Phi", "0.15", "--protocol",
                     str(steps), "--to", "50 mbar"], "replaces --to")
    steps.write_text("50\t4\nfifty\t5\n")
    _one_line_error(["transient", str(EXAMPLE / "rigid-syringe"), "--E-s", "25 kPa", "--Phi", "0.15", "--protocol",
                     str(steps)], "steps.txt:2: expected 'set point<TAB>hold'")
