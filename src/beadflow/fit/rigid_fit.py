"""Fit ``Phi`` and ``E_s`` on rigid-wall runs with lmfit (the paper's "Experimental comparison").

Only the reference porosity ``Phi`` and the skeleton modulus ``E_s`` are unknown; everything else comes
from each run's ``run.toml`` (:class:`~beadflow.fit.flow.RunConstants`). The model is the dimensional
steady flow ``Q*(P*; Phi, E_s)`` of :func:`~beadflow.fit.flow.flow_rate`, with ``P = P*/E_s``,
``L = rho g l0/E_s`` and the flow scale ``k_bar E_s r0^2/(mu l0)`` all moving with ``E_s``: the rigid
closed form (Hewitt's large-``S`` limit), or the membrane model with the syringe's own stiffness when
``run.toml`` gives a ``[wall]`` table for a rigid run.

How the fit is done (all with lmfit's own machinery):

* **Data**: the steady steps of each ingest output (``--all-steps``: every step with a flow), weights
  ``1/sigma`` from ``q_stderr_m3_per_s``. Several runs are one joint residual: their steps are stacked
  into one :class:`lmfit.Model` whose independent variables carry each step's run constants, so the
  joint fit keeps ``fit_report``, ``conf_interval``, ``eval_uncertainty`` and ``save_modelresult``.
* **Parameters**: ``Phi`` bounded in (0, 1); ``log10_E_s`` bounded in [1, 9] (``E_s = 10**log10_E_s``
  is an lmfit expression parameter, so its standard error comes from the covariance). ``E_s`` spans
  decades and the flow depends on it only through ratios ``P*/E_s``, ``rho g l0/E_s``: on the log scale
  both parameters are of order one, the scan and the steps of the fit are even across decades,
  positivity needs no bound at zero, and the profile intervals map exactly onto ``E_s`` (the
  correlation with ``Phi`` is the same to first order).
* **Covariance**: ``scale_covar=False`` by default. The per-step standard errors are measured (Huber
  slope widened for AR(1) residuals; ingest's recovery benchmark finds them calibrated), so the
  uncertainties are not rescaled by the reduced chi-square; a reduced chi-square that the chi-square
  distribution makes implausible is reported as a warning (then ``scale_covar=True`` is the honest
  choice: it inflates the errors by the observed scatter). Profile intervals follow the same choice:
  a chi-square threshold (``Delta chi^2``) with trusted errors, lmfit's F-test with rescaled ones.
* **Start**: a coarse grid scan of ``chi^2`` over the plausible range (``Phi`` 0.01-0.7, ``E_s``
  100 Pa-10 MPa, rigid closed form), as the paper did, then Levenberg-Marquardt from the best cell;
  the result does not depend on the guess.
* **Identifiability**: warnings when no step departs from the Darcy line by much more than its error
  (then ``E_s`` cancels out of the data), when the two parameters are nearly degenerate, when the
  covariance cannot be estimated, or a parameter sits on a bound.
* **Posterior** (optional): lmfit's ``emcee`` method, seeded (the paper's closure only).
* **Law** (``FitSettings.law``): ``mackenzie`` (the paper's closure), ``power`` (also the stiffness exponent
  ``n`` of ``M = (4/9) phi^-n``) or ``power-both`` (also ``m`` of ``k = phi^m``): one lmfit model per law
  (:mod:`~beadflow.fit.model`), the scan repeated at each of ``scan_n`` (and ``scan_m``), intervals and
  bounds over every fitted parameter. ``n = 1`` with Kozeny-Carman is the paper's closure: the fits nest.

The parts have modules of their own: :mod:`~beadflow.fit.settings` (:class:`FitSettings`),
:mod:`~beadflow.fit.data` (:class:`RunData`, :func:`load_run`, :class:`Design`), :mod:`~beadflow.fit.model`
(the lmfit model), :mod:`~beadflow.fit.scan`, :mod:`~beadflow.fit.checks`, :mod:`~beadflow.fit.intervals`,
:mod:`~beadflow.fit.posterior`, :mod:`~beadflow.fit.progress` and :mod:`~beadflow.fit.result`
(:class:`RigidFit`); this one runs them.
"""
from __future__ import annotations

