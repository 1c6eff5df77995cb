"""Time the time-dependent model: a six-step protocol at the defaults against another source tree (same
run, alternated), and the accuracy each number of cells buys against a fine reference.

    .venv/bin/python benchmarks/bench_transient.py [--repeats 5] [--runs 1] [--baseline /tmp/tbase/src] [--cells 64,128,256] [--coupled]

Scene ``data/raw/example/silicone-sleeve`` with its true ``Phi = 0.15``, ``E_s = 25 kPa`` (membrane wall).

* **Speed** (``--baseline``): six inlet pressures from 20 to 117 mbar (every other set point of the example
  run) held 30 s each, from rest, ``simulate`` at its defaults (256 cells, rtol 1e-6, error estimate on).
  Each repeat runs one child process per tree, alternated (this tree first, then the baseline); a child
  warms up on 32 cells, then times one run (wall and CPU), or the median of ``--runs`` runs (a run of this tree
  is short enough for one pause of the shared host to move it by a fifth). Medians over the repeats, and the
  range of the repeats' own ratios.
* **The coupled wall** (``--baseline`` with ``--coupled``): twelve steps (20 to 139 mbar, 30 s each), the coupled
  wall as the report's hold check runs it (64 cells, rtol 1e-8, no estimate; the window and log-spaced output
  times), alternated the same way.
* **Accuracy** (``--cells``): twelve pressures from 20 to 139 mbar, 30 s each; per number of cells the
  median wall and CPU time without the error estimate, the time with it, the estimate, the true error (the
  largest relative difference of ``Q_out`` from a reference, 512 cells at rtol 1e-8, at 1, 3, 10 and 29.9 s
  after every step), how many times the true error the estimate is, and the error of the per-step 0.1%
  settling times.

Quote the machine load (printed) with the numbers.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "data" / "raw" / "example" / "silicone-sleeve" / "run.toml"
PHI, E_S = 0.15, 25e3
P_MBAR = [20.0, 23.9, 28.5, 33.9, 40.5, 48.3, 57.6, 68.7, 81.9, 97.7, 116.5, 139.0]

#: One timed run in a child process (prints one JSON line): the six-step protocol at the defaults, or (last
#: argument "coupled") the coupled wall as the report's hold check runs it (fit/holdcheck.py,
#: report/transient.py): 64 cells, rtol 1e-8, no error estimate, 64 samples in the second half of every hold
#: and 40 log-spaced before it. Each warms up on fewer cells first.
CHILD = r"""
import json, sys, time
import numpy as np
from beadflow.lab.protocol import step_protocol
from beadflow.lab.scene import Scene
from beadflow.model.transient import simulate
scene = Scene.load(sys.argv[1])
p = np.array(json.loads(sys.argv[2])) * 100.0 + scene.head_pressure(scene.level0)
proto = step_protocol(scene, float(sys.argv[3]), p, "30 s")
g = scene.groups(float(sys.argv[3]))
kw = dict(L=g["L"], S=g["S"], T=g["T"], Phi=float(sys.argv[4]))
if sys.argv[5] == "coupled":
    segs = proto.segments()
    times = np.unique(np.concatenate([np.linspace(a + 0.5 * (b - a), b * (1 - 1e-12), 64) for a, b, *_ in segs]
                                     + [a + np.geomspace(1e-4 * (b - a), 0.5 * (b - a), 40) for a, b, *_ in segs]))
    kw.update(wall="coupled", rtol=1e-8, error_estimate=False, times=times)
    warm, timed = dict(cells=16), dict(cells=64)
else:
    kw.update(wall="membrane")
    warm, timed = dict(cells=32, error_estimate=False), {}
simulate(proto, **{**kw, **warm})
walls, cpus = [], []
for _ in range(int(sys.argv[6])):
    t0, c0 = time.perf_counter(), time.process_time()
    r = simulate(proto, **{**kw, **timed})
    walls.append(time.perf_counter() - t0)
    cpus.append(time.process_time() - c0)
print(json.dumps(dict(wall=float(np.median(walls)), cpu=float(np.median(cpus)), steps=r.diagnostics["steps"],
                      est=r.estimated_rel_error, Q_end=[h["Q_end"] for h in r.holds],
                      settling=[h["settling_time"]["0.1%"] for h in r.holds])))
