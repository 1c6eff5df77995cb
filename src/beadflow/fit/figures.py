"""Figures of a fit and of a prediction: flow against inlet pressure, linear and log-log.

Built on :func:`beadflow.plotting.subplots` (a free-standing figure, whatever the caller's backend) and
written with :func:`beadflow.plotting.save_figure` (atomic, byte-reproducible). Units on the axes are
``units`` (:class:`LabUnits` by default: pressure in mbar, flow in mL/min; the report passes its own), the
tables stay in SI. The report draws its fit and prediction figures with these same functions.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from beadflow.model.result import STRAIN_LIMIT
from beadflow.plotting import save_figure, subplots

MBAR = 100.0  # Pa
ML_PER_MIN = 1e-6 / 60.0  # m^3/s
DPI = 130


class LabUnits:
    """The lab's units of the command-line figures: pressure in mbar, flow in mL/min (SI in)."""

    flow_unit, pressure_unit, modulus_unit = "mL/min", "mbar", "kPa"

    @staticmethod
    def flow(q_si):
        return q_si / ML_PER_MIN

    @staticmethod
    def pressure(p_si):
        return p_si / MBAR

    @staticmethod
    def modulus(e_si):
        return e_si / 1e3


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
    """Labels, limits and grids of a (linear, log-log) pair of flow axes, and the legend below the figure."""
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
    """Log axes labelled 20, 30, 100 rather than 2 x 10^1 (a linear axis keeps its own labels, signs and all)."""
    from matplotlib.ticker import LogFormatter

    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() != "log":
            continue
        axis.set_major_formatter(LogFormatter(labelOnlyBase=False))
        axis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(1.5, 0.6)))


def draw_fit(steps, curve, units=None):
    """The rigid fit: data with two-standard-error bars, fitted curve with its band, the Darcy line and
    the plateau level (linear and log-log), and the residuals in standard errors below (``fit_steps.csv``,
    ``fit_curve.csv``); a :class:`matplotlib.figure.Figure`."""
    u = units or LabUnits()
    fig, axes = subplots(2, 2, figsize=(11.2, 6.6), layout="margins", height_ratios=[1, 0.45])
    top, res = axes[0], axes[1]
    res[1].sharex(top[1])
    series = []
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
        series.append((s["p_inlet_Pa"], s["residual_sigma"], c, _plain(run)))
    q_all = np.r_[steps["q_m3_per_s"].to_numpy(float), curve["q_fit_m3_per_s"].to_numpy(float)]
    _flow_axes(top, u, np.nanmin(q_all[q_all > 0]), np.nanmax(q_all))
    top[0].set_title("rigid fit", fontsize=10)
    top[1].set_title("rigid fit (log-log)", fontsize=10)
    _residual_axes(res, u, series)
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


def draw_prediction(name, table, pj, units=None, fit_steps=None, fit_curve=None):
    """A predicted run (``prediction.csv`` and ``prediction.json``): its data, the prediction with its
    band, the Darcy line and the plateau level (linear and log-log); the rigid data and fit for a
    flexible run; the small-strain limit (:func:`strain_limit_pressure`) as a vertical line with the
    region beyond it shaded; below, each step's residual in standard errors (measurement and band). A
    :class:`matplotlib.figure.Figure`."""
    u, name = units or LabUnits(), _plain(name)
    fig, grid_axes = subplots(2, 2, figsize=(11.2, 6.4), layout="margins", height_ratios=[1, 0.42])
    axes, res = grid_axes[0], grid_axes[1]
    res[0].sharex(axes[0])
    res[1].sharex(axes[1])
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
        axes[1].text(0.98, 0.03, f"small strain holds over the whole curve (max strain {max_e:.2g})",
                     transform=axes[1].transAxes, ha="right", va="bottom", fontsize=7.5, color=LIMIT_COLOUR)
    _residual_axes(res, u, [(steps["p_inlet_Pa"], steps["residual_sigma"], colour, name)])
    return fig


def _residual_axes(axes, u, series):
    """The residual panels below a (linear, log-log) pair: residuals in standard errors against the inlet
    pressure, with the zero line and +/- 2 dashed; ``series`` is ``[(p_Pa, residual, colour, label)]``."""
    for ax, log in zip(axes, (False, True)):
        for p, r, colour, label in series:
            ax.plot(u.pressure(np.asarray(p, float)), np.asarray(r, float), "o", ms=3.5, color=colour, label=label)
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


def drawing_tag(what: str, units=None) -> str:
    """What a saved figure shows and how it was drawn: ``what`` (``fit``, ``prediction of NAME``), the units
    of its axes, and a digest of the drawing code (this module, :mod:`beadflow.plotting`) and matplotlib's
    version. The CLI's figures carry it (:func:`beadflow.plotting.png_tag`); a figure whose tag equals the
    one it would be drawn with now is the same picture, so the report uses the file (:func:`drawn_png`)."""
    u = units or LabUnits()
    return f"{what}; pressure in {u.pressure_unit}; flow in {u.flow_unit}; drawn by {_code_digest()}"


