"""The prediction: band from the fit's covariance, the truth inside it, verdicts, validity, failures reported."""
import json
import shutil

import numpy as np
import pandas as pd
import pytest

from beadflow.errors import InputError, OptionError
from beadflow.fit import PredictSettings, RigidFit, flow_rate, plateau_verdict, predict
from beadflow.fit.predict import _draws
from tests.fit.conftest import TRUE_E_S, TRUE_PHI

REQUIRED = ("p_inlet_Pa", "q_pred_m3_per_s", "q_lo_m3_per_s", "q_hi_m3_per_s", "q_meas_m3_per_s")


def test_the_generated_truth_lies_within_the_flexible_band(flexible_prediction, example):
    pred = flexible_prediction
    steps = pred.steps
    c = pred.run.constants
    # auto picks the wall the generator's effects rules picked for the truth (coupled for this sleeve)
    assert pred.wall == example[1]["flexible"]["model"]["wall"] == "coupled"
    assert pred.n_samples == 200 and len(steps) == 18
    # the generator's own model curve (true Phi and E_s) at the measured pressures ...
    q_true = flow_rate(steps["p_inlet_Pa"], TRUE_PHI, TRUE_E_S, c.weight, c.conductance, c.stiffness, c.bending,
                       wall=pred.wall)
    assert np.all((steps["q_lo_m3_per_s"] <= q_true) & (q_true <= steps["q_hi_m3_per_s"]))
    # ... and the band is a band, not a line: it spans the truth's offset but stays well under 1 %
    width = (steps["q_hi_m3_per_s"] - steps["q_lo_m3_per_s"]) / steps["q_pred_m3_per_s"]
    assert np.all(width > 0) and np.all(width < 0.01)
    assert np.all((steps["q_lo_m3_per_s"] <= steps["q_pred_m3_per_s"]) & (steps["q_pred_m3_per_s"] <= steps["q_hi_m3_per_s"]))


def test_the_flexible_data_agree_with_the_prediction(flexible_prediction, example):
    # no parameter was fitted to the sleeve data: residuals within their combined errors
    steps = flexible_prediction.steps
    assert np.abs(steps["residual_sigma"]).max() < 4
    truth = pd.DataFrame(example[1]["flexible"]["steps"])
    rel = steps.sort_values("step")["q_pred_m3_per_s"].to_numpy() / truth["q_steady_m3_per_s"].to_numpy() - 1
    assert np.abs(rel).max() < 0.005
    r = flexible_prediction.residuals
    assert r["n"] == r["n_compared"] == 18 and r["inside_band"] == 18


def test_verdicts_read_as_in_the_paper(flexible_prediction, example_fit_dir, example):
    v = flexible_prediction.verdicts
    assert v["data"]["verdict"] == "no plateau" and v["model"]["verdict"] == "no plateau"
    assert v["model_grid"]["verdict"] == "no plateau"
    rigid = predict(example_fit_dir, example[0]["rigid"], kind="rigid", n_samples=50)
    assert rigid.wall == "rigid"
    assert rigid.verdicts["data"]["verdict"] == "plateau" and rigid.verdicts["model"]["verdict"] == "plateau"
    assert np.abs(rigid.steps["residual_sigma"]).max() < 4


def test_validity_flags_along_the_curve(flexible_prediction):
    t = flexible_prediction.table
    assert set(t["point"]) == {"step", "grid"} and (t["status"] == "ok").all()
    assert t["p_inlet_Pa"].is_monotonic_increasing
    strain = t["max_strain"].to_numpy()
    # the sleeve bulges more as the pressure rises; from ~16 kPa the strain is beyond the small-strain limit
    assert np.all(np.diff(strain) > 0)
    assert (~t["valid_small_strain"] == (strain > 0.2)).all()
    v = flexible_prediction.validity["step"]
    assert v["strain_above_limit"] == int(np.sum(strain[t["point"] == "step"] > 0.2)) > 0
    assert any("small-strain" in w for w in flexible_prediction.warnings)


