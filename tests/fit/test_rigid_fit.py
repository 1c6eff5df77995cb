"""The rigid-wall fit: recovery with calibrated uncertainties, no dependence on the guess, checks, files."""
import itertools
import json
import shutil

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binom

from beadflow.errors import InputError
from beadflow.fileio import sha256_file
from beadflow.fit import FitSettings, RigidFit, fit_rigid, load_run
from beadflow.fit.data import Design
from beadflow.fit.scan import scan_chi_square
from tests.fit.conftest import TRUE_E_S, TRUE_PHI, generated
from tests.lab.samples import tables, toml_text

NO_INTERVALS = FitSettings(sigmas=())


def test_the_example_is_recovered_within_5_percent_and_its_errors(example_fit):
    f = example_fit
    assert abs(f.Phi / TRUE_PHI - 1) < 0.05 and abs(f.E_s / TRUE_E_S - 1) < 0.05
    assert abs(f.Phi - TRUE_PHI) < 3 * f.Phi_stderr and abs(f.E_s - TRUE_E_S) < 3 * f.E_s_stderr
    lo, hi = f.intervals["E_s_Pa"]["2sigma"]
    assert lo < TRUE_E_S < hi
    lo, hi = f.intervals["Phi"]["2sigma"]
    assert lo < TRUE_PHI < hi
    assert f.n_steps == 20 and f.result.success and not f.warnings
    assert -1 < f.correlation < 0  # a higher porosity and a softer skeleton trade off
    assert f.E_s_stderr == pytest.approx(np.log(10) * f.E_s * f.log10_E_s_stderr, rel=1e-6)


def test_profile_intervals_match_the_standard_errors_of_a_well_determined_fit(example_fit):
    # errors trusted (scale_covar off): the 1-sigma profile is the Delta chi^2 = 1 interval ~ value +/- stderr
    f = example_fit
    for name, value, err in (("Phi", f.Phi, f.Phi_stderr), ("E_s_Pa", f.E_s, f.E_s_stderr)):
        lo, hi = f.intervals[name]["1sigma"]
        assert lo < value < hi
        assert (hi - lo) / 2 == pytest.approx(err, rel=0.1)


def test_each_profile_limit_has_its_levels_delta_chi_square(example_fit):
    """The limits are where the profile reaches Delta chi^2 = 1 and 4 (errors trusted): checked by lmfit's own
    minimisation of the other parameter at every limit (independent of the profile search that found it)."""
    import math

    from beadflow.fit.profile import profile_chi2

    r = example_fit.result

    def residual(p):
        return r.userfcn(p, *r.userargs, **r.userkws)

    for name, key, to_x in (("Phi", "Phi", float), ("log10_E_s", "E_s_Pa", math.log10)):
        for level, target in (("1sigma", 1.0), ("2sigma", 4.0)):
            for limit in example_fit.intervals[key][level]:
                chi, _ = profile_chi2(residual, r.params, name, to_x(limit))
                assert chi - r.chisqr == pytest.approx(target, abs=0.01), (key, level, limit)

@pytest.mark.slow
def test_coverage_of_the_reported_uncertainties_over_seeds(tmp_path):
    """Generated rigid runs (every artefact on, 10 steps of 30 s): the truth lies within 1.96 reported standard
    errors in ~95% of seeds, within 1 in ~68%, and inside the joint 95% ellipse in ~95%. Bounds are two-sided
    binomial 99.9% ranges, so the test fails for errors that are too small and for errors that are too large."""
    n = 80
    z, d2 = [], []
    for seed in range(n):
        out, _ = generated(tmp_path / f"s{seed}", "rigid", seed=1000 + seed, steps=10)
        f = fit_rigid(out, NO_INTERVALS)
        z.append([(f.Phi - TRUE_PHI) / f.Phi_stderr, (f.E_s - TRUE_E_S) / f.E_s_stderr])
        d = np.array([f.Phi - TRUE_PHI, np.log10(f.E_s / TRUE_E_S)])
        d2.append(d @ np.linalg.solve(f.covariance, d))
    z, d2 = np.abs(np.array(z)), np.array(d2)

    def in_range(hits, p):
        lo, hi = binom.ppf(0.0005, n, p), binom.isf(0.0005, n, p)
        return lo <= hits <= hi

    for k in range(2):
        assert in_range(np.sum(z[:, k] < 1.96), 0.95), np.sum(z[:, k] < 1.96)
        assert in_range(np.sum(z[:, k] < 1.0), 0.6827), np.sum(z[:, k] < 1.0)
    assert in_range(np.sum(d2 < 5.991), 0.95), np.sum(d2 < 5.991)


