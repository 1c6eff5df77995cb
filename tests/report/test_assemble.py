"""Parts of the report's assembly that need no campaign: the reproduce block, the section list."""
import subprocess
from pathlib import Path
from types import SimpleNamespace

import pytest

from beadflow.report import assemble as asm


def _git(*args, cwd):
    subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                   env={"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@x", "GIT_COMMITTER_NAME": "t",
                        "GIT_COMMITTER_EMAIL": "t@x", "HOME": str(cwd), "PATH": "/usr/bin:/bin"})


@pytest.fixture
def project(tmp_path):
    (tmp_path / "lab").mkdir()
    (tmp_path / "lab" / "pipeline.toml").write_text("[campaign]\n")
    return tmp_path


def test_reproduce_clones_the_real_remote_without_credentials(project):
    _git("init", "-q", cwd=project)
    _git("add", ".", cwd=project)
    _git("commit", "-qm", "x", cwd=project)
    _git("remote", "add", "origin", "https://alice:s3cret@git.example.org/lab/beads.git", cwd=project)
    pl = SimpleNamespace(path=project / "lab" / "pipeline.toml", root=project / "lab")
    text = asm.reproduce_commands(pl, {"commit": "abc123"})
    first = text.splitlines()[0]
    assert first == "git clone https://git.example.org/lab/beads.git beadflow && cd beadflow && git checkout abc123"
    assert "s3cret" not in text and "<this repository>" not in text
    assert "beadflow run lab/pipeline.toml --force" in text  # the file's path inside the clone


def test_reproduce_without_a_remote_goes_to_the_project(project):
    _git("init", "-q", cwd=project)
    pl = SimpleNamespace(path=project / "lab" / "pipeline.toml", root=project / "lab")
    first = asm.reproduce_commands(pl, {"commit": "abc123"}).splitlines()[0]
    assert first.startswith(f"cd {Path(project).resolve()} && git checkout abc123")
    first = asm.reproduce_commands(pl, {}).splitlines()[0]
    assert first.startswith(f"cd {project / 'lab'}") and "not a git work tree" in first


def test_sections_are_a_list_of_named_builders():
    names = [b.__name__ for b in asm.SECTIONS]
    assert names[0] == "summary_section" and names[-1] == "reproduce_section"
    assert all(callable(b) and b.__doc__ for b in asm.SECTIONS)


def test_stage_warnings_are_put_in_the_display_units():
    from beadflow.report.format import DisplayUnits

    text = ("the model's strain exceeds the small-strain limit at 6 of the 18 measured pressures (from 1.841e+04 Pa): "
            "outside the model's validity; q = 1.7e-07 m^3/s, step 3, 0.2 strain")
    got = asm.in_units(text, DisplayUnits())
    assert got == ("the model's strain exceeds the small-strain limit at 6 of the 18 measured pressures (from 184.1 "
                   "mbar): outside the model's validity; q = 10.20 mL/min, step 3, 0.2 strain")
    assert asm.in_units(text, DisplayUnits(pressure_unit="kPa")).count("18.41 kPa") == 1


def test_every_effect_has_words_in_the_ledger():
    from beadflow.model.options import EFFECTS
    from beadflow.report.assemble import EFFECT_WORDS

    assert set(EFFECT_WORDS) == set(EFFECTS)
