"""Time the time-dependent model on the example scene's protocol: 12 steps held 30 s each (target: under
2 s with the membrane wall), and the accuracy that buys against a fine reference.

    .venv/bin/python benchmarks/bench_transient.py [--repeats 5] [--cells 48,64,96,128]

Scene ``data/raw/example/silicone-sleeve`` with its true ``Phi = 0.15``, ``E_s = 25 kPa``; 12 inlet pressures
from 20 to 140 mbar (the first 12 set points of the example run) held 30 s each, from rest. For each number of
cells: the median wall time of ``simulate`` without (and its CPU time: on a loaded machine the better guide
to the unloaded wall time) and with the error estimate (a rerun at half the cells),
the estimate, and the true error: the largest relative difference of ``Q_out`` from a reference (512 cells,
rtol 1e-8) at the output times (1, 3, 10 and 29.9 s after every step), and of the per-step 0.1% settling
times. Quote the machine load (printed) with the numbers.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import numpy as np  # noqa: E402

from beadflow.lab.protocol import step_protocol, time_scale  # noqa: E402
from beadflow.lab.scene import Scene  # noqa: E402
from beadflow.model.transient import simulate  # noqa: E402

SCENE = ROOT / "data" / "raw" / "example" / "silicone-sleeve" / "run.toml"
PHI, E_S = 0.15, 25e3
P_MBAR = [20.0, 23.9, 28.5, 33.9, 40.5, 48.3, 57.6, 68.7, 81.9, 97.7, 116.5, 139.0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cells", default="48,64,96,128")
    args = ap.parse_args(argv)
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
    print(f"{'cells':>5} {'median s':>9} {'cpu s':>7} {'w/ est. s':>9} {'estimate':>9} {'true err':>9} {'settle err':>10} {'steps':>6}")
    for n in [int(x) for x in args.cells.split(",")]:
        t_plain, t_est, cpu = [], [], []
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            r = simulate(proto, times=times, cells=n, error_estimate=False, **kw)
            t_plain.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        for _ in range(max(1, args.repeats // 2)):
            t0 = time.perf_counter()
            re = simulate(proto, times=times, cells=n, **kw)
            t_est.append(time.perf_counter() - t0)
        err = float(np.max(np.abs(r.Q_out / ref.Q_out - 1)))
        st = np.array([h["settling_time"]["0.1%"] for h in r.holds]) * unit
        print(f"{n:>5} {statistics.median(t_plain):>9.3f} {statistics.median(cpu):>7.3f} {statistics.median(t_est):>9.3f} {re.estimated_rel_error:>9.1e} "
              f"{err:>9.1e} {float(np.max(np.abs(st / ref_st - 1))):>10.1e} {r.diagnostics['steps']:>6}")
    print("load average (1, 5, 15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
