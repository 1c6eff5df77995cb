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


#: Characters that make pandas quote a text field (the fast path leaves such tables to pandas).
_QUOTED = (",", '"', "\n", "\r")


def csv_text(frame, float_format: str = "%.12g") -> str:
    """``frame.to_csv(index=False, float_format=float_format)``, byte for byte, about twice as fast.

    Rows are formatted by one ``%`` format string per row (C-level formatting) instead of pandas'
    per-value path; missing floats are written empty, as pandas does. A table pandas would quote or
    write specially (text with commas, quotes or line breaks, missing text, other column types) goes to
    pandas itself.
    """
    columns = _row_format(frame, float_format)
    if columns is None:
        return frame.to_csv(index=False, float_format=float_format)
    cols, fmt = columns
    rows = zip(*(c.tolist() for c in cols)) if cols else iter(())
    return ",".join(str(c) for c in frame.columns) + "\n" + "".join([fmt % r + "\n" for r in rows])


def _row_format(frame, float_format):
    """The columns as arrays and the row's ``%`` format, or None where pandas would write differently."""
    if any(c in str(name) for name in frame.columns for c in _QUOTED):
        return None
    cols, fmts = [], []
    for name in frame.columns:
        s = frame[name]
        kind = s.dtype.kind
        if kind == "f":
            a = s.to_numpy(dtype=float)
            miss = np.isnan(a)
            if miss.any():
                cols.append(np.where(miss, "", np.char.mod(float_format, np.where(miss, 0.0, a))).astype(object))
                fmts.append("%s")
            else:
                cols.append(a)
                fmts.append(float_format)
        elif kind in "iub":
            cols.append(s.to_numpy())
            fmts.append("%d" if kind in "iu" else "%s")
        elif kind in "OUT" or str(s.dtype) in ("str", "string"):
            if s.isna().any():
                return None
            a = s.astype(str).to_numpy(dtype=object)
            if any(c in v for v in set(a) for c in _QUOTED):
                return None
            cols.append(a)
            fmts.append("%s")
        else:
            return None
    return cols, ",".join(fmts)
