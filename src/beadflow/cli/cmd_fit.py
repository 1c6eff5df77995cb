"""``beadflow fit``: Phi and E_s from rigid-wall ingest outputs (fit.json, modelresult.json, report, plots)."""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path


from beadflow.cli import Argument, Option, command, echo

HELP = (
    "Fit the reference porosity Phi and the skeleton modulus E_s on rigid-wall runs (lmfit).\n\n"
    "Each OUT_DIR is a beadflow ingest output (steps.csv + run.toml); several are fitted jointly. The model is "
    "the rigid closed form (or the membrane model with the syringe's stiffness when run.toml has a [wall]), "
    "weighted by the per-step standard errors, started from a coarse chi-square scan. FIT_DIR gets fit.json "
    "(values, standard errors, correlation, intervals, chi-square, data hashes), modelresult.json (lmfit's "
    "save_modelresult), fit_report.txt, fit_steps.csv, fit_curve.csv, scan.csv and fit.png; with --transient also "
    "the factor on the permeability prefactor from the within-step relaxations.\n\n"
    "Example: beadflow fit out/example/rigid-syringe --out data/processed/fit/rigid-syringe"
)


@command("fit", help=HELP, no_args_is_help=True)
def fit_cmd(
    out_dirs: list[Path] = Argument(..., metavar="OUT_DIR...", help="Ingest output folders of rigid runs."),
    out: Path = Option(None, "--out", "-o", help="Fit folder (default: data/processed/fit/<run ids>)."),
    all_steps: bool = Option(False, "--all-steps", help="Fit every step with a flow, not only steady ones."),
    law: str = Option("mackenzie", "--law", help="The closure fitted: mackenzie (the paper's: Mackenzie stiffness, "
                           "Kozeny-Carman permeability; Phi and E_s), power (also the stiffness exponent n of "
                           "M = (4/9) phi^-n) or power-both (also the permeability exponent m of k = phi^m)."),
    wall: str = Option("auto", "--wall", help="Model: auto (rigid closed form, or membrane when run.toml "
                             "gives the syringe's [wall]), rigid, membrane or coupled."),
    scale_covar: bool = Option(False, "--scale-covar", help="Rescale the uncertainties by the reduced "
                                     "chi-square (default: the per-step standard errors are trusted)."),
    no_scan: bool = Option(False, "--no-scan", help="Start from the guess instead of the chi-square scan."),
    guess_phi: float = Option(0.2, "--guess-phi", help="Start value of Phi with --no-scan."),
    guess_e_s: str = Option("10 kPa", "--guess-E-s", help="Start value of E_s with --no-scan, e.g. '25 kPa'."),
    scan_e_s: str = Option("100 Pa, 10 MPa", "--scan-E-s", help="Range of the E_s scan (log-spaced)."),
    scan_phi: str = Option("0.01, 0.7", "--scan-phi", help="Range of the Phi scan."),
    sigmas: str = Option("1, 2", "--sigmas", help="Levels of the profile-likelihood intervals ('' for none)."),
    posterior: bool = Option(False, "--posterior", help="Also sample the posterior (lmfit's emcee method)."),
    seed: int = Option(0, "--seed", help="Seed of the posterior sampler."),
    walkers: int = Option(24, "--walkers", help="emcee walkers."),
    mcmc_steps: int = Option(2000, "--mcmc-steps", help="emcee steps per walker."),
    burn: int = Option(300, "--burn", help="emcee steps discarded per walker."),
    thin: int = Option(10, "--thin", help="Keep every THIN-th emcee step."),
    no_figure: bool = Option(False, "--no-figure", help="Do not draw fit.png."),
    holds: str = Option("auto", "--holds", help="The transient effect: check every hold against the "
                              "time-dependent model at the fitted values (holds.csv) and, when on (auto: when a "
                              "window-mean flow is off the steady flow by more than the tolerance), fit the model's "
                              "window-mean flow; off: steady fit, short holds reported; none: no check."),
    transient: bool = Option(False, "--transient", help="Then fit a factor on the Kozeny-Carman permeability "
                                   "prefactor k_bar together with Phi and E_s to the within-step flow rates (ingest's "
                                   "relaxation.csv) with the time-dependent model, with profile-likelihood intervals of the "
                                   "three, and say whether the factor is consistent with 1 (from its profile; "
                                   "permeability.json, permeability_bins.csv, permeability.png). Slow: some 100-200 "
                                   "runs of the model through every run's protocol."),
    transient_cells: int = Option(32, "--transient-cells", help="Cells of the time-dependent model in the "
                                        "transient fit."),
):
    from beadflow.cli.parsing import parse_floats, parse_pair
    from beadflow.errors import InputError
    from beadflow.fit import FitSettings
    from beadflow.fit.campaign import HOLDS, fit_campaign
    from beadflow.units import to_si

    if holds not in HOLDS:
        raise InputError(f"--holds {holds!r}; allowed: {', '.join(HOLDS)}")
    preflight(out, "fit.json", "fit", "fit")
    settings = FitSettings(
        all_steps=all_steps, law=law, wall=wall, scale_covar=scale_covar, scan=not no_scan, guess_Phi=guess_phi,
        guess_E_s=to_si(guess_e_s, "[pressure]", key="--guess-E-s"),
        scan_E_s=parse_pair(scan_e_s, "--scan-E-s", convert=lambda v: to_si(v, "[pressure]", key="--scan-E-s"),
                            example="'100 Pa, 10 MPa'"),
        scan_Phi=parse_pair(scan_phi, "--scan-phi", convert=lambda v: to_si(v, "[dimensionless]", key="--scan-phi"),
                            example="'0.01, 0.7'"),
        sigmas=parse_floats(sigmas, "--sigmas", example="'1, 2'"), posterior=posterior, seed=seed, walkers=walkers,
        steps=mcmc_steps, burn=burn, thin=thin,
    )
    what = "fitting, then sampling the posterior" if posterior else "fitting"
    with live_bars() as phase:
        campaign = fit_campaign(out_dirs, settings, holds=holds, relaxation=transient,
                                relaxation_options={"cells": transient_cells}, progress=phase(what, "evaluations"),
                                relaxation_progress=phase("transient fit", "model runs"))
    target = out if out is not None else default_out("fit", "+".join(r.name for r in campaign.runs))
    with _stderr().status("writing the fit folder", spinner="dots"):
        campaign.save(target, figure=not no_figure)
    if campaign.relaxation_error is not None:  # the steady fit is kept: the data cannot tell the factor
        raise InputError(f"{campaign.relaxation_error} (the steady fit was written to {target})")
    for w in campaign.warnings:
        echo(f"beadflow: warning: {w}", err=True)
    echo(campaign.headline())
    if campaign.relaxation is not None:
        for w in campaign.relaxation.warnings:
            echo(f"beadflow: warning: transient fit: {w}", err=True)
        echo(campaign.relaxation.headline())
        echo(campaign.relaxation.verdict())
        for line in campaign.relaxation.interval_lines():
            echo(f"  profile: {line}")
    echo(f"wrote {target}")


