"""Files and tables of steady results: the model returns data (:class:`~beadflow.model.result.SteadyResult`),
this module writes and reads it (atomically, through :mod:`beadflow.fileio`).

>>> from beadflow.results_io import save_result, load_result, to_table   # doctest: +SKIP
>>> save_result(r, "out/r.npz"); back = load_result("out/r.npz")          # doctest: +SKIP

Every table beadflow writes as CSV (ingest's steps, the fit's and the prediction's tables, a map) also
goes to Parquet with :func:`write_parquet` / :func:`tables_to_parquet` and back with :func:`read_parquet`,
with the optional ``parquet`` extra (``pip install -e ".[parquet]"``: pyarrow).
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


PARQUET_HINT = 'Parquet needs pyarrow: pip install -e ".[parquet]"'


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise InputError(PARQUET_HINT) from None
    return pa, pq


def write_parquet(df, path, metadata: dict | None = None) -> Path:
    """Write a table (pandas DataFrame) as Parquet, atomically, with ``metadata`` (JSON) under the key
    ``beadflow`` of its schema; the same bytes for the same table. Needs the ``parquet`` extra."""
    pa, pq = _pyarrow()
    table = pa.Table.from_pandas(df, preserve_index=False)
    if metadata is not None:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                               b"beadflow": json.dumps(metadata, sort_keys=True).encode()})
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return write_bytes(Path(path), buf.getvalue())


def read_parquet(path):
    """``(DataFrame, metadata dict)`` of a Parquet file written by :func:`write_parquet`."""
    pa, pq = _pyarrow()
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", path=path)
    table = pq.read_table(path)
    meta = (table.schema.metadata or {}).get(b"beadflow")
    return table.to_pandas(), (json.loads(meta) if meta else {})


def tables_to_parquet(folder, out_dir=None) -> list[Path]:
    """Every CSV table under ``folder`` (a stage output, or a whole ``data/processed/<campaign>``) as
    Parquet: ``x.csv`` -> ``x.parquet`` beside it, or under ``out_dir`` with the same relative path.
    ``# key: value`` header lines (a map's settings) become the file's metadata. Returns the written paths."""
    import pandas as pd

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("no such folder", path=folder)
    _pyarrow()
    written = []
    for csv in sorted(folder.rglob("*.csv")):
        meta = {}
        with open(csv, encoding="utf-8") as fh:
            for line in fh:
                if not line.startswith("# "):
                    break
                key, _, value = line[2:].rstrip("\n").partition(": ")
                try:
                    meta[key] = json.loads(value)
                except ValueError:
                    meta[key] = value
        df = pd.read_csv(csv, comment="#" if meta else None)
        dest = (Path(out_dir) / csv.relative_to(folder) if out_dir is not None else csv).with_suffix(".parquet")
        written.append(write_parquet(df, dest, meta or None))
    return written


__all__ = ["save_result", "load_result", "save_json", "to_table", "profile_table", "write_parquet", "read_parquet",
           "tables_to_parquet"]
