"""Hostile inputs to the time-dependent model: each refused with one clear error naming the value and the
allowed range, before any work; and unloading steps (water drawn back in through the outlet) flagged."""
import re

import numpy as np
import pytest

from beadflow.errors import InputError, OptionError
from beadflow.model.transient import Protocol, relaxation_time, simulate, step
from beadflow.model.transient.protocol import MAX_KNOTS, P_MAX, T_MAX


@pytest.mark.parametrize("P", [1e300, -1.0, np.nan, np.inf])
def test_pressures_outside_the_model_are_refused_naming_the_range(P):
    with pytest.raises(InputError, match="out of range|non-finite") as err:
        Protocol.step(0.0, P, 10.0)
    if np.isfinite(P):
        assert f"{P:g}" in str(err.value) and f"{P_MAX:g}" in str(err.value)
    with pytest.raises(InputError, match="P0"):
        Protocol.step(1e300, 1.0, 10.0)


def test_zero_porosity_is_refused_not_divided_by():
    with pytest.raises(OptionError, match="0 < Phi < 1"):
        relaxation_time(0.0)
    with pytest.raises(OptionError, match="Phi=0 is out of range"):
        step(0.0, 1.0, 10.0, S=100.0, Phi=0.0, cells=32, error_estimate=False)


@pytest.mark.parametrize("t,P,words", [
    ([0.0, 2.0, 1.0], [1.0, 1.0, 1.0], "must not decrease: sample 2 has t = 1"),
    ([0.0, 1.0, 2.0], [1.0, np.nan, 1.0], "non-finite time or pressure at sample 1"),
    ([0.0, 1.0, 2.0], [1.0, -0.5, 1.0], "P = -0.5 at sample 1 is out of range"),
])
def test_a_bad_sample_of_a_measured_log_is_named_not_sorted_or_clipped(t, P, words):
    with pytest.raises(InputError, match=words):
        Protocol.from_samples(t, P)


def test_work_is_bounded_by_the_input():
    with pytest.raises(OptionError, match=r"cells=100000 is out of range; need 16 <= cells <= 4096"):
        step(0.0, 1.0, 10.0, S=100.0, Phi=0.12, cells=100_000)
    with pytest.raises(OptionError, match=r"need 16 <= cells <= 1024 for the coupled wall"):
        step(0.0, 1.0, 10.0, S=100.0, Phi=0.12, cells=2048, wall="coupled")
    n = 1_000_000  # a million-row protocol: refused at once, with what to do
    with pytest.raises(InputError, match=f"{n} knots is more than the {MAX_KNOTS}.*from_samples with a larger tol"):
        Protocol(np.arange(n, dtype=float), np.ones(n), 0.0)
    with pytest.raises(InputError, match=re.escape(f"lasts 1e+300 time units; need <= {T_MAX:g}")):
        Protocol.step(0.0, 1.0, 1e300)
    with pytest.raises(OptionError, match="L=1e\\+300 is out of range"):
        step(0.0, 1.0, 10.0, L=1e300, wall="rigid", Phi=0.12, cells=32)


def test_unloading_steps_are_flagged_with_the_negative_outflow():
    down = step(3.0, 0.5, 50.0, S=100.0, T=1e-4, Phi=0.12, cells=48, error_estimate=False)
    up = step(0.5, 3.0, 50.0, S=100.0, T=1e-4, Phi=0.12, cells=48, error_estimate=False)
    h = down.holds[0]
    # the outflow sampled at the output times turns negative too: the flag says what the histories show
    assert h["unloading"] and h["Q_out_min"] < 0 and np.min(down.Q_out) < 0
    assert down.diagnostics["unloading_holds"] == [1]
    assert any("draws water back in through the outlet" in w for w in down.warnings)
    assert not up.holds[0]["unloading"] and np.min(up.Q_out) > 0 and up.diagnostics["unloading_holds"] == []
    assert "signed" in down.to_dict()["description"]["Q_out"]