def test_the_band_is_seeded(example_fit_dir, example):
    a = predict(example_fit_dir, example[0]["rigid"], kind="rigid", n_samples=40, seed=3)
    b = predict(example_fit_dir, example[0]["rigid"], kind="rigid", n_samples=40, seed=3)
    c = predict(example_fit_dir, example[0]["rigid"], kind="rigid", n_samples=40, seed=4)
    pd.testing.assert_frame_equal(a.table, b.table)
    assert not np.allclose(a.table["q_lo_m3_per_s"], c.table["q_lo_m3_per_s"], rtol=0, atol=0)
    none = predict(example_fit_dir, example[0]["rigid"], kind="rigid", n_samples=0)
    assert none.table["q_lo_m3_per_s"].isna().all() and none.table["q_pred_m3_per_s"].notna().all()


def test_the_interpolated_band_matches_a_fully_sampled_one(example, example_fit):
    kw = dict(kind="flexible", n_samples=20, seed=1, n_grid=40)
    full = predict(example_fit, example[0]["flexible"], band_grid=40, **kw).table
    part = predict(example_fit, example[0]["flexible"], band_grid=8, **kw).table
    assert not full["band_interpolated"].any() and part["band_interpolated"].sum() == 40 - 8
    assert part.loc[part["band_interpolated"], "n_band"].isna().all()
    width = full["q_hi_m3_per_s"] - full["q_lo_m3_per_s"]
    for edge in ("q_lo_m3_per_s", "q_hi_m3_per_s"):
        assert np.max(np.abs(part[edge] - full[edge]) / width) < 0.05


def test_draws_follow_the_fit_covariance(example_fit):
    x = _draws(example_fit, PredictSettings(n_samples=4000, seed=1))
    y = np.column_stack([x[:, 0], np.log10(x[:, 1])])
    se = np.sqrt(np.diag(example_fit.covariance) / len(y))
    assert np.all(np.abs(y.mean(axis=0) - example_fit.best_values) < 4 * se)
    np.testing.assert_allclose(np.cov(y.T), example_fit.covariance, rtol=0.1)


@pytest.mark.slow
def test_points_without_a_steady_state_are_reported(example, example_fit_dir, tmp_path):
    soft = tmp_path / "soft"
    shutil.copytree(example[0]["flexible"], soft)
    toml = (soft / "run.toml").read_text()
    (soft / "run.toml").write_text(toml.replace('youngs_modulus = "2.1 MPa"', 'youngs_modulus = "0.3 MPa"'))
    pred = predict(example_fit_dir, soft, kind="flexible", n_samples=5, n_grid=8)
    steps = pred.steps
    failed = steps["status"] != "ok"  # no steady state, or (far beyond the strain limit) not converged
    assert (steps["status"] == "no-steady-state").sum() >= 1 and len(steps) == 18  # reported, not dropped
    assert steps.loc[failed, "q_pred_m3_per_s"].isna().all() and steps.loc[~failed, "q_pred_m3_per_s"].notna().all()
    assert (steps.loc[failed, "n_band_failed"] > 0).all()
    v = pred.validity["step"]
    assert v["no_steady_state"] + v["not_converged"] == failed.sum()
    assert any("no steady state" in w for w in pred.warnings)


def test_a_flexible_scene_without_wall_properties(example, example_fit_dir, tmp_path):
    bare = tmp_path / "bare"
    shutil.copytree(example[0]["flexible"], bare)
    text = (bare / "run.toml").read_text()
    start = text.index("[wall]")
    end = text.index("[", start + 1)
    (bare / "run.toml").write_text(text[:start] + text[end:])
    with pytest.raises(InputError, match=r"run.toml, key 'wall'.*youngs_modulus"):
        predict(example_fit_dir, bare, kind="flexible")


def test_the_run_must_be_of_the_kind_asked(example, example_fit_dir):
    with pytest.raises(InputError, match="rigid run; predict it with --rigid"):
        predict(example_fit_dir, example[0]["rigid"], kind="flexible")
    with pytest.raises(InputError, match="flexible run; predict it with --flexible"):
        predict(example_fit_dir, example[0]["flexible"], kind="rigid")
    with pytest.raises(OptionError):
        predict(example_fit_dir, example[0]["flexible"], kind="flexible", wall="rigid")
    with pytest.raises(InputError, match="no posterior"):
        predict(example_fit_dir, example[0]["flexible"], kind="flexible", band="posterior")


