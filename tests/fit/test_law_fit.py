"""``fit_rigid(..., FitSettings(law=...))``: the stiffness exponent ``n`` (and ``m``) with ``Phi`` and ``E_s``.

The data are the bundled example's steps with their flows replaced by the model at known values plus
seeded noise of the recorded standard errors (the truth is known; the flows are checked against an
adaptive quadrature of the rigid closed form first), and, in the slow tests, generated runs made with
``M = (4/9) phi^-1.5`` over seeds.
"""
import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from scipy.integrate import quad
from scipy.optimize import brentq

from beadflow.errors import OptionError
from beadflow.fit import FitSettings, RigidFit, fit_rigid
from tests.fit.law_runs import E_S, N, PHI, synthetic
from tests.fit.relaxation_runs import binomial_bounds

NO_INTERVALS = dict(sigmas=())


def rigid_flow_by_quadrature(p, Phi, E_s, weight, conductance, n, m=None):
    """``W(Phi) - W(varphi)`` by scipy's adaptive quadrature of ``a = pi lam sigma'`` (the law written out
    here, not beadflow's), with ``varphi`` from ``P + L + sigma(varphi) = 0`` by Brent's method; m^3/s."""
    def k(phi):
        return phi**3 / (1 - phi) ** 2 if m is None else phi**m

    def sigma(phi):
        return 4 / 9 * phi**-n * (phi - Phi) / (1 - Phi)

    def a(phi):
        dsig = (-n * 4 / 9 * phi ** (-n - 1) * (phi - Phi) + 4 / 9 * phi**-n) / (1 - Phi)
        return np.pi * k(phi) * (1 - phi) / (1 - Phi) * dsig

    load = (p + weight) / E_s
    varphi = brentq(lambda x: load + sigma(x), 1e-12, Phi, xtol=1e-15, rtol=1e-15)
    return quad(a, varphi, Phi, epsabs=0, epsrel=1e-12, limit=200)[0] * conductance * E_s


@pytest.fixture(scope="module")
def data(example, tmp_path_factory):
    return synthetic(example[0]["rigid"], tmp_path_factory.mktemp("law") / "n15")


@pytest.fixture(scope="module")
def power_fit(data):
    return fit_rigid(data[0], FitSettings(law="power", sigmas=(1.0, 2.0)))


def test_the_synthetic_flows_are_the_closed_form_by_adaptive_quadrature(data):
    out, q, run = data
    c = run.constants
    p = pd.read_csv(out / "steps.csv")["p_inlet_Pa"].to_numpy(float)
    ref = np.array([rigid_flow_by_quadrature(pk, PHI, E_S, c.weight, c.conductance, N) for pk in p])
    np.testing.assert_allclose(q, ref, rtol=1e-9)


def test_power_recovers_n_phi_and_e_s_within_their_errors(power_fit):
    f = power_fit
    assert f.law == "power" and set(f.exponents) == {"n"}
    for value, err, truth in ((f.exponents["n"], f.exponent_stderr["n"], N), (f.Phi, f.Phi_stderr, PHI),
                              (f.E_s, f.E_s_stderr, E_S)):
        assert err is not None and err > 0
        assert abs(value - truth) < 4 * err, (value, err, truth)
    lo, hi = f.intervals["n"]["2sigma"]
    assert lo < f.exponents["n"] < hi
    assert (f.intervals["n"]["1sigma"][1] - f.intervals["n"]["1sigma"][0]) / 2 == pytest.approx(
        f.exponent_stderr["n"], rel=0.2)
    corr = f.correlations
    assert corr["parameters"] == ["Phi", "E_s", "n"]
    mat = np.array(corr["matrix"])
    np.testing.assert_allclose(np.diag(mat), 1.0, rtol=1e-12)
    np.testing.assert_allclose(mat, mat.T, rtol=1e-12)
    assert mat[0, 1] == pytest.approx(f.correlation, rel=1e-9)
    assert f"n = {f.exponents['n']:.5g}" in f.headline()


