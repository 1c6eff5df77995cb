"""Helpers of the fit tests: ingesting the bundled example and small generated runs with known truth.

The session fixtures built on them (``example``, ``example_fit``, ``example_fit_dir``,
``flexible_prediction``) are in tests/conftest.py, shared with the fit CLI's tests.
"""
from __future__ import annotations

from pathlib import Path

from beadflow.lab.ingest import IngestSettings, analyse_run, write_run
from tests.lab.samples import REALISTIC, make_run

EXAMPLE = Path(__file__).resolve().parents[2] / "data" / "raw" / "example"
TRUE_PHI, TRUE_E_S = 0.15, 2.5e4


def ingest_to(run_dir, out_dir) -> Path:
    """Ingest ``run_dir`` into ``out_dir`` (no figure) and return ``out_dir``."""
    return write_run(analyse_run(run_dir, IngestSettings(figure=False)), out_dir)


def generated(tmp, kind="rigid", seed=1, artefacts=REALISTIC, **simulate_keys):
    """Simulate a run of the paper's set-up into ``tmp/run``, ingest it into ``tmp/out``; return (out, truth)."""
    tmp = Path(tmp)
    folder, truth = make_run(tmp / "run", kind, artefacts, seed, **simulate_keys)
    return ingest_to(folder, tmp / "out"), truth
