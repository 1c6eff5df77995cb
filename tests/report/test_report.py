"""The whole report of a prepared campaign (tests/report/conftest.py), read as a lab would read it."""
import base64
import copy
import html.parser
import io
import json
import os
import re
import shutil
import subprocess

import numpy as np
import pandas as pd
import pint
import pytest

from beadflow.model.result import STRAIN_LIMIT
from beadflow.report import assemble as asm
from beadflow.report.figures import draw_fit, draw_prediction, strain_limit_pressure
from beadflow.report.format import DisplayUnits
from tests.report.conftest import HOSTILE, SLEEVE

pytestmark = pytest.mark.slow
ureg = pint.UnitRegistry()


class _Doc(html.parser.HTMLParser):
    """Tables (header, rows) with the heading before each, tags, external references, visible text."""

    def __init__(self):
        super().__init__()
        self.tables, self.tags, self.external, self.text = [], [], [], []
        self._row = self._cell = None
        self._heading = ""
        self._in_h = False

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for key, v in attrs:
            if key in ("src", "href", "srcset", "data", "action") and not (v or "").startswith(("data:", "#")):
                self.external.append(v)
            if key.startswith("on"):
                self.external.append(key)
        if tag == "table":
            self.tables.append({"heading": self._heading, "rows": []})
        elif tag == "tr":
            self._row = []
        elif tag in ("td", "th"):
            self._cell = []
        elif tag in ("h2", "h3"):
            self._in_h, self._heading = True, ""

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self._row.append("".join(self._cell))
            self._cell = None
        elif tag == "tr":
            self.tables[-1]["rows"].append(self._row)
        elif tag in ("h2", "h3"):
            self._in_h = False

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)
        if self._in_h:
            self._heading += data


@pytest.fixture(scope="module")
def doc(campaign):
    _, out = campaign
    d = _Doc()
    d.feed((out / "report.html").read_text(encoding="utf-8"))
    return d


def _table(doc, first_header, heading=None):
    for t in doc.tables:
        if t["rows"][0][0] == first_header and (heading is None or heading in t["heading"]):
            return pd.DataFrame(t["rows"][1:], columns=t["rows"][0])
    raise AssertionError(f"no table starting with {first_header!r} under {heading!r}")


def _pm(cell):
    """``"v ± e"`` or ``"(v ± e)e+05"`` -> (value, error, decimals of the value's last digit)."""
    m = re.fullmatch(r"\(?(-?[\d.]+) ± ([\d.]+)\)?(?:e([+-]\d+))?", cell)
    v, e, k = m.group(1), m.group(2), int(m.group(3) or 0)
    place = -len(v.split(".")[1]) if "." in v else len(e) - len(e.rstrip("0"))  # of the last kept digit
    return float(v) * 10.0 ** k, float(e) * 10.0 ** k, -(place + k)


def test_run_file_text_is_escaped_never_markup(campaign, doc):
    _, out = campaign
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "<script" not in page and "<b>" not in page
    assert "script" not in doc.tags and "b" not in doc.tags
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; ü x" in page and "&lt;b&gt;sleeve &amp; ü x" in page
    text = "".join(doc.text)
    assert text.count(HOSTILE) >= 3 and text.count(SLEEVE) >= 5  # title, run id, notes; the run's folder name
    assert doc.external == []  # and nothing is loaded from outside the file


def test_the_report_speaks_plain_words_in_one_unit_system(doc):
    # all but the two files shown as they are (lmfit's fit report, pipeline.toml)
    text = " ".join(t for t in doc.text if "[[Fit Statistics]]" not in t and "[campaign]" not in t)
    for machine in ("contcondnond", "eq.", "\\eqref", "_Pa", "m3_per_s", "m^3/s)", "wall_compliance\"", "{\""):
        assert machine not in text, machine
    headers = [h for t in doc.tables for h in t["rows"][0]]
    assert not [h for h in headers if re.search(r"_(Pa|s|m3)|q_|p_", h)]
    headers += [r[0] for t in doc.tables for r in t["rows"]]  # and the row names (the fit's quantities)
    units = {u for h in headers for u in re.findall(r"\((mL/min|mbar|kPa|Pa|m\^3/s|uL/h)\b", h)}
    assert units == {"mL/min", "mbar", "kPa"}


