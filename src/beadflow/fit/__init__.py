"""Fit ``Phi`` and ``E_s`` on rigid-wall runs, and predict other runs' curves with their uncertainty.

>>> from beadflow.fit import fit_rigid, predict, RigidFit                     # doctest: +SKIP
>>> fit = fit_rigid(["out/example/rigid-syringe"]); fit.save("data/processed/fit/rigid-syringe")
>>> pred = predict(fit, "out/example/silicone-sleeve", kind="flexible"); pred.save("data/processed/predict/x")

Modules: :mod:`~beadflow.fit.flow` (the dimensional flow ``Q*(P*; Phi, E_s)`` of a run),
:mod:`~beadflow.fit.rigid_fit` (the steady fit, :func:`fit_rigid`, composed of :mod:`~beadflow.fit.settings`,
:mod:`~beadflow.fit.data`, :mod:`~beadflow.fit.model`, :mod:`~beadflow.fit.scan`, :mod:`~beadflow.fit.checks`,
:mod:`~beadflow.fit.intervals`, :mod:`~beadflow.fit.posterior`, :mod:`~beadflow.fit.progress`),
:mod:`~beadflow.fit.holdcheck` (every hold against the time-dependent model),
:mod:`~beadflow.fit.relaxation` (the relaxation fit of the factor on ``k_bar``),
:mod:`~beadflow.fit.campaign` (:func:`fit_campaign`, the three in order, as the CLI and the pipeline run them),
:mod:`~beadflow.fit.result` (:class:`RigidFit`, :class:`CampaignFit`: reports and the fit folder),
:mod:`~beadflow.fit.predict` (prediction with a sampled band, residuals, verdicts, validity flags),
:mod:`~beadflow.fit.figures` (plots).
"""
from __future__ import annotations

from beadflow.fit.campaign import fit_campaign
from beadflow.fit.data import Design, RunData, load_run
from beadflow.fit.flow import RunConstants, flow_rate, model_wall
from beadflow.fit.predict import Prediction, PredictSettings, plateau_verdict, predict
from beadflow.fit.result import CampaignFit, RigidFit
from beadflow.fit.rigid_fit import fit_rigid
from beadflow.fit.settings import FitSettings

__all__ = ["RunConstants", "flow_rate", "model_wall", "FitSettings", "RigidFit", "CampaignFit", "fit_rigid",
           "fit_campaign", "load_run", "RunData",
           "Design", "PredictSettings", "Prediction", "predict", "plateau_verdict"]
