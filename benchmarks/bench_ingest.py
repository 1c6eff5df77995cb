"""Time ``beadflow ingest``: a 2-hour generated run, and a lab-scale run of large logs.

    .venv/bin/python benchmarks/bench_ingest.py [--repeats 5] [--hours 2] [--dialect kern]
    .venv/bin/python benchmarks/bench_ingest.py --large [--repeats 3] [--pressure-mb 200] [--balance-mb 155]

Default: generates the run once with ``beadflow simulate``'s generator (every artefact on, 240 steps of
30 s cycling between 20 and 200 mbar), then ingests it ``--repeats`` times into a fresh folder each and
prints the median wall time of the whole ingest (reading, analysis, steps.csv, ingest.json, qc.png)
and of the analysis alone (target: under 5 s).

``--large`` (issue 10, item 7; target: under 2 min with the QC figure and under 1 GB of memory):
writes, in a temporary folder deleted afterwards, a run whose ESI pressure export is
``--pressure-mb`` MB and whose kern balance log is ``--balance-mb`` MB (10 Hz, 5-minute steps cycling
between 20 and 200 mbar, a flow proportional to the inlet pressure, 2 mg balance noise, 1 mg
resolution, a beaker emptied every 200 g), then runs the real command ``python -m beadflow ingest``
on it in a fresh process each repeat, and reports the median wall time and the median peak resident
memory (``ru_maxrss`` of that process, from ``os.wait4``), with and without the figure.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from beadflow.lab.ingest import IngestSettings, analyse_run, ingest  # noqa: E402
from beadflow.lab.simulate import Simulation, simulate  # noqa: E402
from tests.lab.samples import REALISTIC, scene_tables, tables, toml_text  # noqa: E402


def make_run(folder: Path, hours: float, dialect: str) -> Path:
    steps = int(round(hours * 3600 / 30))
    ladder = np.geomspace(20, 200, 10)
    pressures = [f"{p:.1f} mbar" for p in np.resize(np.concatenate([ladder, ladder[-2:0:-1]]), steps)]
    artefacts = {**REALISTIC, "emptying": "500 g"}
    tables_ = scene_tables("rigid", artefacts, pressures=pressures, changes={
        "reservoir.inner_diameter": "250 mm", "reservoir.initial_level_above_bed_top": "300 mm"},
        balance_dialect=dialect, capacity="2200 g", seed=2026)
    simulate(Simulation.from_dict(tables_, source="bench-scene.toml"), folder)
    return folder


# ------------------------------------------------------------------------------------------ large run
HOLD = 300.0  # s per step
RATE = 10.0  # Hz, pressure export
FLOW = 1.5e-3 / 20000.0  # kg/s per Pa of inlet pressure (0.075 g/s at 20 mbar... 0.75 g/s at 200 mbar)
PIECE = 200_000  # lines formatted at a time


def _write_lines(path: Path, n: int, make):
    with open(path, "wb") as fh:
        for a in range(0, n, PIECE):
            fh.write(make(a, min(n, a + PIECE)))


def make_large_run(folder: Path, pressure_mb: float, balance_mb: float, seed: int = 7) -> tuple[int, int]:
    """Write a run of about ``pressure_mb`` MB of pressure export and ``balance_mb`` MB of kern log."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    ladder = np.geomspace(20, 200, 10) * 100.0
    cycle = np.concatenate([ladder, ladder[-2:0:-1]])
    header = "Time [s]\tKenobi Ch.  1(Target)[mbar]\tKenobi Ch.  1(Read)[mbar]\tKenobi Ch.  2(Target)[mbar]\t" \
             "Kenobi Ch.  2(Read)[mbar]\tFlow 1(Read)[µl/min]\t\r\n"
    fmt = "%.4f\t%.4f\t%.4f\t0.0000\t0.0000\t%.4f\t\r\n"
    per_line = len(fmt % (180000.0, 100.0, 100.0, 5000.0))
    n_p = int(pressure_mb * 1e6 / per_line)
    duration = n_p / RATE

    def p_set(t):
        return cycle[(t // HOLD).astype(int) % len(cycle)]

    def pressure(a, b):
        t = np.arange(a, b) / RATE
        target = p_set(t)
        read = target + rng.normal(0.0, 30.0, len(t))
        flow = FLOW * target / 1000.0 * 6e10
        rows = np.column_stack([t, target / 100.0, read / 100.0, flow]).tolist()
        text = (header if a == 0 else "") + "".join(fmt % tuple(r) for r in rows)
        return text.encode("latin-1")

    _write_lines(folder / "pressure.txt", n_p, pressure)
    bfmt = "%s    %s%9.3f g\r\n"
    per_b = len(bfmt % ("2025-03-14 10:00:00.000", "+", 100.0))
    n_b = int(balance_mb * 1e6 / per_b)
    rate_b = n_b / (duration + 4.0)
    start = np.datetime64("2025-03-14T10:00:00.000")
    # cumulative mass at the start of each step, so that any slice of the log can be computed alone
    edges = np.arange(0.0, duration + HOLD + 10.0, HOLD)
    per_step = FLOW * cycle[np.arange(len(edges)) % len(cycle)]
    base = np.concatenate([[0.0], np.cumsum(per_step * HOLD)])

    def balance(a, b):
        t = -2.0 + np.arange(a, b) / rate_b
        k = np.clip((t // HOLD).astype(int), 0, len(per_step) - 1)
        cum = np.where(t < 0, 0.0, base[k] + per_step[k] * (t - k * HOLD))
        mass = np.mod(cum, 0.2) + rng.normal(0.0, 2e-6, len(t))
        grams = np.round(mass * 1e6) / 1e3
        stamps = np.datetime_as_string(start + np.round(t * 1e3).astype("timedelta64[ms]"), unit="ms")
        return "".join(bfmt % (s.replace("T", " "), "-" if g < 0 else "+", abs(g))
                       for s, g in zip(stamps.tolist(), grams.tolist())).encode("ascii")

    _write_lines(folder / "balance.txt", n_b, balance)
    t = tables(**{"pressure.read_column": "Kenobi Ch. 1(Read)", "reservoir.refilled": True,
                  "run.id": "large-run"})
    (folder / "run.toml").write_text(toml_text(t))
    return n_p, n_b


def run_cli(run: Path, out: Path, *extra: str) -> tuple[float, float, float, str]:
    """Wall time (s), CPU time (s), peak RSS (MB), of that process alone, and stdout of ``python -m beadflow
    ingest``."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "beadflow", "ingest", str(run), "--out", str(out), *extra],
                            stdout=open(out.parent / "stdout.txt", "wb"), stderr=open(out.parent / "stderr.txt", "wb"),
                            env=env, cwd=ROOT)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, so Popen must not wait again
    if proc.returncode != 0:
        raise SystemExit(f"ingest failed: {(out.parent / 'stderr.txt').read_text()}")
    cpu = usage.ru_utime + usage.ru_stime
    return wall, cpu, usage.ru_maxrss / 1024.0, (out.parent / "stdout.txt").read_text().strip()


def large(args) -> None:
    with tempfile.TemporaryDirectory(prefix="bench-ingest-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        n_p, n_b = make_large_run(tmp / "run", args.pressure_mb, args.balance_mb)
        sizes = [(tmp / "run" / f).stat().st_size / 1e6 for f in ("pressure.txt", "balance.txt")]
        print(f"large run: pressure export {sizes[0]:.0f} MB ({n_p} lines), balance log {sizes[1]:.0f} MB "
              f"({n_b} lines), {n_p / RATE / 3600:.0f} h, steps of {HOLD:g} s; written in "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
        for label, extra in (("with the QC figure", ()), ("without the figure (--no-figure)", ("--no-figure",))):
            walls, cpus, peaks = [], [], []
            for i in range(args.repeats):
                out = tmp / f"o{i}{len(extra)}" / "out"
                out.parent.mkdir()
                wall, cpu, peak, said = run_cli(tmp / "run", out, *extra)
                walls.append(wall)
                cpus.append(cpu)
                peaks.append(peak)
                print(f"  {label} #{i + 1}: {wall:.1f} s wall, {cpu:.1f} s CPU, peak RSS {peak:.0f} MB ({said}); "
                      f"load {os.getloadavg()[0]:.1f}", flush=True)
            print(f"ingest {label}: median {statistics.median(walls):.1f} s wall (min {min(walls):.1f}, max "
                  f"{max(walls):.1f}), median {statistics.median(cpus):.1f} s CPU, median peak RSS "
                  f"{statistics.median(peaks):.0f} MB over {args.repeats}; load {os.getloadavg()[0]:.1f}", flush=True)
            if args.figure_only:
                break


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--hours", type=float, default=2.0)
    parser.add_argument("--dialect", default="kern", choices=["kern", "sics", "csv"])
    parser.add_argument("--large", action="store_true", help="the lab-scale run of large logs (issue 10)")
    parser.add_argument("--pressure-mb", type=float, default=200.0)
    parser.add_argument("--balance-mb", type=float, default=155.0)
    parser.add_argument("--figure-only", action="store_true", help="with --large: skip the --no-figure runs")
    args = parser.parse_args()
    if args.large:
        large(args)
        return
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