def test_tables_are_converted_with_the_right_factors(campaign, doc):
    path, _ = campaign
    steps = pd.read_csv(path.parent / "data/processed/example/ingest/rigid-syringe/steps.csv")
    t = _table(doc, "step", "rigid-syringe (rigid)")
    assert len(t) == len(steps)
    for cell, q, p in zip(t["flow (mL/min, ± s.e.)"], steps["q_m3_per_s"], steps["p_inlet_Pa"]):
        v, _e, dec = _pm(cell)
        assert abs(v - ureg.Quantity(q, "m^3/s").to("mL/min").magnitude) <= 0.5 * 10.0 ** -dec * (1 + 1e-9)
    for cell, p in zip(t["inlet pressure (mbar, ± s.d.)"], steps["p_inlet_Pa"]):
        v, _, dec = _pm(cell)
        assert abs(v - ureg.Quantity(p, "Pa").to("mbar").magnitude) <= 0.5 * 10.0 ** -dec * (1 + 1e-9)


def test_fit_values_are_rounded_to_their_uncertainty(campaign, doc):
    path, out = campaign
    fit = json.loads((path.parent / "data/processed/example/fit/fit.json").read_text())
    t = _table(doc, "quantity", "Summary").set_index("quantity")
    for row, value, err, scale in (("porosity Phi", fit["Phi"], fit["Phi_stderr"], 1.0),
                                   ("skeleton modulus E_s (kPa)", fit["E_s_Pa"], fit["E_s_Pa_stderr"], 1e-3)):
        v, e, dec = _pm(t.loc[row, "value"])
        assert abs(v - value * scale) <= 0.5 * 10.0 ** -dec * (1 + 1e-9)
        assert 0.5 * err * scale <= e <= 1.2 * err * scale
        assert 1 <= len(f"{e:.{dec}f}".replace(".", "").lstrip("0")) <= 2
    rms = _table(doc, "run", "Summary").set_index("run").loc[SLEEVE, "rms relative residual"]
    data = json.loads((out / "report.json").read_text())
    exact = data["predictions"][SLEEVE]["residuals"]["rms_rel_residual"]
    assert rms.endswith(" %") and float(rms[:-2]) == pytest.approx(100 * exact, rel=0.05)


def test_report_json_keeps_si_numbers_and_names_the_display_units(campaign):
    path, out = campaign
    data = json.loads((out / "report.json").read_text())
    proc = path.parent / "data/processed/example"
    fit = json.loads((proc / "fit/fit.json").read_text())
    assert data["units"] == {"flow": "mL/min", "pressure": "mbar", "modulus": "kPa"}
    assert data["fit"]["Phi"] == fit["Phi"] and data["fit"]["E_s_Pa"] == fit["E_s_Pa"]
    table = pd.read_csv(proc / "predict" / SLEEVE / "prediction.csv")
    got = pd.DataFrame(data["predictions"][SLEEVE]["table"])
    # report.json's tables keep 15 decimal places (pandas double_precision=15), as they did before
    np.testing.assert_allclose(got["q_pred_m3_per_s"], table["q_pred_m3_per_s"], rtol=0, atol=0.5e-15)


def test_effects_are_a_table_not_json(doc):
    t = _table(doc, "stage", "Effects")
    assert {"effect", "setting", "used", "change of the flow rate", "why"} <= set(t.columns)
    assert "bed weight (gravity)" in set(t["effect"]) and "gravity = auto" in set(t["setting"])
    models = [x for x in doc.tables if x["rows"][0][:3] == ["stage", "run", "wall model"]]
    assert len(models) == 1 and len(models[0]["rows"]) == 1 + 1 + 2  # fit, and the two predicted runs


def test_reproduce_block_names_the_project_when_there_is_no_git(campaign, doc):
    path, _ = campaign
    pre = [t for t in doc.text if "beadflow run" in t and "--force" in t]
    assert pre and "<this repository>" not in pre[0] and "git clone" not in pre[0]
    assert f"cd {path.parent}" in pre[0]


