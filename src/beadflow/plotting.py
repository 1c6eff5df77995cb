"""Figures for the library: built on :class:`matplotlib.figure.Figure`, never through pyplot.

A library figure must not touch the caller's matplotlib state: no backend switch, no global figure
registry. :func:`new_figure` makes a free-standing figure (it renders with the Agg canvas whatever the
session's backend), :func:`save_figure` writes it atomically and byte-reproducibly. Only the CLI picks a
backend (``MPLBACKEND=Agg`` unless the user set one).
"""
from __future__ import annotations

import functools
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
        ``"margins"`` (:func:`margins_layout`: a grid of subplots whose margins fit the text around each
        axes), ``"constrained"``, ``"tight"`` or None.
    **kwargs
        Passed to :class:`~matplotlib.figure.Figure`.
    """
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout=margins_layout() if layout == "margins" else layout, **kwargs)


def subplots(nrows=1, ncols=1, *, figsize=(6.4, 4.8), layout=None, squeeze=True, **kwargs):
    """``(figure, axes)`` like :func:`matplotlib.pyplot.subplots`, on a free-standing figure."""
    fig = new_figure(figsize, layout=layout)
    return fig, fig.subplots(nrows, ncols, squeeze=squeeze, **kwargs)


#: Space (inches) kept around the text of each axes by :func:`margins_layout`, as constrained layout's pad.
MARGIN_PAD = 3 / 72
#: Rounds of measuring and placing in :func:`fit_margins` (the tick locators of an axes depend on its size).
MARGIN_ROUNDS = 2


def margins_layout(pad: float = MARGIN_PAD):
    """A layout engine (``layout=`` of :func:`new_figure`) for a figure whose axes are one grid of subplots:
    at every drawing, :func:`fit_margins` sets the grid's margins and spacings to the text around the axes,
    and each axis makes ticks only where they are drawn (:func:`ticks_in_view`).

    It gives what constrained layout gives such a figure at a fraction of its cost: constrained layout asks
    every axes for its tight bounding box, several times per drawing, which sets and measures every tick
    label of every axis again each time (most of the drawing time of a small figure). A figure it cannot
    lay out (axes off the grid, colorbars, figure-level axis labels) is left to constrained layout.
    :func:`figure_bytes` lays a PNG out once before drawing it (no second, dry drawing for the layout).
    """
    return _matplotlib_parts()["MarginsLayout"](pad=pad)


def ticks_in_view(fig) -> None:
    """Make every axis of ``fig`` compute only the ticks inside its view: its locators wrapped (once) to drop
    the locations beyond the axis ends, which matplotlib makes a tick for (lines, labels, formatting) and
    then does not draw: a log axis's locator gives whole decades, some 40 % more ticks than are seen. The
    ticks drawn, their labels and every other use of the locators (autoscaling, limits) are the same."""
    wrap = _matplotlib_parts()["InView"]
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            for ticker in (axis.major, axis.minor):
                if not isinstance(ticker.locator, wrap):
                    ticker.locator = wrap(ticker.locator, axis)


def _in_view(base, axis):
    return _matplotlib_parts()["InView"](base, axis)


def _plain_log(base, label_only_base, minor_thresholds, linthresh):
    return _matplotlib_parts()["PlainLog"](base=base, labelOnlyBase=label_only_base,
                                           minor_thresholds=minor_thresholds, linthresh=linthresh)


@functools.lru_cache(maxsize=1)
def _matplotlib_parts() -> dict:
    """The classes that subclass matplotlib's (defined at first use: importing this module does not import
    matplotlib)."""
    import math

    import matplotlib
    import numpy as np
    from matplotlib.layout_engine import ConstrainedLayoutEngine, LayoutEngine
    from matplotlib.ticker import Locator, LogFormatter

    class MarginsLayout(LayoutEngine):
        _adjust_compatible = True
        _colorbar_gridspec = False

        def __init__(self, *, pad=MARGIN_PAD, **kwargs):
            super().__init__(**kwargs)
            self._params = {"pad": pad}

        def set(self, *, pad=None):
            if pad is not None:
                self._params["pad"] = pad

        def __reduce__(self):  # picklable (a figure pickles its engine), though defined in a function
            return margins_layout, (self._params["pad"],)

        def execute(self, fig, renderer=None):
            ticks_in_view(fig)
            if not fit_margins(fig, self._params["pad"], renderer):
                ConstrainedLayoutEngine().execute(fig)

    class InView(Locator):
        """A locator's locations inside the axis's view (``base``: the locator, which does all else)."""

        def __init__(self, base, axis):
            self.base = base
            self.set_axis(axis)

        def __reduce__(self):
            return _in_view, (self.base, self.axis)

        def set_axis(self, axis):
            self.axis = axis
            self.base.set_axis(axis)

        def __call__(self):
            locs = self.base()
            if not len(locs):
                return locs
            t = self.axis.get_transform()
            lo, hi = np.sort(t.transform(np.asarray(self.axis.get_view_interval(), dtype=float)))
            at = t.transform(np.asarray(locs, dtype=float))
            tol = 1e-10 * max(abs(hi - lo), 1e-300)  # as the axis's own test of a tick to draw
            return np.asarray(locs)[(at >= lo - tol) & (at <= hi + tol)]

        def tick_values(self, vmin, vmax):
            return self.base.tick_values(vmin, vmax)

        def set_params(self, **kwargs):
            self.base.set_params(**kwargs)

        def nonsingular(self, v0, v1):
            return self.base.nonsingular(v0, v1)

        def view_limits(self, vmin, vmax):
            return self.base.view_limits(vmin, vmax)

        def __getattr__(self, name):  # anything else a caller asks of the locator
            if name == "base":
                raise AttributeError(name)
            return getattr(self.base, name)

    class PlainLog(LogFormatter):
        """matplotlib's log tick labels (:class:`~matplotlib.ticker.LogFormatterSciNotation`: which ticks get
        a label, ``10⁻²`` at a decade, ``2×10⁻²`` between) as plain text, not mathtext: mathtext is parsed
        (pyparsing) for every label of every drawing, and its parser is built once per process at a high
        cost, for labels that Unicode superscripts write as well."""

        def __reduce__(self):  # picklable (a figure pickles its formatters), though defined in a function
            return _plain_log, (self._base, self.labelOnlyBase, self.minor_thresholds, self._linthresh), self.__dict__

        def __call__(self, x, pos=None):
            if x == 0:
                return "0"
            sign = "\u2212" if x < 0 else ""
            x = abs(x)
            fx = math.log(x) / math.log(self._base)
            decade = abs(fx - round(fx)) < 1e-10
            exponent = round(fx) if decade else math.floor(fx)
            coeff = self._base ** (fx - exponent)
            if (self.labelOnlyBase and not decade) or (self._sublabels is not None
                                                        and round(coeff) not in self._sublabels):
                return ""
            if abs(fx) < matplotlib.rcParams["axes.formatter.min_exponent"]:
                return f"{sign}{x:g}"
            power = f"{self._base:g}" + superscript(exponent)
            if decade:
                return sign + power
            return f"{sign}{round(coeff) if abs(coeff - round(coeff)) < 1e-10 else coeff:g}\u00d7{power}"

    return {"MarginsLayout": MarginsLayout, "InView": InView, "PlainLog": PlainLog}


def plain_text_ticks(fig) -> None:
    """Give every axis of ``fig`` (and of its inset axes) that carries matplotlib's default log tick labels
    (mathtext) the same labels as plain text (:func:`_matplotlib_parts`' ``PlainLog``): the same ticks labelled,
    ``10⁻²`` rather than ``$\\mathdefault{10^{-2}}$``. :func:`figure_bytes` does it to every figure it renders."""
    from matplotlib.ticker import LogFormatterMathtext

    pending = list(fig.axes)
    while pending:
        ax = pending.pop()
        pending.extend(ax.child_axes)
        for axis in (ax.xaxis, ax.yaxis):
            for ticker in (axis.major, axis.minor):
                f = ticker.formatter
                if isinstance(f, LogFormatterMathtext):
                    new = _plain_log(f._base, f.labelOnlyBase, f.minor_thresholds, f._linthresh)
                    (axis.set_major_formatter if ticker is axis.major else axis.set_minor_formatter)(new)


def superscript(k: int) -> str:
    """An integer in Unicode superscript digits (``-2`` as ``⁻²``), as :func:`decade_label` writes exponents."""
    return str(k).translate(_SUPERSCRIPT)


def fit_margins(fig, pad: float = MARGIN_PAD, renderer=None) -> bool:
    """Set the margins and spacings of ``fig``'s grid of subplots to the text around each axes: tick labels,
    axis labels, offset texts and titles, the figure's legends placed outside (``loc="outside ..."``) and its
    suptitle, each measured with the renderer's font metrics, plus ``pad`` inches around them. Artists inside
    an axes do not count (as in constrained layout, a legend in an axes is the axes' own business). Returns
    False (nothing changed) for a figure this does not lay out: axes not all on one grid, colorbars,
    ``supxlabel``/``supylabel``, subfigures. ``renderer``: the one the figure will be drawn with (default:
    its canvas's).
    """
    axes = [ax for ax in fig.axes if ax.get_visible()]
    specs = [ax.get_subplotspec() for ax in axes]
    if not axes or None in specs or fig.subfigs or fig._supxlabel is not None or fig._supylabel is not None:
        return False
    gs = specs[0].get_gridspec()
    if any(s.get_gridspec() is not gs for s in specs) or any(getattr(ax, "_colorbar", None) for ax in axes):
        return False
    renderer = renderer or fig._get_renderer()
    nrows, ncols = gs.get_geometry()
    W, H = fig.get_size_inches()
    texts = _TextBoxes(fig, renderer)
    for _ in range(MARGIN_ROUNDS):
        ext = [_decorations(ax, texts) for ax in axes]  # inches outside each axes
        # an axis label or title longer than its axes spills past its ends, beside the neighbour's text (above
        # it, below it), not into it: it counts at the figure's edges only, as in constrained layout
        outer = {side: max([max(e[side], e["spills"][side]) for s, e in zip(specs, ext)
                            if _on_edge(s, side, nrows, ncols)], default=0.0)
                 for side in ("left", "right", "bottom", "top")}
        for side, inches in _figure_decorations(fig, renderer, pad).items():
            outer[side] += inches
        left, right = (outer["left"] + pad) / W, 1 - (outer["right"] + pad) / W
        bottom, top = (outer["bottom"] + pad) / H, 1 - (outer["top"] + pad) / H
        gw = _gap(specs, ext, ncols, "colspan", "right", "left") + 2 * pad
        gh = _gap(specs, ext, nrows, "rowspan", "bottom", "top") + 2 * pad
        cell_w = ((right - left) * W - (ncols - 1) * gw) / ncols
        cell_h = ((top - bottom) * H - (nrows - 1) * gh) / nrows
        if cell_w <= 0.05 * W or cell_h <= 0.05 * H:
            return False  # no room left for the axes: constrained layout says so in its own way
        params = dict(left=left, right=right, bottom=bottom, top=top, wspace=gw / cell_w, hspace=gh / cell_h)
        gs.update(**params)
        fig.subplots_adjust(**params)  # places the axes (a free-standing figure's gridspec does not)
        for ax, e in zip(axes, ext):
            _place_titles(ax, e["below_titles"])
    return True


def _on_edge(spec, side, nrows, ncols) -> bool:
    return {"left": spec.colspan.start == 0, "right": spec.colspan.stop == ncols, "top": spec.rowspan.start == 0,
            "bottom": spec.rowspan.stop == nrows}[side]


def _gap(specs, ext, n, span, before, after) -> float:
    """The widest text between two neighbouring columns (rows) of the grid: what the cells ending at a
    boundary put after themselves (``before``: their right or bottom) plus what the cells starting there put
    before (their left or top); inches."""
    widest = 0.0
    for b in range(1, n):
        ending = [e[before] for s, e in zip(specs, ext) if getattr(s, span).stop == b]
        starting = [e[after] for s, e in zip(specs, ext) if getattr(s, span).start == b]
        widest = max(widest, max(ending, default=0.0) + max(starting, default=0.0))
    return widest


def _decorations(ax, texts) -> dict:
    """Inches of text ``ax`` puts outside its box on each side (``left, right, bottom, top``): its tick labels,
    axis labels, offset texts and titles, where the axes' drawing will put them at its present size; and
    ``below_titles``, the pixels above its top that its top tick labels, axis label and offset text take (the
    titles go above, :func:`_place_titles`); ``spills``, the inches its axis labels and titles reach past
    its ends when longer than the axes. ``texts``: a :class:`_TextBoxes`."""
    px = ax.figure.dpi  # pixels per inch of the renderer
    box = ax.get_position()
    size = {"x": box.width * ax.figure.get_figwidth() * px, "y": box.height * ax.figure.get_figheight() * px}
    out = dict(left=0.0, right=0.0, bottom=0.0, top=0.0)
    over_top = {}  # pixels above the axes' top taken by its x axis (top ticks, label) and its y offset text
    spills = dict(left=0.0, right=0.0, bottom=0.0, top=0.0)  # inches of axis labels longer than the axes
    for name in ("x", "y"):
        axis = getattr(ax, f"{name}axis")
        lo_side, hi_side = ("bottom", "top") if name == "x" else ("left", "right")
        across = {lo_side: 0.0, hi_side: 0.0}  # pixels of tick labels beyond the spine on either side
        offset = None
        for ticks, group, locs in ((axis.majorTicks, axis.major, axis.get_majorticklocs()),
                                   (axis.minorTicks, axis.minor, axis.get_minorticklocs())):
            if not len(locs) or not ticks:
                continue
            tick = ticks[0]
            labels = group.formatter.format_ticks(locs)
            if group is axis.major and hasattr(group.formatter, "get_offset"):
                offset = group.formatter.get_offset()
            shown = [(f, t) for f, t in zip(_fractions(axis, locs), labels) if t and -1e-9 <= f <= 1 + 1e-9]
            gap = (tick.get_tick_padding() + tick.get_pad()) * px / 72
            for side, label, on in ((lo_side, tick.label1, tick.label1.get_visible()),
                                    (hi_side, tick.label2, tick.label2.get_visible())):
                if not on:
                    continue
                for f, text in shown:
                    b = texts.box(text, label)
                    at = f * size[name]  # along the axis, pixels from its start
                    if name == "x":
                        along = (b.x0 + at, b.x1 + at)
                        across[side] = max(across[side], gap + (-b.y0 if side == "bottom" else b.y1))
                    else:
                        along = (b.y0 + at, b.y1 + at)
                        across[side] = max(across[side], gap + (-b.x0 if side == "left" else b.x1))
                    start, end = ("left", "right") if name == "x" else ("bottom", "top")
                    out[start] = max(out[start], -along[0] / px)
                    out[end] = max(out[end], (along[1] - size[name]) / px)
        label = axis.label
        extra = {lo_side: across[lo_side], hi_side: across[hi_side]}
        if label.get_visible() and label.get_text():
            b = texts.box(label.get_text(), label)
            side = axis.get_label_position()
            extra[side] = across[side] + axis.labelpad * px / 72 + (b.height if name == "x" else b.width)
            spill = ((b.width if name == "x" else b.height) - size[name]) / 2 / px  # a label longer than the axes
            for end in (("left", "right") if name == "x" else ("bottom", "top")):
                spills[end] = max(spills[end], spill)
        if offset and axis.offsetText.get_visible():
            b = texts.box(offset, axis.offsetText)
            pad_px = axis.OFFSETTEXTPAD * px / 72
            if name == "x":  # below (above) the tick labels, at the right end
                side = "top" if axis.get_ticks_position() == "top" else "bottom"
                extra[side] = max(extra[side], across[side] + pad_px + b.height)
            else:  # above the axes' top, at the left
                over_top["y offset"] = pad_px + b.y1
        for side in extra:
            out[side] = max(out[side], extra[side] / px)
        if name == "x":
            over_top["x"] = extra["top"]
    below = max(over_top.values(), default=0.0)  # pixels: what the titles go above
    top = 0.0
    for title in (ax.title, ax._left_title, ax._right_title):
        if title.get_visible() and title.get_text():
            b = texts.box(title.get_text(), title)
            top = max(top, below + ax.titleOffsetTrans.transform((0.0, 0.0))[1] + b.y1)  # the title pad, the text
            x = title.get_position()[0] * size["x"]
            spills["left"] = max(spills["left"], -(x + b.x0) / px)
            spills["right"] = max(spills["right"], (x + b.x1 - size["x"]) / px)
    out["top"] = max(out["top"], below / px, top / px)
    out["below_titles"] = below
    out["spills"] = spills
    return out


def _place_titles(ax, below: float) -> None:
    """Put the titles of ``ax`` ``below`` pixels (:func:`_decorations`' ``below_titles``) above its top: over
    its top tick labels, axis label and offset text, where the axes would move them itself at every drawing,
    at the cost of a tight bounding box of its y axis per title (a good part of a small figure's drawing)."""
    titles = (ax.title, ax._left_title, ax._right_title)
    if not any(t.get_text() for t in titles):
        return
    height = ax.get_position().height * ax.figure.bbox.height
    for title in titles:
        title.set_y(1.0 + below / height)
    ax._autotitlepos = False  # matplotlib's mark of a title placed by hand (``set_title(y=...)``)


def _fractions(axis, locs):
    """Where ``locs`` lie along ``axis``, 0 at the start of its view, 1 at its end (in the axis's scale)."""
    import numpy as np

    t = axis.get_transform()
    lo, hi = t.transform(np.sort(np.asarray(axis.get_view_interval(), dtype=float)))
    return (t.transform(np.asarray(locs, dtype=float)) - lo) / (hi - lo)


class _TextBoxes:
    """Boxes (display pixels, relative to the anchor point) of strings drawn as given text artists are:
    one scratch copy of each artist, its text set to each string in turn."""

    def __init__(self, fig, renderer):
        self.fig, self.renderer, self.seen, self.copies = fig, renderer, {}, {}

    def box(self, text, like):
        key = (text, id(like))
        if key not in self.seen:
            if id(like) not in self.copies:
                from matplotlib.text import Text
                from matplotlib.transforms import IdentityTransform

                t = Text()
                t.update_from(like)
                t.set_rotation_mode(like.get_rotation_mode())
                t.set_parse_math(like.get_parse_math())  # run text shown as written is measured as written
                t.set_transform(IdentityTransform())
                t.set_figure(self.fig)
                self.copies[id(like)] = (t, like)  # the artist is kept: its id is not reused meanwhile
            t = self.copies[id(like)][0]
            t.set_text(text)
            self.seen[key] = t.get_window_extent(self.renderer)
        return self.seen[key]


def _figure_decorations(fig, renderer, pad) -> dict:
    """Inches the figure's own text takes at each edge: legends placed outside (``loc="outside lower ..."``),
    put at that edge, and the suptitle (moved to the top edge, as constrained layout puts it)."""
    out = dict(left=0.0, right=0.0, bottom=0.0, top=0.0)
    px = fig.dpi
    for leg in fig.legends:
        side = {"lower": "bottom", "upper": "top", "left": "left", "right": "right"}.get(leg._outside_loc)
        if side is None or leg._bbox_to_anchor is not None or not leg.get_visible():
            continue
        b = leg.get_window_extent(renderer)
        border = leg.borderaxespad * leg._fontsize / 72  # inches between the figure's edge and the legend
        out[side] += border + (b.height if side in ("bottom", "top") else b.width) / px + pad
    title = fig._suptitle
    if title is not None and title.get_visible() and title.get_text():
        if getattr(title, "_autopos", False):
            title.set_position((title.get_position()[0], 1 - pad / fig.get_figheight()))
        b = title.get_window_extent(renderer)
        out["top"] += (fig.bbox.y1 - b.y0) / px
    return out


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


#: zlib level of the PNGs :func:`figure_bytes` writes: 3 encodes in about half the time of zlib's default 6, and
#: an RGB figure at 3 is no larger than matplotlib's RGBA at 6.
PNG_COMPRESSION = 3


def figure_bytes(fig, fmt: str = "png", dpi: int = 150, tag: str | None = None) -> bytes:
    """The figure rendered to ``fmt`` (``png``, ``svg``, ``pdf``) as bytes, reproducibly (a PNG carries
    ``tag``, see :func:`png_tag`), its log axes labelled in plain text (:func:`plain_text_ticks`)."""
    import matplotlib

    plain_text_ticks(fig)
    if fmt == "png":
        return _png(fig, dpi, figure_metadata("png", tag))
    buf = io.BytesIO()
    # SVG element ids are hashes salted with a random uuid unless a salt is set: fixed, they repeat
    with matplotlib.rc_context({"svg.hashsalt": "beadflow"}):
        fig.savefig(buf, format=fmt, dpi=dpi, metadata=figure_metadata(fmt, tag))
    return buf.getvalue()


def _png(fig, dpi, metadata) -> bytes:
    """``fig`` drawn once on one Agg canvas and encoded as a PNG: what ``savefig`` writes, at less cost.

    A :func:`margins_layout` figure is laid out here with the very renderer it is then drawn with (matplotlib
    keeps text metrics per renderer: the text is measured once) and drawn without its engine (matplotlib
    would draw it twice: a dry drawing to lay it out, then the drawing); another engine lays the figure out
    in its drawing, as in ``savefig``. A figure opaque everywhere is written as RGB (the alpha channel of
    such a figure says nothing), at zlib level :data:`PNG_COMPRESSION`. The figure's dpi, canvas and
    engine are back after."""
    import matplotlib
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image, PngImagePlugin

    engine = fig.get_layout_engine()
    margins = isinstance(engine, _matplotlib_parts()["MarginsLayout"])
    own_canvas, own_dpi = fig.canvas, fig.dpi
    canvas = FigureCanvasAgg(fig)
    try:
        fig.dpi = dpi
        if margins:
            engine.execute(fig, canvas.get_renderer())
            with matplotlib.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
                fig.set_layout_engine(None)  # (with those off, None is no engine rather than the rc's)
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
    finally:
        if margins:
            fig.set_layout_engine(engine)
        fig.dpi = own_dpi
        fig.set_canvas(own_canvas)
    image = Image.frombuffer("RGBA", (rgba.shape[1], rgba.shape[0]), rgba, "raw", "RGBA", 0, 1)
    if (rgba[..., 3] == 255).all():
        image = image.convert("RGB")
    info = PngImagePlugin.PngInfo()
    for key, value in metadata.items():
        info.add_text(key, value)
    buf = io.BytesIO()
    image.save(buf, format="png", pnginfo=info, dpi=(dpi, dpi), compress_level=PNG_COMPRESSION)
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
    return {0: "1", 1: "10"}.get(k, "10" + superscript(k))


def plain_log_ticks(ax) -> None:
    """Label the log-scaled axes of ``ax`` with :func:`decade_label` (matplotlib's default log labels are
    mathtext, parsed again at every render: most of the drawing time of a small map)."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() == "log":
            axis.set_major_formatter(FuncFormatter(decade_label))
            axis.set_minor_formatter(NullFormatter())
