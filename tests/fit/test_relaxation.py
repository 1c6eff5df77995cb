"""The relaxation fit: its model against the steady closed form and its own time scaling; recovery of a
known permeability factor from generated runs; the verdict on 1."""
import numpy as np
import pandas as pd
import pytest

from beadflow.fit import FitSettings
from beadflow.fit.flow import RunConstants, flow_rate
from beadflow.fit.campaign import fit_campaign
from beadflow.fit.relaxation import RelaxationFit, _Run, bin_model, fit_relaxation, permeability_reading
from beadflow.lab.bins import step_bins
from beadflow.lab.scene import Scene
from tests.fit.conftest import EXAMPLE, TRUE_E_S, TRUE_PHI, generated

CLEAN = {"settling": True, "resolution": "1 mg", "noise": "2 mg"}
# 0.5 mm beads: relaxations of several seconds against 20 s holds, six steps into the plateau
SLOW_BED = dict(artefacts=CLEAN, changes={"bed.bead_diameter": "0.5 mm"}, hold="20 s", transient="on",
                pressures=["20 mbar", "60 mbar", "150 mbar", "400 mbar", "1000 mbar", "2000 mbar"])
FAST = FitSettings(all_steps=True, sigmas=(), scan_points=(16, 17))


def _run(scene, p_inlet, hold, bins):
    t = np.arange(len(p_inlet)) * hold
    steps = pd.DataFrame(dict(step=np.arange(1, len(p_inlet) + 1), t_change_s=t, t_start_s=t + 10.0, t_end_s=t + hold,
                              p_inlet_Pa=p_inlet, p_hydrostatic_Pa=0.0))
    b = pd.DataFrame(bins, columns=["t_start_s", "t_end_s"])
    return _Run("r", scene, steps, b, "rigid")


def test_late_bins_carry_k_times_the_steady_closed_form():
    scene = Scene.load(EXAMPLE / "rigid-syringe" / "run.toml")
    p = np.array([3000.0, 9000.0])
    edges = [step_bins(k * 200.0, (k + 1) * 200.0) for k in range(2)]
    late = [(e[-2], e[-1]) for e in edges]  # 100-200 s after each change: hundreds of relaxation times
    c = RunConstants.from_scene(scene, "rigid")
    q_ss = flow_rate(p, TRUE_PHI, TRUE_E_S, c.weight, c.conductance, wall="rigid")
    for k in (1.0, 2.5):
        q, _, _ = bin_model(_run(scene, p, 200.0, late), TRUE_PHI, TRUE_E_S, k, cells=48, rtol=1e-8)
        assert q == pytest.approx(k * q_ss, rel=1e-6)


def test_a_bins_model_rate_is_taken_over_its_readings_span():
    """The model's rate of a bin is the least-squares slope of its volume over the readings the data's rate used
    (t_first_s .. t_last_s), as the data's over the balance's readings: on a decaying relaxation the rate over
    the bin's edges is lower. Checked against the slope of the model's volume at the readings themselves."""
    from beadflow.fit.relaxation import bin_spans
    from beadflow.lab.bins import ls_slope

    scene = Scene.load(EXAMPLE / "rigid-syringe" / "run.toml")
    p = np.array([3000.0, 9000.0])
    edges = step_bins(40.0, 80.0, first=0.4)[:3]  # 0.4-0.8-1.6 s after the second change: still relaxing
    bins = [(a, b) for a, b in zip(edges[:-1], edges[1:])]
    run = _run(scene, p, 40.0, bins)
    read = [np.arange(a, b - 1e-9, 0.05) for a, b in bins]  # a 20 Hz balance from each bin's start
    spanned = _Run("r", scene, run.steps, run.bins.assign(t_first_s=[r[0] for r in read], t_last_s=[r[-1] for r in read]),
                   "rigid")
    assert np.array_equal(bin_spans(run.bins)[1], run.bins["t_end_s"].to_numpy())  # no readings' span: the edges
    q_span, tr, unit = bin_model(spanned, TRUE_PHI, TRUE_E_S, 1.0, cells=64, rtol=1e-9)
    q_edges, _, _ = bin_model(run, TRUE_PHI, TRUE_E_S, 1.0, cells=64, rtol=1e-9)
    from beadflow.fit.holdcheck import model_groups, run_protocol, window_rates

    _, unit, _, _, proto = run_protocol(scene, run.steps, TRUE_E_S, 1.0)
    for k, r in enumerate(read):
        tt = r / unit
        _, res = window_rates(proto, tt[:1], tt[-1:], 2, extra_times=tt, cells=64, rtol=1e-9,
                              **model_groups(scene, TRUE_E_S, TRUE_PHI, "rigid"))
        V = np.interp(tt, res.t, res.fluid_expelled)
        truth = float(ls_slope(tt, V, 1)[0]) * float(scene.flow_scale(TRUE_E_S))
        assert q_span[k] == pytest.approx(truth, rel=2e-3)
        assert abs(q_edges[k] / truth - 1) > 5 * abs(q_span[k] / truth - 1)


def test_the_factor_scales_time_and_flow_together():
    # q_k(t) = k q_1(k t): the bins [a, b] at k = 2 are half the bins [2a, 2b] at k = 1
    scene = Scene.load(EXAMPLE / "rigid-syringe" / "run.toml")
    p = np.array([20000.0])
    fast = [(0.05, 0.1), (0.1, 0.2), (0.2, 0.4)]
    slow = [(2 * a, 2 * b) for a, b in fast]
    q2, _, _ = bin_model(_run(scene, p, 40.0, fast), 0.15, 4e3, 2.0, cells=64, rtol=1e-9)
    q1, _, _ = bin_model(_run(scene, p, 80.0, slow), 0.15, 4e3, 1.0, cells=64, rtol=1e-9)
    assert q2 / 2.0 == pytest.approx(q1, rel=1e-5)
    assert q1[0] > 1.05 * q1[-1]  # the bins do see the relaxation


