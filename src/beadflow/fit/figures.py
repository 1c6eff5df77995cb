"""Figures of a fit and of a prediction: flow against inlet pressure, linear and log-log.

Built on :func:`beadflow.plotting.subplots` (a free-standing figure, whatever the caller's backend) and
written with :func:`beadflow.plotting.save_figure` (atomic, byte-reproducible). Units on the axes are the
lab's: pressure in mbar, flow in mL/min (the tables stay in SI).
"""
from __future__ import annotations

import numpy as np

from beadflow.plotting import save_figure, subplots

MBAR = 100.0  # Pa
ML_PER_MIN = 1e-6 / 60.0  # m^3/s
RIGID_COLOUR, FLEX_COLOUR, REF_COLOUR = "tab:blue", "tab:red", "0.45"


DPI = 130


def _axes(ncols=2, height=4.2):
    fig, axes = subplots(1, ncols, figsize=(5.6 * ncols, height), layout="constrained")
    return fig, np.atleast_1d(axes)


def _data(ax, p, q, dq, colour, label):
    ax.errorbar(np.asarray(p) / MBAR, np.asarray(q) / ML_PER_MIN, yerr=2.0 * np.asarray(dq) / ML_PER_MIN, fmt="o",
                ms=3.5, color=colour, ecolor=colour, elinewidth=1, capsize=2, label=label, zorder=3)


def _references(ax, p, q_darcy, q_plateau, label_suffix=""):
    ax.plot(np.asarray(p) / MBAR, np.asarray(q_darcy) / ML_PER_MIN, ls=":", color=REF_COLOUR,
            label=f"Darcy line{label_suffix}")
    ax.axhline(float(np.atleast_1d(q_plateau)[0]) / ML_PER_MIN, ls="--", lw=0.9, color=REF_COLOUR,
               label=f"plateau level{label_suffix}")


def _finish(axes, title, q_max, q_min):
    for ax, log in zip(axes, (False, True)):
        ax.set_xlabel("inlet pressure above the outlet (mbar)")
        ax.set_ylabel("flow rate (mL/min)")
        if log:
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_ylim(0.7 * q_min / ML_PER_MIN, 1.6 * q_max / ML_PER_MIN)
            ax.set_title(f"{title} (log-log)", fontsize=10)
        else:
            ax.set_xlim(left=0)
            ax.set_ylim(0, 1.15 * q_max / ML_PER_MIN)
            ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, which="both" if log else "major")
    axes[0].legend(fontsize=7.5, loc="upper left")


def fit_figure(fit, steps, curve, path) -> None:
    """Data with 2-sigma error bars, the fitted curve with its band, the Darcy line and the plateau level."""
    fig, axes = _axes()
    colours = [RIGID_COLOUR, "tab:green", "tab:purple", "tab:orange", "tab:brown"]
    for ax in axes:
        for k, run in enumerate(curve["run"].unique()):
            c = colours[k % len(colours)]
            s = steps[steps["run"] == run]
            cv = curve[curve["run"] == run]
            _data(ax, s["p_inlet_Pa"], s["q_m3_per_s"], s["q_stderr_m3_per_s"], c, f"{run} (data, 2 s.e.)")
            p, q, dq = (cv[k].to_numpy() / f for k, f in (("p_inlet_Pa", MBAR), ("q_fit_m3_per_s", ML_PER_MIN),
                                                           ("q_fit_stderr_m3_per_s", ML_PER_MIN)))
            ax.plot(p, q, color=c, label=f"{run} fit")
            if np.isfinite(dq).any():
                ax.fill_between(p, q - 2 * dq, q + 2 * dq, color=c, alpha=0.2, lw=0)
            if k == 0:
                _references(ax, cv["p_inlet_Pa"], cv["q_darcy_m3_per_s"], cv["q_plateau_m3_per_s"])
    title = f"rigid fit: Phi = {fit.Phi:.5g}, E_s = {fit.E_s:.5g} Pa"
    q = np.r_[steps["q_m3_per_s"].to_numpy(float), curve["q_fit_m3_per_s"].to_numpy(float)]
    _finish(axes, title, np.nanmax(q), np.nanmin(q))
    save_figure(fig, path, dpi=DPI)


def prediction_figure(pred, path) -> None:
    """The fitted rigid data and curve, the predicted run's data, its prediction with the band, the Darcy
    line and the plateau level of the predicted run's scene; linear and log-log."""
    fig, axes = _axes()
    steps = pred.table[pred.table["point"] == "step"]
    grid = pred.table[pred.table["point"] == "grid"]
    colour = FLEX_COLOUR if pred.kind == "flexible" else RIGID_COLOUR
    q = np.r_[steps["q_meas_m3_per_s"].to_numpy(float), grid["q_pred_m3_per_s"].to_numpy(float)]
    if pred.kind == "flexible" and pred.fit_steps is not None:
        q = np.r_[q, pred.fit_steps["q_m3_per_s"].to_numpy(float)]
    for ax in axes:
        if pred.kind == "flexible" and pred.fit_steps is not None:
            fs, fc = pred.fit_steps, pred.fit_curve
            _data(ax, fs["p_inlet_Pa"], fs["q_m3_per_s"], fs["q_stderr_m3_per_s"], RIGID_COLOUR, "rigid data (fitted)")
            for run in fc["run"].unique():
                cv = fc[fc["run"] == run]
                ax.plot(cv["p_inlet_Pa"] / MBAR, cv["q_fit_m3_per_s"] / ML_PER_MIN, color=RIGID_COLOUR,
                        label=f"rigid fit ({run})")
        _data(ax, steps["p_inlet_Pa"], steps["q_meas_m3_per_s"], steps["q_meas_stderr_m3_per_s"], colour,
              f"{pred.run.name} (data, 2 s.e.)")
        p = grid["p_inlet_Pa"].to_numpy() / MBAR
        ax.plot(p, grid["q_pred_m3_per_s"] / ML_PER_MIN, ls="--" if pred.kind == "flexible" else "-", color=colour,
                label=f"{pred.wall} prediction")
        if np.isfinite(grid["q_lo_m3_per_s"]).any():
            ax.fill_between(p, grid["q_lo_m3_per_s"] / ML_PER_MIN, grid["q_hi_m3_per_s"] / ML_PER_MIN, color=colour,
                            alpha=0.25, lw=0, label=f"{pred.settings.level:.0%} band ({pred.n_samples} samples)")
        _references(ax, grid["p_inlet_Pa"], grid["q_darcy_m3_per_s"], grid["q_plateau_m3_per_s"])
    v = pred.verdicts
    title = (f"{pred.kind} prediction: data '{v['data']['verdict']}', model '{v['model']['verdict']}'")
    _finish(axes, title, np.nanmax(q), np.nanmin(q[q > 0]))
    save_figure(fig, path, dpi=DPI)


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
                         fmt="o", ms=3, color=c, elinewidth=0.8, capsize=1.5, label=f"{run} (bins, 2 s.e.)", zorder=3)
        axes[0].plot(mid, b["q_model_m3_per_s"] / ML_PER_MIN, "x", ms=4, color="k", zorder=4,
                     label="model bin rate" if k == 0 else None)
        if curve is not None and len(curve):
            cv = curve[curve["run"] == run]
            axes[0].plot(cv["t_s"], cv["q_out_m3_per_s"] / ML_PER_MIN, lw=0.9, color=c, alpha=0.8,
                         label=f"{run} model outflow")
        axes[1].plot(mid, b["residual"], "o", ms=3, color=c, label=run)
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