def test_the_result_does_not_depend_on_the_guess(example):
    out = example[0]["rigid"]
    ref = fit_rigid(out, NO_INTERVALS)
    for Phi0, E0 in itertools.product([0.02, 0.1, 0.4, 0.65], [3e2, 1e4, 3e5, 8e6]):
        # plain Levenberg-Marquardt from each corner of the plausible range finds the same optimum ...
        f = fit_rigid(out, FitSettings(scan=False, guess_Phi=Phi0, guess_E_s=E0, sigmas=()))
        assert abs(f.Phi - ref.Phi) < 1e-2 * ref.Phi_stderr and abs(f.E_s - ref.E_s) < 1e-2 * ref.E_s_stderr
        # ... and with the scan the guess is not even used
        g = fit_rigid(out, FitSettings(guess_Phi=Phi0, guess_E_s=E0, sigmas=()))
        assert (g.Phi, g.E_s) == (ref.Phi, ref.E_s)


def test_the_scan_brackets_the_optimum(example_fit):
    s = example_fit.scan
    Phi, E_s = s.best
    i, j = np.searchsorted(s.Phi, Phi), np.searchsorted(s.E_s, E_s)
    assert abs(np.log(Phi / example_fit.Phi)) <= np.log(s.Phi[1] / s.Phi[0])
    assert abs(np.log(E_s / example_fit.E_s)) <= np.log(s.E_s[1] / s.E_s[0])
    assert not s.on_edge and 0 < i < len(s.Phi) - 1 and 0 < j < len(s.E_s) - 1
    assert np.nanmin(s.chi_square) >= example_fit.result.chisqr


def test_scan_is_one_evaluation_of_the_closed_form(example_fit):
    d = example_fit.design
    s = scan_chi_square(d, shape=(5, 7))
    assert s.chi_square.shape == (5, 7) and len(s.table()) == 35


def test_data_in_the_darcy_regime_warn_that_E_s_is_not_identified(tmp_path):
    # a stiff skeleton at low pressures: P ~ 2e-4, the flow is Darcy's to within the noise
    out, _ = generated(tmp_path, "rigid", seed=1, E_s="1e8 Pa", start="5 mbar", stop="200 mbar", steps=8)
    f = fit_rigid(out)
    text = " ".join(f.warnings)
    assert "cannot identify both parameters" in text and "Darcy" in text
    assert "poorly determined" in text
    # Phi alone is still measured (the Darcy line fixes it)
    assert abs(f.Phi - TRUE_PHI) < 5 * f.Phi_stderr


def test_a_joint_fit_of_two_runs(example, tmp_path):
    a = example[0]["rigid"]
    b, _ = generated(tmp_path, "rigid", seed=7, steps=10)
    fa, fb = fit_rigid(a, NO_INTERVALS), fit_rigid(b, NO_INTERVALS)
    joint = fit_rigid([a, b], NO_INTERVALS)
    assert joint.n_steps == fa.n_steps + fb.n_steps and len(joint.runs) == 2
    assert joint.Phi_stderr < min(fa.Phi_stderr, fb.Phi_stderr)
    assert joint.result.chisqr >= fa.result.chisqr + fb.result.chisqr - 1e-9
    for f in (fa, fb):
        assert abs(joint.Phi - f.Phi) < 3 * f.Phi_stderr and abs(joint.E_s - f.E_s) < 3 * f.E_s_stderr
    assert list(joint.steps_table()["run"].unique()) == ["rigid-syringe", "rigid-test"]


def _stiff_syringe(example, tmp_path):
    out = tmp_path / "stiff"
    shutil.copytree(example[0]["rigid"], out)
    with open(out / "run.toml", "a") as fh:
        fh.write('\n[wall]\nyoungs_modulus = "1.5 GPa"\nthickness = "1.5 mm"\npoisson_ratio = 0.4\n')
    return out


def test_a_stiff_syringe_uses_the_membrane_model(example, tmp_path):
    out = _stiff_syringe(example, tmp_path)
    rigid = fit_rigid(example[0]["rigid"], NO_INTERVALS)
    stiff = fit_rigid(out, NO_INTERVALS)
    assert stiff.runs[0].constants.wall == "membrane" and rigid.runs[0].constants.wall == "rigid"
    # a syringe ~1e4 times stiffer than the bed barely matters, and the forced rigid model is the closed form
    assert abs(stiff.E_s / rigid.E_s - 1) < 0.02 and abs(stiff.Phi / rigid.Phi - 1) < 0.02
    forced = fit_rigid(out, FitSettings(wall="rigid", sigmas=()))
    assert (forced.Phi, forced.E_s) == (rigid.Phi, rigid.E_s)


