"""The lab pipeline of ``pipeline.toml``: ingest -> fit -> predict -> report, each stage cached.

- :mod:`~beadflow.pipeline.config`: the schema (its ``[effects]`` table derived from the model's options
  table) and the validated :class:`Pipeline`;
- :mod:`~beadflow.pipeline.cache`: stage keys, the lock file, staleness;
- :mod:`~beadflow.pipeline.stages`: the bodies of the fit, predict and report stages;
- :mod:`~beadflow.pipeline.engine`: builds the campaign's stages and runs the stale ones.
"""
from __future__ import annotations

from beadflow.pipeline.cache import Lock, Stage, staleness
from beadflow.pipeline.config import SCHEMA, STAGE_TABLES, STAGES, Pipeline, default_pipeline_path, load
from beadflow.pipeline.engine import StageReport, build_stages, execute, run, status

__all__ = ["Lock", "Stage", "staleness", "SCHEMA", "STAGE_TABLES", "STAGES", "Pipeline", "default_pipeline_path",
           "load", "StageReport", "build_stages", "execute", "run", "status"]