import dataclasses
import math
import warnings as _warnings
from pathlib import Path

import numpy as np

from beadflow.errors import InputError
from beadflow.fit.checks import check_fit, diagnostics, identifiability
from beadflow.fit.data import Design, RunData, data_hashes, load_run, pressure_grid
from beadflow.fit.intervals import profile_intervals
from beadflow.fit.model import (INDEPENDENT, LOG10_E_S_BOUNDS, N_PARAMS, N_START, M_START, PHI_BOUNDS, VARIED,
                                make_model, rigid_flow_model, varied)
from beadflow.fit.posterior import Posterior, sample_posterior
from beadflow.fit.progress import PLAN_FIT, PLAN_PROFILE, FitProgress
from beadflow.fit.result import FILES, SCHEMA, RigidFit
from beadflow.fit.scan import Scan, scan_chi_square
from beadflow.fit.settings import FitSettings
from beadflow.provenance import git_state, now, versions


def fit_rigid(out_dirs, settings: FitSettings | None = None, *, progress=None, factors=None) -> RigidFit:
    """Fit ``Phi`` and ``E_s`` (and the law's exponents, ``settings.law``) on one or several rigid-wall ingest
    outputs.

    Parameters
    ----------
    out_dirs : path-like or sequence of path-like
        ``beadflow ingest`` output folders of rigid runs (each with ``steps.csv`` and ``run.toml``).
    settings : FitSettings, optional
    progress : callable, optional
        Called as ``progress(done, total)`` after each model evaluation of the scan, the least-squares fit,
        the profile intervals and the sampler (see :mod:`beadflow.fit.progress`: ``total`` is the work
        known so far, and it can grow while a phase iterates).
    factors : array_like, optional
        Per stacked step, the model's flow over the steady flow (the window-mean of the time-dependent
        model, :func:`beadflow.fit.campaign.fit_campaign`): the model is ``factors * Q*``.

    Returns
    -------
    RigidFit
        ``.Phi``, ``.E_s`` (Pa), their standard errors and correlation, profile intervals, the lmfit
        ``ModelResult`` (``.result``), checks and warnings; ``.save(folder)`` writes it.

    Raises
    ------
    InputError
        A folder that is not an ingest output, a flexible run, fewer usable steps than parameters,
        all steps flagged, flow rates or standard errors that are not positive, columns not in SI units.
    """
    settings = settings or FitSettings()
    dirs = [out_dirs] if isinstance(out_dirs, (str, Path)) else list(out_dirs)
    if not dirs:
        raise InputError("no ingest output folders given")
    runs = [load_run(d, all_steps=settings.all_steps, wall=settings.wall, gravity=settings.gravity,
                     bending=settings.bending) for d in dirs]
    for r in runs:
        if r.run_wall != "rigid":
            raise InputError(f"run '{r.name}' is a flexible run ([run] wall = \"{r.run_wall}\"); Phi and E_s are "
                             f"fitted on rigid-wall runs, then 'beadflow predict --flexible' predicts this one",
                             path=Path(r.folder) / "run.toml", key="run.wall")
    names = [r.name for r in runs]
    if len(set(names)) < len(names):
        for i, r in enumerate(runs):
            r.name = f"{r.name}#{i + 1}"
    design = Design.stack(runs, settings.wall, settings.rtol)
    if factors is not None:  # model f*q vs data q  ==  model q vs data q/f with errors sigma/f
        f = np.asarray(factors, dtype=float)
        design = dataclasses.replace(design, q=design.q / f, sigma=design.sigma / f)
    n = design.p.size
    names = varied(settings.law)
    if n < len(names):
        where = ", ".join(f"{r.name}: {len(r.steps)}" for r in runs)
        listed = ", ".join("E_s" if v == "log10_E_s" else v for v in names)
        raise InputError(f"{n} usable step(s) ({where}) is fewer than the {len(names)} fitted parameters ({listed}); "
                         f"a fit needs at least {len(names)} (and a pressure ladder reaching beyond the Darcy regime)")
    grids = scan_exponents(settings)
    plan = {"scan": settings.scan_points[0] * len(grids) if settings.scan else 0, "fit": PLAN_FIT,
            "intervals": PLAN_PROFILE * 2 * len(names) * len(settings.sigmas),
            "posterior": settings.walkers * (settings.steps + 1) if settings.posterior else 0}
    track = FitProgress(progress, plan)
    iter_cb = track.tick if progress is not None else None
    warnings = []
    scan = None
    exponents = {"n": N_START, "m": M_START}
    if settings.scan:
        with track.phase("scan"):
            scans = [scan_chi_square(design, settings.scan_Phi, settings.scan_E_s, settings.scan_points,
                                     progress=iter_cb, exponents=g) for g in grids]
        scan = min(scans, key=lambda s: np.nanmin(s.chi_square))
        exponents.update(scan.exponents)
        start = scan.best
        if scan.on_edge:
            warnings.append(f"the chi-square scan's best cell (Phi = {start[0]:.3g}, E_s = {start[1]:.3g} Pa) lies on "
                            f"the edge of the scanned range; the optimum may lie outside the plausible range")
    else:
        start = (settings.guess_Phi, settings.guess_E_s)
    model = make_model(settings.law)
    params = model.make_params(Phi=dict(value=start[0]), log10_E_s=dict(value=math.log10(start[1])),
                               **{k: dict(value=exponents[k]) for k in names[N_PARAMS:]})
    with _warnings.catch_warnings(), track.phase("fit"):
        _warnings.simplefilter("ignore", RuntimeWarning)
        result = model.fit(design.q, params, weights=1.0 / design.sigma, scale_covar=settings.scale_covar,
                           iter_cb=iter_cb, **design.independent())
    fit = RigidFit(result=result, runs=tuple(runs), settings=settings, scan=scan, created_utc=now(), git=git_state(),
                   versions=versions())
    warnings += check_fit(fit, design)
    with track.phase("intervals"):
        intervals = profile_intervals(result, settings, warnings)  # its evaluations reach result.iter_cb
    result.iter_cb = None
    fit = dataclasses.replace(fit, intervals=intervals)
    fit = dataclasses.replace(fit, diagnostics=diagnostics(fit, design))
    warnings += identifiability(fit)
    posterior = None
    if settings.posterior:
        with track.phase("posterior"):
            posterior = sample_posterior(model, design, result, settings, warnings, iter_cb=iter_cb)
    fit = dataclasses.replace(fit, posterior=posterior, warnings=tuple(warnings))
    return fit


def scan_exponents(settings: FitSettings) -> list:
    """The exponents of each chi-square scan of ``settings.law``: ``[{}]`` for the paper's closure, one
    ``{"n": ...}`` per ``scan_n`` for ``power``, every ``{"n": ..., "m": ...}`` pair for ``power-both``."""
    if settings.law == "mackenzie":
        return [{}]
    if settings.law == "power":
        return [{"n": n} for n in settings.scan_n]
    return [{"n": n, "m": m} for n in settings.scan_n for m in settings.scan_m]


__all__ = ["FitSettings", "RunData", "Design", "Scan", "Posterior", "RigidFit", "fit_rigid", "load_run",
           "make_model", "rigid_flow_model", "scan_chi_square", "scan_exponents", "data_hashes", "pressure_grid", "SCHEMA", "FILES",
           "VARIED", "N_PARAMS", "PHI_BOUNDS", "LOG10_E_S_BOUNDS", "INDEPENDENT"]