def test_every_solve_of_the_fit_uses_the_rtol_it_is_given(example, tmp_path, monkeypatch):
    """issue 10: the fit fixed rtol = 1e-8 whatever [solver] rtol said; now FitSettings.rtol reaches the fit,
    its checks, its curve with the band, and the saved settings."""
    import beadflow.model.solve as solve_module

    out = _stiff_syringe(example, tmp_path)
    seen = []
    real = solve_module.solve

    def spy(*args, **kw):
        seen.append(kw.get("rtol"))
        return real(*args, **kw)

    monkeypatch.setattr(solve_module, "solve", spy)
    fit = fit_rigid(out, FitSettings(sigmas=(), rtol=1e-5))
    n_fit = len(seen)
    folder = fit.save(tmp_path / "fit", figure=False)
    assert n_fit > 0 and len(seen) > n_fit and set(seen) == {1e-5}
    back = RigidFit.load(folder)
    assert back.settings.rtol == 1e-5
    seen.clear()
    back.curve(n=5)
    assert seen and set(seen) == {1e-5}
    monkeypatch.setattr(solve_module, "solve", real)
    tight = fit_rigid(out, FitSettings(sigmas=()))
    assert tight.settings.rtol == 1e-8
    # a looser solve moves the values by far less than their errors
    assert abs(fit.E_s - tight.E_s) < 0.05 * tight.E_s_stderr and abs(fit.Phi - tight.Phi) < 0.05 * tight.Phi_stderr


def test_the_fit_reports_its_progress_and_is_unchanged_by_it(example, example_fit):
    """issue 10: fit_rigid showed nothing while it ran; now the scan rows and every model evaluation of the
    fit and its intervals reach progress(done, total), done steadily up to total, and the fit is the same."""
    from beadflow.fit.result import modelresult_json

    seen = []
    fit = fit_rigid(example[0]["rigid"], progress=lambda done, total: seen.append((done, total)))
    done = [d for d, _ in seen]
    rows = fit.settings.scan_points[0]
    assert done[:rows] == list(range(1, rows + 1))  # one report per scan row
    assert all(b - a in (0, 1) for a, b in zip(done, done[1:])) and all(d <= t for d, t in seen)
    assert seen[-1][0] == seen[-1][1] > rows + fit.result.nfev  # the intervals' evaluations were counted
    assert (fit.Phi, fit.E_s, fit.Phi_stderr, fit.E_s_stderr) == (
        example_fit.Phi, example_fit.E_s, example_fit.Phi_stderr, example_fit.E_s_stderr)
    assert fit.intervals == example_fit.intervals and fit.result.iter_cb is None
    assert modelresult_json(fit.result) == modelresult_json(example_fit.result)


def test_the_posterior_reports_its_progress(example):
    seen = []
    kw = dict(posterior=True, seed=5, walkers=8, steps=60, burn=10, thin=5, sigmas=())
    fit_rigid(example[0]["rigid"], FitSettings(**kw), progress=lambda done, total: seen.append((done, total)))
    assert seen[-1][0] == seen[-1][1] >= 8 * 60  # every walker's every step


def test_scale_covar_rescales_by_the_reduced_chi_square(example_fit, example):
    scaled = fit_rigid(example[0]["rigid"], FitSettings(scale_covar=True, sigmas=()))
    k = np.sqrt(example_fit.result.redchi)
    assert scaled.Phi == pytest.approx(example_fit.Phi, rel=1e-9)
    assert scaled.Phi_stderr == pytest.approx(k * example_fit.Phi_stderr, rel=1e-3)
    assert scaled.E_s_stderr == pytest.approx(k * example_fit.E_s_stderr, rel=1e-3)


def test_a_reduced_chi_square_far_above_one_is_a_warning(example, tmp_path):
    out = tmp_path / "shrunk"
    shutil.copytree(example[0]["rigid"], out)
    t = pd.read_csv(out / "steps.csv")
    t["q_stderr_m3_per_s"] /= 10  # errors claimed ten times too small
    t.to_csv(out / "steps.csv", index=False)
    f = fit_rigid(out, NO_INTERVALS)
    assert f.result.redchi > 30 and any("--scale-covar" in w for w in f.warnings)


