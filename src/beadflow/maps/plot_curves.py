"""Drawing the flow-rate curves on free-standing matplotlib figures.

- :func:`plot_pressure_family`: Q against P (or P/S, or L/2) for several S, with the Darcy line, Hewitt's
  plateau and the asymptotic formula, every curve stopped where the max strain first exceeds 0.2
  (figure "Mainresults2");
- :func:`figure_flow_rates`: its three panels (Q-P with chi(z) profiles in an inset, the P/S collapse,
  P against L/2 with the weak T dependence);
- :func:`figure_soft_wall`: soft walls without a plateau, Q against P and against L (figure "Mainresults3");
- :func:`figure_plateau_error`: relative distance to Hewitt's plateau (appendix figure "PlatComp").
"""
from __future__ import annotations

import numpy as np

from beadflow.model.result import STRAIN_LIMIT
from beadflow.plotting import subplots


def s_colours(S):
    """One colour per S (viridis over log S), as a dict."""
    from matplotlib import colormaps

    S = sorted(set(float(s) for s in S))
    cmap = colormaps["viridis"]
    t = np.linspace(0.0, 0.9, len(S)) if len(S) > 1 else [0.0]
    return {s: cmap(v) for s, v in zip(S, t)}


def plot_pressure_family(ax, df, *, x: str = "P", colours=None, style: str = "-", label: bool = True,
                         references: bool = True, asymptotic: bool = True, lw: float = 1.6):
    """Draw Q against ``x`` for each S of ``df`` (only the ``shown`` part of each curve).

    ``x`` is ``"P"``, ``"P/S"``, ``"L"`` or ``"L/2"``. References against P or L: the Darcy line
    (dashed black) and Hewitt's plateau (grey dash-dotted); the asymptotic formula is dotted in each
    curve's colour (pressure-driven curves only).
    """
    colours = colours or s_colours(df.S.unique())
    for s, d in df.groupby("S", sort=True):
        d = d[d.shown]
        if d.empty:
            continue
        xs = {"P": d.P, "P/S": d.P / d.S, "L": d.L, "L/2": d.L / 2.0}[x]
        ax.loglog(xs, d.Q, style, color=colours[float(s)], lw=lw, label=f"S = {s:g}" if label else None)
        if asymptotic and x in ("P", "P/S") and (d.L == 0).all():
            ax.loglog(xs, d.Q_asymptotic, ":", color=colours[float(s)], lw=1.2)
    if references and x in ("P", "L"):
        load = np.geomspace(df[x][df[x] > 0].min(), df[x].max(), 200)
        pos = (df.P + df.L) > 0
        k_Phi = float((df.Q_darcy[pos] / (np.pi * (df.P + df.L)[pos])).iloc[0])  # the law's k(Phi)
        ax.loglog(load, np.pi * load * k_Phi, "k--", lw=1.0, label="Darcy (undeformable)" if label else None)
        if np.isfinite(df.Q_plateau.iloc[0]):  # type-1 laws have no plateau
            ax.axhline(float(df.Q_plateau.iloc[0]), color="0.45", ls="-.", lw=1.0,
                       label="plateau (Hewitt)" if label else None)
    ax.set_ylabel(r"$Q_0$")
    ax.grid(True, which="major", alpha=0.25)


def _ylim(ax, df):
    q = df.Q[df.shown & np.isfinite(df.Q)]
    if len(q):
        ax.set_ylim(q.min() / 2, q.max() * 2)


def figure_flow_rates(data: dict):
    """The flow-rate figure: (a) Q-P with profiles inset, (b) Q against P/S, (c) Q-P against Q-(L/2), T dependence."""
    fig, axes = subplots(1, 3, figsize=(15, 4.8), layout="constrained")
    pr, gr, ts = data["pressure"], data["gravity"], data["pressure_T_small"]
    colours = s_colours(pr.S.unique())
    T, Phi = float(pr["T"].iloc[0]), float(pr.Phi.iloc[0])
    ax = axes[0]
    plot_pressure_family(ax, pr, colours=colours)
    inset = data["inset"]
    ax.plot(inset["P"], inset["Q"], "o", mfc="none", mec="k", ms=6)
    _ylim(ax, pr)
    ax.set_xlabel(r"$\mathcal{P}$")
    ax.set_title(f"(a) L = 0, T = {T:g}, Phi = {Phi:g}; dotted: asymptotic", fontsize=9)
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.2, 0.02))
    sub = ax.inset_axes([0.64, 0.1, 0.34, 0.36])
    for k, p in enumerate(inset["P"]):
        sub.plot(inset["z"], inset["chi"][k], lw=1.1, label=f"P = {p:g}")
    sub.set_xlabel("z", fontsize=7, labelpad=0)
    sub.set_ylabel(r"$\chi$", fontsize=7, labelpad=0)
    sub.set_title(f"S = {inset['S']:g}", fontsize=7)
    sub.tick_params(labelsize=6)
    sub.legend(fontsize=5.5, loc="lower center")
    ax = axes[1]
    plot_pressure_family(ax, pr, x="P/S", colours=colours, references=False)
    _ylim(ax, pr)
    ax.set_xlabel(r"$\mathcal{P}/\mathcal{S}$")
    ax.set_title("(b) against P/S: collapse at large P", fontsize=9)
    ax = axes[2]
    plot_pressure_family(ax, pr, colours=colours, asymptotic=False)
    plot_pressure_family(ax, gr, x="L/2", colours=colours, style="--", label=False, references=False,
                         asymptotic=False, lw=1.3)
    plot_pressure_family(ax, ts, colours=colours, style=":", label=False, references=False, asymptotic=False,
                         lw=2.0)
    _ylim(ax, pr)
    ax.set_xlabel(r"$\mathcal{P}$ (solid, dotted) or $\mathcal{L}/2$ (dashed)")
    T_small = float(ts["T"].iloc[0])
    ax.set_title(f"(c) solid: Q(P); dashed: Q(L/2) at P = 0; dotted: T = {T_small:g}", fontsize=9)
    fig.suptitle(f"Flow rate against driving, stiff walls (curves stop where max strain > {STRAIN_LIMIT:g})",
                 fontsize=10)
    return fig


