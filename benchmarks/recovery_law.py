"""Recovery of the stiffness exponent ``n`` by ``beadflow fit --law power`` over many seeds.

    .venv/bin/python benchmarks/recovery_law.py [--seeds 1-60] [--n 1.5] [--jobs 1]
        [--out bench-out/recovery_law.csv] [--table-only]

For every seed: a SYNTHETIC rigid run of the paper's set-up made with ``M = (4/9) phi^-n`` (every artefact
on, ten 30 s steps from 20 to 2000 mbar; tests/fit/law_runs.py) is generated, ingested and fitted with the
power law (``Phi``, ``E_s``, ``n``; profile-likelihood interval of ``n`` at 1.96 sigma). One CSV row per
fit, appended as it finishes (a rerun skips the seeds already there: the study can be stopped and
resumed). Then the table: seeds, the bias of ``n`` (mean of fitted - true, with its standard error), the
median standard error, the coverage of the 95 % profile and linear intervals with Clopper-Pearson 95 %
bounds, the counts a calibrated 95 % interval gives with probability 99 % (binomial), mean z-scores of
``Phi`` and ``E_s``, and the median time of one fit. Quote the machine load (printed) with the times.
"""
from __future__ import annotations

import os
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "src"))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from studies import append_rows, guarded_row, parser, read_rows, seeds_of  # noqa: E402

from tests.fit.law_runs import TRUE_N, study_row, summary  # noqa: E402
from tests.fit.relaxation_runs import binomial_bounds, proportion_interval  # noqa: E402

FIELDS = ["n_true", "seed", "n", "n_stderr", "lo95", "hi95", "covered95", "linear_covered95", "z_n", "z_Phi",
          "z_E_s", "n_steps", "fit_s", "warnings", "error"]


def one(job):
    n, seed = job
    import warnings

    warnings.simplefilter("ignore", RuntimeWarning)
    return guarded_row(study_row, dict(n_true=n, seed=seed), seed, n)


def table(rows) -> str:
    lines = ["| true n | seeds | bias of n (+/- s.e.) | median s.e. of n | 95% profile coverage [CP 95%] | "
             "linear 95% | 99% band of a calibrated count | mean z Phi, E_s | fit s (median) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for n_true in sorted({float(r["n_true"]) for r in rows}):
        sel = [r for r in rows if float(r["n_true"]) == n_true]
        s = summary(sel)
        k = s["seeds"]
        if k == 0:
            continue
        ok = [r for r in sel if not r.get("error")]
        lo, hi = proportion_interval(s["covered95"], k)
        blo, bhi = binomial_bounds(k)
        zp = statistics.fmean(float(r["z_Phi"]) for r in ok)
        ze = statistics.fmean(float(r["z_E_s"]) for r in ok)
        t = statistics.median(float(r["fit_s"]) for r in ok)
        failed = f" (+{s['failed']} failed)" if s["failed"] else ""
        lines.append(f"| {n_true:g} | {k}{failed} | {s['bias']:+.2g} +/- {s['bias_stderr']:.1g} | "
                     f"{s['median_stderr']:.2g} | {s['covered95']}/{k} = {s['covered95'] / k:.0%} [{lo:.0%}, {hi:.0%}] | "
                     f"{s['linear_covered95'] / k:.0%} | {blo}-{bhi} | {zp:+.2f}, {ze:+.2f} | {t:.1f} |")
    return "\n".join(lines)


def main(argv=None):
    ap = parser(__doc__, "1-60", ROOT / "bench-out" / "recovery_law.csv")
    ap.add_argument("--n", type=float, default=TRUE_N, help="true stiffness exponent")
    args = ap.parse_args(argv)
    rows = read_rows(args.out)
    if not args.table_only:
        done = {(float(r["n_true"]), int(r["seed"])) for r in rows}
        jobs = [(args.n, s) for s in seeds_of(args.seeds) if (args.n, s) not in done]
        append_rows(jobs, one, args.out, FIELDS, rows, lambda row: f"n {row['n_true']:g} seed {row['seed']}: " + (
            row.get("error") or f"n = {row['n']:.4f} +/- {row['n_stderr']:.2g}, 95% [{row['lo95']:.4f}, "
                                f"{row['hi95']:.4f}], {row['fit_s']:.1f} s"), args.jobs)
    print(table(rows))


if __name__ == "__main__":
    main()
