"""Ingested runs shared by the fit tests: the bundled example and small generated runs with known truth."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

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


@pytest.fixture(scope="session")
def example(tmp_path_factory):
    """The bundled example ingested: ``{"rigid": out_dir, "flexible": out_dir}`` and their truth."""
    base = tmp_path_factory.mktemp("example")
    out = {"rigid": ingest_to(EXAMPLE / "rigid-syringe", base / "rigid-syringe"),
           "flexible": ingest_to(EXAMPLE / "silicone-sleeve", base / "silicone-sleeve")}
    truth = {k: json.loads((EXAMPLE / name / "truth.json").read_text())
             for k, name in (("rigid", "rigid-syringe"), ("flexible", "silicone-sleeve"))}
    return out, truth


@pytest.fixture(scope="session")
def example_fit(example):
    from beadflow.fit import fit_rigid

    return fit_rigid(example[0]["rigid"])


@pytest.fixture(scope="session")
def example_fit_dir(example_fit, tmp_path_factory):
    return example_fit.save(tmp_path_factory.mktemp("fit") / "fit")


@pytest.fixture(scope="session")
def flexible_prediction(example, example_fit_dir):
    from beadflow.fit import predict

    return predict(example_fit_dir, example[0]["flexible"], kind="flexible", n_samples=200, seed=0)
