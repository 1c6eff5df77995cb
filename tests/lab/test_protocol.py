"""The scene's poroelastic time unit, step protocols in lab units, and the hold planner."""
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from beadflow.cli import app
from beadflow.errors import InputError
from beadflow.lab.protocol import plan, step_protocol, time_scale, to_model_time, to_seconds
from beadflow.lab.scene import Scene
from beadflow.model.transient import relaxation_time

EXAMPLE = Path(__file__).resolve().parents[2] / "data" / "raw" / "example"


@pytest.fixture(scope="module")
def rigid():
    return Scene.load(EXAMPLE / "rigid-syringe" / "run.toml")


def test_time_scale_is_mu_l0_squared_over_kbar_E_s(rigid):
    E_s = 25e3
    assert time_scale(rigid, E_s) == pytest.approx(rigid.mu * rigid.l0**2 / ((rigid.r_b**2 / 150.0) * E_s), rel=1e-12)
    assert to_seconds(rigid, to_model_time(rigid, "2 min", E_s), E_s) == pytest.approx(120.0, rel=1e-12)
    with pytest.raises(InputError):
        time_scale(rigid, -1.0)


def test_step_protocol_in_lab_units(rigid):
    a = step_protocol(rigid, 25e3, [2000.0, 4000.0], "30 s")
    b = step_protocol(rigid, 25e3, [2000.0, 4000.0], ["0.5 min", "30 s"])
    np.testing.assert_allclose(a.t, b.t, rtol=1e-14)
    assert a.t[-1] == pytest.approx(60.0 / time_scale(rigid, 25e3), rel=1e-12)
    np.testing.assert_allclose(a.P[::2], [rigid.P(2000.0, 25e3), rigid.P(4000.0, 25e3)])
    with pytest.raises(InputError):
        step_protocol(rigid, 25e3, [1.0, 2.0], ["1 s"])


def test_plan_settling_is_a_few_relaxation_times_and_the_hold_covers_it(rigid):
    steps = plan(rigid, 25e3, 0.15, [2000.0, 10000.0], target=1e-3, cells=64)
    tau = relaxation_time(0.15) * time_scale(rigid, 25e3)
    for s in steps:
        # a small step needs ln(2000) relaxation times; compaction makes larger ones a little slower
        assert 0.5 * np.log(2000.0) * tau < s["settling_s"] < 3.0 * np.log(2000.0) * tau
        assert s["hold_s"] >= 1.25 * s["settling_s"] + rigid.min_window
        assert s["settle_ok"] == (s["settling_s"] <= rigid.settle)
    looser = plan(rigid, 25e3, 0.15, [2000.0, 10000.0], target=1e-2, cells=64)
    assert all(l["settling_s"] < s["settling_s"] for l, s in zip(looser, steps))


def test_protocol_command_json():
    res = CliRunner().invoke(app, ["protocol", str(EXAMPLE / "rigid-syringe"), "--set-points", "20 mbar,100 mbar", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert [s["set_point_Pa"] for s in d["steps"]] == [2000.0, 10000.0]
    assert d["total_s"] == sum(s["hold_s"] for s in d["steps"])
    bad = CliRunner().invoke(app, ["protocol", str(EXAMPLE / "rigid-syringe"), "--E-s", "25 kg"])
    assert bad.exit_code == 2 and len(bad.stderr.strip().splitlines()) == 1
