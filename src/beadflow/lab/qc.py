"""The ingest QC figure: collected mass and pressure against time, with the windows used."""
from __future__ import annotations

import numpy as np

#: Most points drawn per curve (longer logs are thinned for drawing only).
MAX_POINTS = 20000


def qc_figure(analysis, path) -> None:
    """Draw the QC figure of a :class:`~beadflow.lab.ingest.RunAnalysis` to ``path`` (PNG, drawn by Agg without pyplot).

    Top: stitched cumulative outflow (g) with each window's fitted line (green: steady, red: not);
    grey marks show beaker emptyings. Bottom: read, target and inlet pressure (mbar) with the windows shaded.
    """
    from matplotlib.figure import Figure

    a = analysis
    fig = Figure(figsize=(10, 6.5), dpi=100, layout="constrained")
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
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
    fig.savefig(path, format="png", metadata={"Software": None})


def _thin(x, y):
    step = max(1, int(np.ceil(len(x) / MAX_POINTS)))
    return x[::step], y[::step]