def test_save_and_load_round_trip(example_fit, example_fit_dir, example):
    names = sorted(p.name for p in example_fit_dir.iterdir() if not p.name.startswith("."))
    assert names == sorted(["fit.json", "modelresult.json", "fit_report.txt", "fit_steps.csv", "fit_curve.csv",
                            "scan.csv", "fit.png"])
    s = json.loads((example_fit_dir / "fit.json").read_text())
    for key in ("Phi", "Phi_stderr", "E_s_Pa", "E_s_Pa_stderr", "correlation", "chi_square", "n_steps",
                "intervals", "reduced_chi_square", "versions"):
        assert s[key] is not None, key
    assert s["n_steps"] == 20 and s["Phi"] == example_fit.Phi and s["E_s_Pa"] == example_fit.E_s
    h = s["runs"][0]["hashes"]
    assert h["steps.csv"] == sha256_file(example[0]["rigid"] / "steps.csv")
    assert set(h["raw"]) == {"run.toml", "pressure", "balance"} and h["ingest.json"]
    assert s["versions"]["lmfit"] and s["versions"]["beadflow"]
    back = RigidFit.load(example_fit_dir)
    assert (back.Phi, back.E_s, back.Phi_stderr, back.E_s_stderr) == (
        example_fit.Phi, example_fit.E_s, example_fit.Phi_stderr, example_fit.E_s_stderr)
    np.testing.assert_allclose(back.covariance, example_fit.covariance, rtol=1e-12)
    assert back.result.chisqr == pytest.approx(example_fit.result.chisqr)
    np.testing.assert_allclose(back.result.best_fit, example_fit.result.best_fit, rtol=1e-12)
    pd.testing.assert_frame_equal(back.runs[0].steps, example_fit.runs[0].steps, check_dtype=False)
    assert "[[Variables]]" in (example_fit_dir / "fit_report.txt").read_text()
    # lmfit's own loader reads the file with nothing but the model function
    from lmfit.model import load_modelresult

    from beadflow.fit.model import rigid_flow_model

    mr = load_modelresult(str(example_fit_dir / "modelresult.json"), funcdefs={"rigid_flow_model": rigid_flow_model})
    assert mr.params["E_s"].value == pytest.approx(example_fit.E_s)


def test_fit_steps_and_curve_tables(example_fit_dir, example_fit):
    steps = pd.read_csv(example_fit_dir / "fit_steps.csv")
    assert np.abs(steps["residual_sigma"]).max() < 4
    assert np.allclose(steps["q_fit_m3_per_s"], example_fit.result.best_fit)
    curve = pd.read_csv(example_fit_dir / "fit_curve.csv")
    assert curve["p_inlet_Pa"].min() < steps["p_inlet_Pa"].min() and (curve["q_fit_stderr_m3_per_s"] > 0).all()
    assert (curve["q_fit_m3_per_s"] < curve["q_darcy_m3_per_s"]).all()


def test_the_posterior_is_seeded_and_agrees_with_the_fit(example):
    kw = dict(posterior=True, seed=5, walkers=16, steps=300, burn=100, thin=5, sigmas=())
    a = fit_rigid(example[0]["rigid"], FitSettings(**kw))
    b = fit_rigid(example[0]["rigid"], FitSettings(**kw))
    pd.testing.assert_frame_equal(a.posterior.samples, b.posterior.samples)
    d = a.posterior.describe()
    assert len(a.posterior.samples) == 16 * (300 - 100) // 5
    assert abs(d["Phi"]["median"] - a.Phi) < 1.5 * a.Phi_stderr
    assert abs(d["E_s_Pa"]["median"] - a.E_s) < 1.5 * a.E_s_stderr
    assert d["Phi"]["std"] == pytest.approx(a.Phi_stderr, rel=0.5)
    assert 0.1 < d["acceptance_fraction"] < 0.9 and d["correlation"] < -0.8


# ------------------------------------------------------------------------------------------ bad input
def _edit_steps(src, dst, **columns):
    shutil.copytree(src, dst)
    t = pd.read_csv(dst / "steps.csv")
    for name, f in columns.items():
        t[name] = f(t)
    t.to_csv(dst / "steps.csv", index=False)
    return dst


