"""The bodies of the pipeline's fit, predict and report stages (each writes into a given folder).

They compose the library: :func:`beadflow.fit.campaign.fit_campaign`, :func:`beadflow.fit.predict`, the effects
ledger (:func:`beadflow.lab.effects.decide_effects`) and the report builder. The engine that caches
and orders them is :mod:`beadflow.pipeline.engine`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from beadflow.fileio import write_json
from beadflow.model.options import EFFECTS


def _policy(settings) -> dict:
    return {k: settings["effects"][k] for k in EFFECTS}


def _scene_effects(out_dir: Path, Phi: float, E_s: float, settings):
    """The effects ledger of the run whose ingest output is ``out_dir``, at trial ``Phi`` and ``E_s``."""
    import pandas as pd

    from beadflow.lab.scene import Scene
    from beadflow.lab.effects import decide_effects

    scene = Scene.load(out_dir / "run.toml")
    steps = pd.read_csv(out_dir / "steps.csv")
    p = steps["p_inlet_Pa"].to_numpy(float)
    p = p[np.isfinite(p) & (p > 0)]
    g = scene.groups(E_s, p)  # a flexible scene without [wall] stops here, naming the key
    return decide_effects(g["P"], g["L"], g.get("S"), g.get("T"), Phi, policy=_policy(settings),
                          tolerance=settings["effects"]["tolerance"])


def _ledger_json(name, ledger, Phi, E_s) -> dict:
    d = ledger.to_dict()
    d.update(run=name, decided_at={"Phi": Phi, "E_s_Pa": E_s})
    return d


def fit_takes_rtol() -> bool:
    """Whether the fit has a solver tolerance of its own (``FitSettings.rtol``): then ``[solver] rtol``
    reaches it (and is part of its cache key). It has: a constant, so that building the stages does not
    import the fit (about 0.4 s, which a run that skips the fit stage would pay for nothing);
    tests/pipeline/test_stages.py checks it against ``FitSettings``."""
    return True


def _with_progress(fn, progress) -> dict:
    import inspect

    return {"progress": progress} if progress is not None and "progress" in inspect.signature(fn).parameters else {}


def fit_body(rigid_dirs, settings):
    """Fit Phi and E_s on the rigid runs, with the effects their scenes call for
    (:func:`beadflow.fit.campaign.fit_campaign`, as ``beadflow fit`` runs it)."""

    def body(tmp: Path, progress=None):
        from beadflow.fit import FitSettings, fit_rigid
        from beadflow.fit.campaign import fit_campaign

        from beadflow.fit.flow import model_wall
        from beadflow.lab.scene import Scene

        fs = settings["fit"]
        base = dict(all_steps=fs["all_steps"], posterior=fs["posterior"], seed=fs["seed"], law=fs["law"])
        if fit_takes_rtol():
            base["rtol"] = settings["solver"]["rtol"]
        # 1. a first fit with every effect on gives the values at which the effects are judged (bending is
        # off where every run is a rigid tube, whose model has none: the same fit, and then the same
        # settings as the fit of step 2 whenever gravity stays on, which then is not repeated)
        tubes = all(model_wall(Scene.load(d / "run.toml")) == "rigid" for d in rigid_dirs)
        first = fit_rigid(rigid_dirs, FitSettings(**base, bending=not tubes), progress=progress)
        ledgers = [_scene_effects(d, first.Phi, first.E_s, settings) for d in rigid_dirs]
        opts = [led.solve_options() for led in ledgers]
        gravity = any(o["gravity"] == "on" for o in opts)
        compliant = any(o["wall"] != "rigid" for o in opts)
        bending = any(o.get("bending", "on") == "on" for o in opts if o["wall"] != "rigid")
        wall = ("coupled" if any(o["wall"] == "coupled" for o in opts) else "membrane") if compliant else "rigid"
        # 2. the fit with exactly those effects, every hold checked against the time-dependent model (the
        # transient effect), and the relaxation fit when asked for
        chosen = FitSettings(**base, wall=wall if compliant else "auto", gravity=gravity, bending=bending)
        campaign = fit_campaign(rigid_dirs, chosen, holds=settings["effects"]["transient"],
                                tolerance=settings["effects"]["tolerance"], relaxation=fs["permeability"],
                                progress=progress, relaxation_progress=progress,
                                steady=first if first.settings == chosen else None)
        if campaign.relaxation_error is not None:
            raise campaign.relaxation_error
        campaign.save(tmp)
        write_json(tmp / "effects.json", {
            "stage": "fit", "model": {"wall": wall, "gravity": gravity, "bending": bending},
            "ledgers": [_ledger_json(d.name, led, first.Phi, first.E_s) for d, led in zip(rigid_dirs, ledgers)],
        })
    return body


def predict_body(fit_dir: Path, run_out: Path, kind: str, settings):
    """Predict one run's curve from the fit, with the effects its scene calls for at the fitted values."""

    def body(tmp: Path, progress=None):
        from beadflow.fit import PredictSettings, RigidFit, predict

        fit = RigidFit.load(fit_dir)
        ledger = _scene_effects(run_out, fit.Phi, fit.E_s, settings)
        o = ledger.solve_options()
        ps = settings["predict"]
        wall = o["wall"]
        if kind == "rigid" and wall != "rigid":
            wall = "auto"  # a syringe with known stiffness: the fit's own rule
        pset = PredictSettings(kind=kind, wall=wall, gravity=o["gravity"] == "on", bending=o.get("bending", "on") == "on",
                               n_samples=ps["band_samples"], seed=ps["seed"], n_grid=ps["grid_points"],
                               rtol=settings["solver"]["rtol"])
        pred = predict(fit, run_out, pset, **_with_progress(predict, progress))  # the fit loaded once
        pred.save(tmp)
        write_json(tmp / "effects.json", {"stage": "predict", "kind": kind,
                                          "ledgers": [_ledger_json(run_out.name, ledger, fit.Phi, fit.E_s)]})
    return body


def report_body(pl, ingest_out: dict, fit_out: Path, predicted: list):
    """Build the reproducibility report from the stage outputs."""

    def body(tmp: Path, progress=None):
        from beadflow.report.assemble import assemble

        assemble(pl, ingest_out, fit_out, predicted, tmp, progress=progress)
    return body

