"""The report's figures, drawn from the stage outputs in the report's unit system.

Every figure is a free-standing :class:`matplotlib.figure.Figure` (:func:`beadflow.plotting.subplots`);
each returns a :class:`~beadflow.report.build.Figure` whose caption describes exactly the panels drawn.
"""
from __future__ import annotations

import numpy as np

from beadflow.model.result import STRAIN_LIMIT
from beadflow.plotting import subplots
from beadflow.report.build import figure_from_matplotlib
from beadflow.report.format import DisplayUnits, number

RIGID_COLOUR, FLEX_COLOUR, REF_COLOUR, LIMIT_COLOUR = "tab:blue", "tab:red", "0.45", "#7b2cbf"
RUN_COLOURS = ("tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown")


def _plain(text) -> str:
    """Text from a run file as matplotlib shows it literally (a ``$`` would start mathtext)."""
    return str(text).replace("$", r"\$")


def _errorbars(ax, u, p, q, dq, colour, label):
    ax.errorbar(u.pressure(np.asarray(p, float)), u.flow(np.asarray(q, float)), yerr=2.0 * u.flow(np.asarray(dq, float)),
                fmt="o", ms=3.5, color=colour, ecolor=colour, elinewidth=1, capsize=2, label=label, zorder=3)


def _references(ax, u, p, q_darcy, q_plateau):
    ax.plot(u.pressure(np.asarray(p, float)), u.flow(np.asarray(q_darcy, float)), ls=":", color=REF_COLOUR,
            label="Darcy line")
    ax.axhline(float(u.flow(np.atleast_1d(np.asarray(q_plateau, float))[0])), ls="--", lw=0.9, color=REF_COLOUR,
               label="plateau level")


def _flow_axes(axes, u, q_min, q_max):
    for ax, log in zip(axes, (False, True)):
        ax.set_xlabel(f"inlet pressure above the outlet ({u.pressure_unit})")
        ax.set_ylabel(f"flow rate ({u.flow_unit})")
        if log:
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_ylim(0.7 * u.flow(q_min), 1.6 * u.flow(q_max))
        else:
            ax.set_xlim(left=0)
            ax.set_ylim(0, 1.15 * u.flow(q_max))
        ax.grid(alpha=0.3, which="both" if log else "major")
        if log:
            _plain_log_ticks(ax)
    handles, labels = axes[0].get_legend_handles_labels()
    axes[0].figure.legend(handles, labels, loc="outside lower center", ncols=min(4, len(labels)), fontsize=7.5,
                          frameon=False)


def _plain_log_ticks(ax):
    """Log axes labelled 20, 30, 100 rather than 2 x 10^1."""
    from matplotlib.ticker import LogFormatter

    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(LogFormatter(labelOnlyBase=False))
        axis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(1.5, 0.6)))


def fit_figure(steps, curve, units: DisplayUnits):
    """The rigid fit (:func:`draw_fit`) with its caption."""
    return figure_from_matplotlib(draw_fit(steps, curve, units), "fit", "Rigid-wall data with two-standard-error "
                                  "bars, the fitted model with its band, the Darcy line and the plateau level (left "
                                  "linear, right log-log); below, each step's residual in standard errors (dashed: "
                                  "+/- 2).")