@functools.lru_cache(maxsize=1)
def _code_digest() -> str:
    """A digest of what draws the figures (this module's and :mod:`beadflow.plotting`'s source, the small-strain
    limit they mark, matplotlib's version); empty when a source cannot be read (then no file is ever reused)."""
    import hashlib

    import matplotlib

    import beadflow.plotting

    h = hashlib.sha256(f"{matplotlib.__version__} {STRAIN_LIMIT!r}".encode())
    try:
        for source in (__file__, beadflow.plotting.__file__):
            h.update(Path(source).read_bytes())
    except (OSError, TypeError):
        return ""
    return h.hexdigest()[:16]


def drawn_png(path, what: str, units=None) -> bytes | None:
    """The bytes of the figure at ``path`` if it was saved with :func:`drawing_tag` ``(what, units)``, that
    is, drawn by this code from the same stage outputs in these units; None otherwise (draw it)."""
    from beadflow.plotting import png_tag

    from beadflow.errors import InputError
    from beadflow.fileio import read_regular

    if not _code_digest():
        return None
    try:  # a regular file only (a FIFO or a folder there is not waited on, nor read): else it is drawn
        png = read_regular(path, "a figure")
    except (InputError, OSError):
        return None
    return png if png_tag(png) == drawing_tag(what, units) else None


def fit_figure(fit, steps, curve, path) -> None:
    """``fit.png`` of ``beadflow fit``: :func:`draw_fit` in the lab's units."""
    save_figure(draw_fit(steps, curve), path, dpi=DPI, tag=drawing_tag("fit"))


def prediction_figure(pred, path) -> None:
    """``prediction.png`` of ``beadflow predict``: :func:`draw_prediction` in the lab's units."""
    save_figure(draw_prediction(pred.run.name, pred.table, pred.summary(), None, pred.fit_steps, pred.fit_curve), path,
                dpi=DPI, tag=drawing_tag(f"prediction of {pred.run.name}"))


def _axes(ncols=2, height=4.2):
    fig, axes = subplots(1, ncols, figsize=(5.6 * ncols, height), layout="margins")
    return fig, np.atleast_1d(axes)


def permeability_figure(pf, path) -> None:
    """The transient fit: within-step rates (2-s.e. bars, bin widths) with the model's outflow and bin
    rates against time, and the residuals in standard errors."""
    fig, axes = _axes(height=4.0)
    colours = [RIGID_COLOUR, "tab:green", "tab:purple", "tab:orange", "tab:brown"]
    bins, curve = pf.bins, pf.curve
    for k, run in enumerate(bins["run"].unique()):
        c = colours[k % len(colours)]
        b = bins[bins["run"] == run]
        mid = 0.5 * (b["t_start_s"] + b["t_end_s"]).to_numpy()
        half = 0.5 * (b["t_end_s"] - b["t_start_s"]).to_numpy()
        axes[0].errorbar(mid, b["q_m3_per_s"] / ML_PER_MIN, xerr=half, yerr=2.0 * b["q_stderr_m3_per_s"] / ML_PER_MIN,
                         fmt="o", ms=3, color=c, elinewidth=0.8, capsize=1.5, label=f"{_plain(run)} (bins, 2 s.e.)", zorder=3)
        axes[0].plot(mid, b["q_model_m3_per_s"] / ML_PER_MIN, "x", ms=4, color="k", zorder=4,
                     label="model bin rate" if k == 0 else None)
        if curve is not None and len(curve):
            cv = curve[curve["run"] == run]
            axes[0].plot(cv["t_s"], cv["q_out_m3_per_s"] / ML_PER_MIN, lw=0.9, color=c, alpha=0.8,
                         label=f"{_plain(run)} model outflow")
        axes[1].plot(mid, b["residual"], "o", ms=3, color=c, label=_plain(run))
    axes[0].set_xlabel("time from the first change (s)")
    axes[0].set_ylabel("flow rate (mL/min)")
    q = bins["q_m3_per_s"].to_numpy(float)
    axes[0].set_ylim(0, 1.3 * np.nanmax(q) / ML_PER_MIN)
    e = pf.stderr.get("k_factor")
    kf = f"{pf.k_factor:.4g}" + (f" +/- {e:.2g}" if e is not None else "")
    axes[0].set_title(f"transient fit: Phi = {pf.values['Phi']:.4g}, E_s = {pf.values['E_s_Pa']:.4g} Pa, "
                      f"k_bar factor {kf}", fontsize=9)
    axes[0].legend(fontsize=7, loc="lower right")
    axes[1].axhline(0.0, color=REF_COLOUR, lw=0.8)
    for s in (-2.0, 2.0):
        axes[1].axhline(s, color=REF_COLOUR, lw=0.6, ls=":")
    axes[1].set_xlabel("time from the first change (s)")
    axes[1].set_ylabel("residual (standard errors)")
    axes[1].set_title(f"chi-square {pf.chi_square:.4g} on {pf.dof} dof", fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
    save_figure(fig, path, dpi=DPI)
