"""What accuracy costs in time: both methods over a ladder of tolerances/resolutions on a fixed panel.

The panel includes a point just below the edge of existence (0.995 of P*) and one beyond it (where only
the time to prove there is no steady state is measured); kirchhoff rows also give the time per point
when the point is solved in a batch of :data:`BATCH` nearby loads.

For each case of :data:`PANEL` the reference is a kirchhoff solve at ``rtol = 1e-12`` (its error
estimate is reported beside it). ``kirchhoff`` runs over a ladder of requested tolerances, ``newton-fd``
over a ladder of grid sizes M (one grid each, the paper's scheme); each point is timed as the median of
``repeats`` wall-clock runs. Outputs: ``bench.csv`` (one row per case, method and rung), ``bench.md``
(a table per case and a summary of the accuracy gain of the default method at equal time) and
``bench.png`` (error against time, log-log, one line per method and case).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beadflow.fileio import write_text
from beadflow.model.solve import solve


@dataclass(frozen=True)
class Case:
    name: str
    P: float
    L: float
    S: float
    T: float = 1e-4
    Phi: float = 0.05
    wall: str = "membrane"
    exists: bool = True  # False: a point beyond the edge of existence (only the time to say so is measured)


#: The fixed panel: one case per regime the solver must handle.
PANEL = (
    Case("rigid-like", P=10.0, L=0.0, S=1e7),
    Case("plateau", P=890.0, L=0.0, S=1e7),
    Case("breakthrough", P=890.0, L=0.0, S=1e4),
    Case("soft-wall super-Darcy", P=0.1, L=0.0, S=0.2),
    Case("gravity-driven", P=0.0, L=1350.0, S=1e4),
    Case("coupled", P=0.1, L=0.0, S=0.2, wall="coupled"),
    Case("edge (P = 0.995 P*)", P=1.3, L=0.0, S=1.0),
    Case("beyond the edge", P=1.5, L=0.0, S=1.0, exists=False),
)
#: The hostile panel: extremes of every group, each decided in bounded time (solved, flagged, proved to
#: have no steady state, or refused with the regime and what to try). ``(name, groups, decision)``, the
#: decision a status of :class:`~beadflow.model.result.SteadyResult` or ``"refused"`` (an
#: :class:`~beadflow.errors.OptionError`). ``benchmarks/bench_solver.py --hostile`` times each case;
#: ``tests/model/steady/test_solver.py`` checks the decisions.
_BASE = dict(P=1.0, L=0.0, S=10.0, T=1e-4, Phi=0.05)
HOSTILE = tuple((name, {**_BASE, **kw}, decision) for name, kw, decision in (
    ("P = 0", dict(P=0.0), "ok"),
    ("P = 1e-300", dict(P=1e-300), "ok"),
    ("P = 1e-12", dict(P=1e-12), "ok"),
    ("P = 1e6", dict(P=1e6), "no-steady-state"),
    ("P = 1e300", dict(P=1e300), "no-steady-state"),
    ("L = 1e-300", dict(L=1e-300), "ok"),
    ("L = 1e3", dict(L=1e3), "no-steady-state"),
    ("L = 1e300", dict(L=1e300), "no-steady-state"),
    ("S = 1e-300", dict(S=1e-300), "refused"),
    ("S = 1e-12", dict(S=1e-12), "no-steady-state"),
    ("S = 1e-4", dict(S=1e-4), "no-steady-state"),
    ("S = 1e300", dict(S=1e300), "ok"),
    ("T = 5e-324", dict(T=5e-324), "refused"),
    ("T = 1e-30", dict(T=1e-30), "not-converged"),
    ("T = 1e30", dict(T=1e30), "ok"),
    ("T = 1e300", dict(T=1e300), "refused"),
    ("Phi = 1e-300", dict(Phi=1e-300), "not-converged"),
    ("Phi = 1e-12", dict(Phi=1e-12), "ok"),
    ("Phi = 0.999999", dict(Phi=0.999999), "ok"),
    ("Phi = 1 - 1e-15", dict(Phi=1 - 1e-15), "no-steady-state"),
    ("issue 17: L = 100, S = 100, Phi = 0.1", dict(L=100.0, S=100.0, Phi=0.1), "no-steady-state"),
    ("issue 17: S = 1e-12, L = 0.01, Phi = 0.1", dict(S=1e-12, L=0.01, Phi=0.1), "no-steady-state"),
    ("issue 21: T = 1e300 at S = 1", dict(S=1.0, T=1e300), "refused"),
))


def decide(groups: dict, **kw):
    """The decision of one point of :data:`HOSTILE`: its status, or ``"refused"`` with the message."""
    from beadflow.errors import OptionError

    g = dict(groups)
    try:
        r = solve(g.pop("P"), errors="flag", profiles=False, **g, **kw)
    except OptionError as exc:
        return "refused", str(exc)
    return r.status, r


#: Points per batch of the batch column (loads spread over 1% below the case's P).
BATCH = 64

KIRCHHOFF_RTOLS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11)
NEWTON_FD_M = (625, 1250, 2500, 5000, 10000, 20000)
QUICK_RTOLS = (1e-3, 1e-6, 1e-8, 1e-10)
QUICK_M = (625, 1250, 2500)


def _time(fn, repeats):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def run(repeats: int = 5, quick: bool = False, cases=PANEL, progress=None):
    """Measure the panel; returns a pandas DataFrame (one row per case, method and rung)."""
    import pandas as pd

    rows = []
    rtols = QUICK_RTOLS if quick else KIRCHHOFF_RTOLS
    Ms = QUICK_M if quick else NEWTON_FD_M
    for case in cases:
        kw = dict(L=case.L, S=case.S, T=case.T, Phi=case.Phi, wall=case.wall, profiles=False, errors="flag")
        ref = solve(case.P, rtol=1e-12, **kw)
        batch = case.P * np.linspace(0.99, 1.0, BATCH)
        for rtol in rtols:
            t, r = _time(lambda: solve(case.P, rtol=rtol, **kw), repeats)
            tb, _ = _time(lambda: solve(batch, rtol=rtol, **kw), max(1, repeats // 2))
            rows.append(_row(case, "kirchhoff", "rtol", rtol, t, r, ref, tb / BATCH))
            if progress:
                progress()
        for M in Ms if case.exists else ():
            t, r = _time(lambda: solve(case.P, method="newton-fd", resolution=M, **kw), max(1, repeats if M <= 5000 else min(repeats, 3)))
            rows.append(_row(case, "newton-fd", "M", M, t, r, ref))
            if progress:
                progress()
    return pd.DataFrame(rows)


def _row(case, method, knob, value, t, r, ref, batch_t=np.nan):
    return dict(case=case.name, P=case.P, L=case.L, S=case.S, T=case.T, Phi=case.Phi, wall=case.wall,
                method=method, knob=knob, value=value, time_s=t, batch_time_per_point_s=batch_t, status=r.status,
                Q=r.Q, Q_ref=ref.Q, rel_error=abs(r.Q - ref.Q) / abs(ref.Q), estimated_rel_error=r.estimated_rel_error,
                ref_estimated_rel_error=ref.estimated_rel_error, nodes=r.nodes, iterations=r.iterations)


def accuracy_gain(df):
    """Per case: newton-fd error over the kirchhoff error at the same time (log-log interpolation).

    For every newton-fd rung, the kirchhoff error-time curve (made monotone: the best error reached at
    that time or less) is evaluated at the newton-fd time; the median ratio over the rungs is reported,
    with the smallest ratio. Kirchhoff errors are floored at 1e-16 (the reference's own accuracy).
    """
    out = {}
    for case, d in df.groupby("case", sort=False):
        k = d[d.method == "kirchhoff"].sort_values("time_s")
        f = d[d.method == "newton-fd"].sort_values("time_s")
        if f.empty:
            continue
        kt = k.time_s.to_numpy()
        ke = np.maximum(np.minimum.accumulate(k.rel_error.to_numpy()), 1e-16)
        ratios = []
        for t, e in zip(f.time_s, f.rel_error):
            if t < kt[0]:
                ek = ke[0]  # slower than the fastest kirchhoff rung would be fairer still
            else:
                ek = 10 ** np.interp(np.log10(t), np.log10(kt), np.log10(ke))
            ratios.append(e / ek)
        out[case] = (float(np.median(ratios)), float(np.min(ratios)))
    return out


def summary_markdown(df) -> str:
    """One row per case: the default method at rtol 1e-8 against the paper's scheme at two grids."""
    gains = accuracy_gain(df)
    lines = ["| case | kirchhoff, rtol 1e-8: time / error | newton-fd, M=2500: time / error | "
             "newton-fd, M=20000: time / error | accuracy gain at equal time (median) |",
             "|---|---:|---:|---:|---:|"]
    for case, d in df.groupby("case", sort=False):
        def cell(method, value):
            r = d[(d.method == method) & np.isclose(d.value, value)]
            if r.empty:
                return "n/a"
            r = r.iloc[0]
            return f"{r.time_s * 1e3:.3g} ms / {r.rel_error:.1e}"
        gain = f"{gains[case][0]:.2g}" if case in gains else "n/a (no steady state)"
        lines.append(f"| {case} | {cell('kirchhoff', 1e-8)} | {cell('newton-fd', 2500)} | {cell('newton-fd', 20000)} | "
                     f"{gain} |")
    return "\n".join(lines) + "\n"


def markdown(df) -> str:
    lines = ["| case | method | setting | time (median) | in a batch, per point | status | rel. error vs reference "
             "| estimated error | nodes |",
             "|---|---|---|---:|---:|---|---:|---:|---:|"]
    for _, r in df.iterrows():
        setting = f"rtol={r.value:.0e}" if r.knob == "rtol" else f"M={int(r.value)}"
        batch = f"{r.batch_time_per_point_s * 1e3:.3g} ms" if np.isfinite(r.batch_time_per_point_s) else ""
        lines.append(f"| {r.case} | {r.method} | {setting} | {r.time_s * 1e3:.3g} ms | {batch} | {r.status} | "
                     f"{r.rel_error:.2e} | {r.estimated_rel_error:.1e} | {int(r.nodes)} |")
    gains = accuracy_gain(df)
    lines = ["## Summary", "", summary_markdown(df), "## All rungs", ""] + lines
    lines += ["", "| case | accuracy gain of kirchhoff over newton-fd at equal time (median, min) |", "|---|---:|"]
    for case, (med, mn) in gains.items():
        lines.append(f"| {case} | {med:.3g} (min {mn:.3g}) |")
    return "\n".join(lines) + "\n"


def plot(df, path):
    """Error against time, log-log, one line per method and case (saved atomically)."""
    import matplotlib as mpl

    from beadflow.plotting import save_figure, subplots

    fig, ax = subplots(figsize=(7.5, 5.2), layout="tight")
    colors = mpl.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (case, d) in enumerate(df.groupby("case", sort=False)):
        for method, style in (("kirchhoff", "-o"), ("newton-fd", "--s")):
            m = d[d.method == method].sort_values("time_s")
            ax.loglog(m.time_s * 1e3, np.maximum(m.rel_error, 1e-16), style, color=colors[i % len(colors)],
                      ms=4, label=f"{case} ({method})")
    ax.set_xlabel("wall time per solve, median [ms]")
    ax.set_ylabel("relative error in Q vs reference")
    ax.set_title("beadflow: accuracy against time (solid: kirchhoff, dashed: newton-fd)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6.5, ncol=2)
    return save_figure(fig, path, dpi=130)


def write(df, out_dir) -> dict:
    """Write ``bench.csv``, ``bench.md`` and ``bench.png`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "bench.csv", df.to_csv(index=False, float_format="%.6g"))
    write_text(out / "bench.md", markdown(df))
    plot(df, out / "bench.png")
    return {"csv": out / "bench.csv", "md": out / "bench.md", "png": out / "bench.png"}
