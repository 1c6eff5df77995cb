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


#: The PNG text key of a figure's drawing tag (:func:`save_figure`'s ``tag``, read by :func:`png_tag`).
TAG_KEY = "beadflow-figure"


def figure_metadata(suffix: str, tag: str | None = None):
    """Metadata that keeps saved figures byte-identical between reruns (no creation dates); a PNG also
    carries ``tag`` (what drew it, :data:`TAG_KEY`) when one is given."""
    suffix = suffix if suffix.startswith(".") else "." + suffix
    if suffix == ".svg":
        return {"Date": None}
    if suffix == ".png":
        return {"Software": "beadflow (matplotlib)", **({TAG_KEY: tag} if tag else {})}
    if suffix == ".pdf":
        return {"CreationDate": None, "ModDate": None}
    return None


def figure_bytes(fig, fmt: str = "png", dpi: int = 150, tag: str | None = None) -> bytes:
    """The figure rendered to ``fmt`` (``png``, ``svg``, ``pdf``) as bytes, reproducibly (a PNG carries
    ``tag``, see :func:`png_tag`)."""
    import matplotlib

    buf = io.BytesIO()
    # SVG element ids are hashes salted with a random uuid unless a salt is set: fixed, they repeat
    with matplotlib.rc_context({"svg.hashsalt": "beadflow"}):
        fig.savefig(buf, format=fmt, dpi=dpi, metadata=figure_metadata(fmt, tag))
    return buf.getvalue()


def save_figure(fig, path, dpi: int = 150, tag: str | None = None) -> Path:
    """Save a figure atomically (format from the suffix); returns the path. ``tag`` (PNG only) says what
    drew the figure, so that a later reader can use the file instead of drawing it again (:func:`png_tag`)."""
    path = Path(path)
    return write_bytes(path, figure_bytes(fig, path.suffix.lstrip("."), dpi, tag))


def png_tag(png: bytes) -> str | None:
    """The drawing tag a PNG was saved with (:func:`save_figure`), or None (no tag, not a PNG, or cut short)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(png)) as im:  # reads the header and text chunks, not the pixels
            return im.info.get(TAG_KEY) if im.format == "PNG" else None
    except (OSError, SyntaxError, ValueError, UnidentifiedImageError):
        return None


def render_in_background(fig, fmt: str = "svg", dpi: int = 150):
    """Start rendering ``fig`` to ``fmt`` in a forked child (:func:`beadflow.forked.start`); returns a
    function that gives the bytes of :func:`figure_bytes`.

    The caller goes on (drawing another format, writing tables) while the child draws its copy of the
    figure: a second format then costs no wall time on a second core. The caller writes the bytes.
    """
    from beadflow.forked import start

    return start(figure_bytes, fig, fmt, dpi)


_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079")


def decade_label(x, pos=None) -> str:
    """``10⁻⁵``-style text for a power of ten (empty otherwise): log tick labels without mathtext."""
    import math

    if not (x > 0 and math.isfinite(x)):
        return ""
    e = math.log10(x)
    k = round(e)
    if abs(e - k) > 1e-9:
        return ""
    return {0: "1", 1: "10"}.get(k, "10" + str(k).translate(_SUPERSCRIPT))


def plain_log_ticks(ax) -> None:
    """Label the log-scaled axes of ``ax`` with :func:`decade_label` (matplotlib's default log labels are
    mathtext, parsed again at every render: most of the drawing time of a small map)."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() == "log":
            axis.set_major_formatter(FuncFormatter(decade_label))
            axis.set_minor_formatter(NullFormatter())
