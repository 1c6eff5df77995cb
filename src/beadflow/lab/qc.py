"""The ingest QC figure: collected mass and pressure against time, with the windows used."""
from __future__ import annotations

import numpy as np

import beadflow.plotting as plotting

#: Most points drawn per curve: longer logs are reduced, for drawing only, to the minimum and maximum of
#: each of ``MAX_POINTS // 2`` equal slices (spikes and beaker emptyings stay visible).
MAX_POINTS = 20000


def qc_figure(analysis, path) -> None:
    """Draw the QC figure of a :class:`~beadflow.lab.ingest.RunAnalysis` to ``path`` (PNG).

    Top: stitched cumulative outflow (g) with each window's fitted line (green: steady, red: not);
    grey marks show beaker emptyings, black ticks the level shifts found inside windows. Middle: read,
    target and inlet pressure (mbar) with the windows shaded. Bottom: each step's flow rate (mL/min, two
    standard errors) against its inlet pressure. Curves longer than :data:`MAX_POINTS` are drawn as
    their min/max envelope, so the figure costs the same for a day-long log as for a short one.
    """
    from matplotlib.collections import LineCollection, PolyCollection

    a = analysis
    fig = plotting.new_figure((10, 9.5), layout="margins", dpi=100)
    ax_m, ax_p, ax_q = fig.subplots(3, 1, height_ratios=[1, 1, 0.9])
    ax_p.sharex(ax_m)
    ok = np.isfinite(a.stitched.cumulative)
    tb, cum = a.t_balance[ok], a.stitched.cumulative[ok]
    ax_m.plot(*envelope(tb, cum * 1e3), lw=0.8, color="0.3", label="collected (stitched)")
    for e in a.stitched.events:
        ax_m.axvspan(e["t_start"], e["t_end"], color="0.85", lw=0)
    table = a.table
    steady = table["steady"].to_numpy(dtype=bool)
    t0, t1 = table["t_start_s"].to_numpy(float), table["t_end_s"].to_numpy(float)
    for ax in (ax_m, ax_p):
        for mask, colour in ((steady, "tab:green"), (~steady, "tab:red")):
            boxes = [[(x0, 0), (x1, 0), (x1, 1), (x0, 1)] for x0, x1 in zip(t0[mask], t1[mask])]
            if boxes:
                ax.add_collection(PolyCollection(boxes, facecolors=colour, alpha=0.08, linewidths=0,
                                                 transform=ax.get_xaxis_transform()))
    segments = {True: [], False: []}
    m0 = np.interp(t0, tb, cum) if len(tb) else np.zeros(len(t0))
    for k, fit in enumerate(a.fits):
        if fit is None or not len(tb):
            continue
        tt = np.array([t0[k], t1[k]])
        segments[bool(steady[k])].append(np.column_stack([tt, (m0[k] + fit.slope * (tt - tt[0])) * 1e3]))
    for flag, colour in ((True, "tab:green"), (False, "tab:red")):
        if segments[flag]:
            ax_m.add_collection(LineCollection(segments[flag], colors=colour, linewidths=1.6))
    shifts = [s["t_s"] for d in a.diagnostics for s in d.get("level_shifts", [])]
    if shifts:
        ax_m.plot(shifts, np.interp(shifts, tb, cum * 1e3), "k|", ms=12, label="level shift (split)")
    ax_m.set_ylabel("collected mass (g)")
    ax_m.set_title(f"{a.scene.run_id} ({a.scene.wall}): windows start {a.settings['settle']:g} s after each change",
                   parse_math=False)  # run text is shown as written: '$' is no mathtext
    p = a.pressure
    ax_p.plot(*envelope(p.t, p.read / 100.0), lw=0.8, color="tab:blue", label="controller (read)")
    if p.target is not None:
        ax_p.plot(*envelope(p.t, p.target / 100.0), lw=0.8, ls="--", color="0.4", label="target")
    if a.settings["hydrostatic"]:
        inlet = p.read + a.scene.head_pressure(a.level)
        ax_p.plot(*envelope(p.t, inlet / 100.0), lw=0.8, color="tab:orange", label="inlet (+ reservoir head)")
    ax_p.set_ylabel("pressure (mbar)")
    ax_p.set_xlabel("time on the pressure clock (s)")
    ax_p.legend(loc="upper left", fontsize=8)
    ax_m.legend(loc="upper left", fontsize=8)
    for flag, colour, label in ((True, "tab:green", "steady"), (False, "tab:red", "not steady")):
        rows = table[table["steady"] == flag]
        if len(rows):
            ax_q.errorbar(rows["p_inlet_Pa"] / 100.0, rows["q_m3_per_s"] * 6e7, yerr=2 * rows["q_stderr_m3_per_s"] * 6e7,
                          fmt="o", ms=4, color=colour, label=label)
    ax_q.set_xlabel("inlet pressure (mbar)")
    ax_q.set_ylabel("flow rate (mL/min)")
    ax_q.legend(loc="upper left", fontsize=8)
    plotting.save_figure(fig, path, dpi=100)


def envelope(x, y, max_points: int | None = None):
    """``(x, y)`` reduced to at most ``max_points`` (default :data:`MAX_POINTS`) for drawing: the minimum
    and the maximum of ``y`` in each of ``max_points // 2`` consecutive slices, in time order."""
    x, y = np.asarray(x), np.asarray(y)
    limit = MAX_POINTS if max_points is None else max_points
    n = len(x)
    if n <= limit:
        return x, y
    buckets = max(1, limit // 2)
    size = -(-n // buckets)
    pad = buckets * size - n
    yy = np.concatenate([y, np.full(pad, np.nan)]).reshape(buckets, size)
    valid = ~np.all(np.isnan(yy), axis=1)
    filled = np.where(np.isnan(yy), np.inf, yy)
    lo = np.argmin(filled, axis=1)
    hi = np.argmax(np.where(np.isnan(yy), -np.inf, yy), axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    base = np.arange(buckets) * size
    idx = np.column_stack([base + first, base + second])[valid].ravel()
    idx = np.minimum(idx, n - 1)
    return x[idx], y[idx]
