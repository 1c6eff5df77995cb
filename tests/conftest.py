import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA_RAW = ROOT / "data" / "raw"


@pytest.fixture(autouse=True)
def _no_runtime_warnings_as_errors():
    # numpy warnings inside the solvers are handled explicitly; keep test output readable
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield
