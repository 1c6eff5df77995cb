"""The report as a reader sees it: the HTML rendered by headless Chromium, the PDF read back with poppler,
and the figures' own tick labels, checked for the defects issue 20 found.

The defects looked for (each test names the one it checks):

- a negative tick label printed without its minus sign (``1, 0, 1`` on the residual axes);
- a section or figure title clipped or cut (every title appears whole on the page);
- text outside the page or over its edge (PDF words outside the page box or its margins; in Chromium's
  print of the HTML, words past the page's right edge, i.e. a table wider than the page);
- a ``no`` in red where no is not bad news (``uncommitted changes``), raw SI or exponent numbers in the
  text (``-1.8e-07``), ``[unit]`` beside ``(unit)``.

Chromium (``chromium``) and poppler (``pdftotext``) are system packages (``apt-get install chromium
poppler-utils``; ``.ci/run`` installs them); a test that needs one says so when it is missing.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from beadflow.report import assemble as asm

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
PDFTOTEXT = shutil.which("pdftotext")
needs_poppler = pytest.mark.skipif(PDFTOTEXT is None, reason="poppler's pdftotext is not installed "
                                   "(apt-get install poppler-utils)")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium is not installed (apt-get install chromium)")


def _words(pdf) -> list[dict]:
    """Every word of a PDF with its page size and box (points), from ``pdftotext -bbox``."""
    out = subprocess.run([PDFTOTEXT, "-bbox", str(pdf), "-"], capture_output=True, text=True, check=True).stdout
    out = re.sub(r"<!DOCTYPE[^>]*>", "", out).replace('xmlns="http://www.w3.org/1999/xhtml"', "")
    words = []
    for k, page in enumerate(ET.fromstring(out).iter("page"), 1):
        w, h = float(page.get("width")), float(page.get("height"))
        for word in page.iter("word"):
            words.append({"page": k, "W": w, "H": h, "text": word.text or "",
                          **{key: float(word.get(key)) for key in ("xMin", "yMin", "xMax", "yMax")}})
    return words


def _text(pdf) -> str:
    """The PDF's text in reading order, whitespace collapsed (plain ``pdftotext``: ligatures such as the
    ``ff`` of "Effects" come back as letters, which ``-bbox`` splits into words of their own)."""
    out = subprocess.run([PDFTOTEXT, str(pdf), "-"], capture_output=True, text=True, check=True).stdout
    return " ".join(out.split())


def _section_titles(campaign) -> list[str]:
    html = (campaign[1] / "report.html").read_text(encoding="utf-8")
    import html as h

    return [h.unescape(t) for t in re.findall(r"<h2 id='[^']*'>(.*?)</h2>", html)]


@pytest.fixture(scope="module")
def html_print(campaign, tmp_path_factory):
    """Chromium's print of report.html to PDF (A4), as a reader's browser lays it out."""
    if CHROMIUM is None:
        pytest.skip("headless Chromium is not installed (apt-get install chromium)")
    out = tmp_path_factory.mktemp("chromium") / "report-html.pdf"
    run = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-pdf-header-footer",
                          f"--print-to-pdf={out}", (campaign[1] / "report.html").as_uri()], capture_output=True,
                         text=True, timeout=300)
    assert out.exists(), run.stderr[-2000:]
    return out


# ------------------------------------------------------------------------------------------ the PDF
@needs_poppler
def test_no_pdf_text_lies_outside_the_page_or_its_margins(campaign):
    words = _words(campaign[1] / "report.pdf")
    assert len(words) > 1000
    from beadflow.report.build import MARGIN

    m = 72 * MARGIN - 2.0  # points; a word may touch the margin, not cross it
    outside = [w for w in words if w["xMin"] < m or w["xMax"] > w["W"] - m or w["yMin"] < 0.3 * m or w["yMax"] > w["H"]]
    assert not outside, [(w["page"], w["text"], round(w["xMin"]), round(w["xMax"])) for w in outside[:10]]


@needs_poppler
def test_every_section_title_is_whole_in_the_pdf(campaign):
    text = _text(campaign[1] / "report.pdf")
    titles = _section_titles(campaign)
    # every section but the law comparison, which is there only when the fit stage fitted a power law (the
    # example's fits the paper's closure)
    assert asm.laws_section in asm.SECTIONS and not any(t.startswith("Which law?") for t in titles)
    assert len(titles) == len(asm.SECTIONS) - 1
    for k, title in enumerate(titles, 1):
        assert f"{k}. {title}" in text, title  # in the contents and as a heading, not cut


@needs_poppler
def test_the_pdf_has_no_mixed_brackets_and_no_si_fit_report(campaign):
    text = _text(campaign[1] / "report.pdf")
    body = text.split("pipeline.toml as used")[0]  # the file as used is shown as it is
    assert not re.search(r"\[(s|mbar|kPa|mL/min)\]", body)
    assert "[[Fit Statistics]]" not in body  # lmfit's SI report is in the HTML only
    assert "lmfit's own report, in SI units, is in the HTML report" in body


def test_biases_are_percentages_not_raw_floats(campaign):
    html = (campaign[1] / "report.html").read_text(encoding="utf-8")
    tables = re.findall(r"<table>.*?</table>", html, re.S)
    held = [t for t in tables if "window-mean bias" in t]
    assert held
    for t in held:
        head = re.findall(r"<th[^>]*>(.*?)</th>", t)
        k = head.index("window-mean bias")
        for row in re.findall(r"<tr>(.*?)</tr>", t)[1:]:
            cell = re.findall(r"<td[^>]*>(.*?)</td>", row)[k]
            assert re.fullmatch(r"below 0\.001 %|[+-]?\d+(\.\d+)? %", cell), cell


# ------------------------------------------------------------------------------------------ the HTML
@needs_poppler
def test_chromium_lays_the_html_out_within_the_page(html_print, campaign):
    words = _words(html_print)
    assert len(words) > 1000
    over = [w for w in words if w["xMax"] > w["W"] + 0.5 or w["xMin"] < -0.5]
    assert not over, [(w["page"], w["text"]) for w in over[:10]]
    text = _text(html_print)
    for title in _section_titles(campaign):
        assert title in text, title


def test_no_is_red_only_where_it_is_bad_news(campaign):
    html = (campaign[1] / "report.html").read_text(encoding="utf-8")
    assert "uncommitted changes</td><td class=\"l\"><span" not in html
    row = re.search(r"uncommitted changes</td><td[^>]*>(.*?)</td>", html).group(1)
    assert "flag" not in row and row in ("none", "n/a") or row.startswith("yes: ")
    # the ingest table's steady column is still marked
    assert '<span class="ok">yes</span>' in html


# ------------------------------------------------------------------------------------------ the figures
def _agg(fig):
    """The figure on an Agg canvas (a free-standing figure has none), drawn: tick labels are set."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    return fig