def draw_fit(steps, curve, units: DisplayUnits):
    """The rigid fit: data with two-standard-error bars, fitted curve with its band, the Darcy line and
    the plateau level (linear and log-log), and the residuals in standard errors below (``fit_steps.csv``,
    ``fit_curve.csv``); a :class:`matplotlib.figure.Figure`."""
    u = units
    fig, axes = subplots(2, 2, figsize=(11.2, 6.6), layout="constrained", height_ratios=[1, 0.45])
    top, res = axes[0], axes[1]
    res[1].sharex(top[1])
    for k, run in enumerate(curve["run"].unique()):
        c = RUN_COLOURS[k % len(RUN_COLOURS)]
        s = steps[steps["run"] == run]
        cv = curve[curve["run"] == run]
        p = u.pressure(cv["p_inlet_Pa"].to_numpy(float))
        q = u.flow(cv["q_fit_m3_per_s"].to_numpy(float))
        dq = u.flow(cv["q_fit_stderr_m3_per_s"].to_numpy(float))
        for ax in top:
            _errorbars(ax, u, s["p_inlet_Pa"], s["q_m3_per_s"], s["q_stderr_m3_per_s"], c, f"{_plain(run)} (data, 2 s.e.)")
            ax.plot(p, q, color=c, label=f"{_plain(run)} fit")
            if np.isfinite(dq).any():
                ax.fill_between(p, q - 2 * dq, q + 2 * dq, color=c, alpha=0.2, lw=0)
            if k == 0:
                _references(ax, u, cv["p_inlet_Pa"], cv["q_darcy_m3_per_s"], cv["q_plateau_m3_per_s"])
        for ax in res:
            ax.plot(u.pressure(s["p_inlet_Pa"].to_numpy(float)), s["residual_sigma"].to_numpy(float), "o", ms=3.5,
                    color=c, label=_plain(run))
    q_all = np.r_[steps["q_m3_per_s"].to_numpy(float), curve["q_fit_m3_per_s"].to_numpy(float)]
    _flow_axes(top, u, np.nanmin(q_all[q_all > 0]), np.nanmax(q_all))
    top[0].set_title("rigid fit", fontsize=10)
    top[1].set_title("rigid fit (log-log)", fontsize=10)
    for ax, log in zip(res, (False, True)):
        ax.axhline(0, color="k", lw=0.8)
        for lv in (-2, 2):
            ax.axhline(lv, color=REF_COLOUR, lw=0.7, ls="--")
        ax.set_ylabel("residual (standard errors)")
        ax.set_xlabel(f"inlet pressure above the outlet ({u.pressure_unit})")
        ax.grid(alpha=0.3)
        if log:
            ax.set_xscale("log")
            _plain_log_ticks(ax)
        else:
            ax.set_xlim(left=0)
    return fig


def strain_limit_pressure(grid) -> float | None:
    """Lowest inlet pressure (Pa) on the dense curve where the max strain reaches :data:`STRAIN_LIMIT`
    (linear interpolation between grid points); None if it stays below everywhere."""
    g = grid.sort_values("p_inlet_Pa")
    p = g["p_inlet_Pa"].to_numpy(float)
    e = g["max_strain"].to_numpy(float)
    above = np.flatnonzero(np.isfinite(e) & (e > STRAIN_LIMIT))
    if not above.size:
        return None
    k = int(above[0])
    if k == 0:
        return float(p[0])
    return float(p[k - 1] + (STRAIN_LIMIT - e[k - 1]) * (p[k] - p[k - 1]) / (e[k] - e[k - 1]))


def prediction_figure(name, table, pj, units: DisplayUnits, fit_steps=None, fit_curve=None):
    """A predicted run (:func:`draw_prediction`) with a caption that says where small strain ends."""
    u = units
    fig = draw_prediction(name, table, pj, units, fit_steps, fit_curve)
    grid = table[table["point"] == "grid"]
    p_lim = strain_limit_pressure(grid)
    band = pj.get("band", {})
    max_e = float(np.nanmax(grid["max_strain"].to_numpy(float))) if len(grid) else float("nan")
    if p_lim is None:
        where = (f"The model stays within small strain (max strain {number(max_e, 2)} <= {STRAIN_LIMIT:g}) over the "
                 "whole curve.")
    else:
        where = (f"The purple line marks where the largest strain reaches {STRAIN_LIMIT:g} "
                 f"({number(float(u.pressure(p_lim)), 3)} {u.pressure_unit}): beyond it (shaded) the small-strain "
                 "model is used outside its range.")
    rigid = (" The rigid run's data and fit are drawn for comparison."
             if pj["kind"] == "flexible" and fit_steps is not None and fit_curve is not None else "")
    caption = (f"Prediction for {name} ({pj['kind']}, {pj['wall']} wall) from the rigid fit, with its "
               f"{band.get('level', 0.95):.0%} band from {band.get('n_samples', '?')} samples of the fitted "
               f"parameters, against the data (two-standard-error bars); the Darcy line and the plateau level for "
               f"reference; left linear, right log-log.{rigid} {where}")
    return figure_from_matplotlib(fig, f"prediction-{name}", caption)


