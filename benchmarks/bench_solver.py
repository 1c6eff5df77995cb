"""Time the steady solver: single calls against the batch, the edge, BLAS threads, the CLI, the hostile panel.

    .venv/bin/python benchmarks/bench_solver.py                  # this checkout (PYTHONPATH decides)
    PYTHONPATH=/tmp/base/src .venv/bin/python benchmarks/bench_solver.py   # an older tree, same script
    .venv/bin/python benchmarks/bench_solver.py --hostile        # each case of beadflow.bench.HOSTILE

Prints one JSON object: medians (ms) of

- ``scalar_panel``: single ``solve`` calls at rtol 1e-8 over :data:`CASES` (median over cases of each
  case's median over repeats), and ``batch_1000_per_point``: one call with 1000 points (P log-spaced
  1e-3..1e3 at S = 1e4), per point; ``single_over_batch`` is their ratio;
- ``beyond_edge_first`` / ``beyond_edge_again``: a point with no steady state (S = 1, P = 1.5), the first
  call in a fresh process and the same call repeated; ``near_edge_first``: S = 1, P = 1.3;
- ``edge_curve_cpu_default`` / ``edge_curve_cpu_1thread``: CPU ms a point of a curve of 41 single calls
  across the edge at S = 1 (P from 0.8 to 1.2 of P*), in a fresh process with the default BLAS threads and
  with ``OPENBLAS_NUM_THREADS=1``;
- ``cli_solve_cpu`` / ``import_numpy_cpu``: CPU ms of ``beadflow solve --P 890 --S 1e4`` and of
  ``python -c "import numpy"`` as whole processes (medians of 5, alternated);
and the load average (the machine is shared: quote it with any figure). ``--hostile`` times each case of
:data:`beadflow.bench.HOSTILE` in a fresh process, wall clock ``s`` and CPU ``cpu_s`` of the decision (``worst`` names
the slowest; on this shared machine the CPU seconds are the nearer estimate of a quiet one).
"""
from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import time

#: (name, P, L, S) at T = 1e-4, Phi = 0.05: the membrane cases of beadflow.bench.PANEL.
CASES = (("rigid-like", 10.0, 0.0, 1e7), ("plateau", 890.0, 0.0, 1e7), ("breakthrough", 890.0, 0.0, 1e4),
         ("soft-wall super-Darcy", 0.1, 0.0, 0.2), ("gravity-driven", 0.0, 1350.0, 1e4))

CURVE = ("import time, numpy as np; from beadflow.model.solve import solve; solve(0.5, S=2.0);"
         "t = time.process_time(); [solve(float(P), S=1.0, errors='flag', profiles=False) "
         "for P in np.linspace(0.8, 1.2, 41) * 1.30633]; print((time.process_time() - t) / 41)")
FIRST = ("import time; from beadflow.model.solve import solve; solve(0.5, S=2.0);"
         "t = time.perf_counter(); solve({P}, S=1.0, errors='flag'); print(time.perf_counter() - t)")


def median_ms(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(ts)


def child_cpu(cmd, env=None):
    """CPU seconds (user + system) of one child process running ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=False, capture_output=True, env=env)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def run_py(code, env=None):
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    return float(out.stdout.strip().splitlines()[-1])


def main():
    import numpy as np

    from beadflow.model.solve import solve

    res = {"load_before": os.getloadavg()[0]}
    per_case = []
    for _, P, L, S in CASES:
        kw = {"L": L, "S": S, "T": 1e-4, "Phi": 0.05, "rtol": 1e-8, "profiles": False}
        solve(P, **kw)
        per_case.append(median_ms(lambda P=P, kw=kw: solve(P, **kw), 21))
    res["scalar_panel"] = statistics.median(per_case)
    res["scalar_per_case"] = dict(zip([c[0] for c in CASES], per_case))
    P = np.logspace(-3, 3, 1000)
    solve(P[:10], S=1e4, rtol=1e-8, profiles=False)
    res["batch_1000_per_point"] = median_ms(lambda: solve(P, S=1e4, rtol=1e-8, profiles=False), 5) / 1000
    res["single_over_batch"] = res["scalar_panel"] / res["batch_1000_per_point"]
    res["beyond_edge_first"] = statistics.median(1e3 * run_py(FIRST.format(P=1.5)) for _ in range(3))
    solve(1.5, S=1.0, errors="flag")
    res["beyond_edge_again"] = median_ms(lambda: solve(1.5, S=1.0, errors="flag"), 11)
    res["near_edge_first"] = statistics.median(1e3 * run_py(FIRST.format(P=1.3)) for _ in range(3))
    one = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    default = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                              "MKL_NUM_THREADS")}
    d, o = [], []
    for _ in range(3):  # alternated
        d.append(1e3 * run_py(CURVE, default))
        o.append(1e3 * run_py(CURVE, one))
    res["edge_curve_cpu_default"], res["edge_curve_cpu_1thread"] = statistics.median(d), statistics.median(o)
    exe = os.path.join(os.path.dirname(sys.executable), "beadflow")
    cli = [sys.executable, "-m", "beadflow", "solve", "--P", "890", "--S", "1e4"]
    c, n = [], []
    for _ in range(5):
        c.append(1e3 * child_cpu(cli))
        n.append(1e3 * child_cpu([sys.executable, "-c", "import numpy"]))
    res["cli_solve_cpu"], res["import_numpy_cpu"] = statistics.median(c), statistics.median(n)
    res["cli_over_numpy"] = res["cli_solve_cpu"] / res["import_numpy_cpu"]
    res["help_exists"] = os.path.exists(exe)
    res["load_after"] = os.getloadavg()[0]
    print(json.dumps(res, indent=1))


HOSTILE_ONE = ("import time, json; from beadflow.bench import HOSTILE, decide; name, g, want = HOSTILE[{i}];"
               "t, c = time.perf_counter(), time.process_time(); got, _ = decide(g);"
               "dt, dc = time.perf_counter() - t, time.process_time() - c;"
               "print(json.dumps([name, got, want, dt, dc]))")


def hostile():
    from beadflow.bench import HOSTILE

    rows = []
    for i in range(len(HOSTILE)):
        out = subprocess.run([sys.executable, "-c", HOSTILE_ONE.format(i=i)], capture_output=True, text=True,
                             check=True)
        name, got, want, dt, dc = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append({"case": name, "decision": got, "expected": want, "s": round(dt, 3), "cpu_s": round(dc, 3)})
    worst = max(rows, key=lambda r: r["s"])
    print(json.dumps({"load": os.getloadavg()[0], "cases": rows, "worst": worst}, indent=1))


if __name__ == "__main__":
    hostile() if "--hostile" in sys.argv[1:] else main()
