"""pipeline.toml settings that would write over raw data or outside the project are refused, naming the key
(issue 10: `reports = "data/raw"`, `campaign.name = "../data"`, `raw` inside `processed`, `name = "../../../x"`,
`processed` outside the project, a missing campaign.name)."""
import shutil
from pathlib import Path

import pytest

from beadflow import pipeline as pipe
from beadflow.errors import InputError

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def project(tmp_path):
    """A project laid out like the repository: data/raw/example/<runs>, pipeline.toml at the top."""
    shutil.copytree(ROOT / "data" / "raw" / "example", tmp_path / "data" / "raw" / "example",
                    ignore=shutil.ignore_patterns("*.scene.toml", "*.md"))
    shutil.copy(ROOT / "pipeline.toml", tmp_path / "pipeline.toml")
    return tmp_path


def edit(project, *pairs):
    p = project / "pipeline.toml"
    text = p.read_text()
    for old, new in pairs:
        assert old in text, old
        text = text.replace(old, new)
    p.write_text(text)
    return p


def test_the_repository_layout_is_accepted(project):
    pl = pipe.load(project / "pipeline.toml")
    assert pl.reports == (project / "reports").resolve()


@pytest.mark.parametrize("pairs,key,needle", [
    ([('reports = "reports"', 'reports = "data/raw"')], "campaign.name", "under the raw data"),
    ([('reports = "reports"', 'reports = "data"'), ('name = "example"', 'name = "raw"')], "campaign.name",
     "raw data"),
    ([('name = "example"', 'name = "../data"')], "campaign.name", "plain folder name"),
    ([('name = "example"', 'name = "../../../x"')], "campaign.name", "plain folder name"),
    ([('name = "example"', 'name = ""')], "campaign.name", "plain folder name"),
    ([('raw = "data/raw/example"', 'raw = "data/pp/ingest"'), ('processed = "data/processed/example"', 'processed = "data/pp"')],
     "campaign.processed", "contains the raw data"),
    ([('processed = "data/processed/example"', 'processed = "../elsewhere"')], "campaign.processed", "outside the project"),
    ([('processed = "data/processed/example"', 'processed = "."')], "campaign.processed", "contains the raw data"),
    ([('reports = "reports"', 'reports = "/tmp"')], "campaign.reports", "outside the project"),
    ([('name = "example"\n', '')], "campaign.name", "missing"),
])
def test_outputs_over_raw_data_or_outside_the_project_are_refused(project, pairs, key, needle):
    if "data/pp" in str(pairs):
        shutil.move(project / "data" / "raw" / "example", project / "data" / "pp" / "ingest")
    before = sorted(p.relative_to(project) for p in project.rglob("*"))
    with pytest.raises(InputError, match=needle) as exc:
        pipe.load(edit(project, *pairs))
    assert exc.value.key == key
    assert sorted(p.relative_to(project) for p in project.rglob("*")) == before  # nothing was written
