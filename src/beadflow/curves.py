"""Flow-rate curves: Q against the load for several stiffness ratios S (the paper's results figures).

:func:`flow_curves` solves a family in one sweep and returns a long table; the ``plot_*`` functions
draw the paper's panels from such tables:

- :func:`plot_pressure_family`: Q against P (or P/S, or L/2) for several S, with the Darcy line, Hewitt's
  plateau and the asymptotic formula (eq. asympflowrate), every curve stopped where the max strain first
  exceeds 0.2 (figure "Mainresults2");
- :func:`figure_flow_rates`: its three panels (Q-P with chi(z) profiles in an inset, the P/S collapse,
  P against L/2 with the weak T dependence);
- :func:`figure_soft_wall`: soft walls without a plateau, Q against P and against L (figure "Mainresults3");
- :func:`figure_plateau_error`: relative distance to Hewitt's plateau (appendix figure "PlatComp").

:func:`write_curves` computes and writes them all (``beadflow curves``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from beadflow.errors import OptionError
from beadflow.fileio import write_text
from beadflow.model.result import STRAIN_LIMIT
from beadflow.model.solve import solve
from beadflow.sweep import sweep

#: Stiff walls (an intermediate plateau exists): the S of the flow-rate figure.
STIFF_S = (1e2, 1e3, 1e4, 1e5, 1e6, 1e7)
#: Soft walls that keep contact but have no plateau (the soft-wall figure).
SOFT_S = (0.2, 0.5, 1.0, 2.0, 5.0, 10.0)
#: Inset of the flow-rate figure: chi(z) for S = 1e4 at these P.
INSET_S, INSET_P = 1e4, (10.0, 250.0, 800.0)
#: Curves use the solver's default accuracy with a cap on the hard points near the strain limit.
CURVE_MAX_NODES = 512
TABLE_COLUMNS = ("family", "S", "P", "L", "T", "Phi", "Q", "Q_darcy", "Q_plateau", "Q_asymptotic", "max_strain",
                 "contact_ok", "compacted", "regime", "status", "shown")


def flow_curves(S, load, *, along: str = "P", P: float = 0.0, L: float = 0.0, T: float = 1e-4, Phi: float = 0.05,
                wall: str = "membrane", strain_limit: float = STRAIN_LIMIT, require_contact: bool = False,
                rtol: float | None = None, max_nodes: int = CURVE_MAX_NODES, family: str = "",
                executor: str = "process", workers: int | None = None, scheduler=None, progress=None):
    """Q against the load (``P`` or ``L``) for each S, as a long table.

    Parameters
    ----------
    S : sequence of float
        Stiffness ratios, one curve each.
    load : array_like
        Values of the load along the curves (increasing).
    along : {"P", "L"}
        The varied group; the other keeps its fixed value ``P`` or ``L``.
    T, Phi, wall :
        Other groups and the wall model.
    strain_limit : float
        Curves stop before the first point whose max strain exceeds this (the paper's 0.2).
    require_contact : bool
        Stop also where the contact condition fails (admissible solutions only).
    rtol, max_nodes :
        Solver accuracy (default the solver's) and resolution cap.
    family : str
        A label stored in the ``family`` column.
    executor, workers, scheduler, progress :
        See :func:`beadflow.sweep.sweep`.

    Returns
    -------
    pandas.DataFrame
        One row per (S, load) point with :data:`TABLE_COLUMNS`; ``shown`` marks the part of each curve
        before it stops (strain limit, no solution, or contact failure).
    """
    import pandas as pd

    if along not in ("P", "L"):
        raise OptionError("along", along, ("P", "L"))
    S = np.asarray(S, dtype=float).ravel()
    load = np.asarray(load, dtype=float).ravel()
    groups = {"P": P, "L": L}
    groups[along] = load[:, None]
    r = sweep(groups["P"], L=groups["L"], S=S[None, :], T=T, Phi=Phi, wall=wall, rtol=rtol, max_nodes=max_nodes,
              executor=executor, workers=workers, scheduler=scheduler, progress=progress)
    ok = np.asarray(r.status) == "ok"
    with np.errstate(invalid="ignore"):
        good = ok & (np.asarray(r.max_strain, dtype=float) <= strain_limit)
    if require_contact:
        good &= np.asarray(r.contact_ok, dtype=bool)
    shown = np.cumprod(good, axis=0).astype(bool)  # up to the first bad point of each curve
    cols = {}
    for name in TABLE_COLUMNS[1:-1]:
        cols[name] = np.ravel(np.broadcast_to(np.asarray(getattr(r, name)), (load.size, S.size)).T)
    df = pd.DataFrame(cols)
    df.insert(0, "family", family)
    df["shown"] = np.ravel(shown.T)
    return df


def chi_profiles(P, S, *, L=0.0, T=1e-4, Phi=0.05) -> dict:
    """``z``, ``chi(z)`` (one row per point) and ``Q`` of a few points: one batch solve with profiles."""
    r = solve(np.asarray(P, dtype=float), L=L, S=S, T=T, Phi=Phi, profiles=True, errors="flag")
    return {"z": np.asarray(r.z), "chi": np.asarray(r.profiles["chi"]), "Q": np.asarray(r.Q)}


def compute_flow_rates(*, S=STIFF_S, P=None, T: float = 1e-4, T_small: float = 1e-7, Phi: float = 0.05,
                       n: int = 80, executor: str = "process", workers=None, scheduler=None, progress=None) -> dict:
    """Data of the flow-rate figure: Q-P at ``T``, Q-L at P = 0, Q-P at ``T_small``, inset profiles."""
    P = np.logspace(-3, 6, n) if P is None else np.asarray(P, dtype=float)
    kw = dict(T=T, Phi=Phi, executor=executor, workers=workers, scheduler=scheduler, progress=progress)
    data = {
        "pressure": flow_curves(S, P, along="P", family="pressure", **kw),
        "gravity": flow_curves(S, 2.0 * P, along="L", family="gravity", **kw),
        "pressure_T_small": flow_curves(S, P, along="P", family=f"pressure T={T_small:g}",
                                        **{**kw, "T": T_small}),
    }
    data["inset"] = dict(S=INSET_S, P=np.asarray(INSET_P), **chi_profiles(INSET_P, INSET_S, T=T, Phi=Phi))
    return data


def compute_soft_wall(*, S=SOFT_S, T: float = 1e-4, Phi: float = 0.05, n: int = 60, executor: str = "process",
                      workers=None, scheduler=None, progress=None) -> dict:
    """Data of the soft-wall figure: Q-P (L = 0) and Q-L (P = 0), admissible solutions only, and the chi(z)
    profiles at the last shown point of each curve (the insets)."""
    kw = dict(T=T, Phi=Phi, require_contact=True, executor=executor, workers=workers, scheduler=scheduler,
              progress=progress)
    data = {"pressure": flow_curves(S, np.logspace(-3, 0.5, n), along="P", family="soft pressure", **kw),
            "gravity": flow_curves(S, np.logspace(-3, 0.7, n), along="L", family="soft gravity", **kw)}
    for key, along in (("pressure", "P"), ("gravity", "L")):
        last = data[key][data[key].shown].groupby("S").tail(1)
        loads = {"P": last.P.to_numpy(), "L": last.L.to_numpy()}
        data[key + "_inset"] = dict(S=last.S.to_numpy(), load=loads[along],
                                    **chi_profiles(loads["P"], last.S.to_numpy(), L=loads["L"], T=T, Phi=Phi))
    return data


def compute_plateau_error(*, S=STIFF_S[1:], T: float = 1e-4, Phi: float = 0.05, n: int = 100, **kw):
    """Q-P curves for the relative distance to Hewitt's plateau (stopped at the strain limit)."""
    return flow_curves(S, np.logspace(-2, 6, n), along="P", T=T, Phi=Phi, family="plateau error", **kw)


# ---------------------------------------------------------------------------------------------- plots
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def s_colours(S):
    """One colour per S (viridis over log S), as a dict."""
    plt = _plt()
    S = sorted(set(float(s) for s in S))
    cmap = plt.get_cmap("viridis")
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
        Phi = float(df.Phi.iloc[0])
        ax.loglog(load, np.pi * load * Phi**3 / (1 - Phi) ** 2, "k--", lw=1.0,
                  label="Darcy (undeformable)" if label else None)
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
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), layout="constrained")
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
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), layout="constrained")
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
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.6), layout="constrained")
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


