"""The report stage reports its progress section by section (the pipeline's live bar)."""
from types import SimpleNamespace

import beadflow.report.assemble as assemble_module


def test_assemble_ticks_after_each_section_and_the_files(monkeypatch, tmp_path):
    campaign = SimpleNamespace(provenance={"versions": {"beadflow": "x"}, "when": "now"}, data={})
    monkeypatch.setattr(assemble_module, "read_campaign", lambda *a: campaign)
    written = {}
    monkeypatch.setattr(assemble_module, "write_report",
                        lambda out, title, sections, data, **kw: written.update(sections=sections) or {"html": out})
    pl = SimpleNamespace(settings={"report": {"title": "t", "pdf": False}, "campaign": {"name": "c"}})
    seen = []

    def fit_section(c):
        return "fit"

    def empty_section(c):
        return None

    paths = assemble_module.assemble(pl, {}, tmp_path, [], tmp_path, sections=[fit_section, empty_section],
                                     progress=lambda done, total, what=None: seen.append((done, total, what)))
    assert seen == [(1, 3, "fit"), (2, 3, "empty"), (3, 3, "HTML, JSON and PDF written")]
    assert written["sections"] == ["fit"] and paths == {"html": tmp_path}
