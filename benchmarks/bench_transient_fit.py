"""Time ``beadflow fit --transient`` (the permeability factor from the within-step relaxations) and what
its resolution buys.

    .venv/bin/python benchmarks/bench_transient_fit.py [--repeats 3] [--cells 24,32,48] [--reference 96]

Generates one SYNTHETIC run (the tests' paper set-up with 0.5 mm beads, six steps of 20 s from 20 to
2000 mbar, a true permeability factor of 1.5, balance noise 2 mg; seed 2), ingests it and fits ``Phi``
and ``E_s`` with the holds checked, once. Then, for each number of cells of the time-dependent model,
the median wall and CPU time of :func:`beadflow.fit.relaxation.fit_relaxation` (with the profiles of all
three parameters, as ``beadflow fit --transient``) over ``--repeats`` runs, the fit's own evaluations
(``nfev``) and all model runs with the profiles, the CPU time per model run, and the fitted values' differences from a fit at
``--reference`` cells (in units of their standard errors: what the resolution costs in accuracy). Quote
the machine load (printed) with the numbers.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "src"))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from beadflow.fit import FitSettings  # noqa: E402
from beadflow.fit.campaign import fit_campaign  # noqa: E402
from beadflow.fit.relaxation import fit_relaxation  # noqa: E402
from tests.fit.conftest import generated  # noqa: E402

RUN = dict(seed=2, artefacts={"settling": True, "resolution": "1 mg", "noise": "2 mg"},
           changes={"bed.bead_diameter": "0.5 mm"}, hold="20 s", transient="on", permeability_factor=1.5,
           pressures=["20 mbar", "60 mbar", "150 mbar", "400 mbar", "1000 mbar", "2000 mbar"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cells", default="24,32,48")
    ap.add_argument("--reference", type=int, default=96)
    args = ap.parse_args(argv)
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        out, truth = generated(Path(tmp), **RUN)
        steady = fit_campaign(out, FitSettings(all_steps=True, sigmas=(), scan_points=(16, 17))).steady
        print(f"steady fit: {steady.headline()}")
        ref = fit_relaxation(steady, cells=args.reference, rtol=1e-7)
        print(f"reference ({args.reference} cells, rtol 1e-7): {ref.headline()} [{ref.elapsed_s:.1f} s, {ref.nfev} evaluations]")
        print("       " + "; ".join(ref.interval_lines()))
        print("cells  median_s  cpu_s  nfev  runs  cpu s/run  dPhi/se  dE_s/se  dk/se   k_factor")
        for cells in (int(c) for c in args.cells.split(",")):
            times, cpus, pf = [], [], None
            for _ in range(args.repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                pf = fit_relaxation(steady, cells=cells)
                times.append(time.perf_counter() - t0)
                cpus.append(time.process_time() - c0)
            med, cpu = statistics.median(times), statistics.median(cpus)
            d = [(pf.values[k] - ref.values[k]) / ref.stderr[k] for k in ("Phi", "E_s_Pa", "k_factor")]
            print(f"{cells:5d}  {med:8.2f}  {cpu:5.2f}  {pf.nfev:4d}  {pf.evaluations:4d}  {cpu / pf.evaluations:9.3f}"
                  f"  {d[0]:+7.3f}  {d[1]:+7.3f}  {d[2]:+6.3f}  {pf.k_factor:.4f} +/- {pf.stderr['k_factor']:.3f}")
            print("       " + "; ".join(pf.interval_lines()))
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
