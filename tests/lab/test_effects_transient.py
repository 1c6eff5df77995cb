"""The ``transient`` effect's ``auto`` rule: on when a hold's window opens before the flow has settled."""
import numpy as np
import pytest

from beadflow.errors import OptionError
from beadflow.lab.effects import SAFETY, Holds, decide_effects, hold_table
from beadflow.model.transient import consolidation_series, linear_diffusivity, relaxation_time

PHI = 0.3
TOL = 1e-3
P_SMALL = 1e-3  # a small step from rest: the linear consolidation series is the truth


def _series_window_bias(a, b):
    """Mean of Q_out/Q_ss - 1 over [a, b] after a small step from rest (linear consolidation)."""
    t = np.geomspace(a, b, 4001)
    return np.trapezoid(consolidation_series(t, linear_diffusivity(PHI)) - 1.0, t) / (b - a)


def test_short_window_turns_it_on_with_the_numbers_and_long_one_leaves_it_out():
    tau = relaxation_time(PHI)
    short = Holds.from_steps([P_SMALL], hold=3.0 * tau, settle=0.5 * tau)
    long_ = Holds.from_steps([P_SMALL], hold=40.0 * tau, settle=20.0 * tau)
    on = decide_effects([P_SMALL], 0.0, None, None, PHI, tolerance=TOL, holds=short)["transient"]
    off = decide_effects([P_SMALL], 0.0, None, None, PHI, tolerance=TOL, holds=long_)["transient"]
    assert on.used and not off.used
    truth = _series_window_bias(0.5 * tau, 3.0 * tau)
    assert truth > SAFETY * TOL  # the constructed scene really calls for it
    assert on.influence == pytest.approx(truth, rel=0.03)
    assert off.influence < SAFETY * TOL
    assert f"{on.influence:.2g}" in on.reason and f"{0.5 * tau:.3g}" in on.reason and f"{3.0 * tau:.3g}" in on.reason
    assert on.to_dict()["holds"][0]["settling_01pct"] is None  # not settled to 0.1% within the hold (needs ~7.6 tau)
    assert "longer than the hold" in on.reason
    assert off.to_dict()["holds"][0]["settling_01pct"] == pytest.approx(np.log(2e3) * tau, rel=0.05)
    assert "transient" in decide_effects([P_SMALL], 0.0, None, None, PHI).markdown()


def test_without_holds_auto_leaves_it_out_and_policy_overrides():
    led = decide_effects([0.1], 0.0, None, None, PHI)
    assert not led.used("transient") and "no hold times" in led["transient"].reason
    short = Holds.from_steps([P_SMALL], hold=1.0, settle=0.1)
    assert not decide_effects([0.1], 0.0, None, None, PHI, holds=short, policy={"transient": "off"}).used("transient")
    assert decide_effects([0.1], 0.0, None, None, PHI, policy={"transient": "on"}).used("transient")


def test_hold_table_times_in_seconds_and_bad_windows_refused():
    tau = relaxation_time(PHI)
    h = Holds.from_steps([P_SMALL, 2 * P_SMALL], hold=2.0 * tau, settle=0.5 * tau, time_unit=7.0)
    rows = hold_table(h, 0.0, None, None, PHI)
    assert [r["step"] for r in rows] == [1, 2]
    assert rows[0]["hold"] == pytest.approx(14.0 * tau) and rows[0]["settle"] == pytest.approx(3.5 * tau)
    with pytest.raises(OptionError, match="shorter than the hold"):
        Holds.from_steps([0.1], hold=1.0, settle=2.0)