def preflight(out, marker: str, what: str, stage: str) -> None:
    """Before any long work: refuse an output folder that would be refused at the end (raw data, a folder
    beadflow did not create, no permission, no space); without ``--out``, check the default's parent."""
    from beadflow import fileio
    from beadflow.lab.outputs import check_replaceable

    if out is not None:
        check_replaceable(out, marker, what)
    else:
        fileio.probe_writable(Path("data") / "processed" / stage / "x")


def default_out(stage: str, name: str) -> Path:
    """``data/processed/<stage>/<name>`` below the working directory."""
    safe = "".join(c if c.isalnum() or c in "-_.+" else "_" for c in name).strip(".") or stage
    return Path("data") / "processed" / stage / safe


@contextmanager
def live_bar(description: str, unit: str = "points"):
    """A live rich bar on stderr with rate and time left; yields a ``progress(done, total)`` callback.

    Nothing is drawn when stderr is not a terminal; the bar disappears when the work is done.
    """
    with live_bars() as phase:
        yield phase(description, unit)


@contextmanager
def live_bars():
    """Live rich bars on stderr, one per phase of a piece of work; yields ``phase(description, unit)``, which
    returns that phase's ``progress(done, total)`` callback. A phase's bar appears at its first call and
    hides the bar before it; nothing is drawn when stderr is not a terminal."""
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)
    from rich.text import Text

    class Rate(ProgressColumn):
        def render(self, task):
            unit = task.fields.get("unit", "points")
            return Text(f"{task.speed:,.0f} {unit}/s" if task.speed else "", style="progress.data.speed")

    console = _stderr()
    if not console.is_terminal:
        yield lambda description, unit="points": (lambda done, total: None)
        return
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), Rate(), TimeElapsedColumn(),
               TextColumn("left"), TimeRemainingColumn())
    with Progress(*columns, console=console, transient=True) as bar:
        def phase(description, unit="points"):
            task = None

            def progress(done, total):
                nonlocal task
                if task is None:
                    for t in bar.tasks:
                        bar.update(t.id, visible=False)
                    task = bar.add_task(description, total=None, unit=unit)
                bar.update(task, completed=done, total=total)
            return progress
        yield phase


def _stderr():
    from rich.console import Console

    return Console(stderr=True)
