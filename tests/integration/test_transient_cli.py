"""``beadflow transient`` run as a user would: the JSON contract, the outputs and one-line errors."""
import json

import numpy as np
import pandas as pd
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