def _tick_texts(ax, axis="y"):
    ticks = ax.yaxis.get_major_ticks() if axis == "y" else ax.xaxis.get_major_ticks()
    lo, hi = ax.get_ylim() if axis == "y" else ax.get_xlim()
    return [(t.get_loc(), t.label1.get_text()) for t in ticks if lo <= t.get_loc() <= hi and t.label1.get_visible()]


def _check_signs(pairs):
    for loc, text in pairs:
        if loc < 0 and text:
            assert text.startswith(("\u2212", "-")), (loc, text)


def test_residual_axes_keep_their_minus_signs(campaign):
    import pandas as pd

    from beadflow.report.figures import draw_fit, draw_prediction
    from beadflow.report.format import DisplayUnits

    path, _ = campaign
    proc = path.parent / "data" / "processed" / "example"
    steps, curve = pd.read_csv(proc / "fit" / "fit_steps.csv"), pd.read_csv(proc / "fit" / "fit_curve.csv")
    fig = _agg(draw_fit(steps, curve, DisplayUnits()))
    residual_axes = [ax for ax in fig.axes if "residual" in ax.get_ylabel()]
    assert len(residual_axes) == 2
    for ax in residual_axes:
        pairs = _tick_texts(ax)
        assert any(loc < 0 for loc, _ in pairs)
        _check_signs(pairs)
    import json

    d = proc / "predict" / "rigid-syringe"
    fig = _agg(draw_prediction("rigid-syringe", pd.read_csv(d / "prediction.csv"),
                               json.loads((d / "prediction.json").read_text()), DisplayUnits()))
    res = [ax for ax in fig.axes if "residual" in ax.get_ylabel()]
    assert len(res) == 2
    for ax in res:
        _check_signs(_tick_texts(ax))


def test_figure_titles_are_not_clipped(campaign):
    """Every axes title lies inside its figure (a long run name must not run off the edge)."""
    import pandas as pd

    from beadflow.report.figures import draw_fit
    from beadflow.report.format import DisplayUnits

    path, _ = campaign
    proc = path.parent / "data" / "processed" / "example"
    fig = _agg(draw_fit(pd.read_csv(proc / "fit" / "fit_steps.csv"), pd.read_csv(proc / "fit" / "fit_curve.csv"),
                        DisplayUnits()))
    r = fig.canvas.get_renderer()
    box = fig.bbox
    for ax in fig.axes:
        t = ax.title.get_window_extent(r)
        if ax.title.get_text():
            assert box.x0 - 1 <= t.x0 and t.x1 <= box.x1 + 1 and t.y1 <= box.y1 + 1, ax.title.get_text()
    assert np.isfinite(box.width)


# ------------------------------------------------------------------------------------------ the README's picture
def test_the_readme_screenshot_is_of_todays_report(campaign):
    """docs/report-screenshot.png is regenerated by tools/report_screenshot.py, which records the sections it
    shows: they must be today's (a new or renamed section makes the picture stale)."""
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    sidecar = json.loads((root / "docs" / "report-screenshot.json").read_text())
    assert sidecar["sections"] == _section_titles(campaign), "run tools/report_screenshot.py"
    png = (root / "docs" / "report-screenshot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    assert (w, h) == tuple(sidecar["window_px"])
    assert "report-screenshot.png" in (root / "README.md").read_text()