def test_prediction_plots_mark_the_small_strain_limit(campaign):
    path, _ = campaign
    proc = path.parent / "data/processed/example"
    u = DisplayUnits()
    for run in (SLEEVE, "rigid-syringe"):
        table = pd.read_csv(proc / "predict" / run / "prediction.csv")
        pj = json.loads((proc / "predict" / run / "prediction.json").read_text())
        fig = draw_prediction(run, table, pj, u)
        grid = table[table["point"] == "grid"].sort_values("p_inlet_Pa")
        above = grid["max_strain"].to_numpy() > STRAIN_LIMIT
        vertical = [ln.get_xdata()[0] for ax in fig.axes for ln in ax.get_lines()
                    if len(set(ln.get_xdata())) == 1 and ln.get_color() == "#7b2cbf"]
        if above.any():  # the sleeve: the line lies between the last grid point below and the first above
            k = int(np.argmax(above))
            p = grid["p_inlet_Pa"].to_numpy() / 100.0
            assert len(vertical) == 2 and all(p[k - 1] <= x <= p[k] for x in vertical)
            assert vertical[0] == pytest.approx(strain_limit_pressure(grid) / 100.0)
        else:
            assert vertical == []
            assert any("small strain holds" in t.get_text() for ax in fig.axes for t in ax.texts)


def test_fit_figure_has_the_residual_panel_its_caption_promises(campaign):
    path, _ = campaign
    proc = path.parent / "data/processed/example/fit"
    steps, curve = pd.read_csv(proc / "fit_steps.csv"), pd.read_csv(proc / "fit_curve.csv")
    fig = draw_fit(steps, curve, DisplayUnits())
    res = [ax for ax in fig.axes if ax.get_ylabel().startswith("residual")]
    assert len(res) == 2
    ys = np.concatenate([ln.get_ydata() for ln in res[0].get_lines() if ln.get_marker() == "o"])
    np.testing.assert_allclose(np.sort(ys), np.sort(steps["residual_sigma"].to_numpy()))


def _pdf_text(pdf: bytes) -> str:
    pypdf = pytest.importorskip("pypdf", reason="pypdf (a test dependency) reads the PDF's text in pure Python")
    return "\n".join(p.extract_text() for p in pypdf.PdfReader(io.BytesIO(pdf)).pages)


def test_pdf_carries_the_same_text_and_tables(campaign, doc):
    _, out = campaign
    text = " ".join(_pdf_text((out / "report.pdf").read_bytes()).split())
    title = next(t for t in doc.text if t.startswith(HOSTILE))
    assert " ".join(title.split()) in text
    phi = _table(doc, "quantity", "Summary").set_index("quantity").loc["porosity Phi", "value"]
    for needle in (phi, "porosity Phi", "Effects ledger", "bed weight (gravity)", "gravity = auto",
                   "Ingest quality control", "How to reproduce", "pipeline.toml as used", SLEEVE):
        assert needle in text, needle
    ingest = _table(doc, "step", "rigid-syringe (rigid)")
    assert all(cell in text for cell in ingest["flow (mL/min, ± s.e.)"])  # a whole table, cell by cell


@pytest.mark.skipif(shutil.which("pdftotext") is None, reason="pdftotext (poppler-utils) is not installed")
def test_pdftotext_sees_every_word_on_its_page(campaign):
    _, out = campaign
    boxes = subprocess.run(["pdftotext", "-bbox", str(out / "report.pdf"), "-"], capture_output=True, text=True,
                           check=True).stdout
    pages = [(float(w), float(h)) for w, h in re.findall(r'<page width="([\d.]+)" height="([\d.]+)"', boxes)]
    words = re.findall(r'<word xMin="([\d.-]+)" yMin="([\d.-]+)" xMax="([\d.-]+)" yMax="([\d.-]+)"', boxes)
    assert len(pages) >= 5 and len(words) > 1000
    W, H = pages[0]
    margin = 0.6 * 72 - 3
    for x0, y0, x1, y1 in (map(float, w) for w in words):
        assert margin <= x0 and x1 <= W - margin and 0 <= y0 and y1 <= H


