"""How well ``beadflow ingest`` recovers generated runs: flow and inlet pressure against the truth.

    .venv/bin/python benchmarks/recovery_ingest.py [--seeds 20]

For each seed, generates the realistic rigid run (20 to 2000 mbar) and flexible run (20 to 300 mbar)
of the lab tests (10 steps of 30 s, every artefact on), ingests them and compares every steady
step with ``truth.json``: relative flow error against the window's mean flow and against the steady
model flow, the error in standard errors, and the relative inlet-pressure error.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from beadflow.lab.ingest import IngestSettings, analyse_run  # noqa: E402
from tests.lab.conftest import FLEXIBLE  # noqa: E402
from tests.lab.samples import REALISTIC, make_run  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    args = parser.parse_args()
    for kind, artefacts in (("rigid", REALISTIC), ("flexible", FLEXIBLE)):
        rows = []
        with tempfile.TemporaryDirectory() as tmp:
            for seed in range(args.seeds):
                folder, truth = make_run(Path(tmp) / f"{kind}-{seed}", kind, artefacts, seed)
                table = analyse_run(folder, IngestSettings(figure=False)).table
                true = pd.DataFrame(truth["steps"])
                rows.append(pd.DataFrame({
                    "steady": table["steady"],
                    "rel": table["q_m3_per_s"] / true["q_window_mean_m3_per_s"] - 1,
                    "rel_model": table["q_m3_per_s"] / true["q_steady_m3_per_s"] - 1,
                    "z": (table["q_m3_per_s"] - true["q_window_mean_m3_per_s"]) / table["q_stderr_m3_per_s"],
                    "p": table["p_inlet_Pa"] / true["p_inlet_Pa"] - 1}))
        r = pd.concat(rows)
        s = r[r["steady"]]
        print(f"{kind}: {len(s)} of {len(r)} steps steady over {args.seeds} seeds; "
              f"max |q error| {s['rel'].abs().max():.2%} (vs steady model {s['rel_model'].abs().max():.2%}); "
              f"|z| > 3 in {np.mean(s['z'].abs() > 3):.1%}, std of z {s['z'].std():.2f}; "
              f"max |p_inlet error| {s['p'].abs().max():.3%}")


if __name__ == "__main__":
    main()