def write_curves(out_dir, *, T: float = 1e-4, T_small: float = 1e-7, Phi: float = 0.05, n: int = 80,
                 executor: str = "process", workers=None, scheduler=None, progress=None) -> dict:
    """Compute the curve families and write ``flow-rates.png``, ``soft-wall.png``, ``plateau-error.png`` and
    ``curves.csv`` (all families, long form) into ``out_dir``. Returns the paths by name."""
    import pandas as pd

    from beadflow.regime_map import save_figure

    plt = _plt()
    kw = dict(executor=executor, workers=workers, scheduler=scheduler, progress=progress)
    flow = compute_flow_rates(T=T, T_small=T_small, Phi=Phi, n=n, **kw)
    soft = compute_soft_wall(T=T, Phi=Phi, n=max(20, (3 * n) // 4), **kw)
    plat = compute_plateau_error(T=T, Phi=Phi, n=n, **kw)
    out = Path(out_dir)
    paths = {}
    for name, fig in (("flow-rates", figure_flow_rates(flow)), ("soft-wall", figure_soft_wall(soft)),
                      ("plateau-error", figure_plateau_error(plat))):
        paths[name] = save_figure(fig, out / f"{name}.png", dpi=110)
        plt.close(fig)
    table = pd.concat([flow["pressure"], flow["gravity"], flow["pressure_T_small"], soft["pressure"],
                       soft["gravity"], plat], ignore_index=True)
    paths["csv"] = write_text(out / "curves.csv", table.to_csv(index=False, float_format="%.12g"))
    return paths


def curve_points(n: int = 80) -> int:
    """Number of solves :func:`write_curves` makes (for a progress bar)."""
    soft = max(20, (3 * n) // 4)
    return 3 * n * len(STIFF_S) + 2 * soft * len(SOFT_S) + n * (len(STIFF_S) - 1)


__all__ = ["flow_curves", "chi_profiles", "compute_flow_rates", "compute_soft_wall", "compute_plateau_error",
           "plot_pressure_family", "figure_flow_rates", "figure_soft_wall", "figure_plateau_error", "figure_relative_error",
           "write_curves", "curve_points", "s_colours", "STIFF_S", "SOFT_S", "TABLE_COLUMNS"]