"""


def child(src: str, coupled: bool = False, runs: int = 1) -> dict:
    env = dict(os.environ, PYTHONPATH=src)
    args = [sys.executable, "-c", CHILD, str(SCENE), json.dumps(P_MBAR if coupled else P_MBAR[::2]), str(E_S), str(PHI),
            "coupled" if coupled else "membrane", str(runs)]
    out = subprocess.run(args, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def speed(baseline: str, repeats: int, coupled: bool = False, per_child: int = 1) -> None:
    here = str(ROOT / "src")
    runs = {here: [], baseline: []}
    for _ in range(repeats):
        for src in (here, baseline):
            runs[src].append(child(src, coupled, per_child))
    if coupled:
        print(f"twelve steps (P = {P_MBAR} mbar + head, 30 s each), coupled wall as the report's hold check "
              f"(64 cells, rtol 1e-8, no estimate); {repeats} alternated runs")
    else:
        print(f"six steps (P = {P_MBAR[::2]} mbar + head, 30 s each), membrane, defaults; {repeats} alternated runs")
    if per_child > 1:
        print(f"each child's time: the median of its {per_child} runs")
    print(f"{'tree':>30} {'median wall s':>14} {'median cpu s':>13} {'steps':>6} {'estimate':>9}")
    med = {}
    for src, rs in runs.items():
        med[src] = (statistics.median(r["wall"] for r in rs), statistics.median(r["cpu"] for r in rs))
        print(f"{src:>30} {med[src][0]:>14.3f} {med[src][1]:>13.3f} {rs[0]['steps']:>6} {rs[0]['est']:>9.2e}")
    print(f"speed-up: wall {med[baseline][0] / med[here][0]:.1f}x, cpu {med[baseline][1] / med[here][1]:.1f}x")
    pairs = [b["cpu"] / a["cpu"] for a, b in zip(runs[here], runs[baseline])]
    print(f"the repeats' own cpu ratios: {min(pairs):.1f}x .. {max(pairs):.1f}x")
    a, b = runs[here][0], runs[baseline][0]
    dq = max(abs(x / y - 1) for x, y in zip(a["Q_end"], b["Q_end"]))
    ds = max(abs(x / y - 1) for x, y in zip(a["settling"], b["settling"]))
    print(f"answers: hold-end flows agree to {dq:.1e}, 0.1% settling times to {ds:.1e} (relative)")


def accuracy(cells, repeats: int) -> None:
    sys.path.insert(0, str(ROOT / "src"))
    import numpy as np

    from beadflow.lab.protocol import step_protocol, time_scale
    from beadflow.lab.scene import Scene
    from beadflow.model.transient import simulate

    scene = Scene.load(SCENE)
    unit = time_scale(scene, E_S)
    p = np.array(P_MBAR) * 100.0 + scene.head_pressure(scene.level0)
    proto = step_protocol(scene, E_S, p, "30 s")
    g = scene.groups(E_S)
    kw = dict(L=g["L"], S=g["S"], T=g["T"], Phi=PHI, wall="membrane")
    after = np.array([1.0, 3.0, 10.0, 29.9]) / unit
    times = np.sort(np.concatenate([30.0 / unit * k + after for k in range(len(P_MBAR))]))
    print(f"scene {scene.run_id}: time unit {unit:.4g} s, L={g['L']:.4g}, S={g['S']:.4g}, T={g['T']:.3g}, Phi={PHI}, "
          f"P {proto.P.min():.4g} .. {proto.P.max():.4g}; {len(P_MBAR)} steps x 30 s")
    ref = simulate(proto, times=times, cells=512, rtol=1e-8, error_estimate=False, **kw)
    ref_st = np.array([h["settling_time"]["0.1%"] for h in ref.holds]) * unit
    print(f"reference (512 cells, rtol 1e-8): {ref.elapsed_s:.2f} s; 0.1% settling {ref_st.min():.3g} .. {ref_st.max():.3g} s")
    print(f"{'cells':>5} {'median s':>9} {'cpu s':>7} {'w/ est. s':>9} {'estimate':>9} {'true err':>9} {'est/true':>8} "
          f"{'settle err':>10} {'steps':>6}")
    for n in cells:
        t_plain, t_est, cpu = [], [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            r = simulate(proto, times=times, cells=n, error_estimate=False, **kw)
            t_plain.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        for _ in range(max(1, repeats // 2)):
            t0 = time.perf_counter()
            re = simulate(proto, times=times, cells=n, **kw)
            t_est.append(time.perf_counter() - t0)
        err = float(np.max(np.abs(r.Q_out / ref.Q_out - 1)))
        st = np.array([h["settling_time"]["0.1%"] for h in r.holds]) * unit
        print(f"{n:>5} {statistics.median(t_plain):>9.3f} {statistics.median(cpu):>7.3f} {statistics.median(t_est):>9.3f} "
              f"{re.estimated_rel_error:>9.1e} {err:>9.1e} {re.estimated_rel_error / err:>8.1f} "
              f"{float(np.max(np.abs(st / ref_st - 1))):>10.1e} {r.diagnostics['steps']:>6}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--runs", type=int, default=1, help="timed runs per child process, their median its time (default 1)")
    ap.add_argument("--baseline", help="another tree's src/ (e.g. a worktree of the start of the round)")
    ap.add_argument("--cells", default="", help="comma-separated cell counts for the accuracy table (default: none)")
    ap.add_argument("--coupled", action="store_true", help="time the coupled wall as the report's hold check runs it")
    args = ap.parse_args(argv)
    print("load average before (1, 5, 15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    if args.baseline:
        speed(args.baseline, args.repeats, args.coupled, args.runs)
    if args.cells:
        accuracy([int(x) for x in args.cells.split(",")], args.repeats)
    print("load average after (1, 5, 15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
