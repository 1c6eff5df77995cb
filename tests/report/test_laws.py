"""The report's law comparison (report/laws.py) on a synthetic campaign made with n = 1.5, and on the paper's."""
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import chi2

from beadflow.fit import FitSettings, fit_rigid
from beadflow.report.format import DisplayUnits
from beadflow.report.laws import ALPHA, compare, laws_section, refit_paper_closure
from tests.fit.law_runs import N, synthetic

QUIET = dict(sigmas=())


@pytest.fixture(scope="module")
def stiffer(example, tmp_path_factory):
    """The example's rigid steps with flows of n = 1.5 (seeded noise), fitted with law power; saved."""
    out, _, _ = synthetic(example[0]["rigid"], tmp_path_factory.mktemp("laws") / "n15", seed=11)
    f = fit_rigid(out, FitSettings(law="power", **QUIET))
    return f, f.save(tmp_path_factory.mktemp("laws-fit") / "fit", figure=False)


def test_the_comparison_tells_a_stiffer_bed_from_the_paper_closure(stiffer):
    f, _ = stiffer
    paper = refit_paper_closure(f)
    assert paper.law == "mackenzie" and paper.n_steps == f.n_steps
    c = compare([paper, f])
    base, rich = c["rows"]
    # the numbers against their definitions, from lmfit's own chi-square
    assert base["chi_square"] == pytest.approx(paper.result.chisqr, rel=1e-12)
    assert rich["AIC"] == pytest.approx(f.result.chisqr + 2 * 3, rel=1e-12)
    assert base["BIC"] == pytest.approx(paper.result.chisqr + 2 * np.log(f.n_steps), rel=1e-12)
    assert c["delta_chi_square"] == pytest.approx(paper.result.chisqr - f.result.chisqr, rel=1e-12)
    assert c["p_value"] == pytest.approx(chi2.sf(c["delta_chi_square"], 1), rel=1e-9)
    assert c["distinguishable"] and c["p_value"] < ALPHA and c["delta_AIC"] < 0 and c["delta_BIC"] < 0
    assert "tell the laws apart" in c["verdict"] and "cannot" not in c["verdict"]
    n, err = rich["exponents"]["n"]
    assert abs(n - N) < 4 * err


def test_on_the_paper_closure_data_the_laws_cannot_be_told_apart(example):
    out = example[0]["rigid"]
    paper = fit_rigid(out, FitSettings(**QUIET))
    power = fit_rigid(out, FitSettings(law="power", **QUIET))
    c = compare([paper, power])
    # the example is made with n = 1; at this seed the test does not reject it (1 % of seeds would)
    assert not c["distinguishable"] and c["p_value"] >= ALPHA
    assert "cannot tell the laws apart" in c["verdict"]


def test_compare_needs_the_paper_closure_first_and_the_same_steps(stiffer, example):
    f, _ = stiffer
    with pytest.raises(ValueError, match="paper's closure first"):
        compare([f])
    other = fit_rigid(example[0]["rigid"], FitSettings(**QUIET, all_steps=True))
    if other.n_steps != f.n_steps:
        with pytest.raises(ValueError, match="different steps"):
            compare([other, f])


def test_the_report_section_shows_table_verdict_and_residuals(stiffer):
    f, folder = stiffer
    import json

    c = SimpleNamespace(fit=json.loads((folder / "fit.json").read_text()), fit_out=folder, units=DisplayUnits(), data={})
    sec = laws_section(c)
    texts = [p.text for p in sec.parts if hasattr(p, "text")]
    assert any("tell the laws apart" in t for t in texts)
    tables = [p for p in sec.parts if hasattr(p, "rows") and hasattr(p, "columns")]
    assert len(tables) == 1 and len(tables[0].rows) == 2
    assert tables[0].columns[:3] == ["law", "closure", "parameters"]
    figs = [p for p in sec.parts if hasattr(p, "png")]
    assert len(figs) == 1 and figs[0].png[:8] == b"\x89PNG\r\n\x1a\n"
    assert c.data["laws"]["distinguishable"] is True and len(c.data["laws"]["rows"]) == 2


def test_no_section_for_a_fit_of_the_paper_closure():
    assert laws_section(SimpleNamespace(fit={"law": "mackenzie"})) is None
    assert laws_section(SimpleNamespace(fit={})) is None