def test_compare_walls_adds_the_other_wall_curve(example, example_fit):
    pred = predict(example_fit, example[0]["flexible"], kind="flexible", n_samples=0, n_grid=4, compare_walls=True)
    other = "membrane" if pred.wall == "coupled" else "coupled"
    ok = pred.table["status"] == "ok"
    rel = pred.table.loc[ok, f"q_{other}_m3_per_s"] / pred.table.loc[ok, "q_pred_m3_per_s"] - 1
    # the simplification changes Q by O(Phi): a few percent at Phi = 0.15, which is why auto couples here
    assert 1e-3 < np.abs(rel).max() < 0.05


def test_save_writes_the_tables_and_summary(flexible_prediction, tmp_path):
    out = flexible_prediction.save(tmp_path / "pred")
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["prediction.csv", "prediction.json", "prediction.png"]
    t = pd.read_csv(out / "prediction.csv")
    assert all(c in t.columns for c in REQUIRED)
    assert t.loc[t["point"] == "step", "q_meas_m3_per_s"].notna().all()
    assert t.loc[t["point"] == "grid", "q_meas_m3_per_s"].isna().all()
    s = json.loads((out / "prediction.json").read_text())
    assert s["verdicts"]["data"]["verdict"] == "no plateau" and s["band"]["n_samples"] == 200
    assert s["fit"]["hashes"]["fit.json"] and s["run"]["hashes"]["steps.csv"]
    with pytest.raises(InputError, match="data/raw"):
        flexible_prediction.save(tmp_path / "data" / "raw" / "x")


def test_a_rerun_writes_the_same_bytes(example_fit_dir, example, tmp_path):
    """issue 10: prediction.json carried a timestamp and timings, so every rerun changed it."""
    outs = [predict(example_fit_dir, example[0]["rigid"], kind="rigid", n_samples=10, seed=2, n_grid=10,
                    band_grid=4).save(tmp_path / name) for name in ("a", "b")]
    names = ["prediction.csv", "prediction.json", "prediction.png"]  # beside them beadflow's folder marker
    for name in names:
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name


def test_a_reloaded_fit_predicts_like_the_original(example_fit, example_fit_dir, example):
    a = predict(example_fit, example[0]["rigid"], kind="rigid", n_samples=30, seed=2)
    b = predict(RigidFit.load(example_fit_dir), example[0]["rigid"], kind="rigid", n_samples=30, seed=2)
    pd.testing.assert_frame_equal(a.table, b.table)


# ------------------------------------------------------------------------------------------ the verdict rule
W = 890.0
P = np.geomspace(3e3, 2e5, 15)


def test_predict_reports_progress_in_slices_that_do_not_change_the_result(example_fit, example, monkeypatch):
    """issue 10: predict reported once per 8192 solver points (a bar still for most of a prediction); now
    after every slice of SOLVE_SLICE points, and the slicing changes the prediction only within the solver's
    accuracy."""
    import importlib

    predict_module = importlib.import_module("beadflow.fit.predict")  # the name beadflow.fit.predict is the function
    kw = dict(kind="flexible", n_samples=6, seed=1, n_grid=12, band_grid=6)
    whole = predict(example_fit, example[0]["flexible"], **kw)
    monkeypatch.setattr(predict_module, "SOLVE_SLICE", 16)
    seen = []
    sliced = predict(example_fit, example[0]["flexible"], progress=lambda done, total: seen.append((done, total)),
                     **kw)
    total = seen[-1][1]
    assert [d for d, _ in seen] == list(range(16, total, 16)) + [total] and len(seen) >= 5
    for col in ("q_pred_m3_per_s", "q_lo_m3_per_s", "q_hi_m3_per_s"):
        np.testing.assert_allclose(sliced.table[col], whole.table[col], rtol=1e-9)
    assert (sliced.table["status"] == whole.table["status"]).all()


def test_slices_solved_in_a_forked_child_are_those_solved_here(monkeypatch):
    """The later half of the slices is solved in a forked child: bit for bit what solving every slice in this
    process gives (forking off: beadflow.forked runs it inline), with progress after each slice in order."""
    import importlib

    from beadflow import forked

    predict_module = importlib.import_module("beadflow.fit.predict")
    monkeypatch.setattr(predict_module, "SOLVE_SLICE", 4)
    n = 11
    groups = dict(P=np.linspace(0.1, 1.5, n), L=np.full(n, 0.0356), S=np.full(n, 8.39), T=1.6e-7,
                  Phi=np.full(n, 0.15), wall="coupled")
    seen = []
    both = predict_module._solve_in_slices(groups, n, 1e-8, lambda done, total: seen.append((done, total)))
    monkeypatch.setattr(forked, "can_fork", lambda: False)
    here = predict_module._solve_in_slices(groups, n, 1e-8)
    assert seen == [(4, n), (8, n), (11, n)]
    for name in ("Q", "status", "max_strain"):
        np.testing.assert_array_equal(both[name], here[name])
    assert np.all(both["status"] == "ok") and np.all(np.diff(both["Q"]) > 0)  # the flow grows with P


