"""A small prepared campaign, run once per test session, whose runs carry hostile names and text.

The sleeve run's folder is renamed ``<b>sleeve & ü x`` (a folder name cannot hold ``/``), its run.toml
``[run] id`` and ``notes`` and the report title carry ``<script>alert(1)</script> & ü x``; the stage
settings are made small (band samples, grid points, map resolution) so the whole pipeline runs in a
minute or two.
"""
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HOSTILE = "<script>alert(1)</script> & ü x"
SLEEVE = "<b>sleeve & ü x"


def prepare_campaign(where: Path) -> Path:
    """Copy the example's raw data and pipeline.toml into ``where`` (hostile names, small settings)."""
    raw = where / "data" / "raw" / "example"
    shutil.copytree(ROOT / "data" / "raw" / "example", raw, ignore=shutil.ignore_patterns("*.scene.toml"))
    (raw / "silicone-sleeve").rename(raw / SLEEVE)
    toml = raw / SLEEVE / "run.toml"
    text = toml.read_text(encoding="utf-8")
    text = text.replace('id = "silicone-sleeve"', f'id = "{HOSTILE}"')
    text = text.replace('notes = "', f'notes = "{HOSTILE} | ')
    toml.write_text(text, encoding="utf-8")
    text = (ROOT / "pipeline.toml").read_text(encoding="utf-8")
    for old, new in (('flexible = ["silicone-sleeve"]', f'flexible = ["{SLEEVE}"]'),
                     ("band_samples = 200", "band_samples = 40"), ("grid_points = 120", "grid_points = 40"),
                     ("map_resolution = 60", "map_resolution = 12"),
                     ('title = "', f'title = "{HOSTILE}: ')):
        assert old in text, old
        text = text.replace(old, new)
    (where / "pipeline.toml").write_text(text, encoding="utf-8")
    return where / "pipeline.toml"


@pytest.fixture(scope="session")
def campaign(tmp_path_factory):
    """``(pipeline.toml path, report folder)`` of the prepared campaign after ``beadflow.pipeline.run``."""
    from beadflow.pipeline import run

    path = prepare_campaign(tmp_path_factory.mktemp("report-campaign"))
    run(path, say=lambda *a, **k: None)
    return path, path.parent / "reports" / "example"
