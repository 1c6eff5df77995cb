"""Writing a regime map: the long-form CSV with its settings, ``map.json``, figures, Parquet."""
from __future__ import annotations

import io
import json
from pathlib import Path

from beadflow.errors import InputError
from beadflow.fileio import write_bytes, write_json, write_text
from beadflow.maps.plot_regime import plot_map
from beadflow.maps.regime import RegimeMap
from beadflow.plotting import render_in_background, save_figure
from beadflow.serialize import csv_text


# ---------------------------------------------------------------------------------------------- files
def write_table(m: RegimeMap, path) -> Path:
    """Write the long-form table as CSV with the settings as ``# key: value`` header lines (atomic).

    Read it back with :func:`read_table`.
    """
    head = "".join(f"# {k}: {json.dumps(v)}\n" for k, v in m.settings.items())
    body = csv_text(m.columns())  # no pandas import: the same bytes as m.frame().to_csv
    return write_text(path, head + body)


def read_table(path):
    """Read a map CSV written by :func:`write_table`: ``(DataFrame, settings dict)``."""
    import pandas as pd

    path = Path(path)
    if not path.exists():
        raise InputError("no such file", path=path)
    settings = {}
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if not line.startswith("# "):
                break
            key, _, value = line[2:].partition(": ")
            settings[key] = json.loads(value)
    df = pd.read_csv(path, comment="#", keep_default_na=True, na_values=[""])
    return df, settings


def write_parquet(m: RegimeMap, path) -> Path | None:
    """Write the table as Parquet with the settings in its metadata, if pyarrow is installed; else None."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    table = pa.Table.from_pandas(m.frame(), preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           b"beadflow": json.dumps(m.settings).encode()})
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return write_bytes(path, buf.getvalue())


def write_map(m: RegimeMap, out_dir, *, figure=None, **plot_kw) -> dict:
    """Write ``map.png``, ``map.svg``, ``map.csv`` and ``map.json`` (and ``map.parquet`` with pyarrow).

    ``figure`` is a figure already drawn by :func:`plot_map`; otherwise one is drawn with ``plot_kw``.
    Returns the paths written, by kind.
    """
    out = Path(out_dir)
    fig = figure if figure is not None else plot_map(m, **plot_kw)
    svg = render_in_background(fig, "svg")  # drawn on another core while the PNG and the table are written
    png = save_figure(fig, out / "map.png")
    csv = write_table(m, out / "map.csv")
    js = write_json(out / "map.json", m.settings)
    paths = {"png": png, "svg": write_bytes(out / "map.svg", svg()), "csv": csv, "json": js}
    pq = write_parquet(m, out / "map.parquet")
    if pq is not None:
        paths["parquet"] = pq
    return paths

