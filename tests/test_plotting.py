"""Figures: rendering in a forked child gives the very bytes of rendering here, and SVG reruns repeat."""
import os

import numpy as np
import pytest

from beadflow import forked, plotting


def _figure(seed=0):
    fig, ax = plotting.subplots(figsize=(3, 2))
    x = np.random.default_rng(seed).random(50)
    ax.loglog(np.arange(1, 51), 1 + x, "o-")
    ax.contourf(np.arange(5), np.arange(4), np.arange(20).reshape(4, 5) % 3, hatches=["//", "xx", ""])
    ax.set_title(r"a map $\mathcal{S}$")
    return fig


def test_svg_reruns_are_byte_identical():
    """Two separately drawn figures of the same content (a rerun): the same SVG bytes (ids are salted)."""
    assert plotting.figure_bytes(_figure(), "svg") == plotting.figure_bytes(_figure(), "svg")
    assert plotting.figure_bytes(_figure(), "svg") != plotting.figure_bytes(_figure(seed=1), "svg")


def test_background_render_equals_a_render_here():
    fig = _figure()
    pending = plotting.render_in_background(fig, "svg")
    png = plotting.figure_bytes(fig, "png")  # the caller draws meanwhile, as write_map does
    assert pending() == plotting.figure_bytes(fig, "svg")
    assert png.startswith(b"\x89PNG")


def test_a_failed_child_falls_back_to_rendering_here(monkeypatch):
    """The child dies before sending (here: it exits at once): the bytes are still right, drawn in this process."""
    monkeypatch.setattr(forked, "_child", lambda send, *a: os._exit(3))
    fig = _figure()
    assert plotting.render_in_background(fig, "svg")() == plotting.figure_bytes(fig, "svg")


def test_a_png_carries_its_drawing_tag_and_only_a_png_has_one():
    fig = _figure()
    png = plotting.figure_bytes(fig, "png", dpi=40, tag="fit; pressure in mbar; é")
    assert plotting.png_tag(png) == "fit; pressure in mbar; é"
    assert plotting.png_tag(plotting.figure_bytes(fig, "png", dpi=40)) is None
    assert plotting.png_tag(plotting.figure_bytes(fig, "svg")) is None
    assert plotting.png_tag(png[:40]) is None  # cut short: no tag read past the end


# ------------------------------------------------------------------------------------------ the margins layout
def _panels(layout):
    """A 2 x 2 grid as the fit and prediction figures are: titles, labels, a log-log panel, negative ticks,
    long tick labels, a legend below the figure."""
    fig, axes = plotting.subplots(2, 2, figsize=(8, 5), layout=layout, height_ratios=[1, 0.45])
    x = np.geomspace(20, 2100, 40)
    for k, ax in enumerate(axes.flat):
        ax.plot(x, 1e4 / (1 + x / 300.0) * (1 if k < 2 else 1e-4) - (0 if k < 2 else 0.5), "o-", label=f"series {k}")
        ax.set_xlabel("inlet pressure above the outlet (mbar)")
        ax.set_ylabel("flow rate (mL/min)" if k < 2 else "residual")
    axes[0, 0].set_title("a title as long as a run's name and its verdicts together", fontsize=9)
    axes[0, 1].set_xscale("log")
    axes[0, 1].set_yscale("log")
    axes[1, 1].set_xscale("log")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles * 5, [f"{t} {k}" for k in range(5) for t in labels], loc="outside lower center", ncols=4)
    return fig


def _drawn(fig, dpi=100):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig.set_dpi(dpi)
    FigureCanvasAgg(fig).draw()
    return fig.canvas.get_renderer()


def _texts(fig):
    for ax in fig.axes:
        yield from (ax.title, ax.xaxis.label, ax.yaxis.label)
        for axis in (ax.xaxis, ax.yaxis):
            yield from (t.label1 for t in axis.get_major_ticks() + axis.get_minor_ticks())
    yield from fig.legends


