"""Files and tables of steady results: the model returns data (:class:`~beadflow.model.result.SteadyResult`),
this module writes and reads it (atomically, through :mod:`beadflow.fileio`).

>>> from beadflow.results_io import save_result, load_result, to_table   # doctest: +SKIP
>>> save_result(r, "out/r.npz"); back = load_result("out/r.npz")          # doctest: +SKIP
"""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from beadflow.errors import InputError
from beadflow.fileio import write_bytes, write_json
from beadflow.model.result import FIELD_DTYPES, PROFILE_FIELDS, SCALAR_FIELDS, SteadyResult

KIND = "beadflow.SteadyResult"


def save_result(r: SteadyResult, path) -> Path:
    """Save to ``.npz`` (arrays) with the metadata as JSON inside; :func:`load_result` reads it back."""
    path = Path(path)
    arrays = {name: np.asarray(getattr(r, name)) for name in SCALAR_FIELDS}
    arrays = {k: (v.astype(str) if v.dtype == object else v) for k, v in arrays.items()}
    for k, v in r.profiles.items():
        arrays[f"profile_{k}"] = np.asarray(v)
    if r.z is not None:
        arrays["z"] = np.asarray(r.z)
    meta = dict(wall=r.wall, method=r.method, effects=r.effects, options=r.options, rtol=r.rtol,
                elapsed_s=r.elapsed_s, warnings=r.warnings, scalar=not np.ndim(r.Q), kind=KIND, version=1)
    arrays["__meta__"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return write_bytes(path, buf.getvalue())


def load_result(path) -> SteadyResult:
    """Read a result written by :func:`save_result`."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", path=path)
    with np.load(path, allow_pickle=False) as data:
        if "__meta__" not in data.files:
            raise InputError(f"not a {KIND} file (no metadata)", path=path)
        meta = json.loads(str(data["__meta__"]))
        kw = {}
        for name in SCALAR_FIELDS:
            v = data[name].astype(FIELD_DTYPES[name])
            kw[name] = v.item() if meta["scalar"] else v
        profiles = {k[len("profile_"):]: data[k] for k in data.files if k.startswith("profile_")}
        z = data["z"] if "z" in data.files else None
    return SteadyResult(**kw, wall=meta["wall"], method=meta["method"], effects=meta["effects"],
                        options=meta["options"], rtol=meta["rtol"], elapsed_s=meta["elapsed_s"],
                        warnings=meta["warnings"], z=z, profiles=profiles)


def save_json(r: SteadyResult, path, profiles: bool = False) -> Path:
    """Write :meth:`SteadyResult.to_dict` as JSON (atomic)."""
    return write_json(path, r.to_dict(profiles=profiles))


def to_table(r: SteadyResult):
    """One row per point: inputs, flow rates and diagnostics (pandas), plus the wall and method."""
    import pandas as pd

    df = pd.DataFrame({name: np.ravel(np.asarray(getattr(r, name))) for name in SCALAR_FIELDS})
    df["wall"] = r.wall
    df["method"] = r.method
    return df


def profile_table(r: SteadyResult):
    """Profiles of a single point as a table ``z, phi, chi, p, D_z, u_z, eps_zz`` (pandas)."""
    import pandas as pd

    if np.ndim(r.Q):
        raise TypeError("profile_table() needs a single point: index the batch result first")
    if not r.profiles:
        raise ValueError("this result kept no profiles (solve(..., profiles=True) keeps them)")
    data = {"z": np.asarray(r.z)}
    data.update({k: np.asarray(r.profiles[k]) for k in PROFILE_FIELDS})
    return pd.DataFrame(data)


__all__ = ["save_result", "load_result", "save_json", "to_table", "profile_table"]
