"""The lab layer: run metadata with units, instrument logs, per-step flow rates, synthetic runs.

``beadflow.lab.ingest.ingest`` and ``beadflow.lab.simulate.simulate`` are the two entry points
(their modules keep those names, so they are not re-exported here).

>>> from beadflow.lab import Scene, load_steps                     # doctest: +SKIP
>>> scene, steps = load_steps("out/rigid-syringe")                 # doctest: +SKIP
>>> scene.groups(2.5e4, steps["p_inlet_Pa"])["P"]                  # doctest: +SKIP
"""
from __future__ import annotations

from beadflow.lab.fluid import water_density, water_properties, water_viscosity
from beadflow.lab.ingest import IngestSettings, RunAnalysis, analyse_run, load_steps, write_run
from beadflow.lab.scene import Scene
from beadflow.lab.simulate import Artefacts, Simulation

__all__ = ["Scene", "IngestSettings", "RunAnalysis", "analyse_run", "write_run", "load_steps", "Simulation",
           "Artefacts", "water_density", "water_viscosity", "water_properties"]