def test_the_margins_layout_keeps_every_text_inside_the_figure_and_off_the_other_panels():
    fig = _panels("margins")
    r = _drawn(fig)
    boxes = [ax.get_window_extent(r) for ax in fig.axes]
    for t in _texts(fig):
        if not t.get_visible() or (hasattr(t, "get_text") and not t.get_text()):
            continue
        b = t.get_window_extent(r)
        assert fig.bbox.x0 <= b.x0 and b.x1 <= fig.bbox.x1 and fig.bbox.y0 <= b.y0 and b.y1 <= fig.bbox.y1, t
        mine = t.axes.get_window_extent(r) if getattr(t, "axes", None) is not None else None
        for box in boxes:  # a tick label or title never over another panel (nor a legend over any)
            if box != mine:
                assert not box.overlaps(b), t
    legend = fig.legends[0].get_window_extent(r)
    assert all(legend.y1 < min(t.get_window_extent(r).y0 for t in ax.get_xticklabels() if t.get_text())
               for ax in fig.axes[2:])


def test_the_margins_layout_places_the_panels_as_constrained_layout_does():
    """Two methods, one answer: the panels where constrained layout puts them, to within a few points."""
    mine, theirs = _panels("margins"), _panels("constrained")
    _drawn(mine), _drawn(theirs)
    W, H = mine.get_size_inches() * 72  # points
    for a, b in zip(mine.axes, theirs.axes):
        ea, eb = a.get_position().extents, b.get_position().extents
        assert np.allclose(ea * [W, H, W, H], eb * [W, H, W, H], atol=8.0), (ea, eb)


def test_a_png_laid_out_before_drawing_has_the_pixels_of_a_dry_drawing_layout():
    """figure_bytes lays a margins figure out itself and draws it without the engine (one drawing, not two, on
    one renderer) and with its ticks limited to the view: the pixels of matplotlib's own way (savefig: the
    engine run in a dry drawing, every tick the locators give)."""
    import io

    from PIL import Image

    fast = plotting.figure_bytes(_panels("margins"), "png", dpi=80)
    fig = _panels("margins")

    class Slow(type(fig.get_layout_engine())):  # the layout alone, without ticks_in_view
        def execute(self, f, renderer=None):
            plotting.fit_margins(f, self._params["pad"], renderer)

    fig.set_layout_engine(Slow())
    plotting.plain_text_ticks(fig)  # as figure_bytes labels log axes
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, metadata=plotting.figure_metadata("png"))
    a, b = (np.asarray(Image.open(io.BytesIO(png))) for png in (fast, buf.getvalue()))
    assert b.shape == a.shape[:2] + (4,) and (b[..., 3] == 255).all()  # an opaque figure: written as RGB
    assert a.shape[2] == 3 and (a == b[..., :3]).all()
    assert plotting.figure_bytes(fig, "png", dpi=80) == fast  # and the figure is left as it was: the same again


def test_ticks_in_view_give_the_locations_inside_the_view_only():
    fig, ax = plotting.subplots()
    ax.loglog([22.3, 2624.0], [6.5, 36.6])
    base = ax.xaxis.get_minor_locator()
    everywhere = base()
    plotting.ticks_in_view(fig)
    plotting.ticks_in_view(fig)  # once is enough: not wrapped twice
    inside = ax.xaxis.get_minor_locator()()
    lo, hi = ax.get_xlim()
    assert set(inside) == {x for x in everywhere if lo <= x <= hi} and len(inside) < len(everywhere)
    assert ax.xaxis.get_minor_locator().base is base
    assert ax.xaxis.get_minor_locator().nonsingular(1.0, 1.0) == base.nonsingular(1.0, 1.0)


def test_a_figure_off_the_grid_is_left_to_constrained_layout():
    fig, ax = plotting.subplots(layout="margins")
    ax.plot([0, 1], [0, 1])
    fig.add_axes((0.6, 0.6, 0.2, 0.2))  # an inset: not a cell of the grid
    assert plotting.fit_margins(fig) is False
    theirs, ax2 = plotting.subplots(layout="constrained")
    ax2.plot([0, 1], [0, 1])
    theirs.add_axes((0.6, 0.6, 0.2, 0.2))
    _drawn(fig), _drawn(theirs)
    assert np.allclose(fig.axes[0].get_position().extents, theirs.axes[0].get_position().extents)


