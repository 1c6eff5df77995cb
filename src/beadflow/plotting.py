"""Figures for the library: built on :class:`matplotlib.figure.Figure`, never through pyplot.

A library figure must not touch the caller's matplotlib state: no backend switch, no global figure
registry. :func:`new_figure` makes a free-standing figure (it renders with the Agg canvas whatever the
session's backend), :func:`save_figure` writes it atomically and byte-reproducibly. Only the CLI picks a
backend (``MPLBACKEND=Agg`` unless the user set one).
"""
from __future__ import annotations

import io
from pathlib import Path

from beadflow.fileio import write_bytes


def new_figure(figsize=(6.4, 4.8), *, layout=None, **kwargs):
    """A free-standing :class:`matplotlib.figure.Figure` (not registered with pyplot).

    Parameters
    ----------
    figsize : (float, float)
        Width and height in inches.
    layout : str, optional
        ``"constrained"``, ``"tight"`` or None.
    **kwargs
        Passed to :class:`~matplotlib.figure.Figure`.
    """
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout=layout, **kwargs)


def subplots(nrows=1, ncols=1, *, figsize=(6.4, 4.8), layout=None, squeeze=True, **kwargs):
    """``(figure, axes)`` like :func:`matplotlib.pyplot.subplots`, on a free-standing figure."""
    fig = new_figure(figsize, layout=layout)
    return fig, fig.subplots(nrows, ncols, squeeze=squeeze, **kwargs)


def figure_metadata(suffix: str):
    """Metadata that keeps saved figures byte-identical between reruns (no creation dates)."""
    suffix = suffix if suffix.startswith(".") else "." + suffix
    if suffix == ".svg":
        return {"Date": None}
    if suffix == ".png":
        return {"Software": "beadflow (matplotlib)"}
    if suffix == ".pdf":
        return {"CreationDate": None, "ModDate": None}
    return None


def figure_bytes(fig, fmt: str = "png", dpi: int = 150) -> bytes:
    """The figure rendered to ``fmt`` (``png``, ``svg``, ``pdf``) as bytes, reproducibly."""
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi, metadata=figure_metadata(fmt))
    return buf.getvalue()


def save_figure(fig, path, dpi: int = 150) -> Path:
    """Save a figure atomically (format from the suffix); returns the path."""
    path = Path(path)
    return write_bytes(path, figure_bytes(fig, path.suffix.lstrip("."), dpi))
