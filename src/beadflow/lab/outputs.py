"""Shared by the lab's writers: JSON-ready values and the rule for replacing an output folder."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from beadflow.errors import InputError


def jsonable(x):
    """``x`` with numpy scalars and arrays made plain, paths made strings, NaN and infinity made None."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, Path):
        return str(x)
    return x


def check_replaceable(out_dir, marker: str, what: str) -> None:
    """Refuse to replace ``out_dir`` unless it is new, empty, or an earlier output (holding ``marker``)."""
    out = Path(out_dir)
    if not out.exists():
        return
    if not out.is_dir():
        raise InputError("exists and is not a folder", path=out)
    if any(out.iterdir()) and not (out / marker).exists():
        raise InputError(f"exists, is not empty and is not an earlier {what} (no {marker}); it would be replaced, "
                         f"so choose a new or empty folder", path=out)


def prepare_out_dir(out_dir, marker: str, what: str, inputs, input_kind: str = "input") -> None:
    """Refuse an output folder under ``data/raw/``, inside or around an input folder, or holding other
    content than an earlier output of the same kind (``marker``)."""
    out = Path(out_dir).resolve()
    parts = out.parts
    if any(parts[i:i + 2] == ("data", "raw") for i in range(len(parts) - 1)):
        raise InputError("refusing to write under data/raw/ (raw data are read-only); choose another --out",
                         path=out_dir)
    for folder in inputs:
        f = Path(folder).resolve()
        if out == f or f in out.parents or out in f.parents:
            raise InputError(f"the output folder overlaps the {input_kind} folder {f}; choose another --out",
                             path=out_dir)
    check_replaceable(out_dir, marker, what)
