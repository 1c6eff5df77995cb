"""JSON-ready values: the one encoder every writer uses (results, ingest, fit, predict, report).

NaN and infinity become ``None`` (JSON has neither), numpy scalars and arrays become plain numbers
and lists, paths become strings, and a negative zero becomes zero (a flow of ``-0`` reads as a sign
error). :meth:`beadflow.model.result.SteadyResult.from_dict` turns ``None`` back into NaN.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def jsonable(x):
    """``x`` with numpy scalars and arrays made plain, paths made strings, NaN and infinity made None."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        if x.dtype.kind == "f":  # the common case of large profiles: one pass in numpy
            return np.where(np.isfinite(x), x + 0.0, None).tolist()
        return jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) + 0.0 if math.isfinite(x) else None
    if isinstance(x, Path):
        return str(x)
    return x


__all__ = ["jsonable"]
