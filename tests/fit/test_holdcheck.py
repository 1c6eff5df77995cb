"""hold_check: long holds pass, a hold shorter than the settling time is flagged with the right bias."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from beadflow.errors import InputError
from beadflow.fit.holdcheck import hold_check
from beadflow.lab.protocol import time_scale
from beadflow.lab.scene import Scene
from beadflow.model.transient import relaxation_time

EXAMPLE = Path(__file__).resolve().parents[2] / "data" / "raw" / "example"


def steps_table(holds, settle, p):
    t = np.concatenate([[0.0], np.cumsum(holds)[:-1]])
    return pd.DataFrame(dict(step=np.arange(1, len(holds) + 1), t_change_s=t, t_start_s=t + settle,
                             t_end_s=t + np.asarray(holds), p_inlet_Pa=p))


def test_long_holds_settle_and_a_short_one_is_flagged():
    scene = Scene.load(EXAMPLE / "rigid-syringe" / "run.toml")
    E_s, Phi = 25e3, 0.15
    tau = relaxation_time(Phi) * time_scale(scene, E_s)  # ~0.6 s
    table = steps_table([30.0, 30.0, 0.6 * tau * 3], [10.0, 10.0, 0.2 * tau], [4000.0, 6000.0, 12000.0])
    out = hold_check(scene, table, E_s, Phi, cells=64)
    assert list(out["flag"]) == ["", "", "short hold"]
    assert out["settled"].tolist() == [True, True, False]
    assert abs(out["window_bias"].iloc[0]) < 1e-6
    # the short hold's window mean is above the steady flow (the bed is still expelling fluid) and
    # the first term of the consolidation series bounds it: 2 (dQ/Q) exp(-t/tau) at the window start
    last = out.iloc[-1]
    assert 1e-3 < last["window_bias"] < 2.0 * np.exp(-0.2) and last["end_bias"] < last["window_bias"]
    assert np.isnan(last["settling_01pct_s"])


def test_missing_columns_are_named():
    scene = Scene.load(EXAMPLE / "rigid-syringe" / "run.toml")
    with pytest.raises(InputError, match="t_change_s"):
        hold_check(scene, pd.DataFrame(dict(p_inlet_Pa=[1.0])), 25e3, 0.15)


def test_the_window_flow_is_the_least_squares_slope_of_the_collected_volume():
    """issue 19: the hold check measures the model as ingest measures the data (the slope of the collected
    volume, not the mean flow); checked against numpy's polyfit on the same samples and against the mean."""
    from beadflow.fit.holdcheck import model_groups, run_protocol, window_rates

    scene = Scene.load(EXAMPLE / "rigid-syringe" / "run.toml")
    E_s, Phi = 25e3, 0.15
    tau = relaxation_time(Phi) * time_scale(scene, E_s)
    table = steps_table([30.0, 3.0 * tau], [10.0, 0.3 * tau], [4000.0, 12000.0])
    _, unit, starts, ends, proto = run_protocol(scene, table, E_s)
    a = (table["t_start_s"].to_numpy(float) - table["t_change_s"].iloc[0]) / unit
    b = np.nextafter(ends, -np.inf)
    slope, r = window_rates(proto, a, b, 16, cells=48, **model_groups(scene, E_s, Phi, "rigid"))
    for k in range(2):
        t = np.linspace(a[k], b[k], 16)
        V = np.interp(t, r.t, r.fluid_expelled)
        assert slope[k] == pytest.approx(np.polyfit(t, V, 1)[0], rel=1e-9)
    inside = (r.t >= a[1]) & (r.t <= b[1])
    mean = np.trapezoid(r.Q_out[inside], r.t[inside]) / (b[1] - a[1])
    q_ss = r.holds[1]["Q_steady"]
    # a decaying excess: the slope weighs the window's middle, the mean its large start more
    assert q_ss < slope[1] < mean


def test_a_step_down_is_flagged_unloading_in_the_table():
    """holds.csv's ``unloading``: the step down (the model draws water back in through the outlet, its outflow
    negative somewhere in the hold), not the steps up; the flag is the model's sign of Q_out in that hold."""
    from beadflow.fit.holdcheck import model_groups, run_protocol
    from beadflow.model.transient import simulate

    scene = Scene.load(EXAMPLE / "rigid-syringe" / "run.toml")
    E_s, Phi = 25e3, 0.15
    table = steps_table([20.0, 20.0, 20.0], [10.0, 10.0, 10.0], [4000.0, 12000.0, 1000.0])
    out = hold_check(scene, table, E_s, Phi, cells=48)
    assert out["unloading"].tolist() == [False, False, True]
    _, unit, starts, ends, proto = run_protocol(scene, table, E_s)
    t = np.concatenate([a + np.geomspace(1e-6, 0.999, 200) * (b - a) for a, b in zip(starts, ends)])
    r = simulate(proto, times=np.unique(np.minimum(t, proto.t_end)), cells=48, error_estimate=False,
                 **model_groups(scene, E_s, Phi, "rigid"))
    third = r.t > starts[2]
    assert r.Q_out[third].min() < 0.0 and r.Q_out[~third].min() > 0.0


def test_settled_holds_on_the_coupled_wall_have_no_window_bias():
    """The window flow is the slope of the collected volume, so the volume's integration error shows in it:
    at the transient model's default rtol (1e-6) the example sleeve's settled 40 s holds on the coupled wall
    came out 0.8e-3 to 1.4e-3 off their steady flows, random in sign, and some were flagged "short hold";
    the hold check's own tolerance (HOLD_RTOL) leaves only the cells' error, far below the flag's limit."""
    from beadflow.fit.holdcheck import BIAS_LIMIT

    scene = Scene.load(EXAMPLE / "silicone-sleeve" / "run.toml")
    table = steps_table([40.0] * 5, [20.0] * 5, [1000.0, 2000.0, 3000.0, 4000.0, 5000.0])
    out = hold_check(scene, table, 25e3, 0.15, wall="coupled", cells=48)
    assert out["settled"].all() and (out["flag"] == "").all()
    assert np.max(np.abs(out["window_bias"])) < 0.1 * BIAS_LIMIT
