"""Fit ``Phi`` and ``E_s`` on rigid-wall runs, and predict other runs' curves with their uncertainty.

>>> from beadflow.fit import fit_rigid, predict, RigidFit                     # doctest: +SKIP
>>> fit = fit_rigid(["out/example/rigid-syringe"]); fit.save("data/processed/fit/rigid-syringe")
>>> pred = predict(fit, "out/example/silicone-sleeve", kind="flexible"); pred.save("data/processed/predict/x")

Modules: :mod:`~beadflow.fit.flow` (the dimensional flow ``Q*(P*; Phi, E_s)`` of a run),
:mod:`~beadflow.fit.rigid_fit` (lmfit model, scan, fit, intervals, posterior, ``fit.json``),
:mod:`~beadflow.fit.predict` (prediction with a sampled band, residuals, verdicts, validity flags),
:mod:`~beadflow.fit.figures` (plots).
"""
from __future__ import annotations

from beadflow.fit.flow import RunConstants, flow_rate, model_wall
from beadflow.fit.predict import Prediction, PredictSettings, plateau_verdict, predict
from beadflow.fit.rigid_fit import FitSettings, RigidFit, fit_rigid, load_run

__all__ = ["RunConstants", "flow_rate", "model_wall", "FitSettings", "RigidFit", "fit_rigid", "load_run",
           "PredictSettings", "Prediction", "predict", "plateau_verdict"]
