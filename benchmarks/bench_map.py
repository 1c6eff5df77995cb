"""Time regime maps end to end: compute, draw with all overlays, write PNG, SVG, CSV and JSON.

    .venv/bin/python benchmarks/bench_map.py                 # 100 x 100 (median of 5) and 400 x 400 (once)
    .venv/bin/python benchmarks/bench_map.py --sizes 100 --repeats 3 --workers 2

Targets on the 2-core development machine (issue 12): 100 x 100 under 1.5 s, 400 x 400 under 15 s, memory
under 2 GB. BLAS runs single-threaded here and in the workers (as ``beadflow map`` does: two workers on two
cores, each with a multi-threaded BLAS, fight over the cores in the edge's dense solves).
The map is the paper's: (P, S) plane at L = 0, T = 1e-4, Phi = 0.05, P in [1e-5, 1e6], S in [1e-2, 1e7],
with four flow-rate transects and every overlay (strain contours, strain > 20 %, contact failure,
phi <= Phi edge). Memory is the peak resident set of this process and of the largest worker process
(``resource.getrusage``); their sum over all workers bounds the total. The load average is printed
because the machine is shared: other jobs slow the timings down.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import tempfile
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads, here and in the workers

import beadflow  # noqa: F401
from beadflow.maps import compute_map, plot_map, write_map

TRANSECTS = (0.1, 10.0, 1e4, 1e6)


def run_once(n: int, workers, out_dir) -> dict:
    import matplotlib.pyplot as plt

    t0 = time.perf_counter()
    m = compute_map("P-S", L=0.0, T=1e-4, Phi=0.05, resolution=n, transects=TRANSECTS, workers=workers)
    t1 = time.perf_counter()
    fig = plot_map(m)
    t2 = time.perf_counter()
    write_map(m, out_dir, figure=fig)  # as beadflow map: PNG, SVG (drawn in a forked child meanwhile), CSV, JSON
    t3 = time.perf_counter()
    plt.close(fig)
    return {"compute_s": t1 - t0, "plot_s": t2 - t1, "write_s": t3 - t2, "total_s": t3 - t0, "counts": m.counts()}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 400])
    ap.add_argument("--repeats", type=int, default=5, help="Repeats of sizes up to 200 (the median is reported).")
    ap.add_argument("--workers", type=int, default=None, help="Local worker processes (default all cores).")
    ap.add_argument("--json", default=None, help="Also write the results to this JSON file.")
    args = ap.parse_args(argv)
    results = {"cpu_count": os.cpu_count(), "load_before": os.getloadavg(), "sizes": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            reps = [run_once(n, args.workers, tmp) for _ in range(args.repeats if n <= 200 else 1)]
            best = {k: statistics.median(r[k] for r in reps) for k in ("compute_s", "plot_s", "write_s", "total_s")}
            results["sizes"][n] = {**best, "repeats": len(reps), "all_total_s": [r["total_s"] for r in reps],
                                   "counts": reps[0]["counts"],
                                   "csv_mb": os.path.getsize(os.path.join(tmp, "map.csv")) / 1e6,
                                   "png_kb": os.path.getsize(os.path.join(tmp, "map.png")) / 1e3,
                                   "svg_kb": os.path.getsize(os.path.join(tmp, "map.svg")) / 1e3}
            print(f"{n} x {n}: total {best['total_s']:.2f} s (compute {best['compute_s']:.2f}, plot {best['plot_s']:.2f}, "
                  f"write {best['write_s']:.2f}; median of {len(reps)}; all {[round(r['total_s'], 2) for r in reps]})",
                  flush=True)
    results["load_after"] = os.getloadavg()
    results["peak_rss_main_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    results["peak_rss_worker_mb"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"peak RSS: this process {results['peak_rss_main_mb']:.0f} MB, largest worker "
          f"{results['peak_rss_worker_mb']:.0f} MB; load average before {results['load_before'][0]:.2f}, "
          f"after {results['load_after'][0]:.2f} on {os.cpu_count()} cores")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return results


if __name__ == "__main__":
    main()
