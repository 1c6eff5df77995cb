import os
import stat

import pytest

from beadflow.fileio import atomic_dir, write_json, write_text


def test_atomic_outputs_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        p = write_text(tmp_path / "a.txt", "x")
        with atomic_dir(tmp_path / "d") as d:
            (d / "f").write_text("y")
    finally:
        os.umask(old)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "d").stat().st_mode) == 0o755


def test_an_interrupted_write_leaves_the_old_file(tmp_path):
    p = write_text(tmp_path / "a.txt", "old")
    with pytest.raises(ValueError):
        write_json(p, {"x": float("nan")})  # refused before anything is replaced
    assert p.read_text() == "old"
    assert [f.name for f in tmp_path.iterdir()] == ["a.txt"]


def test_atomic_dir_replaces_as_a_whole_or_not_at_all(tmp_path):
    target = tmp_path / "out"
    with atomic_dir(target) as d:
        (d / "one").write_text("1")
    with pytest.raises(RuntimeError):
        with atomic_dir(target) as d:
            (d / "two").write_text("2")
            raise RuntimeError("interrupted")
    assert sorted(f.name for f in target.iterdir()) == ["one"]
    assert sorted(f.name for f in tmp_path.iterdir()) == ["out"]
