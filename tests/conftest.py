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
