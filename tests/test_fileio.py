import errno
import hashlib
import os
import stat
import subprocess
import sys

import pytest

from beadflow import fileio
from beadflow.errors import InputError
from beadflow.fileio import atomic_dir, write_json, write_text


def visible(folder):
    return sorted(p.name for p in folder.iterdir() if p.name != fileio.MANIFEST)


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
    assert stat.S_IMODE((tmp_path / "d" / "f").stat().st_mode) == 0o644


def test_an_interrupted_write_leaves_the_old_file(tmp_path):
    p = write_text(tmp_path / "a.txt", "old")
    with pytest.raises(ValueError):
        write_json(p, {"x": float("nan")})  # refused before anything is replaced
    assert p.read_text() == "old"
    assert visible(tmp_path) == ["a.txt"]


def test_atomic_dir_replaces_as_a_whole_or_not_at_all(tmp_path):
    target = tmp_path / "out"
    with atomic_dir(target) as d:
        (d / "one").write_text("1")
    with pytest.raises(RuntimeError):
        with atomic_dir(target) as d:
            (d / "two").write_text("2")
            raise RuntimeError("interrupted")
    assert visible(target) == ["one"]
    assert sorted(f.name for f in tmp_path.iterdir()) == ["out"]


# ------------------------------------------------------------------------------------------ ownership
def test_files_a_user_added_survive_a_rerun_and_stale_outputs_go(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out) as d:
        (d / "a.csv").write_text("1")
        (d / "sub").mkdir()
        (d / "sub" / "b.csv").write_text("2")
    (out / "analysis.txt").write_text("mine")
    (out / "sub" / "notes.md").write_text("mine too")
    with atomic_dir(out) as d:
        (d / "a.csv").write_text("new")
    assert (out / "a.csv").read_text() == "new"
    assert (out / "analysis.txt").read_text() == "mine"
    assert (out / "sub" / "notes.md").read_text() == "mine too"
    assert not (out / "sub" / "b.csv").exists()  # written last time, not this time: beadflow's own, removed
    assert fileio.owned_files(out) == ["a.csv"]


