import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from beadflow.errors import InputError
from beadflow.lab.steps import find_steps, fit_rate, reservoir_level, stitch


def ladder(levels, durations, rate=10.0):
    """A sampled staircase; returns times, levels and the index of the first sample of each new level."""
    counts = np.round(np.asarray(durations) * rate).astype(int)
    t = np.arange(counts.sum()) / rate
    return t, np.repeat(np.asarray(levels, dtype=float), counts), np.cumsum(counts)[:-1]


def test_steps_from_the_target_column_are_exact():
    t, target, change = ladder([2000, 3000, 5000, 4000], [30, 30, 20, 30])
    s = find_steps(t, target + 3.0, target)
    assert s.source == "target" and list(s.start[1:]) == list(change)
    assert list(s.p_set) == [2000, 3000, 5000, 4000]
    assert s.t_stop[-1] == t[-1] and list(s.t_change[1:]) == list(t[change])


def test_steps_from_the_read_pressure_with_noise_and_overshoot():
    rng = np.random.default_rng(0)
    t, target, change = ladder([2000, 2550, 3250, 4140], [30, 30, 30, 30])
    read = target.copy()
    for c in change:  # 8 % overshoot decaying over about a second
        jump = target[c] - target[c - 1]
        s = t[c:] - t[c]
        read[c:] += 0.08 * jump * np.exp(-s / 0.4) * np.cos(2 * np.pi * s / 0.8)
    read += rng.normal(0, 20.0, len(t))
    s = find_steps(t, read, None)
    assert s.source == "read" and len(s) == 4
    assert np.abs(s.start[1:] - change).max() <= 1
    assert s.p_set == pytest.approx([2000, 2550, 3250, 4140], abs=10)


def test_constant_pressure_has_no_steps():
    t = np.arange(600) / 10.0
    with pytest.raises(InputError, match="no pressure steps: the target stays at 20 mbar"):
        find_steps(t, np.full(600, 2000.0), np.full(600, 2000.0), source="target")
    with pytest.raises(InputError, match="no pressure steps: the read pressure stays near 20 mbar"):
        find_steps(t, 2000.0 + np.random.default_rng(1).normal(0, 5, 600), None)


def test_changes_below_min_step_are_not_steps():
    t, read, _ = ladder([2000, 2040, 4000], [30, 30, 30])
    s = find_steps(t, read, None, min_step=100.0)
    assert len(s) == 2 and s.p_set == pytest.approx([2000, 4000], abs=50)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(20, 2000), st.floats(6, 40)), min_size=2, max_size=8),
       st.floats(0, 0.5), st.integers(0, 2**31 - 1))
def test_property_step_finder_recovers_generated_ladders(steps, noise_mbar, seed):
    levels = [steps[0][0]]
    for level, _ in steps[1:]:  # neighbours differ by at least 2 mbar and 10 %
        if abs(level - levels[-1]) < max(2.0, 0.1 * levels[-1]):
            level = levels[-1] * 1.25 + 2.0
        levels.append(level)
    levels = np.array(levels) * 100.0
    t, target, change = ladder(levels, [d for _, d in steps])
    rng = np.random.default_rng(seed)
    read = target + rng.normal(0, noise_mbar * 100.0, len(t))
    by_target = find_steps(t, read, target)
    assert list(by_target.start[1:]) == list(change)
    by_read = find_steps(t, read, None)
    assert len(by_read) == len(levels)
    assert np.abs(by_read.start[1:] - change).max() <= 1
    assert by_read.p_set == pytest.approx(levels, abs=max(5.0, 6 * noise_mbar * 100.0))


