"""Drawing a regime map (:class:`~beadflow.maps.regime.RegimeMap`) on a free-standing matplotlib figure."""
from __future__ import annotations

import numpy as np

from beadflow.maps.regime import CLASSES, STRAIN_LEVELS, RegimeMap
from beadflow.model.result import STRAIN_LIMIT
from beadflow.plotting import new_figure, plain_log_ticks


# ---------------------------------------------------------------------------------------------- plot
def class_axes(m, ax, legend: bool):
    """The figure and axes of a class map (laid out by :func:`beadflow.plotting.margins_layout`, with the
    legend below), the cells' classes, their codes, colour map and norm."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    if ax is None:
        fig = new_figure(figsize=(7.6, 6.4) if legend else (6.4, 5.0), layout="margins")
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    names = [c[0] for c in CLASSES]
    cls = m.classes()
    code = np.vectorize(names.index, otypes=[float])(cls) if cls.size else np.zeros(cls.shape)
    cmap = ListedColormap([c[1] for c in CLASSES])
    norm = BoundaryNorm(np.arange(len(CLASSES) + 1) - 0.5, cmap.N)
    return fig, ax, cls, code, cmap, norm


def _edges(v):
    """Cell edges of a log-spaced axis (geometric midpoints, extended by half a step at the ends)."""
    lv = np.log10(v)
    mid = (lv[1:] + lv[:-1]) / 2
    first, last = lv[0] - (mid[0] - lv[0]), lv[-1] + (lv[-1] - mid[-1])
    return 10 ** np.concatenate([[first], mid, [last]])


def _indicator(mask, ok):
    """0/1 field for a filled contour of ``mask`` over the solved points (NaN elsewhere)."""
    return np.where(ok, mask.astype(float), np.nan)


def plot_map(m: RegimeMap, ax=None, *, marks=(), inset_map: RegimeMap | None = None,
             legend: bool = True, title: str | None = None, overlays: bool = True, labels: bool = True):
    """Draw a regime map with the caption's colours and overlays; returns the figure.

    Parameters
    ----------
    m : RegimeMap
    ax : matplotlib Axes, optional
        Draw into this axes (an inset, a panel); default a new figure.
    marks : sequence of Mark
        Points to mark (stars for single points, dots for a run's pressure steps).
    inset_map : RegimeMap, optional
        A second map drawn small in the lower-right corner (the paper's (L, S) inset).
    legend, title, overlays, labels :
        Legend below the map; a title (default from the settings); the strain, contact and compaction
        overlays; axis labels.

    Notes
    -----
    Transects computed with the map (``compute_map(..., transects=...)``) are drawn as dashed vertical
    lines with their Q-P (or Q-L) curves in an upper-left inset. Colours: Darcy blue, sub-Darcy green,
    plateau orange, super-Darcy yellow, no steady state light grey, not converged dark grey.
    Overlays: white dotted contours of max strain 1, 5, 10 %; black cross-hatching where the max
    strain exceeds 20 %; red hatching where the wall loses contact with the bed (the contact
    condition fails); black dash-dotted curve bounding ``phi <= Phi`` everywhere (globally compacted,
    on its large-S / low-load side).
    """
    import matplotlib
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig, ax, cls, code, cmap, norm = class_axes(m, ax, legend)
    ax.pcolormesh(_edges(m.S), _edges(m.load), code, cmap=cmap, norm=norm, shading="flat", rasterized=True)
    ax.set_xscale("log")
    ax.set_yscale("log")
    plain_log_ticks(ax)
    ax.set_xlim(_edges(m.S)[[0, -1]])
    ax.set_ylim(_edges(m.load)[[0, -1]])
    handles = [Patch(facecolor=c, edgecolor="0.3", lw=0.5, label=lab) for name, c, lab in CLASSES
               if name != "not-converged" or np.any(cls == "not-converged")]

    r = m.result
    ok = m.status == "ok"
    X, Y = np.meshgrid(m.S, m.load)
    if overlays:
        draw_overlays(ax, X, Y, r, ok, handles)

    if m.edge is not None and np.any(np.isfinite(m.edge)):
        ax.plot(m.S, m.edge, color="k", lw=1.6, zorder=4)
        handles.append(Line2D([], [], color="k", lw=1.6, label="edge of existence P*(S)"))

    if m.transects is not None and overlays:
        _transects(m, ax, handles)
    for mk in marks:
        ax.scatter(np.atleast_1d(mk.S), np.atleast_1d(mk.load), s=mk.size, marker=mk.marker, color=mk.color,
                   edgecolor="k", linewidths=0.6, zorder=5, clip_on=False, label=mk.label)
        handles.append(Line2D([], [], ls="none", marker=mk.marker, color=mk.color, markeredgecolor="k",
                              markersize=9 if mk.marker == "*" else 5, label=mk.label))
    if inset_map is not None:
        sub = ax.inset_axes([0.6, 0.04, 0.38, 0.36])
        plot_map(inset_map, ax=sub, legend=False, labels=False, title="")
        sub.set_title(f"({inset_map.plane.replace('-', ', ')}), {_fixed_text(inset_map, short=True)}", fontsize=7)
        sub.tick_params(labelsize=6)
        sub.set_xlabel("S", fontsize=7, labelpad=0)
        sub.set_ylabel(inset_map.load_name, fontsize=7, labelpad=0)
    if labels:
        ax.set_xlabel("stiffness ratio S")  # plain text: mathtext costs more than the map's drawing
        ax.set_ylabel("pressure P" if m.load_name == "P" else "gravity L")
    ax.set_title(f"Flow-rate regimes, {_fixed_text(m)}" if title is None else title, fontsize=10)
    if legend:
        fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=7, frameon=True, facecolor="0.8",
                   edgecolor="0.8")
    return fig


def draw_overlays(ax, X, Y, r, ok, handles) -> None:
    """The strain, contact and compaction overlays of a map on the grid ``X, Y`` (the solved points ``ok`` of
    the batch result ``r``); their legend entries are appended to ``handles``."""
    import matplotlib
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if not ok.any():
        return
    strain = np.where(ok, np.asarray(r.max_strain, dtype=float), np.nan)
    with np.errstate(invalid="ignore"):
        over = _indicator(strain > STRAIN_LIMIT, ok)
        lost = _indicator(~np.asarray(r.contact_ok, dtype=bool), ok)
    if np.nanmax(over) > 0:
        ax.contourf(X, Y, over, levels=[0.5, 1.5], colors="none", hatches=["xxx"])
        ax.contour(X, Y, over, levels=[0.5], colors="k", linewidths=0.8)
        handles.append(Patch(facecolor="none", edgecolor="k", hatch="xxx", label="max strain > 20%"))
    if np.nanmax(lost) > 0:
        with matplotlib.rc_context({"hatch.color": "#8b0000"}):
            ax.contourf(X, Y, lost, levels=[0.5, 1.5], colors="none", hatches=["////"])
        ax.contour(X, Y, lost, levels=[0.5], colors="#8b0000", linewidths=0.8)
        handles.append(Patch(facecolor="none", edgecolor="#8b0000", hatch="////", label="contact fails"))
    if np.nanmin(strain) < max(STRAIN_LEVELS) < np.nanmax(strain):
        cs = ax.contour(X, Y, strain, levels=list(STRAIN_LEVELS), colors="white", linestyles=":",
                        linewidths=1.3)
        ax.clabel(cs, fmt=lambda v: f"{100 * v:.0f}%", fontsize=7, inline=True)
        handles.append(Line2D([], [], color="white", ls=":", lw=1.3, label="max strain 1, 5, 10%"))
    comp = _indicator(np.asarray(r.compacted, dtype=bool), ok)
    if 0 < np.nanmean(comp) < 1:
        ax.contour(X, Y, comp, levels=[0.5], colors="k", linestyles="-.", linewidths=1.3)
        handles.append(Line2D([], [], color="k", ls="-.", lw=1.3, label="edge of \u03c6\u2080 \u2264 \u03a6 everywhere"))


def _fixed_text(m: RegimeMap, short: bool = False) -> str:
    f = m.fixed
    other = "L" if m.load_name == "P" else "P"
    sep = ", " if not short else " "
    return sep.join([f"{other} = {f[other]:g}", f"T = {f['T']:g}", f"Phi = {f['Phi']:g}"])


def _transects(m, ax, handles):
    from matplotlib.lines import Line2D

    r, S_values = m.transects, m.transect_S
    colours = ["#d62728", "#9467bd", "#17becf", "#8c564b", "#e377c2", "#1f77b4"]
    sub = ax.inset_axes([0.07, 0.62, 0.3, 0.33])
    Q = np.asarray(r.Q, dtype=float)
    ok = np.asarray(r.status) == "ok"
    for k, s in enumerate(np.asarray(S_values, dtype=float)):
        c = colours[k % len(colours)]
        ax.axvline(s, color=c, ls="--", lw=1.1)
        sub.loglog(m.load[ok[:, k]], Q[ok[:, k], k], color=c, lw=1.2)
        handles.append(Line2D([], [], color=c, ls="--", lw=1.1, label=f"transect S = {s:g}"))
    QD = np.asarray(r.Q_darcy, dtype=float)[:, 0]
    sub.loglog(m.load, QD, "k--", lw=0.8)
    sub.axhline(float(np.ravel(r.Q_plateau)[0]), color="0.4", ls="-.", lw=0.8)
    plain_log_ticks(sub)
    sub.set_facecolor("white")
    sub.tick_params(labelsize=6)
    sub.set_xlabel(m.load_name, fontsize=7, labelpad=0)
    sub.set_ylabel("Q", fontsize=7, labelpad=0)
    finite = Q[ok]
    if finite.size:
        sub.set_ylim(max(np.nanmin(finite), np.nanmax(finite) * 1e-9) / 2, np.nanmax(finite) * 2)