def test_an_existing_folder_beadflow_did_not_create_is_refused(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.md").write_text("keep")
    with pytest.raises(InputError, match="mine.*beadflow did not create it"):
        with atomic_dir(mine) as d:
            (d / "x").write_text("y")
    assert visible(mine) == ["notes.md"] and not (mine / fileio.MANIFEST).exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    with atomic_dir(empty) as d:  # nothing to lose: an empty folder is taken
        (d / "x").write_text("y")
    assert fileio.is_owned(empty)


def test_a_file_named_like_an_output_but_not_written_by_beadflow_is_not_replaced(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out) as d:
        (d / "a").write_text("1")
    (out / "b").write_text("user's b")
    with pytest.raises(InputError, match="b exists and was not written by beadflow"):
        with atomic_dir(out) as d:
            (d / "a").write_text("2")
            (d / "b").write_text("2")
    assert (out / "b").read_text() == "user's b" and (out / "a").read_text() == "1"


def test_single_files_never_replace_what_beadflow_did_not_write(tmp_path):
    (tmp_path / "prof.csv").write_text("user's")
    with pytest.raises(InputError, match="prof.csv: exists and was not written by beadflow"):
        write_text(tmp_path / "prof.csv", "x")
    assert (tmp_path / "prof.csv").read_text() == "user's"
    write_text(tmp_path / "new.csv", "1")  # a new file in the user's folder is fine ...
    assert not (tmp_path / fileio.MANIFEST).exists()  # ... and claims nothing: the folder stays the user's
    with pytest.raises(InputError, match="new.csv: exists and was not written by beadflow"):
        write_text(tmp_path / "new.csv", "2")  # without a manifest, beadflow cannot tell it from the user's
    assert (tmp_path / "new.csv").read_text() == "1"
    mine = tmp_path / "empty"
    mine.mkdir()
    write_text(mine / "a.csv", "1")
    write_text(mine / "a.csv", "2")  # an empty folder is taken: its own file is replaced on a rerun
    assert (mine / "a.csv").read_text() == "2" and fileio.is_owned(mine)


def test_nothing_is_written_under_or_around_raw_data(tmp_path):
    raw = tmp_path / "data" / "raw"
    run = raw / "example" / "run-1"
    run.mkdir(parents=True)
    (run / "run.toml").write_text("[run]\n")
    with pytest.raises(InputError, match="data/raw"):
        write_text(raw / "x" / "report.html", "x")
    with pytest.raises(InputError, match="raw data"):
        with atomic_dir(run) as d:
            (d / "run.toml").write_text("overwritten")
    with pytest.raises(InputError, match="contains the raw data"):
        with atomic_dir(tmp_path / "data") as d:
            (d / "x").write_text("x")
    with pytest.raises(InputError, match="contains the raw data"):
        fileio.check_raw(tmp_path)
    elsewhere = tmp_path / "lab" / "incoming"
    elsewhere.mkdir(parents=True)
    with fileio.protected(elsewhere):
        for target in (elsewhere / "sub", tmp_path / "lab"):
            with pytest.raises(InputError, match="raw data"):
                with atomic_dir(target) as d:
                    (d / "x").write_text("x")
    with atomic_dir(elsewhere / "sub") as d:  # outside the block the folder is not a raw root any more
        (d / "x").write_text("x")
    assert (run / "run.toml").read_text() == "[run]\n"


def test_a_new_folder_under_data_raw_may_be_made_by_a_folder_writer(tmp_path):
    # simulated runs are raw data: `beadflow simulate --out data/raw/synthetic/run-1` makes a new folder
    target = tmp_path / "data" / "raw" / "synthetic" / "run-1"
    for _ in range(2):
        with atomic_dir(target) as d:
            (d / "run.toml").write_text("[run]\n")
    assert fileio.owned_files(target) == ["run.toml"]


def test_a_nested_atomic_dir_writes_straight_into_the_outer_staging_folder(tmp_path):
    with atomic_dir(tmp_path / "out") as outer:
        with atomic_dir(outer) as inner:
            assert inner == outer
            (inner / "f").write_text("1")
        write_text(outer / "g.txt", "2")
        assert not (outer / fileio.MANIFEST).exists()
    assert visible(tmp_path / "out") == ["f", "g.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def _dead_pid() -> int:
    return int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True).stdout)


def _leftover(folder, name, pid):
    folder.mkdir()
    (folder / "steps.csv").write_text("half")
    (folder / fileio.STAGING).write_text(f'{{"written_by": "beadflow", "staging_for": "{name}", "pid": {pid}}}')


def test_leftovers_of_killed_runs_are_known_by_their_marker_not_their_name(tmp_path):
    dead = _dead_pid()
    _leftover(tmp_path / f".run-1.{dead}-abc.tmp", "run-1", dead)
    _leftover(tmp_path / f".run-1.{os.getppid()}-live.tmp", "run-1", os.getppid())  # still running: kept
    users = [tmp_path / ".run-1.old-backup", tmp_path / ".run-1.mycopy.tmp", tmp_path / f".run-1.{dead}-x.tmp",
             tmp_path / "..run-1.x1.tmp.y2.tmp"]  # look-alikes without the marker: the user's
    for p in users:
        p.mkdir()
        (p / "keep.txt").write_text("mine")
    with atomic_dir(tmp_path / "run-1") as d:
        (d / "steps.csv").write_text("whole")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["run-1", f".run-1.{os.getppid()}-live.tmp"] + [p.name for p in users])
    assert all((p / "keep.txt").read_text() == "mine" for p in users)


def test_a_folder_holding_a_file_with_an_output_name_is_not_taken_for_an_output(tmp_path):
    from beadflow.lab.outputs import check_replaceable

    old = tmp_path / "fit"
    old.mkdir()
    (old / "fit.json").write_text("mine")
    with pytest.raises(InputError, match="beadflow did not create it"):
        check_replaceable(old, "fit.json", "fit output")
    assert visible(old) == ["fit.json"] and not (old / fileio.MANIFEST).exists()


def test_a_beadflow_folder_of_another_kind_is_not_taken(tmp_path):
    from beadflow.lab.outputs import check_replaceable

    with atomic_dir(tmp_path / "fit") as d:
        (d / "fit.json").write_text("{}")
    with pytest.raises(InputError, match="not an earlier prediction output"):
        check_replaceable(tmp_path / "fit", "prediction.json", "prediction output")


