"""Time the rigid-wall fit on 20 steps (target: under 2 s) and the flexible prediction with a 200-sample band
(target: under 5 s).

    .venv/bin/python benchmarks/bench_fit.py [--repeats 5] [--samples 200] [--profile]

Ingests the bundled SYNTHETIC example (20 rigid steps, 18 flexible steps) once, then times, as medians
of ``--repeats`` runs: the whole fit (scan, Levenberg-Marquardt, profile intervals and checks), the fit
alone (no intervals), the whole fit reporting to a progress callback (its overhead), saving the fit
folder (figure included), and the flexible prediction (best fit at the 18 measured pressures and 120
grid pressures, ``--samples`` draws at the 18 and 32 of the grid pressures, solved in slices of
``beadflow.fit.predict.SOLVE_SLICE`` points), with the share of the solver in it. ``--profile`` prints
the solver's hottest functions (cProfile) for one prediction.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from beadflow.fit import FitSettings, fit_rigid, predict  # noqa: E402
from beadflow.fit.predict import SOLVE_SLICE  # noqa: E402
from beadflow.lab.ingest import IngestSettings, analyse_run, write_run  # noqa: E402

EXAMPLE = ROOT / "data" / "raw" / "example"


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--profile", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rigid, flexible = (write_run(analyse_run(EXAMPLE / name, IngestSettings(figure=False)), tmp / name)
                           for name in ("rigid-syringe", "silicone-sleeve"))
        t_fit, fit = timed(lambda: fit_rigid(rigid), args.repeats)
        t_bare, _ = timed(lambda: fit_rigid(rigid, FitSettings(sigmas=())), args.repeats)
        reports = []
        t_prog, _ = timed(lambda: fit_rigid(rigid, progress=lambda d, n: reports.append(d)), args.repeats)
        k = iter(range(args.repeats))
        t_save, _ = timed(lambda: fit.save(tmp / f"fit{next(k)}"), args.repeats)
        preds = []

        def run_prediction():
            p = predict(fit, flexible, kind="flexible", n_samples=args.samples, seed=0)
            preds.append(p)
            return p

        t_pred, pred = timed(run_prediction, args.repeats)
        solve = statistics.median(p.solve_s for p in preds)
        points = pred.n_solves
        n_steps = int((pred.table["point"] == "step").sum())
        print(f"fit of Phi and E_s on {fit.n_steps} steps: median {t_fit:.3f} s (target < 2 s); without profile "
              f"intervals {t_bare:.3f} s; with a progress callback {t_prog:.3f} s ({len(reports) // args.repeats} "
              f"reports, ratio {t_prog / t_fit:.2f}); saving the fit folder {t_save:.3f} s")
        print(f"  Phi = {fit.Phi:.5f} +/- {fit.Phi_stderr:.2g}, E_s = {fit.E_s:.1f} +/- {fit.E_s_stderr:.2g} Pa "
              f"(truth 0.15, 25000 Pa)")
        print(f"flexible prediction, {args.samples}-sample band: {n_steps} steps + {len(pred.table) - n_steps} grid "
              f"pressures, draws at the steps and {pred.settings.band_grid} grid pressures ({points} solves in "
              f"slices of {SOLVE_SLICE}): median {t_pred:.2f} s (target < 5 s), of which the membrane solver {solve:.2f} s "
              f"({1e3 * solve / points:.2f} ms per point)")
        if args.profile:
            prof = cProfile.Profile()
            prof.enable()
            predict(fit, flexible, kind="flexible", n_samples=args.samples, seed=0)
            prof.disable()
            s = io.StringIO()
            pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(12)
            print(s.getvalue())


if __name__ == "__main__":
    main()
