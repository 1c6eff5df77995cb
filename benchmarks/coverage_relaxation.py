"""Coverage of the relaxation fit's profile-likelihood interval and the error rates of its verdict.

    .venv/bin/python benchmarks/coverage_relaxation.py [--seeds 1-100] [--factors 1.0,1.5] [--jobs 1]
        [--out bench-out/coverage_relaxation.csv] [--profiles k_factor]

For every seed and true factor on ``k_bar``: a SYNTHETIC six-step run of 0.5 mm beads (20 s holds, 20 to
2000 mbar, balance noise 2 mg, the time-dependent model; tests/fit/relaxation_runs.py) is generated,
ingested, fitted steady with its holds checked and then by the relaxation fit with the factor's profile
(:func:`tests.fit.relaxation_runs.study_row`). One CSV row per fit, appended as it finishes (a rerun skips
the rows already there, so the study can be stopped and resumed). Then the table: per factor, the seeds,
the coverage of the 95% (and 68%) profile interval and of the linear 95% interval with Clopper-Pearson
95% bounds, the counts a calibrated 95% interval gives with probability 99% (binomial), the verdict's
rate of "NOT consistent with 1" (the false-positive rate at 1.0, the power at 1.5), the steady fit's
mean z-scores of Phi and E_s, and the median time of one relaxation fit (with its profiles) and its
model evaluations. Quote the machine load (printed) with the times.
"""
from __future__ import annotations

import math
import os
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "src"))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from studies import append_rows, guarded_row, parser, read_rows, seeds_of  # noqa: E402

from tests.fit.relaxation_runs import binomial_bounds, proportion_interval, study_row  # noqa: E402


FIELDS = ["factor", "seed", "k_factor", "k_stderr", "lo68", "hi68", "lo95", "hi95", "covered68", "covered95",
          "linear_covered95", "consistent_with_1", "delta_chi2_at_1", "z_Phi_steady", "z_E_s_steady", "z_Phi_relaxation",
          "z_E_s_relaxation", "relaxation_s", "relaxation_nfev", "relaxation_evaluations", "campaign_s", "holds_used", "chi_square", "dof",
          "error"]


def one(job):
    factor, seed, profiles = job
    return guarded_row(study_row, dict(factor=factor, seed=seed), factor, seed, profiles)


def table(rows) -> str:
    lines = ["| factor | seeds | 95% profile coverage [CP 95%] | 99% band of a calibrated count | 68% profile | "
             "linear 95% | NOT consistent with 1 [CP 95%] | mean z Phi, E_s (steady) | fit s (median) | evaluations |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for factor in sorted({float(r["factor"]) for r in rows}):
        ok = [r for r in rows if float(r["factor"]) == factor and not r.get("error")]
        failed = sum(1 for r in rows if float(r["factor"]) == factor and r.get("error"))
        n = len(ok)
        if n == 0:
            continue
        c95 = sum(_true(r["covered95"]) for r in ok)
        c68 = sum(_true(r["covered68"]) for r in ok)
        lin = sum(_true(r["linear_covered95"]) for r in ok)
        rej = sum(not _true(r["consistent_with_1"]) for r in ok)
        lo, hi = proportion_interval(c95, n)
        rlo, rhi = proportion_interval(rej, n)
        blo, bhi = binomial_bounds(n)
        zp = statistics.fmean(float(r["z_Phi_steady"]) for r in ok)
        ze = statistics.fmean(float(r["z_E_s_steady"]) for r in ok)
        t = statistics.median(float(r["relaxation_s"]) for r in ok)
        nfev = statistics.median(float(r.get("relaxation_evaluations") or r["relaxation_nfev"]) for r in ok)
        lines.append(f"| {factor:g} | {n}{f' (+{failed} failed)' if failed else ''} | {c95}/{n} = {c95 / n:.0%} "
                     f"[{lo:.0%}, {hi:.0%}] | {blo}-{bhi} | {c68 / n:.0%} | {lin / n:.0%} | {rej}/{n} = {rej / n:.0%} "
                     f"[{rlo:.0%}, {rhi:.0%}] | {zp:+.2f}, {ze:+.2f} | {t:.1f} | {nfev:.0f} |")
    return "\n".join(lines)


def calibration(rows) -> str:
    """Per factor, the distributions a calibrated fit gives exactly: the linear z-score ``(k - true)/stderr`` and
    the signed root of the profile's ``Delta chi^2`` at the truth where the truth is 1 (both mean 0, standard
    deviation 1), and (rows that have it) the mean chi-square over its degrees of freedom."""
    out = []
    for factor in sorted({float(r["factor"]) for r in rows}):
        ok = [r for r in rows if float(r["factor"]) == factor and not r.get("error")]
        if len(ok) < 2:
            continue
        z = [(float(r["k_factor"]) - factor) / float(r["k_stderr"]) for r in ok if r.get("k_stderr")]
        line = (f"factor {factor:g}: z = (k - true)/stderr mean {statistics.fmean(z):+.2f}, sd {statistics.stdev(z):.2f} "
                f"(n = {len(z)})")
        if factor == 1.0:
            root = [math.copysign(math.sqrt(max(float(r["delta_chi2_at_1"]), 0.0)), float(r["k_factor"]) - 1.0) for r in ok]
            line += f"; signed root of the profile's Delta chi2 at 1 mean {statistics.fmean(root):+.2f}, sd {statistics.stdev(root):.2f}"
        chi = [(float(r["chi_square"]), float(r["dof"])) for r in ok if r.get("chi_square") and r.get("dof")]
        if chi:
            line += f"; mean chi-square {statistics.fmean(c for c, _ in chi):.1f} on {statistics.fmean(d for _, d in chi):.0f} dof"
        out.append(line)
    return "\n".join(out)


def _true(v) -> bool:
    return v is True or str(v) == "True"


def main(argv=None):
    ap = parser(__doc__, "1-100", ROOT / "bench-out" / "coverage_relaxation.csv")
    ap.add_argument("--factors", default="1.0,1.5")
    ap.add_argument("--profiles", default="k_factor", help="profiled parameters (k_factor,Phi,E_s_Pa)")
    args = ap.parse_args(argv)
    rows = read_rows(args.out)
    if not args.table_only:
        done = {(float(r["factor"]), int(r["seed"])) for r in rows}
        profiles = tuple(p for p in args.profiles.split(",") if p)
        jobs = [(f, s, profiles) for s in seeds_of(args.seeds) for f in (float(x) for x in args.factors.split(","))
                if (f, s) not in done]
        append_rows(jobs, one, args.out, FIELDS, rows, lambda row: f"factor {row['factor']:g} seed {row['seed']}: " + (
            row.get("error") or f"k = {row['k_factor']:.4f} 95% [{row['lo95']}, {row['hi95']}], consistent with 1: "
                                f"{row['consistent_with_1']}, {row['relaxation_s']:.1f} s, "
                                f"{row['relaxation_nfev']} evaluations"), args.jobs)
    print(table(rows))
    print(calibration(rows))


if __name__ == "__main__":
    main()