def test_the_paper_closure_misses_data_made_with_n_15(data, power_fit):
    """On the same data the nested mackenzie fit (n = 1) has a far larger chi-square."""
    mk = fit_rigid(data[0], FitSettings(**NO_INTERVALS))
    assert mk.result.chisqr > power_fit.result.chisqr + 25.0
    assert power_fit.result.chisqr < mk.result.chisqr


def test_on_the_paper_closure_data_power_finds_n_near_1_and_the_same_fit(example):
    out = example[0]["rigid"]
    mk = fit_rigid(out, FitSettings(**NO_INTERVALS))
    pw = fit_rigid(out, FitSettings(law="power", **NO_INTERVALS))
    n, err = pw.exponents["n"], pw.exponent_stderr["n"]
    assert abs(n - 1.0) < 4 * err
    assert pw.result.chisqr <= mk.result.chisqr + 1e-6  # nested: one more parameter never fits worse
    assert mk.result.chisqr - pw.result.chisqr < 16.0  # ... and not by much when n = 1 is the truth
    assert "exponents" not in mk.summary() and mk.summary()["elastic_law"] == "mackenzie"


@pytest.mark.slow
def test_power_both_fits_m_too(example, tmp_path):
    out, _, _ = synthetic(example[0]["rigid"], tmp_path / "nm", seed=3, n=1.5, m=3.5)
    f = fit_rigid(out, FitSettings(law="power-both", scan_n=(1.0, 1.5, 2.0), scan_m=(3.0, 4.0), **NO_INTERVALS))
    assert set(f.exponents) == {"n", "m"}
    assert f.scan.exponents in ({"n": 1.5, "m": 3.0}, {"n": 1.5, "m": 4.0}, {"n": 1.0, "m": 3.0},
                                {"n": 2.0, "m": 4.0}, {"n": 1.0, "m": 4.0}, {"n": 2.0, "m": 3.0})
    assert f.result.chisqr < 3.0 * f.result.nfree + 10.0
    for k, truth in (("n", 1.5), ("m", 3.5)):
        err = f.exponent_stderr[k]
        if err is not None:
            assert abs(f.exponents[k] - truth) < 5 * err, (k, f.exponents[k], err)
    assert f.laws["permeability_law"].startswith("power:m=")


def test_save_and_load_round_trip_of_a_law_fit(power_fit, tmp_path):
    folder = power_fit.save(tmp_path / "fit", figure=False)
    s = json.loads((folder / "fit.json").read_text())
    assert s["law"] == "power" and s["elastic_law"] == power_fit.laws["elastic_law"]
    assert s["elastic_law"].startswith("power:n=") and s["permeability_law"] == "kozeny-carman"
    assert s["exponents"]["n"] == pytest.approx(power_fit.exponents["n"], rel=1e-12)
    back = RigidFit.load(folder)
    assert back.law == "power" and back.exponents == pytest.approx(power_fit.exponents, rel=1e-12)
    assert back.scan.exponents == power_fit.scan.exponents
    c = back.runs[0].constants
    p = back.runs[0].steps["p_inlet_Pa"].to_numpy(float)
    np.testing.assert_allclose(back.evaluate(p, c), power_fit.evaluate(p, c), rtol=1e-12)
    steps = pd.read_csv(folder / "fit_steps.csv")
    np.testing.assert_allclose(steps["q_fit_m3_per_s"], power_fit.result.best_fit, rtol=1e-9)


@pytest.mark.slow
def test_the_scan_is_repeated_at_every_scan_exponent(data):
    f = fit_rigid(data[0], FitSettings(law="power", scan_n=(1.0, 1.5, 2.0), **NO_INTERVALS))
    assert f.scan.exponents == {"n": 1.5}  # the truth's grid has the smallest chi-square


def test_law_settings_are_checked():
    with pytest.raises(OptionError, match="allowed: mackenzie, power, power-both"):
        FitSettings(law="powr")
    with pytest.raises(OptionError, match="scan_n"):
        FitSettings(law="power", scan_n=(0.0,))
    with pytest.raises(OptionError, match="posterior is sampled for the paper's closure only"):
        FitSettings(law="power", posterior=True)


