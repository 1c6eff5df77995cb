"""``beadflow predict``: a run's curve from a rigid-wall fit, with a sampled band, against its data."""
from __future__ import annotations

from pathlib import Path

from beadflow.cli import Argument, Option, command, echo

HELP = (
    "Predict a run's flow curve from a fit (no further fitting), with a band, and compare it with the data.\n\n"
    "--flexible: the sleeve run's own wall (E_b, t_w, nu_b) gives S and T and the membrane model (or the coupled "
    "one) is solved at its measured pressures and on a grid; --rigid: the same for a rigid run. The band comes "
    "from SAMPLES seeded draws of (Phi, E_s) from the fit's covariance. PRED_DIR gets prediction.csv (steps and "
    "grid: q_pred, q_lo, q_hi, q_meas, residuals, validity flags), prediction.json (verdicts, residual summary, "
    "provenance) and prediction.png.\n\n"
    "Example: beadflow predict --flexible data/processed/fit/rigid-syringe out/example/silicone-sleeve "
    "--out data/processed/predict/silicone-sleeve"
)


@command("predict", help=HELP, no_args_is_help=True)
def predict_cmd(
    fit_dir: Path = Argument(..., metavar="FIT_DIR", help="A beadflow fit output folder."),
    out_dir: Path = Argument(..., metavar="OUT_DIR", help="The ingest output of the run to predict."),
    flexible: bool = Option(False, "--flexible", help="Predict a flexible-wall (sleeve) run."),
    rigid: bool = Option(False, "--rigid", help="Predict a rigid-wall run."),
    out: Path = Option(None, "--out", "-o", help="Prediction folder (default: "
                       "data/processed/predict/<run id>-<flexible|rigid>)."),
    wall: str = Option("auto", "--wall", help="Model: auto (flexible: the coupled wall where its chi-phi "
                       "coupling changes Q by more than 1e-3 at the run's pressures, else the membrane; "
                       "rigid: as the fit), membrane, coupled or rigid."),
    samples: int = Option(200, "--samples", help="Draws of (Phi, E_s) for the band (0: none)."),
    seed: int = Option(0, "--seed", help="Seed of the draws."),
    level: float = Option(0.95, "--level", help="Central probability of the band."),
    grid: int = Option(120, "--grid", help="Pressures of the dense curve."),
    band_grid: int = Option(32, "--band-grid", help="Grid pressures the draws are solved at (the band is "
                            "interpolated in between; the steps are always sampled)."),
    band: str = Option("covariance", "--band", help="covariance (multivariate normal) or posterior "
                       "(the fit's emcee sample)."),
    all_steps: bool = Option(False, "--all-steps", help="Compare every step with a flow, not only steady ones."),
    compare_walls: bool = Option(False, "--compare-walls", help="Also solve the other deformable wall "
                                 "(coupled/membrane) at the best fit."),
    no_figure: bool = Option(False, "--no-figure", help="Do not draw prediction.png."),
):
    from beadflow.cli.cmd_fit import default_out, live_bar, preflight
    from beadflow.errors import InputError
    from beadflow.fit.predict import PredictSettings, predict

    if flexible == rigid:
        raise InputError("say which run this is: --flexible or --rigid (one of them)")
    preflight(out, "prediction.json", "prediction", "predict")
    settings = PredictSettings(kind="flexible" if flexible else "rigid", wall=wall, n_samples=samples, seed=seed,
                               level=level, n_grid=grid, band_grid=band_grid, band=band, all_steps=all_steps, compare_walls=compare_walls)
    with live_bar(f"predicting {'the flexible' if flexible else 'a rigid'} run", "solves") as progress:
        pred = predict(fit_dir, out_dir, settings, progress=progress)
    target = out if out is not None else default_out("predict", f"{pred.run.name}-{pred.kind}")
    pred.save(target, figure=not no_figure)
    for w in pred.warnings:
        echo(f"beadflow: warning: {w}", err=True)
    echo(pred.headline())
    echo(f"wrote {target}")
