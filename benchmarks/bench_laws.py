"""Cost of a general law against the paper's closure: one 40-point membrane batch, the same points.

    python benchmarks/bench_laws.py              # medians of 7 rounds, the laws alternated within each round
    python benchmarks/bench_laws.py --rounds 3

Each round solves the batch (``P`` from 0.1 to 100 at ``S = 1000``, ``T = 1e-4``, ``Phi = 0.05``, one
``beadflow.solve`` call, profiles off) once per law pair, in turn, so that a change in the machine's load
falls on all of them alike; CPU seconds (``time.process_time``) on one BLAS thread. The target (issue 18):
a power-law batch within 3x of the paper's closure. ``cold`` is the first call of a law in the process,
with its potential table built (once per law and ``Phi``, kept on the closure).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import numpy as np  # noqa: E402

LAWS = {
    "paper (mackenzie, kozeny-carman)": ("mackenzie", "kozeny-carman"),
    "power:n=1.5, kozeny-carman": ("power:n=1.5", "kozeny-carman"),
    "power:n=1.5, power:m=3": ("power:n=1.5", "power:m=3"),
    "power:n=2, power:m=4": ("power:n=2", "power:m=4"),
    "power:n=3, kozeny-carman (type 1)": ("power:n=3", "kozeny-carman"),
}
P = np.geomspace(0.1, 100.0, 40)
POINT = dict(S=1000.0, T=1e-4, Phi=0.05)


def run(solve, laws) -> tuple[float, np.ndarray]:
    t0 = time.process_time()
    r = solve(P, **POINT, elastic_law=laws[0], permeability_law=laws[1], profiles=False, errors="flag")
    return time.process_time() - t0, np.asarray(r.status)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    from beadflow.model.solve import solve

    with threadpool_limits(1):
        cold, times = {}, {name: [] for name in LAWS}
        for name, laws in LAWS.items():
            cold[name], status = run(solve, laws)
            if not (status == "ok").all():
                raise SystemExit(f"{name}: {np.sum(status != 'ok')} points not solved")
        for _ in range(args.rounds):
            for name, laws in LAWS.items():
                times[name].append(run(solve, laws)[0])
    base = statistics.median(times[next(iter(LAWS))])
    print(f"40-point membrane batch (P 0.1..100, S=1000, T=1e-4, Phi=0.05), medians of {args.rounds} rounds")
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    print(f"{'laws':38s} {'median s':>9s} {'ratio':>6s} {'cold s':>7s}")
    for name in LAWS:
        med = statistics.median(times[name])
        print(f"{name:38s} {med:9.3f} {med / base:6.2f} {cold[name]:7.3f}")


if __name__ == "__main__":
    main()
