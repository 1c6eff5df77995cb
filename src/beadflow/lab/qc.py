"""The ingest QC figure: collected mass and pressure against time, with the windows used."""
from __future__ import annotations

import numpy as np

#: Most points drawn per curve (longer logs are thinned for drawing only).
MAX_POINTS = 20000


def qc_figure(analysis, path) -> None:
    """Draw the QC figure of a :class:`~beadflow.lab.ingest.RunAnalysis` to ``path`` (PNG, drawn by Agg without pyplot).

    Top: stitched cumulative outflow (g) with each window's fitted line (green: steady, red: not);
    grey marks show beaker emptyings. Middle: read, target and inlet pressure (mbar) with the windows
    shaded. Bottom: each step's flow rate (mL/min, two standard errors) against its inlet pressure.
    """
    from matplotlib.figure import Figure

    a = analysis
    fig = Figure(figsize=(10, 9.5), dpi=100, layout="constrained")
    ax_m, ax_p, ax_q = fig.subplots(3, 1, height_ratios=[1, 1, 0.9])
    ax_p.sharex(ax_m)
    tb, cum = a.t_balance, a.stitched.cumulative
    ok = np.isfinite(cum)
    ax_m.plot(*_thin(tb[ok], cum[ok] * 1e3), lw=0.8, color="0.3", label="collected (stitched)")
    for e in a.stitched.events:
        ax_m.axvspan(e["t_start"], e["t_end"], color="0.85", lw=0)
    table = a.table
    for row, fit in zip(table.itertuples(), a.fits):
        colour = "tab:green" if row.steady else "tab:red"
        for ax in (ax_m, ax_p):
            ax.axvspan(row.t_start_s, row.t_end_s, color=colour, alpha=0.08, lw=0)
        if fit is not None:
            tt = np.array([row.t_start_s, row.t_end_s])
            m0 = np.interp(row.t_start_s, tb[ok], cum[ok]) if ok.any() else 0.0
            ax_m.plot(tt, (m0 + fit.slope * (tt - tt[0])) * 1e3, color=colour, lw=1.6)
    ax_m.set_ylabel("collected mass [g]")
    ax_m.set_title(f"{a.scene.run_id} ({a.scene.wall}): windows start {a.settings['settle']:g} s after each change")
    p = a.pressure
    ax_p.plot(*_thin(p.t, p.read / 100.0), lw=0.8, color="tab:blue", label="controller (read)")
    if p.target is not None:
        ax_p.plot(*_thin(p.t, p.target / 100.0), lw=0.8, ls="--", color="0.4", label="target")
    if a.settings["hydrostatic"]:
        inlet = p.read + a.scene.head_pressure(a.level)
        ax_p.plot(*_thin(p.t, inlet / 100.0), lw=0.8, color="tab:orange", label="inlet (+ reservoir head)")
    ax_p.set_ylabel("pressure [mbar]")
    ax_p.set_xlabel("time on the pressure clock [s]")
    ax_p.legend(loc="upper left", fontsize=8)
    ax_m.legend(loc="upper left", fontsize=8)
    for steady, colour, label in ((True, "tab:green", "steady"), (False, "tab:red", "not steady")):
        rows = table[table["steady"] == steady]
        if len(rows):
            ax_q.errorbar(rows["p_inlet_Pa"] / 100.0, rows["q_m3_per_s"] * 6e7, yerr=2 * rows["q_stderr_m3_per_s"] * 6e7,
                          fmt="o", ms=4, color=colour, label=label)
    ax_q.set_xlabel("inlet pressure [mbar]")
    ax_q.set_ylabel("flow rate [mL/min]")
    ax_q.legend(loc="upper left", fontsize=8)
    fig.savefig(path, format="png", metadata={"Software": None})


def _thin(x, y):
    step = max(1, int(np.ceil(len(x) / MAX_POINTS)))
    return x[::step], y[::step]