def test_the_verdict_follows_the_profile():
    base = dict(values={"Phi": 0.15, "E_s_Pa": 2.5e4, "k_factor": 1.3}, correlation=None, chi_square=1.0,
                reduced_chi_square=1.0, n_bins=10, dof=7, nfev=10, success=True, message="", bins=pd.DataFrame(),
                start={"Phi": 0.15, "E_s_Pa": 2.5e4}, z=1.5, stderr={"k_factor": 0.2})
    spans = {"k_factor": {"68%": [1.1, 1.5], "95%": [0.95, 1.75]}}
    near = RelaxationFit(consistent=True, intervals=spans, at_one={"delta_chi_square": 3.1, "p_value": 0.078, "z": 1.76},
                         **base)
    far = RelaxationFit(consistent=False, intervals=spans, at_one={"delta_chi_square": 9.0, "p_value": 0.0027, "z": 3.0},
                        **base)
    none = RelaxationFit(consistent=None, **{**base, "stderr": {"k_factor": None}})
    assert "consistent with 1" in near.verdict() and "NOT" not in near.verdict()
    assert "95% profile interval [0.95, 1.75]" in near.verdict() and "linear +/- 0.2" in near.verdict()
    assert "NOT consistent with 1" in far.verdict() and "Delta chi-square 9 at 1" in far.verdict()
    assert "cannot be judged" in none.verdict()
    assert near.interval_lines() == ["k_factor 1.3: 68% [1.1, 1.5], 95% [0.95, 1.75] (linear +/- 0.2)"]
    read = RelaxationFit(consistent=True, intervals=spans, at_one=near.at_one, reading="f = 1.3 on ...", **base)
    assert read.verdict() == near.verdict() + "; f = 1.3 on ..."
    assert read.to_dict()["permeability_reading"] == "f = 1.3 on ..." and read.brief()["verdict"] == read.verdict()


def test_the_factor_is_read_as_the_beds_permeability_constant():
    """issue 19: "f = 3.4, i.e. Carman's constant" next to the factor; each run's scene reads it, one sentence
    where the runs agree, one per run where their constants differ."""
    from tests.lab.samples import tables

    scene = Scene.from_dict(tables("rigid"), source="run.toml")
    other = Scene.from_dict(tables("rigid", **{"bed.kozeny_carman": "carman"}), source="run.toml")
    runs = [_Run(n, scene, None, None, "rigid") for n in ("a", "b")]
    text = permeability_reading(runs, 150 / 45)
    assert text == scene.permeability_reading(150 / 45) and "Carman" in text and "r_b^2/45" in text
    mixed = permeability_reading(runs[:1] + [_Run("c", other, None, None, "rigid")], 1.0)
    assert mixed.startswith("run a: f = 1 on the paper's") and "run c: f = 1 on Carman's" in mixed


@pytest.mark.slow
def test_a_known_permeability_factor_is_recovered_and_judged_not_one(tmp_path):
    true_k = 1.5
    z = []
    for seed in (1, 2, 3):
        out, truth = generated(tmp_path / f"s{seed}", seed=seed, permeability_factor=true_k, **SLOW_BED)
        assert truth["permeability_factor"] == true_k
        steady = fit_campaign(out, FAST, holds="auto").steady
        pf = fit_relaxation(steady, profiles=("k_factor",))
        e = pf.stderr
        z.append(((pf.values["Phi"] - TRUE_PHI) / e["Phi"], (pf.values["E_s_Pa"] - TRUE_E_S) / e["E_s_Pa"],
                  (pf.k_factor - true_k) / e["k_factor"]))
        lo, hi = pf.interval("k_factor")
        assert pf.consistent is False and lo > 1.0, pf.verdict()
        assert pf.at_one["delta_chi_square"] > 3.84 and pf.success and pf.dof == pf.n_bins - 3
        assert lo < pf.k_factor < hi and pf.interval("k_factor", "68%")[0] > lo  # nested intervals about the best
    z = np.array(z)
    # three seeds, three parameters: each within 3 standard errors, and no parameter biased across seeds
    assert np.all(np.abs(z) < 3.0), z
    assert np.all(np.abs(z.mean(axis=0)) < 2.0), z


@pytest.mark.slow
def test_the_profile_interval_covers_the_true_factor(tmp_path):
    """A few seeds of the coverage study (benchmarks/coverage_relaxation.py has the table of many): at the
    true factor 1.0 the 95% profile interval holds 1.0 as often as a calibrated interval would (the count
    within the binomial 99% band), so the verdict says "consistent with 1" as often."""
    from tests.fit.relaxation_runs import binomial_bounds, study_row

    rows = [study_row(tmp_path / f"s{seed}", 1.0, seed) for seed in (1, 2, 3, 4)]
    covered = sum(r["covered95"] for r in rows)
    lo, hi = binomial_bounds(len(rows))
    assert lo <= covered <= hi, rows
    rejected = sum(not r["consistent_with_1"] for r in rows)  # the verdict's false positives
    assert rejected <= len(rows) - binomial_bounds(len(rows))[0], rows
    assert all(r["lo68"] > r["lo95"] and r["hi68"] < r["hi95"] for r in rows)
