"""Time the solver where issue 12 asks: single calls, a batch, beyond the edge, the CLI start.

    .venv/bin/python benchmarks/bench_solver.py                  # this checkout (PYTHONPATH decides)
    PYTHONPATH=/tmp/before/src .venv/bin/python benchmarks/bench_solver.py   # an older tree, same script

Prints one JSON object: medians (ms) of

- ``scalar_panel``: single ``solve`` calls at rtol 1e-8 over the membrane cases of the bench panel as it
  was before issue 12 (:data:`CASES`; median over cases of each case's median over repeats), with the
  compiled kernel (``kernel``: whether it is built) and, interleaved in the same run, with
  ``BEADFLOW_KERNEL=numpy`` (``scalar_panel_numpy``);
- ``batch_1000``: one call with 1000 points (P log-spaced 1e-3..1e3 at S = 1e4), per point;
- ``beyond_edge_first`` / ``beyond_edge_again``: a point with no steady state (S = 1, P = 1.5), the first
  call in a fresh process and the same call repeated (loops of single calls along a curve);
- ``near_edge``: S = 1, P = 1.3 (just below the edge; "not-converged" before issue 12);
- ``help_wall`` and ``import_wall``: ``beadflow --help`` and ``python -c "import beadflow"`` wall time,
  fresh processes;
and the load average (the machine is shared: quote it with any figure).
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


#: (name, P, L, S): the membrane cases of beadflow.bench.PANEL before issue 12 (T = 1e-4, Phi = 0.05).
CASES = (("rigid-like", 10.0, 0.0, 1e7), ("plateau", 890.0, 0.0, 1e7), ("breakthrough", 890.0, 0.0, 1e4),
         ("soft-wall super-Darcy", 0.1, 0.0, 0.2), ("gravity-driven", 0.0, 1350.0, 1e4))


def median_ms(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(ts)


def fresh(code, repeats=5):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(code, check=False, capture_output=True)
        ts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(ts)


def first_call(code):
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def main():
    import numpy as np

    from beadflow.model import kernel
    from beadflow.model.solve import solve

    res = {"load_before": os.getloadavg()[0], "kernel": kernel.available()}
    per_case, per_case_np = [], []
    for _, P, L, S in CASES:
        kw = {"L": L, "S": S, "T": 1e-4, "Phi": 0.05, "rtol": 1e-8, "profiles": False}
        solve(P, **kw)
        ts, ts_np = [], []
        for _ in range(21):  # interleaved: the same load for both
            ts.append(median_ms(lambda P=P, kw=kw: solve(P, **kw), 1))
            os.environ["BEADFLOW_KERNEL"] = "numpy"
            ts_np.append(median_ms(lambda P=P, kw=kw: solve(P, **kw), 1))
            del os.environ["BEADFLOW_KERNEL"]
        per_case.append(statistics.median(ts))
        per_case_np.append(statistics.median(ts_np))
    res["scalar_panel"] = statistics.median(per_case)
    res["scalar_panel_numpy"] = statistics.median(per_case_np)
    res["scalar_per_case"] = dict(zip([c[0] for c in CASES], per_case))
    res["scalar_per_case_numpy"] = dict(zip([c[0] for c in CASES], per_case_np))
    P = np.logspace(-3, 3, 1000)
    solve(P[:10], S=1e4, rtol=1e-8, profiles=False)
    res["batch_1000_per_point"] = median_ms(lambda: solve(P, S=1e4, rtol=1e-8, profiles=False), 5) / 1000
    code = ("import time; from beadflow.model.solve import solve; solve(0.5, S=2.0);"
            "t=time.perf_counter(); solve({P}, S=1.0, errors='flag'); print(time.perf_counter()-t)")
    res["beyond_edge_first"] = statistics.median(1e3 * first_call(code.format(P=1.5)) for _ in range(3))
    solve(1.5, S=1.0, errors="flag")
    res["beyond_edge_again"] = median_ms(lambda: solve(1.5, S=1.0, errors="flag"), 11)
    res["near_edge_first"] = statistics.median(1e3 * first_call(code.format(P=1.3)) for _ in range(3))
    res["near_edge_status"] = str(solve(1.3, S=1.0, errors="flag").status)
    exe = os.path.join(os.path.dirname(sys.executable), "beadflow")
    res["help_wall"] = fresh([exe, "--help"])
    res["import_wall"] = fresh([sys.executable, "-c", "import beadflow"])
    res["python_wall"] = fresh([sys.executable, "-c", "pass"])
    res["load_after"] = os.getloadavg()[0]
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
