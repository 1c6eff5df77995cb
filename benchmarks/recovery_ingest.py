"""How well ``beadflow ingest`` recovers generated runs: flow and inlet pressure against the truth, and
how often the level-shift test fires on clean runs and finds injected shifts.

    .venv/bin/python benchmarks/recovery_ingest.py [--seeds 20] [--shift-g 0.5] [--hold "30 s"] [--steps 10]

For each seed, generates the realistic rigid run (20 to 2000 mbar) and flexible run (20 to 300 mbar)
of the lab tests (10 steps of 30 s, every artefact on), ingests them and compares every steady
step with ``truth.json``: relative flow error against the window's mean flow and against the steady
model flow, the error in standard errors, and the relative inlet-pressure error.

Level shifts (issue 10): on these clean runs, the share of windows flagged ``level-shift`` is the
false-alarm rate. Then, in each run, every kern/sics reading after the middle of one window (the step
with the largest flow, or the next one) is shifted by ``--shift-g`` grams; the report gives how often
that window is flagged, its flow error with the test (the window split at the shift) and without it
(``shift_z = inf``, today's behaviour before the test).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from beadflow.lab.ingest import IngestSettings, analyse_run  # noqa: E402
from tests.lab.conftest import FLEXIBLE  # noqa: E402
from tests.lab.samples import REALISTIC, make_run  # noqa: E402

QUICK = IngestSettings(figure=False)
_STAMP = re.compile(rb"^(\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2}\.\d{3})")
_KERN = re.compile(rb"^(?P<head>\S+ \S+) +(?P<sign>[+-]) *(?P<value>\d+\.\d+) (?P<unit>[g ])$")
_SICS = re.compile(rb"^(?P<head>\S+ \S+ S [SD]) +(?P<value>-?\d+\.\d+) g$")


def shift_balance(folder: Path, truth: dict, t_shift: float, grams: float) -> None:
    """Add ``grams`` to every reading of ``balance.txt`` logged after ``t_shift`` (pressure clock)."""
    start = pd.Timestamp("2025-03-14 10:00:00")
    offset = truth["clock_offset_s"]
    path = folder / "balance.txt"
    out = []
    for line in path.read_bytes().split(b"\r\n"):
        m = _STAMP.match(line)
        if m and (pd.Timestamp(m.group(1).decode()) - start).total_seconds() - offset > t_shift:
            k = _KERN.match(line)
            s = _SICS.match(line)
            if k:
                g = float((k["sign"] + k["value"]).decode()) + grams
                line = k["head"] + f" {'-' if g < 0 else '+':>4}{abs(g):>9.3f} ".encode() + k["unit"]
            elif s:
                g = float(s["value"].decode()) + grams
                line = s["head"] + f" {g:>10.3f} g".encode()
        out.append(line)
    path.write_bytes(b"\r\n".join(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--shift-g", type=float, default=0.5)
    parser.add_argument("--hold", default=None, help="hold of each step (default the lab tests' 30 s); long holds "
                        "are the long logs where a scan statistic has most chances to fire")
    parser.add_argument("--steps", type=int, default=None, help="pressure steps per run (default 10)")
    parser.add_argument("--no-shift", action="store_true", help="only the false-alarm rate on clean runs")
    args = parser.parse_args()
    keys = {k: v for k, v in (("hold", args.hold), ("steps", args.steps)) if v is not None}
    for kind, artefacts, dialect in (("rigid", REALISTIC, "kern"), ("flexible", FLEXIBLE, "sics")):
        rows, alarms, windows, found, err_on, err_off = [], 0, 0, 0, [], []
        with tempfile.TemporaryDirectory() as tmp:
            for seed in range(args.seeds):
                folder, truth = make_run(Path(tmp) / f"{kind}-{seed}", kind, artefacts, seed, balance_dialect=dialect,
                                         **keys)
                table = analyse_run(folder, QUICK).table
                true = pd.DataFrame(truth["steps"])
                alarms += int(table["flags"].str.contains("level-shift").sum())
                windows += len(table)
                rows.append(pd.DataFrame({
                    "steady": table["steady"],
                    "rel": table["q_m3_per_s"] / true["q_window_mean_m3_per_s"] - 1,
                    "rel_model": table["q_m3_per_s"] / true["q_steady_m3_per_s"] - 1,
                    "z": (table["q_m3_per_s"] - true["q_window_mean_m3_per_s"]) / table["q_stderr_m3_per_s"],
                    "p": table["p_inlet_Pa"] / true["p_inlet_Pa"] - 1}))
                if args.no_shift:
                    continue
                steady = table.index[table["steady"] & ~table["flags"].str.contains("beaker-emptied")]
                k = int(table.loc[steady, "q_m3_per_s"].idxmax()) if len(steady) else len(table) - 1
                shift_balance(folder, truth, 0.5 * (true["t_start_s"][k] + true["t_end_s"][k]), args.shift_g)
                on = analyse_run(folder, QUICK).table
                off = analyse_run(folder, dataclasses.replace(QUICK, shift_z=math.inf)).table
                found += "level-shift" in on["flags"][k].split(";")
                q_true = true["q_window_mean_m3_per_s"][k]
                err_on.append(on["q_m3_per_s"][k] / q_true - 1)
                err_off.append(off["q_m3_per_s"][k] / q_true - 1)
        r = pd.concat(rows)
        s = r[r["steady"]]
        print(f"{kind} ({dialect}): {len(s)} of {len(r)} steps steady over {args.seeds} seeds; "
              f"max |q error| {s['rel'].abs().max():.2%} (vs steady model {s['rel_model'].abs().max():.2%}); "
              f"|z| > 3 in {np.mean(s['z'].abs() > 3):.1%}, std of z {s['z'].std():.2f}; "
              f"max |p_inlet error| {s['p'].abs().max():.3%}")
        print(f"  level-shift false alarms on the clean runs: {alarms} of {windows} windows ({alarms / windows:.2%})")
        if args.no_shift:
            continue
        print(f"  a {args.shift_g:g} g shift mid-window: flagged in {found} of {args.seeds} runs; flow error "
              f"median {np.median(np.abs(err_on)):.2%} (max {np.max(np.abs(err_on)):.2%}) with the test, "
              f"median {np.median(np.abs(err_off)):.2%} (max {np.max(np.abs(err_off)):.2%}) without it")


if __name__ == "__main__":
    main()