def test_another_unit_system_reaches_every_table(campaign, tmp_path):
    path, out = campaign
    from beadflow.pipeline.config import load

    pl = load(path)
    pl.settings = copy.deepcopy(pl.settings)
    pl.settings["report"].update(flow_unit="uL/h", pressure_unit="kPa", modulus_unit="MPa", pdf=False)
    proc = path.parent / "data/processed/example"
    names = pl.settings["runs"]["rigid"] + pl.settings["runs"]["flexible"]
    asm.assemble(pl, {n: proc / "ingest" / n for n in names}, proc / "fit",
                 [proc / "predict" / n for n in pl.settings["runs"]["flexible"] + pl.settings["runs"]["rigid"]],
                 tmp_path, sections=[asm.summary_section, asm.prediction_section, asm.ingest_section])
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    d = _Doc()
    d.feed(page)
    headers = [h for t in d.tables for h in t["rows"][0]] + [r[0] for t in d.tables for r in t["rows"]]
    assert "mL/min" not in page and "mbar" not in page  # no figure or table left in the default units
    assert {u for h in headers for u in re.findall(r"\((uL/h|kPa|MPa|mL/min|mbar)\b", h)} == {"uL/h", "kPa", "MPa"}
    steps = pd.read_csv(proc / "ingest/rigid-syringe/steps.csv")
    t = _table(d, "step", "rigid-syringe (rigid)")
    for cell, q in zip(t["flow (uL/h, ± s.e.)"], steps["q_m3_per_s"]):
        v, _, dec = _pm(cell)
        assert abs(v - ureg.Quantity(q, "m^3/s").to("uL/h").magnitude) <= 0.5 * 10.0 ** -dec * (1 + 1e-9)
    data = json.loads((tmp_path / "report.json").read_text())
    before = json.loads((out / "report.json").read_text())
    assert data["units"] == {"flow": "uL/h", "pressure": "kPa", "modulus": "MPa"}
    assert data["fit"] == before["fit"] and data["predictions"] == before["predictions"]  # SI numbers unchanged


def test_the_rigid_runs_hold_check_is_the_fits_not_run_again(campaign):
    """The fit stage checked the rigid run's holds on the model the report runs for it (rigid wall, gravity,
    the fitted values): the report takes that check and its outflow from the fit folder, which equal a check
    run afresh with the fit's settings; the sleeve, modelled on a wall the fit did not run, is left to the
    report's own check."""
    from beadflow.fit.holdcheck import hold_check
    from beadflow.lab.ingest import load_steps
    from beadflow.pipeline.config import load

    path, out = campaign
    pl = load(path)
    ingest = {d.name: pl.processed / "ingest" / d.name for d in pl.rigid_runs + pl.flexible_runs}
    predicted = [pl.processed / "predict" / d.name for d in pl.flexible_runs + pl.rigid_runs]
    c = asm.read_campaign(pl, ingest, pl.processed / "fit", predicted)
    assert set(c._holds) == {"rigid-syringe"}
    table, (t, q), model = c._holds["rigid-syringe"]
    assert model == {"wall": "rigid", "gravity": True}
    made = c.fit["holds"]["models"]["rigid-syringe"]
    scene, steps = load_steps(ingest["rigid-syringe"])
    fresh, (t2, q2) = hold_check(scene, steps, c.fit["E_s_Pa"], c.fit["Phi"], wall="rigid", gravity=True,
                                 cells=made["cells"], rtol=made["rtol"], flow_samples=40)
    pd.testing.assert_frame_equal(table, fresh, rtol=1e-10)
    assert np.array_equal(t, t2) and q == pytest.approx(q2, rel=1e-10)
    shown = json.loads((out / "report.json").read_text())["transient"]["runs"]["rigid-syringe"]
    assert [r["settling_01pct_s"] for r in shown] == pytest.approx(list(fresh["settling_01pct_s"]), rel=1e-10)


def _report_images(out) -> dict:
    page = (out / "report.html").read_text(encoding="utf-8")
    return {html.unescape(k): base64.b64decode(v) for k, v in
            re.findall(r"<figure data-key='([^']+)'><img alt='[^']*' src='data:image/png;base64,([^']+)'>", page)}


