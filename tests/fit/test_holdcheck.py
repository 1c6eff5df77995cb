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
