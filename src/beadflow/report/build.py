"""The reproducibility report: one self-contained HTML file (figures embedded) and a PDF of the figures.

The report is assembled from the stage outputs of a pipeline run; everything in it that is a
number also goes into ``report.json``, so two runs can be compared without reading HTML. The only
entries that differ between identical reruns are listed in :data:`VOLATILE` (timestamps and timings).
"""
from __future__ import annotations

import base64
import html
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

from beadflow.fileio import write_bytes, write_json, write_text
from beadflow.lab.outputs import jsonable
from beadflow.provenance import VOLATILE_KEYS, strip_volatile

VOLATILE = VOLATILE_KEYS

CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;
color:#1d232a;line-height:1.45}
h1{font-size:1.7em;border-bottom:2px solid #2a6f97;padding-bottom:.2em}h2{color:#2a6f97;margin-top:2em}
h3{margin-top:1.4em}table{border-collapse:collapse;margin:.6em 0;font-size:.86em}
th,td{border:1px solid #cfd6dd;padding:.25em .55em;text-align:right}th{background:#eef3f7}
td.l,th.l{text-align:left}figure{margin:1em 0}figure img{max-width:100%;border:1px solid #e3e8ec}
figcaption{font-size:.88em;color:#51606d}pre{background:#f5f7f9;padding:.8em;overflow-x:auto;font-size:.8em}
.flag{color:#b23a48;font-weight:600}.ok{color:#2d6a4f;font-weight:600}.muted{color:#6b7a86;font-size:.9em}
nav ol{columns:2;font-size:.92em}code{background:#f1f3f5;padding:0 .2em}
"""


@dataclass
class Figure:
    """A figure for the report: PNG bytes and a caption."""

    key: str
    png: bytes
    caption: str


@dataclass
class Section:
    title: str
    parts: list = field(default_factory=list)  # html strings or Figure objects
    anchor: str = ""

    def add(self, part):
        self.parts.append(part)
        return self


def figure_from_matplotlib(fig, key, caption, dpi=110) -> Figure:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return Figure(key, buf.getvalue(), caption)


def figure_from_file(path, key, caption) -> Figure:
    return Figure(key, Path(path).read_bytes(), caption)


def esc(text) -> str:
    return html.escape(str(text))


def table_html(rows, columns=None, left=(), fmt=None) -> str:
    """A small HTML table from a list of dicts (or a DataFrame); ``left`` columns are left-aligned."""
    import pandas as pd

    df = rows if isinstance(rows, pd.DataFrame) else pd.DataFrame(list(rows))
    if columns is not None:
        df = df[list(columns)]
    fmt = fmt or {}
    head = "".join(f'<th class="{"l" if c in left else ""}">{esc(c)}</th>' for c in df.columns)
    body = []
    for _, r in df.iterrows():
        cells = []
        for c in df.columns:
            v = r[c]
            text = fmt[c](v) if c in fmt else _cell(v)
            cells.append(f'<td class="{"l" if c in left else ""}">{text}</td>')
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _cell(v) -> str:
    if isinstance(v, bool):
        return '<span class="ok">yes</span>' if v else '<span class="flag">no</span>'
    if isinstance(v, float):
        return esc(f"{v:.6g}")
    return esc(v)


def render_html(title: str, sections: list, subtitle: str = "") -> str:
    """A complete HTML document: inline CSS, images as data URIs, no external resources."""
    nav = "".join(f'<li><a href="#{s.anchor or _anchor(s.title)}">{esc(s.title)}</a></li>' for s in sections)
    out = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{esc(title)}</title>",
           f"<meta name='viewport' content='width=device-width,initial-scale=1'><style>{CSS}</style></head><body>",
           f"<h1>{esc(title)}</h1>"]
    if subtitle:
        out.append(f"<p class='muted'>{subtitle}</p>")
    out.append(f"<nav><ol>{nav}</ol></nav>")
    for s in sections:
        out.append(f"<h2 id='{s.anchor or _anchor(s.title)}'>{esc(s.title)}</h2>")
        for p in s.parts:
            if isinstance(p, Figure):
                b64 = base64.b64encode(p.png).decode("ascii")
                out.append(f"<figure data-key='{esc(p.key)}'><img alt='{esc(p.key)}' src='data:image/png;base64,{b64}'>"
                           f"<figcaption>{esc(p.caption)}</figcaption></figure>")
            else:
                out.append(p)
    out.append("</body></html>")
    return "\n".join(out)


def _anchor(title: str) -> str:
    return "".join(ch.lower() if ch.isalnum() else "-" for ch in title).strip("-")


def figures_of(sections) -> list:
    return [p for s in sections for p in s.parts if isinstance(p, Figure)]


def render_pdf(figures, title: str) -> bytes:
    """A PDF with a title page and one page per figure (the PNGs as rendered in the HTML)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    buf = io.BytesIO()
    with PdfPages(buf, metadata={"Title": title, "Creator": "beadflow", "CreationDate": None, "ModDate": None}) as pdf:
        fig = plt.figure(figsize=(8.27, 11.69))
        fig.text(0.5, 0.6, title, ha="center", fontsize=18)
        fig.text(0.5, 0.55, "figures of the beadflow reproducibility report", ha="center", fontsize=11)
        pdf.savefig(fig)
        plt.close(fig)
        for f in figures:
            img = mpimg.imread(io.BytesIO(f.png), format="png")
            h, w = img.shape[:2]
            fig = plt.figure(figsize=(8.27, 8.27 * h / w + 1.2))
            ax = fig.add_axes([0.03, 1.0 / (8.27 * h / w + 1.2), 0.94, 1 - 1.3 / (8.27 * h / w + 1.2)])
            ax.imshow(img)
            ax.axis("off")
            fig.text(0.03, 0.02, "\n".join(_wrap(f.caption, 110)), fontsize=8, va="bottom")
            pdf.savefig(fig)
            plt.close(fig)
    return buf.getvalue()


def _wrap(text, width):
    import textwrap

    return textwrap.wrap(text, width)[:6]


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
        write_bytes(paths["pdf"], render_pdf(figures_of(sections), title))
    return paths


def comparable(report_json_path) -> dict:
    """The machine-readable part of a report with the volatile keys removed (for rerun comparisons)."""
    return strip_volatile(json.loads(Path(report_json_path).read_text()))
