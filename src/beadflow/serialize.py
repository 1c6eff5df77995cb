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

    ``frame`` is a pandas DataFrame, or a dict of equally long 1-D arrays (the table's columns, in
    order), written as ``pandas.DataFrame(frame)`` would be without importing pandas (a map's table
    then costs no pandas import). Rows are formatted by one ``%`` format string per row (C-level
    formatting) instead of pandas' per-value path; missing floats are written empty, as pandas does. A
    table pandas would quote or write specially (text with commas, quotes or line breaks, missing text,
    other column types) goes to pandas itself.
    """
    if isinstance(frame, dict):
        names = list(frame)
        columns = _row_format(names, lambda name: _ArrayColumn(frame[name]), float_format)
        if columns is None:
            import pandas as pd

            frame = pd.DataFrame(frame)
    else:
        names = list(frame.columns)
        columns = _row_format(names, frame.__getitem__, float_format)
    if columns is None:
        return frame.to_csv(index=False, float_format=float_format)
    cols, fmt = columns
    rows = zip(*(c.tolist() for c in cols)) if cols else iter(())
    return ",".join(str(c) for c in names) + "\n" + "".join([fmt % r + "\n" for r in rows])


class _ArrayColumn:
    """The few Series methods :func:`_row_format` uses, on a 1-D numpy array (text: str or object)."""

    def __init__(self, a):
        self.a = np.asarray(a)
        self.dtype = self.a.dtype if self.a.dtype.kind != "U" else np.dtype(object)

    def to_numpy(self, dtype=None):
        return self.a if dtype is None else self.a.astype(dtype)

    def isna(self):
        missing = any(v is None or (isinstance(v, float) and math.isnan(v)) for v in self.a.tolist())
        return np.array([missing])

    def astype(self, _str):
        return _ArrayColumn(np.array([str(v) for v in self.a.tolist()], dtype=object))


def _row_format(names, column, float_format):
    """The columns as arrays and the row's ``%`` format, or None where pandas would write differently."""
    if any(c in str(name) for name in names for c in _QUOTED):
        return None
    cols, fmts = [], []
    for name in names:
        s = column(name)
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
