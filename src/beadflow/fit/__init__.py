"""Fit ``Phi`` and ``E_s`` on rigid-wall runs, and predict other runs' curves with their uncertainty.

>>> from beadflow.fit import fit_rigid, predict, RigidFit                     # doctest: +SKIP
>>> fit = fit_rigid(["out/example/rigid-syringe"]); fit.save("data/processed/fit/rigid-syringe")
>>> pred = predict(fit, "out/example/silicone-sleeve", kind="flexible"); pred.save("data/processed/predict/x")

Modules: :mod:`~beadflow.fit.flow` (the dimensional flow ``Q*(P*; Phi, E_s)`` of a run),
:mod:`~beadflow.fit.rigid_fit` (the fit, :func:`fit_rigid`, composed of :mod:`~beadflow.fit.settings`,
:mod:`~beadflow.fit.data`, :mod:`~beadflow.fit.model`, :mod:`~beadflow.fit.scan`, :mod:`~beadflow.fit.checks`,
:mod:`~beadflow.fit.intervals`, :mod:`~beadflow.fit.posterior`, :mod:`~beadflow.fit.progress`; its result
:mod:`~beadflow.fit.result`),
:mod:`~beadflow.fit.predict` (prediction with a sampled band, residuals, verdicts, validity flags),
:mod:`~beadflow.fit.figures` (plots).
"""
from __future__ import annotations

from beadflow.fit.data import Design, RunData, load_run
from beadflow.fit.flow import RunConstants, flow_rate, model_wall
from beadflow.fit.predict import Prediction, PredictSettings, plateau_verdict, predict
from beadflow.fit.result import RigidFit
from beadflow.fit.rigid_fit import fit_rigid
from beadflow.fit.settings import FitSettings

__all__ = ["RunConstants", "flow_rate", "model_wall", "FitSettings", "RigidFit", "fit_rigid", "load_run", "RunData",
           "Design", "PredictSettings", "Prediction", "predict", "plateau_verdict"]
