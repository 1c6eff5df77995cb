"""The report's figures, drawn from the stage outputs in the report's unit system.

Every figure is a free-standing :class:`matplotlib.figure.Figure` (:func:`beadflow.plotting.subplots`);
each returns a :class:`~beadflow.report.build.Figure` whose caption describes exactly the panels drawn.
"""
from __future__ import annotations

import numpy as np

from beadflow.fit.figures import (  # noqa: F401  (drawn here too; the names stay importable from here)
    FLEX_COLOUR, LIMIT_COLOUR, REF_COLOUR, RIGID_COLOUR, RUN_COLOURS, _plain, _plain_log_ticks, draw_fit,
    draw_prediction, drawn_png, strain_limit_pressure)
from beadflow.model.result import STRAIN_LIMIT
from beadflow.plotting import subplots
from beadflow.report.build import Figure, figure_from_matplotlib
from beadflow.report.format import DisplayUnits, number

def fit_figure(steps, curve, units: DisplayUnits, drawn=None):
    """The rigid fit (:func:`draw_fit`) with its caption; ``drawn``: the fit stage's ``fit.png``, used as it
    is when it is this very figure (:func:`~beadflow.fit.figures.drawn_png`: same code, same units)."""
    caption = ("Rigid-wall data with two-standard-error bars, the fitted model with its band, the Darcy line and the "
               "plateau level (left linear, right log-log); below, each step's residual in standard errors (dashed: "
               "+/- 2).")
    return _stage_or_drawn(drawn, "fit", units, "fit", caption, lambda: draw_fit(steps, curve, units))


def _stage_or_drawn(path, what, units, key, caption, draw):
    """The stage's own PNG at ``path`` where it is this very figure (:func:`~beadflow.fit.figures.drawn_png`),
    else ``draw()`` rendered."""
    png = drawn_png(path, what, units) if path is not None else None
    if png is not None:
        return Figure(key, png, caption)
    return figure_from_matplotlib(draw(), key, caption)


def prediction_figure(name, table, pj, units: DisplayUnits, fit_steps=None, fit_curve=None, drawn=None):
    """A predicted run (:func:`draw_prediction`) with a caption that says where small strain ends; ``drawn``:
    the predict stage's ``prediction.png``, used as it is when it is this very figure (as in :func:`fit_figure`)."""
    u = units
    grid = table[table["point"] == "grid"]
    p_lim = strain_limit_pressure(grid)
    band = pj.get("band", {})
    max_e = float(np.nanmax(grid["max_strain"].to_numpy(float))) if len(grid) else float("nan")
    if p_lim is None:
        where = (f"The model stays within small strain (max strain {number(max_e, 2)} <= {STRAIN_LIMIT:g}) over the "
                 "whole curve.")
    else:
        where = (f"The purple line marks where the largest strain reaches {STRAIN_LIMIT:g} "
                 f"({number(float(u.pressure(p_lim)), 4)} {u.pressure_unit}, interpolated on the dense curve): beyond "
                 "it (shaded) the small-strain "
                 "model is used outside its range.")
    rigid = (" The rigid run's data and fit are drawn for comparison."
             if pj["kind"] == "flexible" and fit_steps is not None and fit_curve is not None else "")
    caption = (f"Prediction for {name} ({pj['kind']}, {pj['wall']} wall) from the rigid fit, with its "
               f"{band.get('level', 0.95):.0%} band from {band.get('n_samples', '?')} samples of the fitted "
               f"parameters, against the data (two-standard-error bars); the Darcy line and the plateau level for "
               f"reference; left linear, right log-log; below, each step's residual in standard errors of the "
               f"measurement and the band (dashed: +/- 2).{rigid} {where}")
    return _stage_or_drawn(drawn, f"prediction of {name}", units, f"prediction-{name}", caption,
                           lambda: draw_prediction(name, table, pj, units, fit_steps, fit_curve))