def draw_prediction(name, table, pj, units: DisplayUnits, fit_steps=None, fit_curve=None):
    """A predicted run (``prediction.csv`` and ``prediction.json``): its data, the prediction with its
    band, the Darcy line and the plateau level (linear and log-log); the rigid data and fit for a
    flexible run; the small-strain limit (:func:`strain_limit_pressure`) as a vertical line with the
    region beyond it shaded. A :class:`matplotlib.figure.Figure`."""
    u, name = units, _plain(name)
    fig, axes = subplots(1, 2, figsize=(11.2, 4.4), layout="constrained")
    steps = table[table["point"] == "step"]
    grid = table[table["point"] == "grid"].sort_values("p_inlet_Pa")
    flexible = pj["kind"] == "flexible"
    colour = FLEX_COLOUR if flexible else RIGID_COLOUR
    q_all = np.r_[steps["q_meas_m3_per_s"].to_numpy(float), grid["q_pred_m3_per_s"].to_numpy(float)]
    show_rigid = flexible and fit_steps is not None and fit_curve is not None
    if show_rigid:
        q_all = np.r_[q_all, fit_steps["q_m3_per_s"].to_numpy(float)]
    p_lim = strain_limit_pressure(grid)
    band = pj.get("band", {})
    p = u.pressure(grid["p_inlet_Pa"].to_numpy(float))
    for ax in axes:
        if show_rigid:
            _errorbars(ax, u, fit_steps["p_inlet_Pa"], fit_steps["q_m3_per_s"], fit_steps["q_stderr_m3_per_s"],
                       RIGID_COLOUR, "rigid data (fitted)")
            for run in fit_curve["run"].unique():
                cv = fit_curve[fit_curve["run"] == run]
                ax.plot(u.pressure(cv["p_inlet_Pa"].to_numpy(float)), u.flow(cv["q_fit_m3_per_s"].to_numpy(float)),
                        color=RIGID_COLOUR, label=f"rigid fit ({_plain(run)})")
        _errorbars(ax, u, steps["p_inlet_Pa"], steps["q_meas_m3_per_s"], steps["q_meas_stderr_m3_per_s"], colour,
                   f"{name} (data, 2 s.e.)")
        ax.plot(p, u.flow(grid["q_pred_m3_per_s"].to_numpy(float)), ls="--" if flexible else "-", color=colour,
                label=f"{pj['wall']} prediction")
        lo, hi = grid["q_lo_m3_per_s"].to_numpy(float), grid["q_hi_m3_per_s"].to_numpy(float)
        if np.isfinite(lo).any():
            ax.fill_between(p, u.flow(lo), u.flow(hi), color=colour, alpha=0.25, lw=0,
                            label=f"{band.get('level', 0.95):.0%} band ({band.get('n_samples', '?')} samples)")
        _references(ax, u, grid["p_inlet_Pa"], grid["q_darcy_m3_per_s"], grid["q_plateau_m3_per_s"])
        if p_lim is not None:
            x = float(u.pressure(p_lim))
            ax.axvline(x, color=LIMIT_COLOUR, lw=1.2)
            ax.axvspan(x, float(np.nanmax(p)) * 1.05, color=LIMIT_COLOUR, alpha=0.07, lw=0,
                       label=f"max strain above {STRAIN_LIMIT:g} (beyond small strain)")
    max_e = float(np.nanmax(grid["max_strain"].to_numpy(float))) if len(grid) else float("nan")
    _flow_axes(axes, u, np.nanmin(q_all[q_all > 0]), np.nanmax(q_all))
    v = pj["verdicts"]
    title = f"{name}: {pj['kind']} prediction (data: {v['data']['verdict']}, model: {v['model']['verdict']})"
    axes[0].set_title(title, fontsize=9)
    axes[1].set_title("log-log", fontsize=9)
    if p_lim is None:
        axes[1].text(0.98, 0.03, f"small strain holds over the whole curve (max strain {number(max_e, 2)})",
                     transform=axes[1].transAxes, ha="right", va="bottom", fontsize=7.5, color=LIMIT_COLOUR)
    return fig


