"""What the seed studies (``coverage_relaxation.py``, ``recovery_law.py``) share: the ``--seeds`` ranges and
the resumable CSV, one row appended per finished fit (a rerun skips the rows already there)."""
from __future__ import annotations

import argparse
import csv
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def seeds_of(text: str) -> list:
    """``"1-3,7"`` -> ``[1, 2, 3, 7]``."""
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def parser(doc: str, seeds: str, out: Path) -> argparse.ArgumentParser:
    """The options every seed study takes: ``--seeds`` (default ``seeds``), ``--jobs``, ``--out`` (its CSV,
    default ``out``) and ``--table-only``; a study adds its own."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--seeds", default=seeds)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", type=Path, default=out)
    ap.add_argument("--table-only", action="store_true", help="print the table of the rows in --out")
    return ap


def read_rows(out: Path) -> list:
    """The rows a study has written to ``out`` so far (none if it has not started); makes its folder."""
    out.parent.mkdir(parents=True, exist_ok=True)
    return list(csv.DictReader(out.open())) if out.exists() else []


def guarded_row(study_row, key: dict, *args) -> dict:
    """``study_row(tmp, *args)`` in a temporary folder; a failed fit is a row too (``key`` and its error): it
    counts against the study."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            return study_row(tmp, *args)
        except Exception as exc:
            return dict(key, error=f"{type(exc).__name__}: {exc}")


def append_rows(jobs, one, out: Path, fields, rows: list, line, workers: int = 1) -> None:
    """Run ``one(job)`` for every job on ``workers`` processes; append each row to ``out`` as it finishes
    (a resumed study keeps its file's columns) and to ``rows``, and print ``line(row)``."""
    print(f"load average before: {os.getloadavg()[0]:.2f}", flush=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for row in pool.map(one, jobs):
            new = not out.exists()
            columns = fields if new else next(csv.reader(out.open()))
            with out.open("a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
                if new:
                    w.writeheader()
                w.writerow(row)
            rows.append({k: str(v) for k, v in row.items()})
            print(line(row), flush=True)
    print(f"{len(jobs)} fit(s) in {time.perf_counter() - t0:.0f} s; load average after: {os.getloadavg()[0]:.2f}")