def test_manifests_are_deterministic(tmp_path):
    for name in ("a", "b"):
        with atomic_dir(tmp_path / name) as d:
            for f in ("z", "y", "x"):
                (d / f).write_text(f)
    assert (tmp_path / "a" / fileio.MANIFEST).read_bytes() == (tmp_path / "b" / fileio.MANIFEST).read_bytes()


# ------------------------------------------------------------------------------------------ errors, hashes
def test_permission_and_disk_errors_read_as_a_path_and_a_cause(tmp_path):
    exc = OSError(errno.EROFS, "Read-only file system", str(tmp_path / "out" / ".ing.x1.tmp"))
    assert fileio.os_error_message(exc) == f"{tmp_path / 'out'}: Read-only file system; choose a writable output folder"
    assert fileio.os_error_message(OSError(errno.ENOSPC, "No space left on device")).startswith("No space left")
    assert fileio.os_error_message(OSError(errno.EBADF, "Bad file descriptor")) is None


def test_sha256_file_is_the_sha256_of_the_bytes(tmp_path):
    data = os.urandom(3 << 20) + b"tail"
    p = tmp_path / "blob"
    p.write_bytes(data)
    assert fileio.sha256_file(p) == hashlib.sha256(data).hexdigest()


def test_a_kill_while_files_are_replaced_leaves_a_manifest_that_accepts_old_or_new_bytes(tmp_path, monkeypatch):
    out = tmp_path / "out"
    with atomic_dir(out) as d:
        (d / "a.csv").write_text("old")
    real = os.replace
    calls = []

    def killed(src, dst):  # the manifest is written, then the process dies before the first file moves
        calls.append(dst)
        if str(dst).endswith("a.csv"):
            raise KeyboardInterrupt
        return real(src, dst)

    monkeypatch.setattr(fileio.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        with atomic_dir(out) as d:
            (d / "a.csv").write_text("new")
    monkeypatch.setattr(fileio.os, "replace", real)
    assert (out / "a.csv").read_text() == "old"
    fileio.verify_dir(out)  # old bytes: accepted
    with atomic_dir(out) as d:  # and the rerun replaces them
        (d / "a.csv").write_text("new")
    assert (out / "a.csv").read_text() == "new"
    m = fileio.read_manifest(out)
    assert m["files"] == {"a.csv": frozenset({hashlib.sha256(b"new").hexdigest()})}


@pytest.mark.parametrize("entry", ["../x", "/etc/passwd", "a/../../x", "", "a\\b", ".", "sub//x"])
def test_a_manifest_entry_that_is_not_a_plain_name_is_refused(tmp_path, entry):
    import json

    with atomic_dir(tmp_path / "out") as d:
        (d / "a").write_text("1")
    m = json.loads((tmp_path / "out" / fileio.MANIFEST).read_text())
    m["files"][entry] = "0" * 64
    (tmp_path / "out" / fileio.MANIFEST).write_text(json.dumps(m))
    with pytest.raises(InputError, match="damaged or forged"):
        with atomic_dir(tmp_path / "out") as d:
            (d / "a").write_text("2")
    assert (tmp_path / "out" / "a").read_text() == "1"


def test_a_link_inside_an_output_folder_is_never_written_through(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "b.csv").write_text("theirs")
    out = tmp_path / "out"
    with atomic_dir(out) as d:
        (d / "sub").mkdir()
        (d / "sub" / "b.csv").write_text("1")
    import shutil

    shutil.rmtree(out / "sub")
    (out / "sub").symlink_to(outside, target_is_directory=True)
    with pytest.raises(InputError, match="link"):
        with atomic_dir(out) as d:
            (d / "sub").mkdir()
            (d / "sub" / "b.csv").write_text("2")
    assert (outside / "b.csv").read_text() == "theirs"
    with pytest.raises(InputError, match="link"):  # nor removed through it
        with atomic_dir(out) as d:
            (d / "other").write_text("x")
    assert (outside / "b.csv").read_text() == "theirs"
