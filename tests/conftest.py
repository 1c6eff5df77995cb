import contextlib
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA_RAW = ROOT / "data" / "raw"


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", default=False,
                     help="also run the end-to-end tests marked slow (the README's test command and CI do)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow"):
        return
    keep, slow = [], []
    for item in items:
        (slow if item.get_closest_marker("slow") else keep).append(item)
    if slow:
        config.hook.pytest_deselected(items=slow)
        items[:] = keep


@pytest.fixture(autouse=True)
def _no_runtime_warnings_as_errors():
    # numpy warnings inside the solvers are handled explicitly; keep test output readable
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


# ------------------------------------------------------------------------------------------ fit
# The bundled example ingested, fitted and predicted: built once per test run (under pytest-xdist too:
# the first worker builds each under a file lock in the run's common temporary folder, the others read
# it), shared by tests/fit and tests/integration/test_fit_cli.py. Tests copy these folders before
# changing anything in them.
def _shared_root(tmp_path_factory) -> Path:
    import os

    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@contextlib.contextmanager
def _locked(path: Path):
    try:
        import fcntl
    except ImportError:  # no POSIX locks: each worker builds its own
        yield
        return
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def shared(tmp_path_factory, name: str, build):
    """``build(folder)`` once per test run; its (picklable) value is kept in ``folder``'s pickle."""
    import pickle

    root = _shared_root(tmp_path_factory)
    folder = root / f"shared-{name}"
    done = folder / "value.pickle"
    with _locked(root / f"shared-{name}.lock"):
        if done.exists():
            return pickle.loads(done.read_bytes())
        folder.mkdir(exist_ok=True)
        value = build(folder)
        done.write_bytes(pickle.dumps(value))
        return value


@pytest.fixture(scope="session")
def example(tmp_path_factory):
    """The bundled example ingested (no figure): ``({"rigid": out_dir, "flexible": out_dir}, truth)``."""
    import json

    from tests.fit.conftest import EXAMPLE, ingest_to

    def build(folder):
        out = {"rigid": ingest_to(EXAMPLE / "rigid-syringe", folder / "rigid-syringe"),
               "flexible": ingest_to(EXAMPLE / "silicone-sleeve", folder / "silicone-sleeve")}
        truth = {k: json.loads((EXAMPLE / name / "truth.json").read_text())
                 for k, name in (("rigid", "rigid-syringe"), ("flexible", "silicone-sleeve"))}
        return out, truth

    return shared(tmp_path_factory, "example", build)


@pytest.fixture(scope="session")
def example_fit(example, tmp_path_factory):
    from beadflow.fit import fit_rigid

    return shared(tmp_path_factory, "example-fit", lambda _: fit_rigid(example[0]["rigid"]))


@pytest.fixture(scope="session")
def example_fit_dir(example_fit, tmp_path_factory):
    return shared(tmp_path_factory, "example-fit-dir", lambda folder: example_fit.save(folder / "fit"))


@pytest.fixture(scope="session")
def flexible_prediction(example, example_fit_dir, tmp_path_factory):
    from beadflow.fit import predict

    # 200 draws for a band worth testing; a 40-point grid (12 of them sampled) for the curve checks
    return shared(tmp_path_factory, "flexible-prediction", lambda _: predict(
        example_fit_dir, example[0]["flexible"], kind="flexible", n_samples=200, seed=0, n_grid=40, band_grid=12))