def test_the_report_shows_a_stage_figure_only_where_it_is_the_same_drawing(campaign, tmp_path):
    """The fit and prediction figures are the stages' own PNGs (same drawing code, units and run); a file
    drawn otherwise (another tag, other units, no file) is drawn again by the report."""
    from beadflow import plotting
    from beadflow.report import figures as rf

    path, out = campaign
    proc = path.parent / "data/processed/example"
    shown = _report_images(out)
    assert shown["fit"] == (proc / "fit" / "fit.png").read_bytes()
    assert shown["prediction-rigid-syringe"] == (proc / "predict" / "rigid-syringe" / "prediction.png").read_bytes()
    # the predict stage titles the sleeve's figure with its run id, the report with its folder: drawn again
    assert plotting.png_tag((proc / "predict" / SLEEVE / "prediction.png").read_bytes()).startswith(f"prediction of {HOSTILE};")
    assert plotting.png_tag(shown[f"prediction-{SLEEVE}"]) is None
    steps, curve = pd.read_csv(proc / "fit" / "fit_steps.csv"), pd.read_csv(proc / "fit" / "fit_curve.csv")
    other = tmp_path / "fit.png"
    plotting.save_figure(draw_fit(steps, curve), other, dpi=50, tag="fit; pressure in mbar; flow in mL/min; drawn by x")
    os.mkfifo(tmp_path / "fifo.png")  # not waited on: drawn
    for drawn, units in ((other, DisplayUnits()), (proc / "fit" / "fit.png", DisplayUnits(flow_unit="uL/h")),
                         (tmp_path / "none.png", DisplayUnits()), (tmp_path / "fifo.png", DisplayUnits())):
        fig = rf.fit_figure(steps, curve, units, drawn=drawn)
        assert fig.png.startswith(b"\x89PNG") and plotting.png_tag(fig.png) is None  # drawn here, untagged
    pj = json.loads((proc / "predict" / "rigid-syringe" / "prediction.json").read_text())
    table = pd.read_csv(proc / "predict" / "rigid-syringe" / "prediction.csv")
    elsewhere = rf.prediction_figure("another-run", table, pj, DisplayUnits(),
                                     drawn=proc / "predict" / "rigid-syringe" / "prediction.png")
    assert plotting.png_tag(elsewhere.png) is None  # the syringe's file is not another run's figure


def _without_volatile(x):
    volatile = {"created_utc", "elapsed_s", "git", "seconds", "when"}
    if isinstance(x, dict):
        return {k: _without_volatile(v) for k, v in x.items() if k not in volatile}
    if isinstance(x, list):
        return [_without_volatile(v) for v in x]
    return x


def test_the_report_is_the_same_built_on_one_core_or_two(campaign, tmp_path, monkeypatch):
    """assemble hands the later builders (asm.LATER) to a forked child while it builds the others: the report's
    numbers, key order and text are those of the same report built in one process, in order."""
    from beadflow import forked
    from beadflow.pipeline.config import load

    path, _ = campaign
    pl = load(path)
    pl.settings = copy.deepcopy(pl.settings)
    pl.settings["report"]["pdf"] = False
    proc = path.parent / "data/processed/example"
    names = pl.settings["runs"]["rigid"] + pl.settings["runs"]["flexible"]
    args = ({n: proc / "ingest" / n for n in names}, proc / "fit",
            [proc / "predict" / n for n in pl.settings["runs"]["flexible"] + pl.settings["runs"]["rigid"]])
    children = []
    real_start = forked.start

    def start(fn, *a):
        if fn is asm._build:
            children.append(forked.can_fork())
        return real_start(fn, *a)

    monkeypatch.setattr(forked, "can_fork", lambda: True)  # whatever threads pytest runs
    monkeypatch.setattr(forked, "start", start)
    asm.assemble(pl, *args, tmp_path / "two")
    groups = asm.LATER
    monkeypatch.setattr(asm, "LATER", ())
    asm.assemble(pl, *args, tmp_path / "one")
    assert children == [True] * len(groups)  # the first build forked its children, the second none
    two, one = (json.loads((tmp_path / d / "report.json").read_text(), object_pairs_hook=list) for d in ("two", "one"))
    assert [k for k, _ in two] == [k for k, _ in one]
    two, one = (json.loads((tmp_path / d / "report.json").read_text()) for d in ("two", "one"))
    assert {"regime_map", "transient", "solver"} <= set(two)
    assert _without_volatile(two) == _without_volatile(one)
    def strip(page):  # the solver's and the run's times, the time of the report
        return re.sub(r"\d{4}-\d\d-\d\dT[\d:]+(\+\d\d:\d\d)?|\d+(\.\d+)? (ms|s)\b", "", page)

    assert strip((tmp_path / "two/report.html").read_text()) == strip((tmp_path / "one/report.html").read_text())