def test_all_steps_flagged(example, tmp_path):
    out = _edit_steps(example[0]["rigid"], tmp_path / "o", steady=lambda t: False, flags=lambda t: "drifting")
    with pytest.raises(InputError, match=r"all 20 steps are flagged not steady \(drifting: 20\).*--all-steps"):
        fit_rigid(out)
    f = fit_rigid(out, FitSettings(all_steps=True, sigmas=()))
    assert f.n_steps == 20


def test_fewer_steady_steps_than_parameters(example, tmp_path):
    out = _edit_steps(example[0]["rigid"], tmp_path / "o", steady=lambda t: t["step"] == 3)
    with pytest.raises(InputError, match="1 usable step.*fewer than the 2 fitted parameters"):
        fit_rigid(out)
    run = load_run(out)
    assert list(run.steps["step"]) == [3] and len(run.excluded["not steady"]) == 19


@pytest.mark.parametrize("value", [0.0, -2e-7])
def test_flow_rates_must_be_positive(example, tmp_path, value):
    out = _edit_steps(example[0]["rigid"], tmp_path / "o",
                      q_m3_per_s=lambda t: np.where(t["step"] == 4, value, t["q_m3_per_s"]))
    with pytest.raises(InputError, match=r"steps.csv:5.*step 4: q_m3_per_s = .*must be positive"):
        fit_rigid(out)


def test_columns_in_other_units_are_named(example, tmp_path):
    out = tmp_path / "o"
    shutil.copytree(example[0]["rigid"], out)
    t = pd.read_csv(out / "steps.csv")
    t.rename(columns={"q_m3_per_s": "q_mL_per_min"}).to_csv(out / "steps.csv", index=False)
    with pytest.raises(InputError, match=r"column 'q_mL_per_min' is not in the units.*'q_m3_per_s'"):
        fit_rigid(out)
    t.rename(columns={"p_inlet_Pa": "p_inlet_mbar"}).to_csv(out / "steps.csv", index=False)
    with pytest.raises(InputError, match="p_inlet_mbar"):
        fit_rigid(out)


def test_a_flexible_run_is_not_fitted(example):
    with pytest.raises(InputError, match="flexible run.*predict --flexible"):
        fit_rigid(example[0]["flexible"])


def test_not_an_ingest_folder(tmp_path):
    with pytest.raises(InputError, match="no steps.csv"):
        fit_rigid(tmp_path)
    with pytest.raises(InputError, match="no such folder"):
        fit_rigid(tmp_path / "missing")
    with pytest.raises(InputError, match="no ingest output"):
        fit_rigid([])


def test_inconsistent_units_in_run_toml(example, tmp_path):
    out = tmp_path / "o"
    shutil.copytree(example[0]["rigid"], out)
    (out / "run.toml").write_text(toml_text(tables("rigid", **{"bed.height": "91 mbar"})))
    with pytest.raises(InputError, match="bed.height"):
        fit_rigid(out)


def test_settings_are_checked():
    from beadflow.errors import OptionError

    with pytest.raises(OptionError):
        FitSettings(guess_Phi=1.2)
    with pytest.raises(OptionError):
        FitSettings(wall="soft")
    with pytest.raises(OptionError):
        FitSettings(burn=2000)
    for bad in (0.0, -1e-6, 1.0, float("nan")):
        with pytest.raises(OptionError, match="rtol"):
            FitSettings(rtol=bad)


def test_design_independent_variables(example_fit):
    d = example_fit.design
    assert isinstance(d, Design) and d.p.shape == d.q.shape == d.weight.shape
    kw = d.independent(np.array([1e3, 2e3]), 0)
    assert kw["p_inlet"].shape == kw["stiffness"].shape == (2,) and np.isinf(kw["stiffness"]).all()


def test_a_fit_is_not_changed_after_it_is_made(example_fit, example_fit_dir):
    """issue 17: later stages set holds, permeability, source and hashes on the fit; now nothing can."""
    import dataclasses

    from beadflow.fit.result import CampaignFit

    for name in ("warnings", "intervals", "source"):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(example_fit, name, None)
    back = RigidFit.load(example_fit_dir)
    assert back.source == example_fit_dir and set(back.hashes) == {"fit.json", "modelresult.json"}
    assert example_fit.source is None and example_fit.hashes is None
    campaign = CampaignFit.load(example_fit_dir)
    assert campaign.holds is None and campaign.relaxation is None and campaign.steady.Phi == example_fit.Phi
    with pytest.raises(dataclasses.FrozenInstanceError):
        campaign.holds = None
