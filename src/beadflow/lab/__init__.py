"""The lab layer: run metadata with units, instrument logs, per-step flow rates, synthetic runs.

``beadflow.lab.ingest.ingest`` and ``beadflow.lab.simulate.simulate`` are the two entry points
(their modules keep those names, so they are not re-exported here). The names below are loaded on
first use, so that importing this package imports none of its modules (and none of them, importing
a sibling, runs into a half-initialised package).

>>> from beadflow.lab import Scene, load_steps                     # doctest: +SKIP
>>> scene, steps = load_steps("out/rigid-syringe")                 # doctest: +SKIP
>>> scene.groups(2.5e4, steps["p_inlet_Pa"])["P"]                  # doctest: +SKIP
"""
from __future__ import annotations

import importlib

_WHERE = {
    "Scene": "scene",
    "IngestSettings": "ingest", "RunAnalysis": "ingest", "analyse_run": "ingest", "write_run": "ingest",
    "load_steps": "ingest",
    "Simulation": "simulate", "Artefacts": "simulate",
    "water_density": "fluid", "water_viscosity": "fluid", "water_properties": "fluid",
}

__all__ = list(_WHERE)


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