def validity_figure(tables: dict, units: DisplayUnits, walls: dict | None = None):
    """Max strain along each predicted curve against the inlet pressure, and the three validity flags."""
    u = units
    walls = walls or {}
    fig, (ax, ax2) = subplots(1, 2, figsize=(11.2, 3.9), layout="margins")
    labels = []
    bulging = []
    for y, (name, t) in enumerate(tables.items()):
        shown = _plain(name)
        g = t[t["point"] == "grid"].sort_values("p_inlet_Pa")
        p = u.pressure(g["p_inlet_Pa"].to_numpy(float))
        wall = walls.get(name)
        (line,) = ax.semilogx(p, g["max_strain"].to_numpy(float), label=f"{shown} ({wall} wall)" if wall else shown)
        st = t[t["point"] == "step"]
        ax.semilogx(u.pressure(st["p_inlet_Pa"].to_numpy(float)), st["max_strain"], "o", ms=3.5, color=line.get_color())
        flags = (g["valid_small_strain"], g["contact_ok"], g["compacted"])
        for k, (ok, colour) in enumerate(zip(flags, ("#b23a48", "#7b2cbf", "#6b7a86"))):
            ok = ok.astype(bool).to_numpy()
            ax2.scatter(p[~ok], np.full((~ok).sum(), 3 * y + k), s=8, color=colour, marker="s")
            ax2.scatter(p[ok], np.full(ok.sum(), 3 * y + k), s=8, color="#2d6a4f", marker="s", alpha=0.35)
        labels += [f"{shown}: strain <= {STRAIN_LIMIT:g}", f"{shown}: wall contact", f"{shown}: phi <= Phi"]
        if wall in ("membrane", "coupled") and not g["compacted"].astype(bool).any():
            bulging.append(name)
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
    for a in (ax, ax2):
        _plain_log_ticks(a)
    caption = ("Left: the largest strain along each predicted curve (line: dense curve, dots: the measured steps) "
               "with the small-strain limit. Right: at every pressure of the dense curve, whether small strain, "
               "wall contact and global compaction (phi <= Phi) hold.")
    if bulging:
        caption += (f" The compaction strip of {', '.join(bulging)} fails everywhere, as it must: the sleeve bulges "
                    "under any inlet pressure, so the bed dilates (phi > Phi) near the inlet; the model allows that "
                    "(the check says where the bed is no longer compacted everywhere, not that the prediction fails).")
    return figure_from_matplotlib(fig, "validity", caption)


def parity_figure(preds: dict, units: DisplayUnits):
    """Measured against predicted flow for every predicted run (two-standard-error bars, the 1:1 line), and
    the relative residual against the predicted flow with the band's half-width."""
    u = units
    fig, (ax, ax2) = subplots(1, 2, figsize=(11.2, 4.2), layout="margins")
    lo_hi = []
    for k, (name, (table_, wall)) in enumerate(preds.items()):
        colour = RUN_COLOURS[k % len(RUN_COLOURS)]
        st = table_[table_["point"] == "step"]
        qp, qm = u.flow(st["q_pred_m3_per_s"].to_numpy(float)), u.flow(st["q_meas_m3_per_s"].to_numpy(float))
        dq = 2.0 * u.flow(st["q_meas_stderr_m3_per_s"].to_numpy(float))
        label = f"{_plain(name)} ({wall} wall)"
        ax.errorbar(qp, qm, yerr=dq, fmt="o", ms=3.5, color=colour, elinewidth=1, capsize=2, label=label)
        rel = 100.0 * (qm / qp - 1.0)
        ax2.errorbar(qp, rel, yerr=100.0 * dq / qp, fmt="o", ms=3.5, color=colour, elinewidth=1, capsize=2, label=label)
        half = 50.0 * (st["q_hi_m3_per_s"].to_numpy(float) - st["q_lo_m3_per_s"].to_numpy(float)) / st[
            "q_pred_m3_per_s"].to_numpy(float)
        order = np.argsort(qp)
        if np.isfinite(half).any():
            ax2.fill_between(qp[order], -half[order], half[order], color=colour, alpha=0.15, lw=0)
        lo_hi += [np.nanmin(np.r_[qp, qm]), np.nanmax(np.r_[qp, qm])]
    lim = (0.9 * min(lo_hi), 1.1 * max(lo_hi)) if lo_hi else (0.1, 1.0)
    ax.plot(lim, lim, color=REF_COLOUR, lw=0.9, ls="--", label="measured = predicted")
    for a in (ax, ax2):
        a.set_xscale("log")
        a.set_xlabel(f"predicted flow ({u.flow_unit})")
        a.grid(alpha=0.3, which="both")
        _plain_log_ticks(a)
    ax.set_yscale("log")
    ax.set_xlim(*lim)
    ax.set_ylim(*lim)
    _plain_log_ticks(ax)
    ax.set_ylabel(f"measured flow ({u.flow_unit})")
    ax.set_title("measured against predicted", fontsize=10)
    ax2.axhline(0.0, color="k", lw=0.8)
    ax2.set_ylabel("measured / predicted - 1 (%)")
    ax2.set_title("relative residual (shaded: the band's half-width)", fontsize=10)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(4, len(labels)), fontsize=7.5, frameon=False)
    return figure_from_matplotlib(fig, "parity", "Every predicted step: measured flow (two-standard-error bars) "
                                  "against the predicted flow, with the line measured = predicted (left, log-log), and "
                                  "the relative residual measured/predicted - 1 with the 95% band's half-width shaded "
                                  "(right). No parameter was fitted to the flexible runs' data.")


