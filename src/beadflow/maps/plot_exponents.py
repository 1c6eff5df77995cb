"""Drawing an exponent regime map (:class:`~beadflow.maps.exponents.ExponentMap`) with the rigid-limit
type-1/type-2 boundary, on a free-standing figure."""
from __future__ import annotations

import numpy as np

from beadflow.maps.exponents import ExponentMap
from beadflow.maps.plot_regime import _edges, class_axes, draw_overlays
from beadflow.maps.regime import CLASSES
from beadflow.plotting import plain_log_ticks


def _linear_edges(v):
    v = np.asarray(v, dtype=float)
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def plot_exponent_map(m: ExponentMap, ax=None, *, legend: bool = True, title: str | None = None,
                      overlays: bool = True):
    """Draw an exponent map in the (P, S) map's colours and overlays, with the rigid limit's boundary.

    The boundary ``n = m`` (derived: a rigid tube's flow plateaus exactly when ``m > n``) is the solid
    magenta line: horizontal at ``n = m`` on the ``n-S`` plane (Kozeny-Carman: ``m = 3``), the diagonal on
    ``n-m``; type-1 media (no plateau, the flow grows without bound) lie above it.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig, ax, cls, code, cmap, norm = class_axes(m, ax, legend)
    log_x = m.plane == "n-S"
    xe = _edges(m.S) if log_x else _linear_edges(m.S)
    ye = _linear_edges(m.n)
    ax.pcolormesh(xe, ye, code, cmap=cmap, norm=norm, shading="flat", rasterized=True)
    if log_x:
        ax.set_xscale("log")
        plain_log_ticks(ax)
    ax.set_xlim(xe[[0, -1]])
    ax.set_ylim(ye[[0, -1]])
    handles = [Patch(facecolor=c, edgecolor="0.3", lw=0.5, label=lab) for name, c, lab in CLASSES
               if name != "not-converged" or np.any(cls == "not-converged")]
    X, Y = np.meshgrid(m.S, m.n)
    if overlays:
        draw_overlays(ax, X, Y, m.result, m.status == "ok", handles)
    boundary = dict(color="#c2185b", lw=2.0, zorder=4)
    if log_x:
        mb = float(np.ravel(m.m)[0])
        ax.axhline(mb, **boundary)
        label = f"rigid limit: plateau below (n < m = {mb:g}), none above"
    else:
        ax.plot(xe[[0, -1]], xe[[0, -1]], **boundary)
        label = "rigid limit n = m: plateau below (n < m), none above"
    handles.append(Line2D([], [], label=label, **boundary))
    ax.set_xlabel(r"stiffness ratio $\mathcal{S}$" if log_x else r"permeability exponent $m$ ($k = \phi^m$)")
    ax.set_ylabel(r"stiffness exponent $n$ ($M = (4/9)\,\phi^{-n}$)")
    f = m.fixed
    fixed = ", ".join(f"{k} = {f[k]:g}" for k in (("P", "L", "T", "Phi") if log_x else ("P", "S", "L", "T", "Phi")))
    perm = "Kozeny-Carman" if log_x and m.settings.get("permeability_law") == "kozeny-carman" else (
        m.settings.get("permeability_law", "") if log_x else r"$k = \phi^m$")
    ax.set_title(f"Flow-rate regimes over the exponents, {fixed}; {perm}".replace("$$", "") if title is None
                 else title, fontsize=10)
    if legend:
        fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.005), ncol=2, fontsize=7,
                   frameon=True, facecolor="0.8", edgecolor="0.8")
    return fig


__all__ = ["plot_exponent_map"]
