"""The report's renderings on small hand-made documents: escaping, no external resources, the PDF's text
and that nothing in it is clipped. (The whole campaign's report is checked in test_report.py.)"""
import html.parser
import io
import shutil
import subprocess

import numpy as np
import pytest

from beadflow.plotting import subplots
from beadflow.report import build
from beadflow.report.build import (
    A4,
    MARGIN,
    PageImage,
    PageText,
    Figure,
    Heading,
    Pre,
    Section,
    Table,
    Text,
    figure_from_matplotlib,
    layout_pdf,
    render_html,
    render_pdf,
)
from tests.report.conftest import HOSTILE

LONG_TITLE = ("Flow through a packed bed of hydrogel beads: rigid syringe and silicone sleeve (synthetic example), "
              "a title far wider than an A4 page")


def _figure() -> Figure:
    fig, ax = subplots(figsize=(6, 3))
    ax.plot([0, 1], [0, 1])
    return figure_from_matplotlib(fig, f"fig-{HOSTILE}", f"caption of {HOSTILE}")


def document():
    wide = Table(["run", "effect", "setting", "used", "change of the flow rate", "why", "sha256"],
                 [[HOSTILE, "bed weight (gravity)", "gravity = auto", "yes", "14 %",
                   "changes Q by up to 0.14 > 0.0005 at the probes, and a long reason that needs wrapping " * 2,
                   "ab" * 32]] * 3, left=("run", "effect", "setting", "why", "sha256"))
    s1 = Section("Summary", anchor="summary")
    s1.add(Text(f"Fitted on the run {HOSTILE}; " + "a long sentence " * 40)).add(wide)
    s1.add(Text(f"{HOSTILE} went wrong", flag="warning:")).add(_figure())
    s2 = Section(f"Runs {HOSTILE}", anchor="runs")
    s2.add(Heading(HOSTILE)).add(Pre(f"[run]\nid = \"{HOSTILE}\"\n" + "x" * 300, summary=f"run.toml of {HOSTILE}"))
    s2.add(Table(["quantity", "value"], [["porosity Phi", "0.149983 ± 0.000024"]], left=("quantity",)))
    return LONG_TITLE, [s1, s2], f"campaign {HOSTILE}"


