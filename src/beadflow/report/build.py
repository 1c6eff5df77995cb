"""The reproducibility report's document model and its two renderings: self-contained HTML and PDF.

A report is a list of :class:`Section`; a section holds blocks (:class:`Text`, :class:`Table`,
:class:`Pre`, :class:`Heading`, :class:`Figure`). Both renderings walk the same blocks, so the PDF
carries the same text and tables as the HTML. Blocks hold plain text: the HTML renderer escapes all of
it (run names, run.toml text, notes and warnings come from user files), so nothing in a block can add
markup. Everything that is a number also goes into ``report.json``; the entries that differ between
identical reruns are listed in :data:`VOLATILE` (timestamps and timings).
"""
from __future__ import annotations

import base64
import contextlib
import functools
import html
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.artist import Artist

from beadflow.fileio import write_bytes, write_json, write_text
from beadflow.lab.outputs import jsonable
from beadflow.plotting import figure_bytes, figure_metadata, new_figure
from beadflow.provenance import VOLATILE_KEYS, strip_volatile

VOLATILE = VOLATILE_KEYS

CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;
color:#1d232a;line-height:1.45}
h1{font-size:1.7em;border-bottom:2px solid #2a6f97;padding-bottom:.2em}h2{color:#2a6f97;margin-top:2em}
h3{margin-top:1.4em}table{border-collapse:collapse;margin:.6em 0;font-size:.86em}
th,td{border:1px solid #cfd6dd;padding:.25em .55em;text-align:right;vertical-align:top}th{background:#eef3f7}
td.l,th.l{text-align:left}figure{margin:1em 0}figure img{max-width:100%;border:1px solid #e3e8ec}
figcaption{font-size:.88em;color:#51606d}pre{background:#f5f7f9;padding:.8em;overflow-x:auto;font-size:.8em}
.flag{color:#b23a48;font-weight:600}.ok{color:#2d6a4f;font-weight:600}.muted{color:#6b7a86;font-size:.9em}
nav ol{columns:2;font-size:.92em}code{background:#f1f3f5;padding:0 .2em}
"""


@dataclass
class Figure:
    """A figure for the report: PNG bytes and a caption (plain text)."""

    key: str
    png: bytes
    caption: str


@dataclass
class Text:
    """A paragraph of plain text; ``flag`` starts it with a highlighted word (e.g. ``"warning:"``)."""

    text: str
    flag: str = ""


@dataclass
class Heading:
    """A sub-heading inside a section."""

    text: str


@dataclass
class Pre:
    """Preformatted text (commands, files as used); ``summary`` folds it away in the HTML; ``pdf`` is what
    the PDF prints instead of the text (None: the text itself)."""

    text: str
    summary: str = ""
    pdf: str | None = None


@dataclass
class Table:
    """A table of plain-text cells; ``left`` names the left-aligned (text) columns, ``marked`` those whose
    ``yes`` is good news and ``no`` bad (coloured in the HTML; other yes/no cells are plain)."""

    columns: list
    rows: list  # list of lists of str
    left: tuple = ()
    marked: tuple = ()


@dataclass
class Section:
    title: str
    parts: list = field(default_factory=list)
    anchor: str = ""

    def add(self, part):
        self.parts.append(part)
        return self


def esc(text) -> str:
    return html.escape(str(text), quote=True)


def figure_from_file(path, key, caption) -> Figure:
    return Figure(key, Path(path).read_bytes(), caption)


def figure_from_matplotlib(fig, key, caption, dpi=110) -> Figure:
    """A :class:`Figure` from a matplotlib figure (rendered reproducibly). A figure with a layout engine
    (constrained layout) is drawn once as laid out; one without is cropped to its tight bounding box (a
    second drawing)."""
    if fig.get_layout_engine() is not None:  # as beadflow.plotting saves every figure (the same metadata)
        return Figure(key, figure_bytes(fig, "png", dpi), caption)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", metadata=figure_metadata("png"))
    return Figure(key, buf.getvalue(), caption)


def table(rows, columns=None, left=(), fmt=None, marked=()) -> Table:
    """A :class:`Table` from a list of dicts (or a DataFrame); ``fmt`` maps a column to a cell formatter;
    ``left`` and ``marked`` as in :class:`Table`."""
    import pandas as pd

    df = rows if isinstance(rows, pd.DataFrame) else pd.DataFrame(list(rows))
    if columns is not None:
        df = df[list(columns)]
    fmt = fmt or {}
    out = [[fmt[c](r[c]) if c in fmt else cell(r[c]) for c in df.columns] for _, r in df.iterrows()]
    return Table([str(c) for c in df.columns], out, tuple(left), tuple(marked))


def cell(v) -> str:
    """The text of a table cell: yes/no for booleans, 4 significant digits for floats."""
    from beadflow.report.format import number

    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, float):
        return number(v)
    if v is None:
        return ""
    return str(v)


# ------------------------------------------------------------------------------------------- HTML
def _html_part(p) -> str:
    if isinstance(p, Figure):
        b64 = base64.b64encode(p.png).decode("ascii")
        return (f"<figure data-key='{esc(p.key)}'><img alt='{esc(p.key)}' src='data:image/png;base64,{b64}'>"
                f"<figcaption>{esc(p.caption)}</figcaption></figure>")
    if isinstance(p, Text):
        flag = f"<span class='flag'>{esc(p.flag)}</span> " if p.flag else ""
        return f"<p>{flag}{esc(p.text)}</p>"
    if isinstance(p, Heading):
        return f"<h3>{esc(p.text)}</h3>"
    if isinstance(p, Pre):
        pre = f"<pre>{esc(p.text)}</pre>"
        return f"<details><summary>{esc(p.summary)}</summary>{pre}</details>" if p.summary else pre
    if isinstance(p, Table):
        def cls(c):
            return ' class="l"' if c in p.left else ""
        head = "".join(f"<th{cls(c)}>{esc(c)}</th>" for c in p.columns)
        body = "".join("<tr>" + "".join(f"<td{cls(c)}>{_html_cell(v) if c in p.marked else esc(v)}</td>"
                                        for c, v in zip(p.columns, r)) + "</tr>" for r in p.rows)
        return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
    raise TypeError(f"not a report block: {type(p).__name__}")


def _html_cell(v) -> str:
    if v == "yes":
        return '<span class="ok">yes</span>'
    if v == "no":
        return '<span class="flag">no</span>'
    return esc(v)


def render_html(title: str, sections: list, subtitle: str = "") -> str:
    """A complete HTML document: inline CSS, images as data URIs, no external resources; all text escaped."""
    nav = "".join(f'<li><a href="#{_anchor(s)}">{esc(s.title)}</a></li>' for s in sections)
    out = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{esc(title)}</title>",
           f"<meta name='viewport' content='width=device-width,initial-scale=1'><style>{CSS}</style></head><body>",
           f"<h1>{esc(title)}</h1>"]
    if subtitle:
        out.append(f"<p class='muted'>{esc(subtitle)}</p>")
    out.append(f"<nav><ol>{nav}</ol></nav>")
    for s in sections:
        out.append(f"<h2 id='{_anchor(s)}'>{esc(s.title)}</h2>")
        out.extend(_html_part(p) for p in s.parts)
    out.append("</body></html>")
    return "\n".join(out)


def _anchor(s: Section) -> str:
    text = s.anchor or s.title
    return "".join(ch.lower() if ch.isascii() and ch.isalnum() else "-" for ch in text).strip("-")


def figures_of(sections) -> list:
    return [p for s in sections for p in s.parts if isinstance(p, Figure)]


# ------------------------------------------------------------------------------------------- PDF
A4 = (8.27, 11.69)  # inches
MARGIN = 0.6  # inches, every side
PT = 1 / 72  # inch


class _Shaper:
    """Each word's glyphs as the PDF backend lays them out (the font's own layout, unhinted, at the size drawn),
    found once per word, size and font; a line's glyphs and width are its words' put end to end.

    A word's layout gives its glyphs (font, characters, glyph index, pen position, kern before it) and its
    advance, the pen's end (the last glyph's position and rounded advance): the width matplotlib gives a text.
    A line of words and single spaces is laid out as the font lays out the whole line (no kerning or shaping
    across a space in the report's fonts: tests/report/test_build.py checks it glyph for glyph), so the width
    the layout measures is the width drawn, and the PDF writes a line's glyphs from its words' layouts.
    A word with a glyph of a fallback font or off the baseline has no glyphs here (None): its line is laid
    out whole where it is drawn.
    """

    def __init__(self):
        self._fonts = {}
        self._words = {}
        self._metrics = {}
        self._chars = {}

    def font(self, family, weight):
        """The FT2Font the PDF backend draws ``family`` and ``weight`` with (found once)."""
        key = (family, weight)
        if key not in self._fonts:
            self._fonts[key] = _ft2font(family, weight)
        return self._fonts[key]

    def word(self, word: str, size, family="sans-serif", weight="normal"):
        """``(advance in points, glyphs or None)`` of ``word``; glyphs as ``(ft_object, char, glyph_index, x,
        prev_kern)``, ``x`` from the word's start."""
        key = (word, size, family, weight)
        out = self._words.get(key)
        if out is None:
            font = self.font(family, weight)
            items = self.layout(word, size, family, weight) if word else []
            glyphs = [(it.ft_object, it.char, it.glyph_index, it.x, it.prev_kern) for it in items]
            end = glyphs[-1][3] + self._metric(font, size, glyphs[-1][2])[0] if glyphs else 0.0
            if any(it.y or it.ft_object is not font for it in items):
                glyphs = None
            out = self._words[key] = (end, glyphs)
        return out

    def layout(self, text: str, size, family="sans-serif", weight="normal") -> list:
        """The font's own layout of ``text`` at ``size`` (unhinted, its fallbacks included): the glyph items
        matplotlib's PDF backend draws."""
        from matplotlib.ft2font import LoadFlags

        font = self.font(family, weight)
        font.clear()
        font.set_size(size, 72)
        return font._layout(text, LoadFlags.NO_HINTING)

    def _metric(self, font, size, glyph):
        """``(rounded advance, linear advance)`` in points of a glyph of ``font`` at ``size``."""
        key = (id(font), size, glyph)
        m = self._metrics.get(key)
        if m is None:
            from matplotlib.ft2font import LoadFlags

            font.set_size(size, 72)
            g = font.load_glyph(glyph, flags=LoadFlags.NO_HINTING)
            m = self._metrics[key] = (g.horiAdvance / 64, g.linearHoriAdvance / 65536)
        return m

    def estimate(self, text: str, family="sans-serif", weight="normal") -> float:
        """Width of ``text`` in ems, estimated: its characters' linear advances summed (no kerning, no
        ligatures: within a percent or so of :meth:`width` over the size), each character's found once."""
        font = self.font(family, weight)
        ems = self._chars.setdefault((family, weight), {})
        missing = set(str(text)) - ems.keys()
        if missing:
            from matplotlib.ft2font import LoadFlags

            font.set_size(100, 72)
            for ch in missing:
                ems[ch] = font.load_char(ord(ch), flags=LoadFlags.NO_HINTING).linearHoriAdvance / 65536 / 100
        return sum(ems[ch] for ch in str(text))

    def width(self, text: str, size, family="sans-serif", weight="normal") -> float:
        """Width of ``text`` in points (its words' advances and the spaces')."""
        words = str(text).split(" ")
        return (sum(self.word(w, size, family, weight)[0] for w in words)
                + (len(words) - 1) * self.word(" ", size, family, weight)[0])

    def line(self, text: str, size, family="sans-serif", weight="normal"):
        """The glyphs of ``text`` as the font lays the whole line out, ``(ft_object, char, glyph_index, x,
        prev_kern)`` (``x`` from the line's start; a kern is how far the pen moved beyond the previous glyph's
        linear advance, as the layout gives it), or None where a word has none."""
        font = self.font(family, weight)
        space_end, space = self.word(" ", size, family, weight)
        out, x0 = [], 0.0

        def put(glyphs, x0):
            for j, (ft, ch, g, x, kern) in enumerate(glyphs):
                if j == 0:  # after a word boundary (or first): what the pen moved beyond the last glyph
                    kern = x0 + x - out[-1][3] - self._metric(font, size, out[-1][2])[1] if out else 0.0
                out.append((ft, ch, g, x0 + x, kern))

        for k, word in enumerate(str(text).split(" ")):
            end, glyphs = self.word(word, size, family, weight)
            if glyphs is None or space is None:
                return None
            if k:
                put(space, x0)
                x0 += space_end
            put(glyphs, x0)
            x0 += end
        return out


class _Pages:
    """Flows blocks down A4 pages (matplotlib figures): wraps text to measured widths, breaks pages."""

    def __init__(self):
        self.pages = []
        self.width = A4[0] - 2 * MARGIN
        self.shaper = _Shaper()
        self.replays = _Replays(self.shaper)
        self._new_page()

    def _new_page(self):
        self.fig = new_figure(A4)
        self.words = self.fig.add_artist(PageText(self.replays))
        self.pages.append(self.fig)
        self.y = A4[1] - MARGIN  # inches from the bottom

    def text_width(self, text: str, size: float, family="sans-serif", weight="normal") -> float:
        """Width in inches of ``text`` at ``size`` points as the PDF draws it (:meth:`_Shaper.width`), plus 1%."""
        return 1.01 * self.shaper.width(text, size, family, weight) * PT

    def _estimate(self, text: str, size: float, family="sans-serif", weight="normal") -> float:
        """:meth:`text_width` estimated without laying ``text`` out (:meth:`_Shaper.estimate`)."""
        return 1.01 * self.shaper.estimate(text, family, weight) * size * PT

    def wrap(self, text: str, width: float, size: float, family="sans-serif", weight="normal") -> list:
        """Greedy word wrap to ``width`` inches (measured: a line's width is its words' and spaces' advances,
        :meth:`text_width`); over-long words are broken by characters."""
        def fits(points):
            return 1.01 * points * PT <= width + 1e-9

        space = self.shaper.word(" ", size, family, weight)[0]
        lines = []
        for para in str(text).split("\n"):
            line, at = "", 0.0  # the line so far and its width (points)
            for word in para.split(" "):
                w = self.shaper.word(word, size, family, weight)[0]
                if fits(at + space + w if line else w):
                    line, at = (f"{line} {word}", at + space + w) if line else (word, w)
                    continue
                if line:
                    lines.append(line)
                if not fits(w):
                    pieces = self._break_word(word, width, size, family, weight)
                    lines += pieces[:-1]
                    word = pieces[-1]
                    w = self.shaper.word(word, size, family, weight)[0]
                line, at = word, w
            lines.append(line)
        return lines

    def _break_word(self, word: str, width: float, size, family, weight) -> list:
        """``word`` cut into pieces that each fit ``width`` (the last may be short), in time linear in its
        length: cuts placed by summed character widths, each piece then measured once (and shortened by
        a character while it does not fit, which a few kerned pairs may need)."""
        pieces, start, acc = [], 0, 0.0
        for i, ch in enumerate(word):
            w = self.text_width(ch, size, family, weight)
            if acc + w > width + 1e-9 and i > start:
                pieces.append(word[start:i])
                start, acc = i, 0.0
            acc += w
        pieces.append(word[start:])
        out, carry = [], ""
        for piece in pieces:
            piece = carry + piece
            carry = ""
            while len(piece) > 1 and self.text_width(piece, size, family, weight) > width + 1e-9:
                carry, piece = piece[-1] + carry, piece[:-1]
            out.append(piece)
        if carry:
            out += self._break_word(carry, width, size, family, weight) if len(carry) > 1 else [carry]
        return out

    def need(self, height: float):
        if self.y - height < MARGIN:
            self._new_page()

    def put(self, x: float, text: str, size: float, top: float | None = None, ha="left", family="sans-serif",
            weight="normal", color="black"):
        """One line of text with its top at ``top`` (default: the cursor), inches from the bottom; its left end
        (``ha="right"``: its right end) ``x`` inches from the left edge."""
        if ha == "right":
            x -= self.text_width(text, size, family, weight) / 1.01
        self.words.add(x, self.y if top is None else top, text, size, family, weight, color)

    def lines(self, lines, size, x=MARGIN, gap=0.3, **kw):
        h = 1.3 * size * PT
        for ln in lines:
            self.need(h)
            self.put(x, ln, size, **kw)
            self.y -= h
        self.y -= gap * size * PT

    def paragraph(self, text, size=9.0, x=MARGIN, **kw):
        self.lines(self.wrap(text, self.width - (x - MARGIN), size, kw.get("family", "sans-serif"),
                             kw.get("weight", "normal")), size, x=x, **kw)

    def table(self, t: Table, size=7.5):
        pad = 0.06
        size, widths = self._fit_columns(t, size, pad)
        h = 1.25 * size * PT

        def cells_lines(row, weight="normal"):
            return [self.wrap(v, w - 2 * pad, size, weight=weight) for v, w in zip(row, widths)]

        head = cells_lines(t.columns, "bold")

        def draw_row(cl, weight="normal", shade=False):
            rows_h = max(len(c) for c in cl) * h + 2 * pad
            self.need(rows_h)
            x0 = MARGIN
            top = self.y
            if shade:
                self.fig.patches.append(_rect(MARGIN, top - rows_h, sum(widths), rows_h, self.fig))
            for c, lines, w in zip(t.columns, cl, widths):
                right = c not in t.left
                for k, ln in enumerate(lines):
                    self.put(x0 + w - pad if right else x0 + pad, ln, size, top=top - pad - k * h,
                             ha="right" if right else "left", weight=weight)
                x0 += w
            self.fig.add_artist(_hline(MARGIN, MARGIN + sum(widths), top - rows_h, self.fig))
            self.y = top - rows_h

        self.need(3 * h + 4 * pad)
        draw_row(head, "bold", shade=True)
        for r in t.rows:
            cl = cells_lines(r)
            if self.y - (max(len(c) for c in cl) * h + 2 * pad) < MARGIN:
                self._new_page()
                draw_row(head, "bold", shade=True)
            draw_row(cl)
        self.y -= 0.5 * size * PT

    def _fit_columns(self, t: Table, size, pad):
        """Font size and column widths (inches) so that the table fits the page width: the natural widths
        if they fit at some size down to 5 pt, else each column at least its longest word, the rest shared.
        Natural widths are measured at the sizes where their estimate (:meth:`_Shaper.estimate`, within 2%)
        says they may fit."""
        def natural(s, width=self.text_width):
            return [max([width(t.columns[j], s, weight="bold")] + [width(r[j], s) for r in t.rows]) + 2 * pad
                    for j in range(len(t.columns))]

        for s in (size, 7.0, 6.5, 6.0, 5.5, 5.0):  # measured at a size where the estimate says it may fit
            if s <= size and sum(natural(s, self._estimate)) <= 1.02 * self.width:
                nat = natural(s)
                if sum(nat) <= self.width:
                    return s, nat
        s = 5.0
        nat = natural(s)
        words = [max(self.text_width(w, s, weight="bold") for w in t.columns[j].split(" ")) for j in range(len(nat))]
        words = [max([w] + [self.text_width(x, s) for r in t.rows for x in str(r[j]).split(" ")]) + 2 * pad
                 for j, w in enumerate(words)]
        spare = self.width - sum(words)
        if spare <= 0:  # even the longest words do not fit: scale (long words are then broken)
            return s, [w * self.width / sum(words) for w in words]
        extra = [n - m for n, m in zip(nat, words)]
        return s, [m + spare * e / sum(extra) for m, e in zip(words, extra)]

    def figure(self, f: Figure, size=8.0):
        w_px, h_px = _png_size(f.png)
        cap = self.wrap(f.caption, self.width, size)
        cap_h = len(cap) * 1.3 * size * PT + 0.1
        w = self.width
        h = w * h_px / w_px
        max_h = A4[1] - 2 * MARGIN - cap_h
        if h > max_h:
            h, w = max_h, max_h * w_px / h_px
        if self.y - h - cap_h < MARGIN:
            if self.y - 0.45 * h - cap_h >= MARGIN and self.y - MARGIN - cap_h > 0.6 * h:
                h2 = self.y - MARGIN - cap_h  # shrink a little rather than leave half a page empty
                w, h = w * h2 / h, h2
            else:
                self._new_page()
        self.fig.add_artist(PageImage(f.png, (MARGIN + (self.width - w) / 2, self.y - h, w, h)))
        self.y -= h + 0.08
        self.lines(cap, size, color="#51606d")
        self.y -= 0.1


class PageText(Artist):
    """Every line of text on one PDF page, drawn by one artist straight through the renderer.

    A page holds about a thousand short lines (table cells mostly) whose widths the layout has measured
    already (:meth:`_Pages.text_width`); as :class:`matplotlib.text.Text` each would be measured again and
    laid out at every drawing. Here each line is given by its left end and its top (inches from the page's
    bottom-left corner) and drawn with its baseline one font ascent below the top, where a ``va="top"``
    Text puts it (the font's typographic ascender, as :meth:`matplotlib.text.Text._get_layout` takes it).
    :meth:`texts` gives the same lines as Text objects placed alike (for checks, not for drawing).
    In a PDF, ``replays`` (shared by a document's pages) writes each line's operators from the glyphs the
    layout measured, and a line drawn once again by its bytes (see :class:`_Replays`).
    """

    def __init__(self, replays: "_Replays | None" = None):
        super().__init__()
        self.items = []
        self._ascents = {}
        self.replays = replays

    def add(self, x, top, text, size, family="sans-serif", weight="normal", color="black"):
        self.items.append((x, top, str(text), size, family, weight, color))
        self.stale = True

    def _font(self, size, family, weight):
        """``(FontProperties, ascent in points)`` of a font: its typographic ascender at ``size``."""
        from matplotlib import font_manager

        key = (size, family, weight)
        if key not in self._ascents:
            prop = font_manager.FontProperties(family=family, size=size, weight=weight)
            font = _ft2font(family, weight)
            table = font.get_sfnt_table("OS/2")
            ascent = table["sTypoAscender"] if table else font.get_sfnt_table("hhea")["ascent"]
            self._ascents[key] = (prop, ascent / font.get_sfnt_table("head")["unitsPerEm"] * size)
        return self._ascents[key]

    def draw(self, renderer):
        if not self.get_visible() or not self.items:
            return
        dpi = self.figure.dpi
        renderer.open_group("page text", gid=self.get_gid())
        gc = renderer.new_gc()
        pdf = self.replays is not None and _is_pdf(renderer)
        for x, top, text, size, family, weight, color in self.items:
            if not text:
                continue
            prop, ascent = self._font(size, family, weight)
            gc.set_foreground(color)
            at = (x * dpi, top * dpi - ascent * dpi / 72)
            if pdf:
                self.replays.draw(renderer, gc, at, text, (size, family, weight), prop)
            else:
                renderer.draw_text(gc, *at, text, prop, 0.0, ismath=False)
        gc.restore()
        renderer.close_group("page text")
        self.stale = False

    def texts(self) -> list:
        """The lines as :class:`matplotlib.text.Text` objects at the same places (baseline-anchored)."""
        from matplotlib.text import Text

        fig = self.figure
        out = []
        for x, top, text, size, family, weight, color in self.items:
            _, ascent = self._font(size, family, weight)
            t = Text(x / A4[0], (top - ascent / 72) / A4[1], text, fontsize=size, family=family, weight=weight,
                     color=color, va="baseline", ha="left", parse_math=False, transform=fig.transFigure)
            t.set_figure(fig)
            out.append(t)
        return out


class PageImage(Artist):
    """A report figure on a page: the PNG ``png`` over the rectangle ``box`` = (left, bottom, width, height),
    inches from the page's bottom-left corner.

    In a report's PDF (:func:`render_pdf`) the figure is one image object of the file (:func:`_pdf_classes`):
    an 8-bit RGB PNG's own compressed rows (its IDAT data; nothing decoded or encoded again), another PNG's
    pixels as 8-bit RGB. Another renderer that scales images (a plain PDF) gets the RGB pixels, every one kept,
    under the matrix that stretches them over the rectangle, as an ``imshow(rgb, interpolation="none")`` on
    axes filling the rectangle would draw them, without building the axes. Another (Agg) gets them resampled
    to its pixels (nearest pixel).
    """

    def __init__(self, png: bytes, box):
        super().__init__()
        self.png = png
        self.box = tuple(box)
        self._rgb = None

    @property
    def rgb(self):
        """The pixels, rows from the top, as 8-bit RGB (decoded once)."""
        if self._rgb is None:
            self._rgb = _png_rgb(self.png)
        return self._rgb

    def get_window_extent(self, renderer=None):
        from matplotlib.transforms import Bbox

        x, y, w, h = (v * self.figure.dpi for v in self.box)
        return Bbox.from_bounds(x, y, w, h)

    def draw(self, renderer):
        if not self.get_visible():
            return
        from matplotlib.transforms import Affine2D

        x, y, w, h = (v * self.figure.dpi for v in self.box)
        gc = renderer.new_gc()
        file = getattr(renderer, "file", None)
        if isinstance(file, _pdf_classes()[1]):  # the PNG as an image of the file, its first row at the top
            from matplotlib.backends.backend_pdf import Op

            renderer.check_gc(gc)
            file.output(Op.gsave, w, 0, 0, h, x, y, Op.concat_matrix, file.png_image(self.png), Op.use_xobject,
                        Op.grestore)
        elif renderer.option_scale_image():  # the unit square onto the rectangle, first row at the top
            renderer.draw_image(gc, x, y, self.rgb, Affine2D(np.array([[w, 0, 0], [0, -h, h], [0, 0, 1.0]])))
        else:
            x0, y0 = round(x), round(y)
            nx, ny = max(round(x + w) - x0, 1), max(round(y + h) - y0, 1)
            rows = ((np.arange(ny) + 0.5) * self.rgb.shape[0] / ny).astype(int)
            cols = ((np.arange(nx) + 0.5) * self.rgb.shape[1] / nx).astype(int)
            px = self.rgb[rows[::-1]][:, cols]  # rows from the bottom, as draw_image takes them without a matrix
            rgba = np.concatenate([px, np.full(px.shape[:2] + (1,), 255, np.uint8)], axis=2)
            renderer.draw_image(gc, x0, y0, rgba)
        gc.restore()
        self.stale = False


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_chunks(png: bytes):
    """``(type, data)`` of each chunk of a PNG file, in order."""
    if png[:8] != PNG_SIGNATURE:
        raise ValueError("not a PNG file")
    at = 8
    while at + 8 <= len(png):
        n = int.from_bytes(png[at:at + 4], "big")
        yield png[at + 4:at + 8], png[at + 8:at + 8 + n]
        at += 12 + n


def _png_size(png: bytes) -> tuple:
    """``(width, height)`` in pixels of a PNG, from its header."""
    head = png[16:24]
    return int.from_bytes(head[:4], "big"), int.from_bytes(head[4:], "big")


def _png_rgb(png: bytes):
    """A PNG's pixels, rows from the top, as an 8-bit RGB array (an alpha channel dropped)."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        return np.asarray(im.convert("RGB"))


def _png_idat(png: bytes):
    """``(width, height, compressed rows)`` of an 8-bit RGB, non-interlaced PNG (rows as PDF's PNG predictors
    take them), or None for another PNG."""
    (kind, head), *_ = _png_chunks(png)
    if kind != b"IHDR" or head[8:10] != b"\x08\x02" or head[12] != 0:  # bit depth 8, colour type RGB, no interlace
        return None
    w, h = _png_size(png)
    return w, h, b"".join(data for kind, data in _png_chunks(png) if kind == b"IDAT")


def _image_stream(png: bytes, level: int) -> tuple:
    """``(width, height, data, PNG predictor parameters or None)`` of a PNG as a PDF image of 8-bit RGB: an
    RGB PNG's own compressed rows; another's pixels decoded, each row after a PNG filter byte "none",
    compressed at zlib ``level`` (0: the pixels as they are, no parameters)."""
    idat = _png_idat(png)
    if idat is not None:
        w, h, data = idat
        return w, h, data, {"Predictor": 10, "Colors": 3, "Columns": w}
    import zlib

    rgb = _png_rgb(png)
    h, w = rgb.shape[:2]
    if not level:
        return w, h, rgb.tobytes(), None
    rows = np.zeros((h, 3 * w + 1), np.uint8)
    rows[:, 1:] = rgb.reshape(h, 3 * w)
    return w, h, zlib.compress(rows.tobytes(), level), {"Predictor": 10, "Colors": 3, "Columns": w}


def _image_streams(pngs: list, level: int) -> list:
    """:func:`_image_stream` of each PNG."""
    return [_image_stream(png, level) for png in pngs]


@functools.cache
def _pdf_classes():
    """``(PdfPages, PdfFile)`` subclasses for a report's PDF: its file embeds a :class:`PageImage`'s PNG as
    one image object of its own (see :meth:`png_image`)."""
    from matplotlib.backends.backend_pdf import Name, PdfFile, PdfPages

    class ReportPdfFile(PdfFile):
        def png_image(self, png: bytes):
            """The name of the image object of ``png`` (one per PNG, written when the file is finished)."""
            entry = self._images.get(id(png))
            if entry is None:
                entry = self._images[id(png)] = (png, next(self._image_seq), self.reserveObject("image"))
            return entry[1]

        def writeImages(self):
            images = self._images
            self._images = {k: v for k, v in images.items() if not isinstance(v[0], bytes)}
            try:
                super().writeImages()
            finally:
                self._images = images
            for png, _, ob in (v for v in images.values() if isinstance(v[0], bytes)):
                self._write_png(png, ob)

        def _write_png(self, png, ob):
            """The PNG as an image object (:func:`_image_stream`; computed already where ``ready`` has it)."""
            from matplotlib import rcParams

            ready = self.ready() if self.ready is not None else {}
            w, h, data, params = ready.get(png) or _image_stream(png, rcParams["pdf.compression"])
            self.beginStream(ob.id, self.reserveObject("length of image stream"),
                             {"Type": Name("XObject"), "Subtype": Name("Image"), "Width": w, "Height": h,
                              "ColorSpace": Name("DeviceRGB"), "BitsPerComponent": 8}, png=params)
            self.currentstream.write(data)
            self.endStream()

    class ReportPdfPages(PdfPages):
        """``ready``, if given, is a function of no argument giving ``{png: image stream}`` for PNGs of the
        document (asked for once the pages are drawn)."""

        def __init__(self, filename, *, metadata=None, ready=None):
            super().__init__(filename, metadata=metadata)
            self.ready = ready

        def _ensure_file(self):
            if self._file is None:
                self._file = ReportPdfFile(self._filename, metadata=self._metadata)
                self._file.ready = functools.cache(self.ready) if self.ready is not None else None
            return self._file

    return ReportPdfPages, ReportPdfFile


def _ft2font(family, weight):
    """The FT2Font matplotlib draws ``family`` and ``weight`` with, at any size (its font fallbacks included)."""
    from matplotlib import font_manager

    prop = font_manager.FontProperties(family=family, weight=weight)
    return font_manager.get_font(font_manager.fontManager._find_fonts_by_props(prop))


def _is_pdf(renderer) -> bool:
    from matplotlib.backends.backend_pdf import PdfFile

    return isinstance(getattr(renderer, "file", None), PdfFile)


class _Tape:
    """A stand-in for a PDF file's current stream that keeps what is written to it."""

    def __init__(self):
        self.parts = []

    def write(self, data):
        self.parts.append(data)

    def take(self) -> bytes:
        out, self.parts = b"".join(self.parts), []
        return out


class _Replays:
    """The PDF operators of each line of text on a document's pages, written once per PDF file and again by
    their bytes where the same line (text, size, font) comes back, at another place.

    :meth:`RendererPdf.draw_text` writes ``q``, the line's placement ``1 0 -0 1 x y cm``, then operators that
    do not depend on the place (the font, glyph codes and kerns, relative to that matrix; the glyphs' subset
    codes and font names are fixed for the file once used); it lays the line out glyph by glyph and loads
    every glyph (most of a report's PDF time). A later drawing of a line writes the placement for its place
    and the recorded rest: the bytes ``draw_text`` would write there. A line's first drawing is written by
    :meth:`_write_line` from the line's glyphs as the layout measured them (``shaper``, :class:`_Shaper`: the
    font's own layout, as ``draw_text`` takes it), with the calls ``draw_text`` makes; the file's first line
    is drawn by ``draw_text`` too and the two compared, and a file where they differ (another backend
    version) gets every first drawing from ``draw_text``. A recording that does not start with the placement
    is not replayed.
    """

    def __init__(self, shaper: _Shaper):
        self.shaper = shaper
        self.file = None
        self.tails = {}
        self.own = None  # this file's first drawings by _write_line (None: not yet compared with draw_text)

    def draw(self, renderer, gc, at, text, key, prop):
        file = renderer.file
        if file is not self.file:
            self.file, self.tails, self.own = file, {}, None
        renderer.check_gc(gc, gc.get_rgb())  # what draw_text does first: its own check then writes nothing
        tail = self.tails.get((text, key))
        if tail is None:
            head = _taped(file, lambda: _place(file, at))
            glyphs = self._glyphs(text, key) if self.own is not False else None
            if self.own and glyphs is not None:
                tail = _taped(file, lambda: self._write_line(renderer, glyphs, prop))
                drawn = head + tail
            else:
                drawn = _taped(file, lambda: renderer.draw_text(gc, *at, text, prop, 0.0, ismath=False))
                tail = drawn[len(head):] if drawn.startswith(head) else False
                if self.own is None and glyphs is not None:
                    self.own = tail is not False and self._writes_as_backend(renderer, glyphs, prop, tail)
            file.write(drawn)
            self.tails[(text, key)] = tail
        elif tail is False:
            renderer.draw_text(gc, *at, text, prop, 0.0, ismath=False)
        else:
            _place(file, at)
            file.write(tail)

    def _writes_as_backend(self, renderer, glyphs, prop, tail) -> bool:
        """Whether :meth:`_write_line` writes ``tail``, what ``draw_text`` wrote for the line (its glyphs'
        codes and fonts are the file's now: writing them again changes nothing)."""
        try:
            return _taped(renderer.file, lambda: self._write_line(renderer, glyphs, prop)) == tail
        except (AttributeError, TypeError, ImportError):  # a matplotlib without the internals it calls
            return False

    def _glyphs(self, text, key):
        """The glyphs of a line (:meth:`_Shaper.line`; where a word has none, the whole line laid out by its
        font), or None where one is off the baseline (a line ``draw_text`` draws)."""
        glyphs = self.shaper.line(text, *key)
        if glyphs is None:
            items = self.shaper.layout(text, *key)
            if any(it.y for it in items):
                return None
            glyphs = [(it.ft_object, it.char, it.glyph_index, it.x, it.prev_kern) for it in items]
        return glyphs

    def _write_line(self, renderer, glyphs, prop):
        """A line's operators after its placement, as ``draw_text`` writes them for horizontal text in an
        embedded TrueType font: one text object; per run of glyphs of one font subset, the font and the
        run's offset, then its glyph codes with the kerns between them."""
        from itertools import groupby

        import matplotlib as mpl
        from matplotlib.backends.backend_pdf import Op
        from matplotlib.font_manager import FontPath

        file, size = renderer.file, prop.get_size_in_points()
        fonttype = mpl.rcParams["pdf.fonttype"]
        track, output = file._character_tracker.track_glyph, file.output
        chunk, prev_font, prev_x = [], None, 0

        def flush():
            if chunk:
                output([(-1000 * next(group) / size) if tp == float else renderer._encode_glyphs(group, fonttype)
                        for tp, group in groupby(chunk, type)], Op.showkern)
                chunk.clear()

        output(Op.begin_text)
        for ft, char, glyph, x, kern in glyphs:
            subset, code = track(ft, char, glyph)
            if (ft, subset) != prev_font:
                flush()
                output(file.fontName(FontPath(ft.fname, ft.face_index), subset), size, Op.selectfont)
                output(x - prev_x, 0, Op.textpos)
                prev_font, prev_x = (ft, subset), x
            if kern:
                chunk.append(kern)
            chunk.append(code)
        flush()
        output(Op.end_text)
        output(Op.grestore)


def _place(file, at):
    """``q`` and the placement ``draw_text`` writes for horizontal text at ``at``."""
    from matplotlib.backends.backend_pdf import Op

    file.output(Op.gsave)
    file.output(1.0, 0.0, -0.0, 1.0, *at, Op.concat_matrix)


def _taped(file, write) -> bytes:
    """What ``write()`` writes to ``file``'s current stream, kept from it."""
    tape, stream = _Tape(), file.currentstream
    file.currentstream = tape
    try:
        write()
    finally:
        file.currentstream = stream
    return tape.take()


def _rect(x, y, w, h, fig):
    from matplotlib.patches import Rectangle

    return Rectangle((x / A4[0], y / A4[1]), w / A4[0], h / A4[1], transform=fig.transFigure, color="#eef3f7", lw=0,
                     zorder=-1)


def _hline(x0, x1, y, fig):
    from matplotlib.lines import Line2D

    return Line2D([x0 / A4[0], x1 / A4[0]], [y / A4[1]] * 2, transform=fig.transFigure, color="#cfd6dd", lw=0.5)


def layout_pdf(title: str, sections: list, subtitle: str = "") -> list:
    """The report's pages as matplotlib figures (A4): title, contents, then every section's blocks."""
    pg = _Pages()
    pg.lines(pg.wrap(title, pg.width, 16, weight="bold"), 16, weight="bold", color="#1d232a")
    if subtitle:
        pg.paragraph(subtitle, 8.5, color="#6b7a86")
    pg.y -= 0.1
    for k, s in enumerate(sections, 1):
        pg.paragraph(f"{k}. {s.title}", 9)
    for k, s in enumerate(sections, 1):
        pg.y -= 0.15
        pg.need(0.9)
        pg.lines(pg.wrap(f"{k}. {s.title}", pg.width, 13, weight="bold"), 13, weight="bold", color="#2a6f97")
        for p in s.parts:
            if isinstance(p, Text):
                pg.paragraph(f"{p.flag} {p.text}" if p.flag else p.text, 9)
            elif isinstance(p, Heading):
                pg.y -= 0.05
                pg.need(0.6)
                pg.lines(pg.wrap(p.text, pg.width, 10.5, weight="bold"), 10.5, weight="bold")
            elif isinstance(p, Pre):
                if p.summary:
                    pg.paragraph(p.summary, 9, weight="bold")
                if p.pdf is not None:
                    pg.paragraph(p.pdf, 9)
                else:
                    pg.lines(pg.wrap(p.text.expandtabs(4), pg.width, 7, family="monospace"), 7, family="monospace")
            elif isinstance(p, Table):
                pg.table(p)
            elif isinstance(p, Figure):
                pg.figure(p)
            else:
                raise TypeError(f"not a report block: {type(p).__name__}")
    n = len(pg.pages)
    for k, fig in enumerate(pg.pages, 1):
        fig.text(0.5, 0.35 * MARGIN / A4[1], f"{k} / {n}", fontsize=7, ha="center", va="center", color="#6b7a86",
                 parse_math=False)
    return pg.pages


def render_pdf(title: str, sections: list, subtitle: str = "") -> bytes:
    """The whole report as a multi-page PDF (same text, tables and figures as the HTML), reproducibly. The
    figures that are not RGB PNGs are decoded and compressed for it in a forked child (:mod:`beadflow.forked`)
    while the pages are laid out and drawn."""
    from matplotlib import rcParams

    from beadflow import forked

    pngs = list({f.png: None for f in figures_of(sections) if _png_idat(f.png) is None})
    level = rcParams["pdf.compression"]
    buf = io.BytesIO()
    metadata = {"Title": title, "Creator": "beadflow", "CreationDate": None, "ModDate": None}
    # decoded in a child meanwhile (stopped if the pages fail)
    child = forked.running(_image_streams, pngs, level) if pngs else contextlib.nullcontext(list)
    with child as streams:
        with _pdf_classes()[0](buf, metadata=metadata, ready=lambda: dict(zip(pngs, streams()))) as pdf:
            for fig in layout_pdf(title, sections, subtitle):
                pdf.savefig(fig)
    return buf.getvalue()


def write_report(out_dir, title, sections, data: dict, *, pdf: bool = True, subtitle: str = "") -> dict:
    """Write ``report.html``, ``report.json`` (numbers; volatile keys listed) and optionally ``report.pdf``."""
    out = Path(out_dir)
    paths = {"html": out / "report.html", "json": out / "report.json"}
    write_text(paths["html"], render_html(title, sections, subtitle))
    data = jsonable(dict(data))
    data["figures"] = [f.key for f in figures_of(sections)]
    data["volatile_keys"] = list(VOLATILE)
    write_json(paths["json"], data, sort_keys=True)
    if pdf:
        paths["pdf"] = out / "report.pdf"
        write_bytes(paths["pdf"], render_pdf(title, sections, subtitle))
    return paths


def comparable(report_json_path) -> dict:
    """The machine-readable part of a report with the volatile keys removed (for rerun comparisons)."""
    return strip_volatile(json.loads(Path(report_json_path).read_text()))