@pytest.mark.slow
def test_the_cli_fits_the_law(data, tmp_path):
    from beadflow.cli import app

    r = CliRunner().invoke(app, ["fit", str(data[0]), "--out", str(tmp_path / "f"), "--law", "power", "--no-figure",
                                 "--holds", "none", "--sigmas", ""])
    assert r.exit_code == 0, r.output
    assert ", n = 1.5" in r.stdout
    assert json.loads((tmp_path / "f" / "fit.json").read_text())["law"] == "power"
    bad = CliRunner().invoke(app, ["fit", str(data[0]), "--out", str(tmp_path / "g"), "--law", "cubic"])
    assert bad.exit_code == 2 and "mackenzie, power, power-both" in bad.stderr and "Traceback" not in bad.output


@pytest.mark.slow
def test_recovery_of_n_over_seeds(tmp_path):
    """Generated runs made with n = 1.5 (every artefact on; tests/fit/law_runs.py): the bias of n is within
    four of its standard errors and the 95 % profile interval covers the truth as often as a binomial 99 %
    band of a calibrated interval allows (benchmarks/recovery_law.py runs the same over many seeds)."""
    from tests.fit.law_runs import TRUE_N, study_row, summary

    rows = [study_row(tmp_path / f"s{seed}", 500 + seed) for seed in range(8)]
    s = summary(rows)
    assert s["failed"] == 0 and s["seeds"] == 8
    assert abs(s["bias"]) < 4 * s["bias_stderr"] + 1e-12, s
    assert abs(s["bias"]) < 3 * s["median_stderr"], s
    lo, hi = binomial_bounds(8)
    assert lo <= s["covered95"] <= hi, s
    assert all(r["n_true"] == TRUE_N for r in rows)


def test_predict_refuses_a_power_law_fit_in_one_line(power_fit, example, tmp_path):
    """predict draws (Phi, E_s) only: from a power-law fit it says so, from Python and from the CLI, and
    writes nothing (it would otherwise predict with the paper's closure at the wrong values)."""
    from beadflow.cli import app
    from beadflow.errors import InputError
    from beadflow.fit import predict

    with pytest.raises(InputError, match=r"fitted the power law \(n = 1\.5.*--law mackenzie"):
        predict(power_fit, example[0]["flexible"], kind="flexible", n_samples=0)
    folder = power_fit.save(tmp_path / "fit", figure=False)
    r = CliRunner().invoke(app, ["predict", str(folder), str(example[0]["flexible"]), "--flexible",
                                 "--out", str(tmp_path / "pred")])
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert len(r.stderr.strip().splitlines()) == 1 and "--law mackenzie" in r.stderr
    assert not (tmp_path / "pred").exists()


def test_the_hold_check_runs_the_fitted_law(power_fit):
    """check_holds of a power-law fit runs the time-dependent model with that law: each hold's steady flow is
    the steady solver's with the law (not the paper's closure's, which differs by far more)."""
    import beadflow
    from beadflow.fit.holdcheck import check_holds

    run, scene, table = check_holds(power_fit)[0]
    p = table["p_inlet_Pa"].to_numpy(float)
    inputs = scene.model_inputs(power_fit.E_s, p)
    law = beadflow.solve(**inputs, Phi=power_fit.Phi, **power_fit.laws, profiles=False)
    paper = beadflow.solve(**inputs, Phi=power_fit.Phi, profiles=False)
    np.testing.assert_allclose(table["Q_steady"], law.Q, rtol=1e-6)
    assert np.max(np.abs(paper.Q / law.Q - 1)) > 1e-2


def test_the_relaxation_fit_refuses_a_power_law_fit(power_fit):
    from beadflow.errors import InputError
    from beadflow.fit.relaxation import fit_relaxation

    with pytest.raises(InputError, match="paper's closure.*fitted the power law"):
        fit_relaxation(power_fit)