def regime_map_figure(pl, ingest_out: dict, fit: dict, units: DisplayUnits, resolution: int = 60,
                      wall: str = "membrane"):
    """The (P, S) regime map at the flexible run's groups (fitted Phi, E_s) with its steps marked.

    The map is the paper's, on the membrane wall; ``wall`` is the wall the run is predicted with, named in
    the caption when it is another. Returns ``(figure or None, data for report.json)``.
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
    L_, T_, S_ = number(g["L"], 3), number(g["T"], 3), number(g["S"], 3)
    Phi_, E_text = fitted_values_text(fit, units)
    mark = scene_mark(run, E_s, "P-S", label=f"{_plain(run.name)}: its steps (S = {S_}, E_s = {E_text})")
    fig = plot_map(m, marks=[mark], title=f"Flow-rate regimes (membrane wall), L = {L_}, T = {T_}, Phi = {Phi_}")
    counts = m.counts()
    data = {"plane": "P-S", "wall": "membrane", "L": float(g["L"]), "T": float(g["T"]), "Phi": float(Phi),
            "S_run": float(g["S"]), "resolution": resolution, "counts": counts,
            "note": (f"Regime map in (P, S) at the sleeve run's L = {L_}, T = {T_} and the fitted Phi = {Phi_}; the "
                     f"dots are {run.name}'s pressure steps at S = {S_} (E_s = {E_text}).")}
    caption = (f"Regime map on the membrane wall (the paper's map) in the dimensionless load P and the sleeve-to-"
               f"skeleton stiffness ratio S at {run.name}'s bed weight L = {L_}, bending group T = {T_} and the "
               f"fitted porosity Phi = {Phi_}; the dots are {run.name}'s pressure steps at S = {S_} (E_s = {E_text}).")
    if wall != "membrane":
        caption += (f" {run.name} itself is predicted with the {wall} wall (the effects ledger), whose flow rates "
                    "differ from the membrane's by a few percent; the regimes at its steps are those of the prediction "
                    "table.")
    caption += _not_converged_words(m, mark)
    return figure_from_matplotlib(fig, "regime-map", caption), data


def fitted_values_text(fit: dict, units: DisplayUnits) -> tuple[str, str]:
    """The fitted Phi and E_s (with its unit) as the summary prints them: rounded to their standard errors."""
    from beadflow.report.format import round_to_uncertainty

    m = float(units.modulus(1.0))
    phi = round_to_uncertainty(fit["Phi"], fit.get("Phi_stderr") or 0.0)
    e = round_to_uncertainty(fit["E_s_Pa"] * m, (fit.get("E_s_Pa_stderr") or 0.0) * m)
    return (phi[0] if phi[2] == 0 else number(fit["Phi"], 6),
            f"{e[0] if e[2] == 0 else number(fit['E_s_Pa'] * m, 6)} {units.modulus_unit}")


def _not_converged_words(m, mark) -> str:
    """The caption's sentence on the map's cells that did not converge: how many, where, and whether any is
    next to the run's steps (within one grid cell in S and a factor of two in P)."""
    status = np.asarray(m.result.status)
    bad = status == "not-converged"
    if not bad.any():
        return ""
    S, P = np.asarray(m.result.S, dtype=float)[bad], np.asarray(m.result.P, dtype=float)[bad]
    grid_S = np.unique(np.asarray(m.result.S, dtype=float))
    cell = float(np.max(np.diff(np.log10(grid_S)))) if grid_S.size > 1 else 1.0
    loads = np.atleast_1d(np.asarray(mark.load, dtype=float))
    near = (np.abs(np.log10(S) - np.log10(float(np.atleast_1d(mark.S)[0]))) <= cell) & \
        (P >= 0.5 * loads.min()) & (P <= 2.0 * loads.max())
    where = "one of them is next to the run's steps" if near.any() else "none is next to the run's steps"
    return (f" {int(bad.sum())} of the {status.size} cells (dark grey, not converged) have no answer: the solver's "
            f"resolution reached the map's cap before two resolutions agreed, at S from {number(S.min(), 2)} to "
            f"{number(S.max(), 2)} on the edge of existence (P from {number(P.min(), 2)} to {number(P.max(), 2)}); "
            f"{where}.")
