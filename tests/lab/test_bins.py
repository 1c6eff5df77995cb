"""Within-step bins: their edges, the least-squares slope, and the rates of a known mass record."""
import numpy as np
import pandas as pd
import pytest

from beadflow.lab.bins import bin_rates, ls_slope, step_bins, usable
from beadflow.lab.steps import Steps, Stitched

RHO = 998.0


def test_edges_double_from_the_first_and_end_at_the_hold():
    e = step_bins(10.0, 40.0)
    assert e.tolist() == [11.0, 12.0, 14.0, 18.0, 26.0, 40.0]
    # a last bin shorter than half the one before is merged into it
    assert step_bins(0.0, 17.0).tolist() == [1.0, 2.0, 4.0, 8.0, 17.0]
    assert step_bins(0.0, 3.0, first=0.5, ratio=3.0).tolist() == [0.5, 1.5, 3.0]
    assert step_bins(0.0, 0.8).size == 0


def test_least_squares_slope_of_a_parabola_is_its_slope_at_the_midpoint():
    # for samples symmetric about c, the LS slope of t^2 is exactly 2c (odd moments vanish)
    a, b = np.array([0.0, 3.0, 10.0]), np.array([2.0, 4.0, 17.0])
    t = a[:, None] + (b - a)[:, None] * np.linspace(0, 1, 9)[None, :]
    slope = ls_slope(t.ravel(), (t**2).ravel(), 3)
    assert slope == pytest.approx(a + b, rel=1e-12)


def test_rates_of_a_known_mass_record_across_an_emptying():
    t = np.arange(0.0, 60.0, 0.1)
    q1, q2 = 2e-5, 5e-5  # kg/s before and after the change at 30 s
    mass = np.where(t < 30, q1 * t, q1 * 30 + q2 * (t - 30))
    segment = np.zeros(t.size, dtype=int)
    segment[t >= 45] = 1
    mass[t >= 45] -= 0.02  # the beaker emptied between readings
    steps = Steps(start=np.array([0, 300]), stop=np.array([300, 600]), t_change=np.array([0.0, 30.0]),
                  t_stop=np.array([30.0, 60.0]), p_set=np.array([1e3, 2e3]), source="target")
    stitched = Stitched(segment=segment, cumulative=mass, events=[{"t_start": 44.95, "t_end": 45.0}])
    rows = bin_rates(steps, t, mass, stitched, np.zeros(t.size, bool), RHO)
    q = np.array([r["q_m3_per_s"] for r in rows])
    first = np.array([r["step"] for r in rows]) == 1
    assert q[first] == pytest.approx(q1 / RHO, rel=1e-9) and q[~first] == pytest.approx(q2 / RHO, rel=1e-9)
    flagged = [r for r in rows if r["flags"]]
    assert flagged and all("beaker-emptied" in r["flags"] and r["t_start_s"] < 45 < r["t_end_s"] for r in flagged)
    ok = usable(pd.DataFrame(rows))
    assert ok.sum() == len(rows) - len(flagged)
    # each rate's readings: the first at or after t_start_s, the last before t_end_s (a model's rate is
    # taken over that span, beadflow.fit.relaxation.bin_spans)
    for r in rows:
        inside = t[(t >= r["t_start_s"]) & (t < r["t_end_s"])]
        assert (r["t_first_s"], r["t_last_s"]) == (inside[0], inside[-1]) and r["t_last_s"] < r["t_end_s"]


def test_standard_errors_are_one_pooled_noise_times_each_bins_design():
    # white balance noise of known sigma on two steps of a 10 Hz record: every bin's standard error is the
    # run's one Huber noise level times its own sqrt(1/Sxx) (not its own scatter, which ten readings
    # estimate to some 25 %), and that noise level is sigma to within the Huber and lag-1 factors
    rng = np.random.default_rng(3)
    sigma = 2e-6  # kg
    t = np.arange(0.0, 40.0, 0.1)
    mass = np.where(t < 20, 2e-5 * t, 4e-4 + 5e-5 * (t - 20)) + rng.normal(0.0, sigma, t.size)
    steps = Steps(start=np.array([0, 200]), stop=np.array([200, 400]), t_change=np.array([0.0, 20.0]),
                  t_stop=np.array([20.0, 40.0]), p_set=np.array([1e3, 2e3]), source="target")
    stitched = Stitched(segment=np.zeros(t.size, dtype=int), cumulative=mass, events=[])
    rows = [r for r in bin_rates(steps, t, mass, stitched, np.zeros(t.size, bool), RHO) if np.isfinite(r["q_m3_per_s"])]
    noise = []
    for r in rows:
        inside = t[(t >= r["t_start_s"]) & (t < r["t_end_s"])]
        noise.append(r["q_stderr_m3_per_s"] * RHO * np.sqrt(np.sum((inside - inside.mean()) ** 2)))
    assert len(rows) == 10 and {r["n_samples"] for r in rows} == {10, 20, 40, 80}
    assert np.ptp(noise) <= 1e-9 * noise[0]
    assert 0.95 * sigma <= noise[0] <= 1.3 * sigma