def figure_soft_wall(data: dict):
    """The soft-wall figure: Q-P at L = 0 and Q-L at P = 0, admissible solutions only, profiles inset."""
    fig, axes = subplots(1, 2, figsize=(11, 4.6), layout="constrained")
    colours = s_colours(data["pressure"].S.unique())
    markers = "osD^vP"
    for ax, key, x in ((axes[0], "pressure", "P"), (axes[1], "gravity", "L")):
        df = data[key]
        plot_pressure_family(ax, df, x=x, colours=colours, asymptotic=False)
        ins = data[key + "_inset"]
        sub = ax.inset_axes([0.06, 0.58, 0.36, 0.37])
        for k, s in enumerate(ins["S"]):
            c = colours[float(s)]
            row = df[(df.S == s) & df.shown].iloc[-1]
            ax.plot(row[x], row.Q, markers[k % 6], color=c, mec="k", ms=6)
            sub.plot(ins["z"], ins["chi"][k], color=c, lw=1.1)
            sub.plot(ins["z"][::32], ins["chi"][k][::32], markers[k % 6], color=c, mec="k", ms=3.5)
        sub.set_xlabel("z", fontsize=7, labelpad=0)
        sub.set_ylabel(r"$\chi$", fontsize=7, labelpad=0)
        sub.tick_params(labelsize=6)
        _ylim(ax, df)
        ax.set_xlabel(r"$\mathcal{P}$ ($\mathcal{L} = 0$)" if x == "P" else r"$\mathcal{L}$ ($\mathcal{P} = 0$)")
        ax.legend(fontsize=7, loc="lower right")
    T, Phi = float(data["pressure"]["T"].iloc[0]), float(data["pressure"].Phi.iloc[0])
    axes[0].set_title("(a) pressure-driven", fontsize=9)
    axes[1].set_title("(b) gravity-driven", fontsize=9)
    fig.suptitle(f"Soft walls without a plateau (T = {T:g}, Phi = {Phi:g}); curves stop at max strain "
                 f"> {STRAIN_LIMIT:g} or loss of contact; insets: chi(z) at the marked points", fontsize=10)
    return fig


def figure_relative_error(df, error, *, ylabel: str, title: str, lines=()):
    """One log-log curve of ``error`` (a column of ``df``, or a function of its rows) against P per S, with
    horizontal reference ``lines`` given as ``(value, style, label)``."""
    fig, ax = subplots(figsize=(7, 4.6), layout="constrained")
    colours = s_colours(df.S.unique())
    for s, d in df.groupby("S", sort=True):
        e = d[error] if isinstance(error, str) else error(d)
        ax.loglog(d.P, np.maximum(e, 1e-16), color=colours[float(s)], lw=1.5, label=f"S = {s:g}")
    for value, style, label in lines:
        ax.axhline(value, color="k" if style == ":" else "0.5", ls=style, lw=1.0, label=label)
    ax.set_xlabel(r"$\mathcal{P}$ ($\mathcal{L}$ = 0)")
    ax.set_ylabel(ylabel)
    T, Phi = float(df["T"].iloc[0]), float(df.Phi.iloc[0])
    ax.set_title(f"{title} (T = {T:g}, Phi = {Phi:g})", fontsize=10)
    ax.grid(True, which="major", alpha=0.25)
    ax.legend(fontsize=7)
    return fig


def figure_plateau_error(df):
    """Relative distance ``|Q/Q_p - 1|`` to Hewitt's plateau against P for several S (shown parts)."""
    return figure_relative_error(df[df.shown], lambda d: np.abs(d.Q / d.Q_plateau - 1.0), ylabel=r"$|Q_0/Q_p - 1|$",
                                 title="Distance to Hewitt's plateau",
                                 lines=((1e-3, ":", "0.1%"), (0.025, "--", "2.5% (plateau class)")))

