"""pipeline.toml: validated, with messages that name the key and list what is allowed."""
import shutil
from pathlib import Path

import pytest

from beadflow import pipeline as pipe
from beadflow.errors import InputError

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def campaign(tmp_path):
    shutil.copytree(ROOT / "data" / "raw" / "example", tmp_path / "raw")
    text = (ROOT / "pipeline.toml").read_text().replace('raw = "data/raw/example"', 'raw = "raw"')
    (tmp_path / "pipeline.toml").write_text(text)
    return tmp_path


def write(campaign, old, new):
    p = campaign / "pipeline.toml"
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new))
    return p


def test_the_bundled_pipeline_is_valid():
    pl = pipe.load(ROOT / "pipeline.toml")
    assert [r.name for r in pl.rigid_runs] == ["rigid-syringe"]
    assert pl.settings["solver"]["rtol"] == 1e-8 and pl.settings["effects"]["gravity"] == "auto"


@pytest.mark.parametrize("old,new,needle", [
    ("[fit]\n", "[fitt]\n", "unknown table [fitt]; allowed: campaign, runs, ingest, fit"),
    ("seed = 1", "sed = 1", "key 'fit.sed': unknown key; allowed in [fit]: all_steps, posterior, seed"),
    ("rtol = 1e-8", 'rtol = "tight"', "key 'solver.rtol': must be a number, got 'tight'"),
    ("hydrostatic = true", "hydrostatic = 1", "key 'ingest.hydrostatic': must be true or false"),
    ('gravity = "auto"', 'gravity = "sometimes"', "key 'effects.gravity': 'sometimes' is not allowed; allowed: auto, on, off"),
    ('rigid = ["rigid-syringe"]', "rigid = []", "key 'runs.rigid': needs at least one rigid run"),
    ('rigid = ["rigid-syringe"]', 'rigid = ["no-such-run"]', "key 'runs.rigid': no run folder with a run.toml"),
    ('rigid = ["rigid-syringe"]', '', "key 'runs.rigid': missing"),
    ("band_samples = 200", "band_samples = 1", "key 'predict.band_samples': must be at least 2"),
    ('settle = ""', 'settle = "10 parsecs"', "key 'ingest.settle'"),
    ('processed = "data/processed/example"', 'processed = "raw/out"', "under the raw data folder"),
    ("[campaign]", "[campaign\n", "malformed TOML"),
])
def test_bad_settings_are_refused_naming_the_key(campaign, old, new, needle):
    p = write(campaign, old, new)
    with pytest.raises(InputError) as exc:
        pipe.load(p)
    assert needle in str(exc.value)
    assert str(p.name) in str(exc.value)


def test_missing_file_and_folder(campaign):
    with pytest.raises(InputError, match="no such file"):
        pipe.load(campaign / "nope.toml")
    assert pipe.load(campaign).path == (campaign / "pipeline.toml").resolve()  # a folder means its pipeline.toml


def test_errors_name_the_line_of_the_key(campaign):
    p = write(campaign, 'gravity = "auto"', 'gravity = "sometimes"')
    line = next(i for i, t in enumerate(p.read_text().splitlines(), 1) if t.startswith("gravity"))
    with pytest.raises(InputError) as exc:
        pipe.load(p)
    assert f"pipeline.toml:{line}" in str(exc.value)