def test_a_margins_figure_pickles_and_draws_the_same_after():
    import pickle

    fig = _panels("margins")
    png = plotting.figure_bytes(fig, "png", dpi=60)
    again = pickle.loads(pickle.dumps(fig))
    assert type(again.get_layout_engine()) is type(fig.get_layout_engine())
    assert plotting.figure_bytes(again, "png", dpi=60) == png


def test_text_shown_as_written_is_measured_as_written():
    """A title with parse_math off (a run's name with a '$') is laid out as the literal text it is drawn as."""
    fig, ax = plotting.subplots(layout="margins")
    ax.set_title(r"$\\frac{a$ run", parse_math=False)
    png = plotting.figure_bytes(fig, "png", dpi=50)
    assert png[:4] == b"\x89PNG"


def test_a_figure_with_transparency_keeps_its_alpha():
    fig, ax = plotting.subplots(figsize=(2, 1.5))
    fig.patch.set_alpha(0.0)
    ax.plot([0, 1], [0, 1])
    from PIL import Image
    import io

    with Image.open(io.BytesIO(plotting.figure_bytes(fig, "png", dpi=40))) as im:
        assert im.mode == "RGBA" and im.getextrema()[3][0] == 0


def _labels(fig, ax):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    return [t.get_text() for t in ax.get_xticklabels() + ax.get_xticklabels(minor=True) if t.get_text()]


@pytest.mark.parametrize("lims", [(1e-5, 1e3), (20, 90), (0.3, 0.5), (2e-3, 5e-3)])
def test_plain_log_ticks_label_what_matplotlib_labels_without_mathtext(lims):
    """The same ticks labelled as by matplotlib's own log labels, the same values, written in plain text."""
    fig, ax = plotting.subplots()
    ax.set_xscale("log")
    ax.set_xlim(*lims)
    theirs = _labels(fig, ax)
    plotting.plain_text_ticks(fig)
    mine = _labels(fig, ax)
    assert len(mine) == len(theirs) > 1 and not any("$" in t for t in mine)

    def value(text):  # '2×10⁻³' -> 2e-3, '10⁴' -> 1e4
        text = text.translate(str.maketrans("\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079",
                                            "-0123456789"))
        coeff, _, power = text.rpartition("\u00d710") if "\u00d7" in text else ("1", "", text[2:])
        return float(coeff) * 10.0 ** int(power)

    def mathtext_value(text):  # '$\\mathdefault{2\\times10^{-3}}$'
        import re

        coeff, power = re.fullmatch(r"\$\\mathdefault\{(?:([\d.]+)\\times)?10\^\{(-?\d+)\}\}\$", text).groups()
        return float(coeff or 1) * 10.0 ** int(power)

    assert [value(t) for t in mine] == pytest.approx([mathtext_value(t) for t in theirs], rel=1e-12)


def test_plain_log_ticks_are_written_with_glyphs_of_the_font():
    """Every character of a plain log label is in DejaVu Sans (none drawn as a missing-glyph box)."""
    from matplotlib import font_manager
    from matplotlib.ft2font import FT2Font

    font = FT2Font(font_manager.findfont("DejaVu Sans"))
    f = plotting._matplotlib_parts()["PlainLog"](labelOnlyBase=False, minor_thresholds=(np.inf, np.inf))
    fig, ax = plotting.subplots()
    ax.set_xscale("log")
    f.set_axis(ax.xaxis)
    text = "".join(f(x) for x in (1e-9, 2e-3, 0.5, 1.0, 30.0, 4e5, 6e7, 8e-8, 9e11))
    assert "\u207b" in text and "\u00d7" in text
    assert all(font.get_char_index(ord(c)) for c in set(text)), text
