"""Time ``beadflow ingest`` on a 2-hour run sampled at 10 Hz in both logs (target: under 5 s).

    .venv/bin/python benchmarks/bench_ingest.py [--repeats 5] [--hours 2] [--dialect kern]

Generates the run once with ``beadflow simulate``'s generator (every artefact on, 240 steps of 30 s
cycling between 20 and 200 mbar), then ingests it ``--repeats`` times into a fresh folder each and
prints the median wall time of the whole ingest (reading, analysis, steps.csv, ingest.json, qc.png)
and of the analysis alone.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from beadflow.lab.ingest import IngestSettings, analyse_run, ingest  # noqa: E402
from beadflow.lab.simulate import Simulation, simulate  # noqa: E402
from tests.lab.samples import REALISTIC, scene_tables  # noqa: E402


def make_run(folder: Path, hours: float, dialect: str) -> Path:
    steps = int(round(hours * 3600 / 30))
    ladder = np.geomspace(20, 200, 10)
    pressures = [f"{p:.1f} mbar" for p in np.resize(np.concatenate([ladder, ladder[-2:0:-1]]), steps)]
    artefacts = {**REALISTIC, "emptying": "500 g"}
    tables = scene_tables("rigid", artefacts, pressures=pressures, changes={
        "reservoir.inner_diameter": "250 mm", "reservoir.initial_level_above_bed_top": "300 mm"},
        balance_dialect=dialect, capacity="2200 g", seed=2026)
    simulate(Simulation.from_dict(tables, source="bench-scene.toml"), folder)
    return folder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--hours", type=float, default=2.0)
    parser.add_argument("--dialect", default="kern", choices=["kern", "sics", "csv"])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        run = make_run(tmp / "run", args.hours, args.dialect)
        made = time.perf_counter() - t0
        balance = run / ("balance.csv" if args.dialect == "csv" else "balance.txt")
        lines = [sum(1 for _ in open(p, "rb")) for p in (run / "pressure.txt", balance)]
        full, alone = [], []
        for i in range(args.repeats):
            t0 = time.perf_counter()
            ingest(run, tmp / f"out{i}")
            full.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            analysis = analyse_run(run, IngestSettings(figure=False))
            alone.append(time.perf_counter() - t0)
        steady = int(analysis.table["steady"].sum())
        print(f"run: {args.hours:g} h, {len(analysis.table)} steps ({steady} steady), pressure export {lines[0]} "
              f"lines, balance log {lines[1]} lines ({args.dialect}); generated in {made:.1f} s")
        print(f"ingest (read + analyse + write, figure included): median {statistics.median(full):.2f} s "
              f"over {args.repeats} (min {min(full):.2f}, max {max(full):.2f})")
        print(f"analysis alone: median {statistics.median(alone):.2f} s")


if __name__ == "__main__":
    main()