class _Page(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags, self.external, self.text = [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for key, v in attrs:
            v = v or ""
            if key in ("src", "href", "srcset", "data", "action", "poster") and not v.startswith(("data:", "#")):
                self.external.append((tag, key, v))
            if key.startswith("on"):
                self.external.append((tag, key, v))

    def handle_data(self, data):
        self.text.append(data)


def test_html_escapes_everything_from_the_run_files_and_loads_nothing():
    title, sections, subtitle = document()
    page_html = render_html(title, sections, subtitle)
    page = _Page()
    page.feed(page_html)
    assert "script" not in page.tags and "b" not in page.tags  # no tag from the text became markup
    assert "<script>" not in page_html and "<b>" not in page_html.replace("<body>", "")
    assert page.external == []
    assert "link" not in page.tags and "iframe" not in page.tags and "@import" not in page_html
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; ü x" in page_html
    text = "".join(page.text)  # what the reader sees is the text itself
    assert text.count(HOSTILE) >= 8
    assert "0.149983 ± 0.000024" in text


def _text_boxes(fig):
    """Every text's box as the PDF backend lays it out (72 dpi, unhinted): the pages are only drawn as PDF."""
    from matplotlib.backends.backend_pdf import PdfFile, RendererPdf

    w, h = fig.get_size_inches()
    renderer = RendererPdf(PdfFile(io.BytesIO()), 72, h * 72, w * 72)
    drawn = [t for a in fig.artists if isinstance(a, PageText) for t in a.texts()]  # the page's lines, as placed
    for t in drawn + fig.texts + [t for ax in fig.axes for t in ax.texts]:
        if t.get_text().strip():
            yield t.get_text(), t.get_window_extent(renderer)


def test_pdf_pages_keep_every_text_inside_the_page():
    pages = layout_pdf(*document())
    assert len(pages) >= 2
    n = images = 0
    for fig in pages:
        assert tuple(fig.get_size_inches()) == pytest.approx(A4)
        fig.set_dpi(72)  # as the PDF backend draws it
        box = fig.bbox
        dpi, tol = fig.dpi, 2 / 72 * fig.dpi  # two points
        for text, bb in _text_boxes(fig):  # inside the side margins, and on the page
            n += 1
            assert bb.x0 >= MARGIN * dpi - tol and bb.x1 <= box.x1 - MARGIN * dpi + tol, (text, bb, box)
            assert bb.y0 >= box.y0 and bb.y1 <= box.y1, (text, bb, box)
        for im in [a for a in fig.artists if isinstance(a, PageImage)]:  # the figures too
            bb = im.get_window_extent()
            assert box.x0 - 0.5 <= bb.x0 and bb.x1 <= box.x1 + 0.5 and box.y0 - 0.5 <= bb.y0 and bb.y1 <= box.y1 + 0.5
            images += 1
    assert n > 30 and images == 1


def _pdf_text(pdf: bytes) -> str:
    pypdf = pytest.importorskip("pypdf", reason="pypdf (a test dependency) reads the PDF's text in pure Python")
    reader = pypdf.PdfReader(io.BytesIO(pdf))
    return "\n".join(p.extract_text() for p in reader.pages)


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_pdf_carries_the_text_and_tables_not_only_the_figures():
    title, sections, subtitle = document()
    pdf = render_pdf(title, sections, subtitle)
    text = _flat(_pdf_text(pdf))
    assert _flat(LONG_TITLE) in text  # wrapped, not clipped: every word is there
    for needle in ("porosity Phi", "0.149983 ± 0.000024", "change of the", "gravity = auto", "warning:", HOSTILE,
                   "[run]"):
        assert needle in text, needle


@pytest.mark.skipif(shutil.which("pdftotext") is None, reason="pdftotext (poppler-utils) is not installed")
def test_pdftotext_reads_the_title_and_finds_no_word_off_the_page(tmp_path):
    title, sections, subtitle = document()
    path = tmp_path / "r.pdf"
    path.write_bytes(render_pdf(title, sections, subtitle))
    out = subprocess.run(["pdftotext", str(path), "-"], capture_output=True, text=True, check=True).stdout
    assert _flat(LONG_TITLE) in _flat(out) and "0.149983 ± 0.000024" in _flat(out)
    boxes = subprocess.run(["pdftotext", "-bbox", str(path), "-"], capture_output=True, text=True, check=True).stdout
    page = html.parser.HTMLParser()
    pages, words = [], []
    page.handle_starttag = lambda tag, attrs: (pages.append(dict(attrs)) if tag == "page" else
                                               words.append((dict(attrs), pages[-1])) if tag == "word" else None)
    page.feed(boxes)
    assert len(words) > 100
    for w, pg in words:
        W, H = float(pg["width"]), float(pg["height"])
        assert 0 <= float(w["xmin"]) and float(w["xmax"]) <= W and 0 <= float(w["ymin"]) and float(w["ymax"]) <= H, w


def test_page_text_lines_sit_where_top_anchored_texts_would():
    """A page's lines (one artist, drawn straight through the renderer) against matplotlib Texts with
    ``va="top"`` at the same tops, measured by the PDF renderer: tops within 0.3 pt, and a right-aligned
    cell's right end within 0.3 pt of a ``ha="right"`` Text's."""
    from matplotlib.backends.backend_pdf import PdfFile, RendererPdf

    title, sections, subtitle = document()
    fig = layout_pdf(title, sections, subtitle)[0]
    fig.set_dpi(72)
    words = next(a for a in fig.artists if isinstance(a, PageText))
    renderer = RendererPdf(PdfFile(io.BytesIO()), 72, A4[1] * 72, A4[0] * 72)
    checked = 0
    for (x, top, text, size, family, weight, _), placed in zip(words.items, words.texts()):
        if not text.strip():
            continue
        ref = fig.text(x / A4[0], top / A4[1], text, fontsize=size, family=family, weight=weight, va="top",
                       parse_math=False)
        a, b = placed.get_window_extent(renderer), ref.get_window_extent(renderer)
        assert abs(a.y1 - b.y1) <= 0.3 and abs(a.x0 - b.x0) <= 0.3, (text, a, b)
        ref.remove()
        checked += 1
    assert checked > 20
    pg = build._Pages()
    for cell in ("0.149983 ± 0.000024", "1.234e-05", "rigid-syringe (rigid)"):
        pg.put(5.0, cell, 7.5, ha="right")
        (x, top, *_), = pg.words.items[-1:]
        ref = pg.fig.text(5.0 / A4[0], top / A4[1], cell, fontsize=7.5, ha="right", va="top", parse_math=False)
        pg.fig.set_dpi(72)
        assert abs(pg.words.texts()[-1].get_window_extent(renderer).x1 - ref.get_window_extent(renderer).x1) <= 0.3


#: Characters the report's text carries beyond ASCII (units, uncertainties, the paper's symbols).
SYMBOLS = "χ² ± Φ Δ ≤ ≥ φ μ κ σ ε · × ° − √ ≈ → Å ü"


def _symbol_document():
    rows = [[f"Φ = 0.15 ± 0.01 ({k})", "χ²/ν ≤ 1.2", "Δp = 50 mbar", "yes"] for k in range(3)]
    rows += [["Φ = 0.15 ± 0.01 (0)", "χ²/ν ≤ 1.2", "Δp = 50 mbar", "no"]] * 30  # lines drawn many times
    s = Section("Symbols Φ, χ² and Δ", anchor="symbols")
    s.add(Text(f"every symbol: {SYMBOLS}")).add(Text(f"{SYMBOLS} again", flag="warning:"))
    s.add(Heading(f"heading {SYMBOLS}")).add(Pre(f"mono {SYMBOLS}\n" * 3))
    s.add(Table(["quantity (Φ)", "χ² test", "Δp", "ok"], rows, left=("quantity (Φ)",), marked=("ok",)))
    s.add(Table(["Φ"] * 12, [["0.149983 ± 0.000024"] * 12] * 3))  # a table set at a smaller size
    return f"Report {SYMBOLS}", [s], f"campaign {SYMBOLS}"


def _pdf_of(pages) -> bytes:
    from matplotlib.backends.backend_pdf import PdfPages

    buf = io.BytesIO()
    with PdfPages(buf, metadata={"CreationDate": None, "ModDate": None}) as pdf:
        for fig in pages:
            pdf.savefig(fig)
    return buf.getvalue()


def test_replayed_lines_write_the_bytes_the_pdf_backend_writes():
    """A line drawn again by its recorded operators: the whole PDF byte for byte as when the PDF backend
    draws every line itself (replays off), with symbols from several font subsets, bold, monospace, colours."""
    doc = _symbol_document()
    replayed = layout_pdf(*doc)
    plain = layout_pdf(*doc)
    texts = [a for fig in plain for a in fig.artists if isinstance(a, PageText)]
    for a in texts:
        a.replays = None
    lines = [it[2:6] for a in texts for it in a.items]
    assert len(lines) - len(set(lines)) > 50  # the document repeats lines, in several sizes
    pdf = _pdf_of(replayed)
    assert pdf == _pdf_of(plain)
    replays = replayed[0].artists[0].replays
    assert len(replays.tails) == len({ln for ln in lines if ln[0]}) and all(replays.tails.values())  # replayable
    assert replays.own  # first drawings written from the line's layout: the bytes draw_text writes


def test_lines_are_drawn_by_the_backend_where_it_writes_them_otherwise(monkeypatch):
    """A draw_text that writes a line's operators otherwise after the placement (another matplotlib): the
    file's first line, drawn by both, differs, and every first drawing is draw_text's (as many calls as
    distinct lines), replayed where it comes back; the PDF as with replays off."""
    from matplotlib.backends.backend_pdf import RendererPdf

    real, calls = RendererPdf.draw_text, []

    def other(self, gc, x, y, s, prop, angle, ismath=False, mtext=None):
        calls.append(s)
        real(self, gc, x, y, s, prop, angle, ismath, mtext)
        self.file.output(b"% drawn otherwise")

    replayed, plain, texts = _replayed_and_plain(monkeypatch, other)
    pdf = _pdf_of(replayed)
    assert pdf == _pdf_of(plain)
    replays = replayed[0].artists[0].replays
    assert replays.own is False and all(replays.tails.values())
    drawn = sum(1 for a in texts for it in a.items if it[2])
    assert len(calls) == len(replays.tails) + drawn + 2 * len(plain)  # the first drawings, the plain document


def _replayed_and_plain(monkeypatch, draw_text):
    """The symbol document laid out twice with the PDF backend's ``draw_text`` replaced: once with replays,
    once without (``texts``: its page texts)."""
    from matplotlib.backends.backend_pdf import RendererPdf

    monkeypatch.setattr(RendererPdf, "draw_text", draw_text)
    doc = _symbol_document()
    replayed, plain = layout_pdf(*doc), layout_pdf(*doc)
    texts = [a for fig in plain for a in fig.artists if isinstance(a, PageText)]
    for a in texts:
        a.replays = None
    return replayed, plain, texts


def test_a_line_is_its_words_laid_out_end_to_end_as_the_font_lays_out_the_line():
    """Every line of the documents (symbols, several fonts and sizes, double spaces), from its words' layouts
    (what the layout measures and the PDF writes): glyph for glyph, position and kern, the font's own layout
    of the whole line (what draw_text writes), and its width the width matplotlib measures for the text."""
    from matplotlib.ft2font import LoadFlags

    pg = build._Pages()
    lines = {(it[2], *it[3:6]) for doc in (document(), _symbol_document(), ("a  b   c", [], ""))
             for fig in layout_pdf(*doc) for a in fig.artists if isinstance(a, PageText) for it in a.items}
    lines.add(("double  spaced   text,  kerned: AVAV To", 9.0, "sans-serif", "normal"))
    assert len({ln[1:] for ln in lines}) >= 5
    for text, size, family, weight in lines:
        font = pg.shaper.font(family, weight)
        font.clear()
        font.set_size(size, 72)
        whole = [(it.ft_object, it.char, it.glyph_index, it.x, it.prev_kern)
                 for it in font._layout(text, LoadFlags.NO_HINTING)]
        assert pg.shaper.line(text, size, family, weight) == whole, text
        font.set_text(text or " ", 0.0, flags=LoadFlags.NO_HINTING)
        width = font.get_width_height()[0] / 64 if text else 0.0
        assert pg.shaper.width(text, size, family, weight) == width, text
    assert any(k for ln in lines for *_, k in pg.shaper.line(*ln) if abs(k) > 0.1)  # real kerns among them


def test_a_table_gets_the_size_measuring_every_size_would_give_it():
    """Tables are measured only at the sizes their estimate says may fit: the size and widths chosen are those
    of measuring every size (the first size down from 7.5 pt whose natural widths fit the page), and the
    estimate is within 2% of the measured width for every cell wider than 5 pt."""
    pg = build._Pages()
    tables = [p for doc in (document(), _symbol_document()) for s in doc[1] for p in s.parts if isinstance(p, Table)]
    text = "0.149983 ± 0.000024 " * 4
    tables += [Table([f"c{j}" for j in range(4)], [[text[:n]] * 4]) for n in range(20, 80, 3)]  # ever wider cells
    sizes = set()
    for t in tables:
        size, widths = pg._fit_columns(t, 7.5, 0.06)
        for s in (7.5, 7.0, 6.5, 6.0, 5.5, 5.0):
            nat = [max([pg.text_width(t.columns[j], s, weight="bold")] + [pg.text_width(r[j], s) for r in t.rows])
                   + 0.12 for j in range(len(t.columns))]
            if sum(nat) <= pg.width:
                assert (size, widths) == (s, nat)
                break
        else:
            assert size == 5.0
        sizes.add(size)
        for cell in [c for r in [t.columns] + t.rows for c in r]:
            w = pg.shaper.width(cell, 7.5)
            assert w <= 5 or abs(pg.shaper.estimate(cell) * 7.5 - w) <= 0.02 * w, cell
    assert len(sizes) >= 3  # tables at their size, at a smaller one, and at the smallest


def test_a_backend_that_writes_lines_otherwise_is_never_replayed(monkeypatch):
    """Where draw_text does not start a line with ``q`` and the line's placement (another matplotlib), every
    line is the backend's own drawing: as many draw_text calls as lines, the PDF as with replays off."""
    from matplotlib.backends.backend_pdf import Op, RendererPdf

    real, calls = RendererPdf.draw_text, []

    def other(self, gc, x, y, s, prop, angle, ismath=False, mtext=None):
        calls.append(s)
        self.check_gc(gc, gc.get_rgb())
        self.file.output(Op.gsave, Op.grestore)  # an empty group first: not the placement replays expect
        return real(self, gc, x, y, s, prop, angle, ismath, mtext)

    replayed, plain, texts = _replayed_and_plain(monkeypatch, other)
    assert _pdf_of(replayed) == _pdf_of(plain)
    drawn = sum(1 for a in texts for it in a.items if it[2])
    assert len(calls) == 2 * drawn + 2 * len(plain)  # every line of both documents, and the page numbers
    replays = replayed[0].artists[0].replays
    assert not any(replays.tails.values()) and replays.own is False


@pytest.mark.skipif(shutil.which("pdftotext") is None, reason="pdftotext (poppler-utils) is not installed")
def test_pdftotext_reads_every_symbol_of_every_line(tmp_path):
    """Each line's text, Greek letters, ±, ², ≤ and the rest, comes back from the PDF as it was given,
    also where a line is a replay (the table's repeated rows)."""
    title, sections, subtitle = _symbol_document()
    path = tmp_path / "s.pdf"
    path.write_bytes(render_pdf(title, sections, subtitle))
    out = subprocess.run(["pdftotext", "-layout", str(path), "-"], capture_output=True, text=True,
                         check=True).stdout
    flat = _flat(out)
    for needle in (f"Report {SYMBOLS}", f"every symbol: {SYMBOLS}", f"warning: {SYMBOLS} again",
                   f"heading {SYMBOLS}", f"mono {SYMBOLS}", "Δp = 50 mbar", "0.149983 ± 0.000024"):
        assert needle in flat, needle
    assert out.count("χ²/ν ≤ 1.2") == 33 and out.count("Φ = 0.15 ± 0.01 (0)") == 31
    fonts = subprocess.run(["pdffonts", str(path)], capture_output=True, text=True, check=True).stdout
    assert "DejaVuSans" in fonts and "DejaVuSans-Bold" in fonts and "DejaVuSansMono" in fonts


def _flag_png(mode="RGB") -> bytes:
    """A 60 x 40 pixel image that shows its orientation: red above blue, a green block at the top left (as an
    RGB PNG, or with ``mode="RGBA"`` one with an opaque alpha channel, as matplotlib writes them)."""
    from PIL import Image

    px = np.zeros((40, 60, 3), np.uint8)
    px[:20] = (220, 30, 30)
    px[20:] = (30, 30, 220)
    px[:10, :10] = (30, 200, 30)
    buf = io.BytesIO()
    Image.fromarray(px).convert(mode).save(buf, format="png")
    return buf.getvalue(), px


def _flag_document(mode="RGB"):
    png, px = _flag_png(mode)
    s = Section("Image", anchor="image").add(Text("above the image")).add(Figure("flag", png, "the flag"))
    return ("Images", [s], ""), px


def _page_box(fig, dpi):
    """The page image's rectangle in pixels of a ``dpi`` rendering, rows from the top: (top, bottom, left, right)."""
    (im,) = [a for a in fig.artists if isinstance(a, PageImage)]
    x, y, w, h = im.box
    return round((A4[1] - y - h) * dpi), round((A4[1] - y) * dpi), round(x * dpi), round((x + w) * dpi)


def _check_flag(page, box, where):
    top, bottom, left, right = box
    h, w = bottom - top, right - left
    assert h > 100 and w > 100, where

    def at(fy, fx):  # the page's colour at a fraction of the image's height and width
        return tuple(int(c) for c in page[top + int(fy * h), left + int(fx * w)][:3])

    def near(c, ref):
        return max(abs(a - b) for a, b in zip(c, ref)) <= 12

    assert near(at(0.05, 0.05), (30, 200, 30)), (where, at(0.05, 0.05))  # green: top left
    assert near(at(0.3, 0.8), (220, 30, 30)) and near(at(0.05, 0.5), (220, 30, 30)), where  # red: top
    assert near(at(0.7, 0.2), (30, 30, 220)) and near(at(0.95, 0.95), (30, 30, 220)), where  # blue: bottom
    assert near(tuple(int(c) for c in page[max(top - 6, 0), left + w // 2][:3]), (255, 255, 255)), where
    assert near(tuple(int(c) for c in page[bottom + 6, left + w // 2][:3]), (255, 255, 255)), where


@pytest.mark.skipif(shutil.which("pdfimages") is None or shutil.which("pdftoppm") is None,
                    reason="pdfimages and pdftoppm (poppler-utils) are not installed")
@pytest.mark.parametrize("mode", ["RGB", "RGBA"])
def test_a_figure_is_embedded_pixel_for_pixel_and_upright(tmp_path, mode):
    """The PDF holds the figure's own pixels, rows from the top (pdfimages gives them back unchanged; an RGB
    PNG's compressed rows are in the file as they are in the PNG) and poppler paints them over the rectangle
    the layout gave, the right way up: green top left, red above blue, margins white."""
    from PIL import Image

    doc, px = _flag_document(mode)
    path = tmp_path / "f.pdf"
    path.write_bytes(render_pdf(*doc))
    subprocess.run(["pdfimages", "-png", str(path), str(tmp_path / "img")], check=True)
    (embedded,) = sorted(tmp_path.glob("img-*.png"))
    assert np.array_equal(np.asarray(Image.open(embedded).convert("RGB")), px)
    png = doc[1][0].parts[1].png
    idat = b"".join(data for kind, data in build._png_chunks(png) if kind == b"IDAT")
    assert (idat in path.read_bytes()) == (mode == "RGB")  # the RGBA PNG's pixels are decoded, then compressed
    subprocess.run(["pdftoppm", "-r", "72", "-png", "-singlefile", str(path), str(tmp_path / "page")], check=True)
    page = np.asarray(Image.open(tmp_path / "page.png").convert("RGB"))
    _check_flag(page, _page_box(layout_pdf(*doc)[0], 72), "pdf")


def test_the_pdf_is_the_same_whether_its_figures_are_decoded_in_a_child_or_here(monkeypatch):
    """RGBA figures are decoded and compressed in a forked child while the pages are drawn: the same bytes
    where no child can be forked (they are then made here), and where the child fails."""
    from beadflow import forked

    doc, _ = _flag_document("RGBA")
    made = render_pdf(*doc)
    monkeypatch.setattr(forked, "can_fork", lambda: False)
    assert render_pdf(*doc) == made
    monkeypatch.undo()
    monkeypatch.setattr(build, "_image_streams", lambda pngs, level: 1 / 0 if forked.os.getpid() != parent
                        else [build._image_stream(p, level) for p in pngs])
    parent = forked.os.getpid()
    assert render_pdf(*doc) == made


@pytest.mark.skipif(shutil.which("pdftoppm") is None, reason="pdftoppm (poppler-utils) is not installed")
def test_a_plain_pdf_of_the_pages_shows_the_figure_as_the_report_pdf_does(tmp_path):
    """The pages saved by matplotlib's own PdfPages (no report file: the figure as matplotlib embeds pixels)
    look as in the report's PDF."""
    from PIL import Image

    doc, _ = _flag_document()
    for name, pdf in (("own", render_pdf(*doc)), ("plain", _pdf_of(layout_pdf(*doc)))):
        (tmp_path / f"{name}.pdf").write_bytes(pdf)
        subprocess.run(["pdftoppm", "-r", "72", "-png", "-singlefile", str(tmp_path / f"{name}.pdf"),
                        str(tmp_path / name)], check=True)
        page = np.asarray(Image.open(tmp_path / f"{name}.png").convert("RGB"))
        _check_flag(page, _page_box(layout_pdf(*doc)[0], 72), name)


def test_a_page_drawn_by_agg_shows_the_figure_upright_where_the_pdf_does():
    """A renderer that does not scale images (Agg) gets the figure resampled, in the same place and way up."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    doc, _ = _flag_document()
    fig = layout_pdf(*doc)[0]
    fig.set_dpi(50)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    _check_flag(np.asarray(canvas.buffer_rgba()), _page_box(fig, 50), "agg")