def test_fit_rate_exact_line_segments_and_outliers():
    t = np.linspace(0, 20, 201)
    y = 3e-4 * t + 0.01
    f = fit_rate(t, y)
    assert f.slope == pytest.approx(3e-4, rel=1e-12) and f.intercepts[0] == pytest.approx(0.01)
    seg = (t > 10).astype(int)
    y2 = y - 0.2 * seg  # a beaker emptied at t = 10: same slope, another intercept
    f2 = fit_rate(t, y2, seg)
    assert f2.slope == pytest.approx(3e-4, rel=1e-10) and f2.intercepts == pytest.approx([0.01, -0.19])
    rng = np.random.default_rng(2)
    noisy = y + rng.normal(0, 1e-5, len(t))
    noisy[-12::3] += 5e-3  # a few outliers near the end pull a least-squares slope
    robust = fit_rate(t, noisy)
    ols = np.polyfit(t, noisy, 1)[0]
    assert abs(robust.slope / 3e-4 - 1) < 0.01 < abs(ols / 3e-4 - 1)


@pytest.mark.parametrize("rho", [0.0, 0.6])
def test_fit_rate_standard_error_covers_the_truth(rho):
    rng = np.random.default_rng(3)
    t = np.arange(200) / 10.0
    z = []
    for _ in range(400):
        e = np.empty(len(t))
        e[0] = rng.normal()
        for i in range(1, len(t)):
            e[i] = rho * e[i - 1] + np.sqrt(1 - rho**2) * rng.normal()
        f = fit_rate(t, 2.0 * t + e)
        z.append((f.slope - 2.0) / f.stderr)
    z = np.array(z)
    assert 0.8 < z.std() < 1.2
    assert np.mean(np.abs(z) > 3) < 0.02


def test_stitch_across_an_emptying_and_ignores_gaps_of_unstable_readings():
    t = np.arange(0, 60, 0.1)
    flow = 2e-4  # kg/s
    mass = flow * t
    on = t < 20
    off = (t >= 20) & (t < 28)
    back = t >= 28
    mass = np.where(off, -0.045, mass)
    mass = np.where(back, flow * (t - 28) + 0.0003, mass)
    usable = np.ones(len(t), bool)
    usable[(t > 40) & (t < 43)] = False  # a gap of unstable readings: the rise across it is flow, not an emptying
    s = stitch(t, mass, usable)
    assert len(s.events) == 1 and s.events[0]["t_start"] == pytest.approx(19.9)
    assert set(s.segment[on]) == {0} and np.all(s.segment[off] == -1) and set(s.segment[back & usable]) == {1}
    ok = np.isfinite(s.cumulative)
    assert s.cumulative[ok] == pytest.approx(flow * t[ok], abs=1e-7)  # continuous, including the lost 8 s
    assert s.events[0]["lost"] == pytest.approx(flow * 8.1, rel=1e-6)


def test_stitch_drops_glitches():
    t = np.arange(100) / 10.0
    mass = 1e-3 * t
    mass[50] -= 0.01
    s = stitch(t, mass, np.ones(100, bool))
    assert s.segment[50] == -1 and s.glitches == 1 and not s.events


def test_reservoir_level_by_hand():
    tb = np.array([0.0, 10.0, 20.0])
    cum = np.array([0.0, 0.010, 0.020])  # 10 g every 10 s
    level = reservoir_level([0.0, 5.0, 20.0], tb, cum, level0=0.15, area=np.pi * 0.05**2, rho=1000.0, refilled=False)
    assert level == pytest.approx([0.15, 0.15 - 5e-6 / (np.pi * 0.05**2), 0.15 - 2e-5 / (np.pi * 0.05**2)])
    assert reservoir_level([5.0], tb, cum, level0=0.15, area=1.0, rho=1000.0, refilled=True) == pytest.approx([0.15])


def test_clock_alignment():
    import datetime as dt

    from beadflow.lab.steps import align_clock

    start = dt.datetime(2025, 3, 14, 10, 0, 0)
    midnight = dt.datetime(2025, 3, 14)
    stamps = np.array([36000.0, 36001.5])  # 10:00:00 and 10:00:01.5 after midnight
    assert align_clock(stamps, midnight, pressure_start=start, offset=-2.5) == pytest.approx([-2.5, -1.0])
    relative = np.array([0.0, 1.0])
    assert align_clock(relative, None, pressure_start=start) == pytest.approx([0.0, 1.0])
    later = dt.datetime(2025, 3, 14, 10, 0, 30)
    assert align_clock(relative, None, pressure_start=start, balance_start=later) == pytest.approx([30.0, 31.0])