def validity_figure(tables: dict, units: DisplayUnits):
    """Max strain along each predicted curve against the inlet pressure, and the three validity flags."""
    u = units
    fig, (ax, ax2) = subplots(1, 2, figsize=(11.2, 3.9), layout="constrained")
    labels = []
    for y, (name, t) in enumerate(tables.items()):
        name = _plain(name)
        g = t[t["point"] == "grid"].sort_values("p_inlet_Pa")
        p = u.pressure(g["p_inlet_Pa"].to_numpy(float))
        (line,) = ax.semilogx(p, g["max_strain"].to_numpy(float), label=name)
        st = t[t["point"] == "step"]
        ax.semilogx(u.pressure(st["p_inlet_Pa"].to_numpy(float)), st["max_strain"], "o", ms=3.5, color=line.get_color())
        flags = (g["valid_small_strain"], g["contact_ok"], g["compacted"])
        for k, (ok, colour) in enumerate(zip(flags, ("#b23a48", "#7b2cbf", "#6b7a86"))):
            ok = ok.astype(bool).to_numpy()
            ax2.scatter(p[~ok], np.full((~ok).sum(), 3 * y + k), s=8, color=colour, marker="s")
            ax2.scatter(p[ok], np.full(ok.sum(), 3 * y + k), s=8, color="#2d6a4f", marker="s", alpha=0.35)
        labels += [f"{name}: strain <= {STRAIN_LIMIT:g}", f"{name}: wall contact", f"{name}: phi <= Phi"]
    ax.axhline(STRAIN_LIMIT, color="k", ls="--", lw=1)
    ax.text(ax.get_xlim()[0], STRAIN_LIMIT * 1.025, f" small-strain limit {STRAIN_LIMIT:g}", fontsize=8, va="bottom")
    ax.set_xlabel(f"inlet pressure ({u.pressure_unit})")
    ax.set_ylabel("largest strain |eps_zz|")
    ax.legend(fontsize=8)
    ax.set_title("strain along the predicted curves", fontsize=10)
    ax2.set_yticks(range(len(labels)), labels, fontsize=7)
    ax2.set_xscale("log")
    ax2.set_xlabel(f"inlet pressure ({u.pressure_unit})")
    ax2.set_title("validity checks (green: holds; red, purple, grey: fails)", fontsize=9)
    return figure_from_matplotlib(fig, "validity", "Left: the largest strain along each predicted curve (line: dense "
                                  "curve, dots: the measured steps) with the small-strain limit. Right: at every "
                                  "pressure of the dense curve, whether small strain, wall contact and global "
                                  "compaction (phi <= Phi) hold.")


def regime_map_figure(pl, ingest_out: dict, fit: dict, units: DisplayUnits, resolution: int = 60):
    """The (P, S) regime map at the flexible run's groups (fitted Phi, E_s) with its steps marked.

    Returns ``(figure or None, data for report.json)``.
    """
    from beadflow.lab.scene import Scene
    from beadflow.maps import compute_map, plot_map, scene_mark

    flex = [ingest_out[r.name] for r in pl.flexible_runs]
    if not flex:
        return None, {"note": "no flexible run: a rigid tube has no finite S to place on the map"}
    run = flex[0]
    scene = Scene.load(run / "run.toml")
    E_s, Phi = fit["E_s_Pa"], fit["Phi"]
    g = scene.groups(E_s)
    m = compute_map("P-S", L=float(g["L"]), T=float(g["T"]), Phi=float(Phi), resolution=resolution,
                    executor="serial")
    mark = scene_mark(run, E_s, "P-S")
    fig = plot_map(m, marks=[mark])
    data = {"plane": "P-S", "L": float(g["L"]), "T": float(g["T"]), "Phi": float(Phi), "S_run": float(g["S"]),
            "resolution": resolution, "counts": m.counts(),
            "note": (f"Regime map in (P, S) at the sleeve run's L = {g['L']:.3g}, T = {g['T']:.3g} and the fitted "
                     f"Phi = {Phi:.4g}; the dots are {run.name}'s pressure steps at S = {g['S']:.3g} "
                     f"(E_s = {E_s:.4g} Pa).")}
    caption = (f"Regime map in the dimensionless load P and the sleeve-to-skeleton stiffness ratio S at {run.name}'s bed weight "
               f"L = {number(g['L'], 3)}, bending group T = {number(g['T'], 3)} and the fitted porosity "
               f"Phi = {number(Phi, 4)}; the dots are {run.name}'s pressure steps at S = {number(g['S'], 3)} "
               f"(E_s = {number(float(units.modulus(E_s)), 4)} {units.modulus_unit}).")
    return figure_from_matplotlib(fig, "regime-map", caption), data
