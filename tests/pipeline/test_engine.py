"""beadflow.pipeline.engine.execute: two stages of one kind run at once, with the outputs of one after the other."""
import json
import os
from pathlib import Path

import pytest

from beadflow import forked
from beadflow.errors import InputError
from beadflow.pipeline.cache import Lock, Stage
from beadflow.pipeline.engine import execute

needs_fork = pytest.mark.skipif(not forked.can_fork(), reason="no fork here, nothing runs beside")


def _body(name, text, pids: Path, fail=False):
    def body(tmp: Path, progress=None):
        with open(pids, "a") as f:  # a test's side channel, outside every stage's folder
            f.write(f"{name} {os.getpid()}\n")
        if fail:
            raise InputError(f"{name} cannot be read")
        (tmp / "out.txt").write_text(text.upper())
    return body


def _campaign(root: Path, fail=None):
    """Two ingests of raw files, and a fit that reads both of their outputs."""
    raw = root / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    pids = root / "pids.txt"
    stages = []
    for name in ("a", "b"):
        (raw / f"{name}.txt").write_text(f"run {name}")
        stages.append(Stage(f"ingest:{name}", "ingest", [raw / f"{name}.txt"], {}, root / "proc" / name,
                            _body(f"ingest:{name}", f"run {name}", pids, fail == name), warm=("json",)))
    stages.append(Stage("fit", "fit", [root / "proc" / "a", root / "proc" / "b"], {}, root / "proc" / "fit",
                        _body("fit", "fit", pids)))
    return stages, pids


def _run(root: Path, fail=None, **kw):
    stages, pids = _campaign(root, fail)
    said = []
    reports = execute(stages, Lock(root / "proc" / "lock.json"), root, say=said.append, **kw)
    return reports, said, pids


def _shown(folder: Path) -> list:
    """What a user sees in ``folder``: no staging folder is left (beadflow's hidden manifest aside)."""
    return sorted(p.name for p in folder.iterdir() if p.name != ".beadflow.json")


def _pid_of(pids: Path) -> dict:
    return dict(line.split() for line in pids.read_text().splitlines())


@needs_fork
def test_two_ingests_run_at_once_with_the_outputs_and_lock_of_one_after_the_other(tmp_path, monkeypatch):
    monkeypatch.setattr(forked, "can_fork", lambda: True)  # whatever threads pytest runs
    reports, said, pids = _run(tmp_path / "two")
    pid = _pid_of(pids)
    assert pid["ingest:a"] == pid["fit"] == str(os.getpid()) != pid["ingest:b"]
    assert "ingest:b: running (never run), beside ingest:a" in said
    assert [r.name for r in reports] == ["ingest:a", "ingest:b", "fit"] and all(r.ran for r in reports)

    monkeypatch.setattr(forked, "can_fork", lambda: False)
    _, said_one, pids_one = _run(tmp_path / "one")
    assert len(set(_pid_of(pids_one).values())) == 1
    assert not any("beside" in s for s in said_one)
    for name in ("a", "b", "fit"):
        assert (tmp_path / "two/proc" / name / "out.txt").read_text() == (tmp_path / "one/proc" / name / "out.txt").read_text()
    two, one = (json.loads((tmp_path / d / "proc/lock.json").read_text()) for d in ("two", "one"))
    assert {k: (v["key"], v["outputs"]) for k, v in two.items()} == {k: (v["key"], v["outputs"]) for k, v in one.items()}

    _, said_again, _ = _run(tmp_path / "two")
    assert said_again == [f"{n}: up to date, skipped" for n in ("ingest:a", "ingest:b", "fit")]


@needs_fork
def test_a_stage_failing_beside_another_fails_the_run_after_the_other_is_kept(tmp_path, monkeypatch):
    monkeypatch.setattr(forked, "can_fork", lambda: True)
    with pytest.raises(InputError, match="ingest:b cannot be read"):  # the child failed; rerun here, it says why
        _run(tmp_path, fail="b")
    assert (tmp_path / "proc/a/out.txt").read_text() == "RUN A"
    assert not (tmp_path / "proc/b").exists() and not (tmp_path / "proc/fit").exists()
    assert set(json.loads((tmp_path / "proc/lock.json").read_text())) == {"ingest:a"}
    assert _shown(tmp_path / "proc") == ["a", "lock.json"]


@needs_fork
def test_a_failing_first_stage_stops_the_one_beside_it_and_keeps_neither(tmp_path, monkeypatch):
    monkeypatch.setattr(forked, "can_fork", lambda: True)
    with pytest.raises(InputError, match="ingest:a cannot be read"):
        _run(tmp_path, fail="a")
    assert _shown(tmp_path / "proc") == []
