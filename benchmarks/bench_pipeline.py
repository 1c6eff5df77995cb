"""Time the whole example campaign: `beadflow run` from nothing (all stages) and when up to date.

    .venv/bin/python benchmarks/bench_pipeline.py [--repeats 3]

Copies the bundled example into a temporary folder each time (the repository is not touched) and
reports the median wall time of a full run (target < 60 s on the 2-core machine) and of a second,
skipping run, with the time of each stage from the first repeat.
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from beadflow import pipeline  # noqa: E402


def campaign(where: Path) -> Path:
    shutil.copytree(ROOT / "data" / "raw" / "example", where / "raw")
    text = (ROOT / "pipeline.toml").read_text().replace('raw = "data/raw/example"', 'raw = "raw"')
    text = text.replace('processed = "data/processed/example"', 'processed = "processed"')
    (where / "pipeline.toml").write_text(text)
    return where / "pipeline.toml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    full, again, stages = [], [], None
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            path = campaign(Path(tmp))
            t0 = time.perf_counter()
            reports = pipeline.run(path, say=lambda m: None)
            full.append(time.perf_counter() - t0)
            stages = stages or reports
            t0 = time.perf_counter()
            pipeline.run(path, say=lambda m: None)
            again.append(time.perf_counter() - t0)
    print(f"full run (all {len(stages)} stages): median {statistics.median(full):.1f} s over {len(full)} "
          f"(min {min(full):.1f}, max {max(full):.1f})")
    print(f"second run (all skipped): median {statistics.median(again):.2f} s")
    for r in stages:
        print(f"  {r.name:28s} {r.seconds:6.1f} s")


if __name__ == "__main__":
    main()