def test_verdict_rule_on_shapes():
    assert plateau_verdict(P, 1e-7 * (P + W), W)["verdict"] == "darcy"
    assert plateau_verdict(P, 1e-7 * (1 - np.exp(-P / 2e4)), W)["verdict"] == "plateau"
    assert plateau_verdict(P, 1e-12 * (P + W) ** 1.4, W)["verdict"] == "no plateau"
    sub_then_super = 1e-7 * (P + W) * (0.7 + 0.3 * (P / P[-1]) ** 0.8)
    assert plateau_verdict(P, sub_then_super, W)["verdict"] == "no plateau"
    assert plateau_verdict(P[:4], 1e-7 * P[:4], W)["verdict"] == "undetermined"


def test_verdict_slope_and_its_error():
    q = 1e-9 * (P + W) ** 0.5
    v = plateau_verdict(P, q * (1 + 1e-3 * np.sin(np.arange(P.size))), W, sigma=1e-3 * q)
    assert v["slope_upper"] == pytest.approx(0.5, abs=0.01) and v["slope_upper_stderr"] < 0.01
    assert v["verdict"] == "no plateau" and v["n_upper"] + v["n_lower"] >= P.size
    nan = q.copy()
    nan[-1] = np.nan
    assert plateau_verdict(P, nan, W)["n_points"] == P.size - 1


def test_the_surrogate_band_matches_the_band_of_every_draw_solved(example_fit, example, monkeypatch):
    """issue 20: the band's draws come from a quadratic surrogate through 9 solves a pressure; solving every
    draw (a second method, the one used for few draws) gives the same band to far below its width."""
    import importlib

    module = importlib.import_module("beadflow.fit.predict")
    kw = dict(kind="flexible", n_samples=40, seed=3, n_grid=10, band_grid=4)
    surrogate = predict(example_fit, example[0]["flexible"], **kw)
    assert surrogate.band_method.startswith("quadratic surrogate")
    assert surrogate.n_solves < 40 * 14  # 9 stencil + 4 check solves per sampled pressure, plus the best fit
    monkeypatch.setattr(module, "SURROGATE_MIN_DRAWS", 10**6)
    solved = predict(example_fit, example[0]["flexible"], **kw)
    assert solved.band_method == "every draw solved"
    width = solved.table["q_hi_m3_per_s"] - solved.table["q_lo_m3_per_s"]
    for edge in ("q_lo_m3_per_s", "q_hi_m3_per_s"):
        assert np.max(np.abs(surrogate.table[edge] - solved.table[edge]) / width) < 1e-5
        np.testing.assert_allclose(surrogate.table[edge], solved.table[edge], rtol=1e-9)
    pd.testing.assert_series_equal(surrogate.table["q_pred_m3_per_s"], solved.table["q_pred_m3_per_s"])


def test_a_surrogate_that_misses_its_checks_falls_back_to_every_draw(example_fit, example, monkeypatch):
    import importlib

    module = importlib.import_module("beadflow.fit.predict")
    monkeypatch.setattr(module, "SURROGATE_TOL", 0.0)  # no surrogate can pass: every draw is solved
    pred = predict(example_fit, example[0]["rigid"], kind="rigid", n_samples=30, seed=3, n_grid=6, band_grid=3)
    assert "every draw solved at" in pred.band_method
    monkeypatch.setattr(module, "SURROGATE_MIN_DRAWS", 10**6)
    solved = predict(example_fit, example[0]["rigid"], kind="rigid", n_samples=30, seed=3, n_grid=6, band_grid=3)
    for edge in ("q_lo_m3_per_s", "q_hi_m3_per_s"):
        np.testing.assert_allclose(pred.table[edge], solved.table[edge], rtol=1e-12)
