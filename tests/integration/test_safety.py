"""The adversarial panel of issue 10: read-only output folders, folders owned by the user, raw-data paths,
awkward run names, honest caching, kill -9 at several moments, and two runs at once.

One campaign is run once per session (``done``) and copied for the tests that need finished outputs; the
multi-second end-to-end tests are marked ``slow``.
"""
import fcntl
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import beadflow.pipeline.cache
from beadflow import pipeline as pipe
from beadflow.cli import app
from beadflow import fileio
from beadflow.fileio import MANIFEST
from beadflow.report.build import comparable
from tests.integration.test_pipeline import kill_inside, make_campaign

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "data" / "raw" / "example"
runner = CliRunner()
SRC = Path(beadflow.pipeline.cache.__file__).parents[2]
ENV = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""), "PYTHONUNBUFFERED": "1"}


def beadflow_cmd(*args):
    return [sys.executable, "-m", "beadflow", *map(str, args)]


def one_line(res, *needles, code=2):
    err = res.stderr.lstrip("\n")  # (a progress bar that closes may leave an empty line before it)
    assert res.exit_code == code, (res.exit_code, res.output, err)
    assert err.startswith("beadflow: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    for n in needles:
        assert str(n) in err, (n, err)
    return err


class Proc:
    def __init__(self, p):
        self.exit_code, self.stdout, self.stderr = p.returncode, p.stdout, p.stderr
        self.output = p.stdout


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ------------------------------------------------------------------------------------------ read-only folders
def _can_mount() -> bool:
    if os.geteuid() != 0:
        return True  # chmod is enough for a normal user
    try:
        p = subprocess.run(["unshare", "-m", "sh", "-c", "mount --bind /tmp /tmp && mount -o remount,ro,bind /tmp"],
                           capture_output=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return False
    return p.returncode == 0


needs_readonly = pytest.mark.skipif(not _can_mount(), reason="no way to make a read-only folder here "
                                    "(root without a private mount namespace)")


def run_readonly(ro: Path, argv, cwd) -> Proc:
    """Run ``argv`` with folder ``ro`` read-only: a private read-only bind mount for root (who ignores file
    modes), the file mode for anyone else."""
    if os.geteuid() == 0:
        script = 'mount --bind "$0" "$0" && mount -o remount,ro,bind "$0" && exec "$@"'
        cmd = ["unshare", "-m", "sh", "-c", script, str(ro), *argv]
        return Proc(subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=cwd, timeout=600))
    mode = ro.stat().st_mode
    ro.chmod(0o555)
    try:
        return Proc(subprocess.run(argv, capture_output=True, text=True, env=ENV, cwd=cwd, timeout=600))
    finally:
        ro.chmod(mode)


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A campaign run once, as a process (as a user runs it, and as the tests below run theirs): a copy of the
    example with its stage outputs and report. (Run inside this test process instead, the coupled wall's hold
    checks in report.json come out up to 5e-9 relative apart in the window flows from any run as a process
    (cause not found); every run as a process agrees with every other, whole or report alone.)"""
    path = make_campaign(tmp_path_factory.mktemp("done"))
    res = subprocess.run(beadflow_cmd("run", path), capture_output=True, text=True, env=ENV, timeout=900)
    assert res.returncode == 0, res.stderr
    return path


def copy_of(done, tmp_path) -> Path:
    shutil.copytree(done.parent, tmp_path / "c")
    return tmp_path / "c" / "pipeline.toml"


@needs_readonly
def test_run_refuses_a_read_only_reports_folder_before_any_stage(tmp_path):
    path = make_campaign(tmp_path)
    (tmp_path / "reports").mkdir()
    res = run_readonly(tmp_path / "reports", beadflow_cmd("run", path), cwd=tmp_path)
    one_line(res, tmp_path / "reports", "Read-only file system" if os.geteuid() == 0 else "Permission denied")
    assert not (tmp_path / "processed" / "ingest").exists()  # refused before the first stage, not after five


#: each writing command, its output in ``{ro}`` (``{proc}``: the finished campaign's stage outputs)
COMMANDS = {
    "ingest": ["ingest", EXAMPLE / "rigid-syringe", "--out", "{ro}/out"],
    "simulate": ["simulate", EXAMPLE / "rigid-syringe.scene.toml", "--out", "{ro}/out"],
    "solve": ["solve", "--P", "890", "--S", "1e4", "--profile", "{ro}/prof.csv"],
    "map": ["map", "--out", "{ro}/out", "--resolution", "4", "--executor", "serial"],
    "bench": ["bench", "--quick", "--repeats", "1", "--out", "{ro}/out"],
    "fit": ["fit", "{proc}/ingest/rigid-syringe", "--out", "{ro}/out"],
    "predict": ["predict", "--flexible", "{proc}/fit", "{proc}/ingest/silicone-sleeve", "--out", "{ro}/out"],
}


@needs_readonly
@pytest.mark.parametrize("name", ["ingest", "simulate", "solve",
                                  pytest.param("map", marks=pytest.mark.slow), pytest.param("bench", marks=pytest.mark.slow),
                                  pytest.param("fit", marks=pytest.mark.slow), pytest.param("predict", marks=pytest.mark.slow)])
def test_every_command_says_in_one_line_that_its_output_folder_is_read_only(name, tmp_path, request):
    proc = request.getfixturevalue("done").parent / "processed" if name in ("fit", "predict") else tmp_path
    ro = tmp_path / "ro"
    ro.mkdir()
    args = [str(a).replace("{ro}", str(ro)).replace("{proc}", str(proc)) for a in COMMANDS[name]]
    res = run_readonly(ro, beadflow_cmd(*args), cwd=tmp_path)
    one_line(res, ro)
    assert "internal error" not in res.stderr


# ------------------------------------------------------------------------------------------ the user's folders
def test_a_folder_owned_by_the_user_is_refused_and_left_alone(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.md").write_text("my notes")
    one_line(runner.invoke(app, ["simulate", str(EXAMPLE / "rigid-syringe.scene.toml"), "--out", str(mine)]),
             mine, "not an earlier simulated run")
    one_line(runner.invoke(app, ["ingest", str(EXAMPLE / "rigid-syringe"), "--out", str(mine)]),
             mine, "not an earlier ingest output")
    assert sorted(p.name for p in mine.iterdir()) == ["notes.md"] and (mine / "notes.md").read_text() == "my notes"


def test_a_file_the_user_added_to_an_output_folder_survives_a_rerun(tmp_path):
    out = tmp_path / "out"
    args = ["ingest", str(EXAMPLE / "rigid-syringe"), "--out", str(out)]
    assert runner.invoke(app, args).exit_code == 0
    (out / "analysis.txt").write_text("my analysis")
    first = (out / "steps.csv").read_bytes()
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert (out / "analysis.txt").read_text() == "my analysis"
    assert (out / "steps.csv").read_bytes() == first


def test_simulate_never_replaces_raw_data(tmp_path):
    raw = tmp_path / "data" / "raw" / "example"
    shutil.copytree(EXAMPLE, raw)
    (raw / "rigid-syringe" / "notes.md").write_text("user's notes")
    before = snapshot(tmp_path)
    for target in (raw / "rigid-syringe", raw, tmp_path / "data"):
        one_line(runner.invoke(app, ["simulate", str(raw / "rigid-syringe.scene.toml"), "--out", str(target)]), target)
    for cmd in (["ingest", str(raw / "rigid-syringe"), "--out", str(raw / "out")],
                ["map", "--out", str(raw / "map"), "--resolution", "4", "--executor", "serial"],
                ["solve", "--P", "890", "--S", "1e4", "--profile", str(raw / "rigid-syringe" / "prof.csv")]):
        one_line(runner.invoke(app, cmd), "raw")
    assert snapshot(tmp_path) == before
    new = tmp_path / "data" / "raw" / "synthetic" / "run-1"  # a new simulated run under data/raw is fine
    assert runner.invoke(app, ["simulate", str(raw / "rigid-syringe.scene.toml"), "--out", str(new)]).exit_code == 0


@pytest.mark.slow
def test_outputs_the_user_added_to_the_pipelines_folders_survive_and_are_not_outputs(done, tmp_path):
    path = copy_of(done, tmp_path)
    report = path.parent / "reports" / "example"
    (report / "notes.md").write_text("for the group meeting")
    (path.parent / "processed" / "fit" / "my-plot.py").write_text("print(1)")
    assert all(not stale for _, stale, _ in pipe.status(path))  # a user's file is not a modified output
    res = runner.invoke(app, ["report", str(path), "--force"])
    assert res.exit_code == 0, res.output
    assert (report / "notes.md").read_text() == "for the group meeting"
    assert (path.parent / "processed" / "fit" / "my-plot.py").exists()
    assert res.stdout.strip().splitlines()[-1] == f"report: {report.resolve() / 'report.html'}"


@pytest.mark.slow
def test_a_folder_of_the_user_where_a_stage_writes_is_refused_before_any_work(done, tmp_path):
    path = copy_of(done, tmp_path)
    fit = path.parent / "processed" / "fit"
    (fit / MANIFEST).unlink()  # as if the user had made this folder
    shutil.rmtree(path.parent / "processed" / "predict")
    lock = pipe.Lock(path.parent / "processed" / "pipeline.lock.json")
    del lock.data["fit"]
    fileio.write_json(lock.path, lock.data, sort_keys=True)  # as beadflow writes it (a hand edit is refused)
    before = snapshot(fit)
    res = runner.invoke(app, ["run", str(path)])
    one_line(res, fit, "beadflow did not create it")
    assert ": running" not in res.stderr and snapshot(fit) == before


# ------------------------------------------------------------------------------------------ honest caching
@pytest.mark.slow
def test_a_change_to_the_code_makes_every_stage_stale(done, tmp_path, monkeypatch):
    path = copy_of(done, tmp_path)
    assert all(not stale for _, stale, _ in pipe.status(path))
    monkeypatch.setattr(beadflow.pipeline.cache, "code_hash", lambda: "0" * 64)
    status = pipe.status(path)
    assert all(stale for _, stale, _ in status)
    assert all(any("code changed" in r for r in reasons) for _, _, reasons in status)


@pytest.mark.parametrize("old,new,expected", [
    ('title = "', 'title = "New title: ', {"report"}),
    ("seed = 2", "seed = 3", {"predict:silicone-sleeve", "predict:rigid-syringe", "report"}),
    ("drift_tolerance = 0.02", "drift_tolerance = 0.03", "all"),
    ("rtol = 1e-8", "rtol = 1e-9", "rtol"),
])
@pytest.mark.slow
def test_a_setting_makes_stale_exactly_the_stages_it_reaches(done, tmp_path, old, new, expected):
    from beadflow.pipeline.stages import fit_takes_rtol

    path = copy_of(done, tmp_path)
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    stale = {name for name, st, _ in pipe.status(path) if st}
    names = {name for name, _, _ in pipe.status(path)}
    if expected == "all":
        expected = names
    elif expected == "rtol":  # [solver] rtol reaches predict and (once the fit takes a tolerance) the fit
        expected = names - {"ingest:rigid-syringe", "ingest:silicone-sleeve"} - (set() if fit_takes_rtol() else {"fit"})
    assert stale == expected


@pytest.mark.slow
def test_the_report_command_says_when_it_builds_on_stale_stages(done, tmp_path):
    path = copy_of(done, tmp_path)
    (path.parent / "processed" / "fit" / "fit_report.txt").write_text("edited by hand")
    res = runner.invoke(app, ["report", str(path)])
    assert res.exit_code == 0, res.output
    assert "warning: report is built on stale stages (fit, predict:silicone-sleeve" in res.stderr
    assert "OUT OF DATE" in res.stdout and "report: " in res.stdout
    status = dict((n, (s, r)) for n, s, r in pipe.status(path))
    assert status["fit"][0] and status["report"][0] and "after fit" in "; ".join(status["report"][1])


@pytest.mark.slow
def test_run_only_fit_rebuilds_what_depends_on_it(done, tmp_path):
    path = copy_of(done, tmp_path)
    text = path.read_text()
    path.write_text(text.replace("all_steps = false", "all_steps = true"))
    res = runner.invoke(app, ["run", str(path), "--only", "fit"])
    assert res.exit_code == 0, res.output
    ran = [line.split(": running")[0] for line in res.stderr.splitlines() if ": running (" in line]
    assert ran[0] == "fit" and "report" in ran
    assert all(not stale for _, stale, _ in pipe.status(path))
    assert "OUT OF DATE" not in res.stdout
    res = runner.invoke(app, ["run", str(path), "--only", "fit", "--force"])  # same bytes: nothing after it reruns
    assert res.exit_code == 0, res.output
    assert all(not stale for _, stale, _ in pipe.status(path)), pipe.status(path)


# ------------------------------------------------------------------------------------------ one run at a time
@pytest.mark.slow
def test_a_second_run_waits_for_the_first_then_gives_up(done, tmp_path):
    path = copy_of(done, tmp_path)
    lock = path.parent / "processed" / ".pipeline.run.lock"
    with open(lock, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        t0 = time.monotonic()
        res = runner.invoke(app, ["run", str(path), "--wait", "1"])
        waited = time.monotonic() - t0
    assert res.stderr.startswith("waiting for the other beadflow run")
    assert res.exit_code == 2 and "another beadflow run still holds the project's lock" in res.stderr
    assert waited >= 1.0
    res = runner.invoke(app, ["run", str(path), "--wait", "1"])  # released: runs (every stage up to date)
    assert res.exit_code == 0 and "waiting" not in res.stderr


@pytest.mark.slow
def test_two_runs_at_once_in_one_folder(done, tmp_path):
    path = copy_of(done, tmp_path)
    cmd = beadflow_cmd("run", path, "--only", "report", "--force")
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    for line in first.stderr:
        if line.startswith("report: running"):
            break
    second = subprocess.run(beadflow_cmd("run", path), capture_output=True, text=True, env=ENV, timeout=600)
    out, err = first.communicate(timeout=600)
    assert first.returncode == 0 and second.returncode == 0, (err, second.stderr)
    assert "waiting for the other beadflow run" in second.stderr
    assert ": running" not in second.stderr  # the first one left every stage up to date
    report = path.parent / "reports" / "example" / "report.json"
    assert comparable(report) == comparable(done.parent / "reports" / "example" / "report.json")


# ------------------------------------------------------------------------------------------ kill -9 and rerun
@pytest.mark.slow
def test_kill_9_at_several_moments_then_a_rerun_gives_the_same_report(done, tmp_path):
    path = make_campaign(tmp_path)
    # the first ingest and the first prediction each have a second stage running beside them, in a forked
    # child: killed with the process, that one computes on, holding the run lock, and the next run waits for it
    for stage in ("ingest:rigid-syringe", "fit", "predict:silicone-sleeve", "report"):
        lines = kill_inside(path, stage, env=ENV)
        assert f"{stage}: running" in "".join(lines)  # it had not run to the end before
        if stage.startswith(("ingest", "predict")):
            assert ", beside " + stage in "".join(lines)
    res = subprocess.run(beadflow_cmd("run", path), capture_output=True, text=True, env=ENV, timeout=900)
    assert res.returncode == 0, res.stderr
    assert all(not stale for _, stale, _ in pipe.status(path))
    assert comparable(tmp_path / "reports" / "example" / "report.json") == \
        comparable(done.parent / "reports" / "example" / "report.json")
    leftovers = [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp") or ".tmp." in p.name]
    assert leftovers == []


# ------------------------------------------------------------------------------------------ awkward names
@pytest.mark.slow
def test_run_names_with_markup_ampersands_unicode_and_spaces(tmp_path):
    names = {"rigid-syringe": "rigid <script>alert(1) & Ω", "silicone-sleeve": "sleeve été & co 2"}
    path = make_campaign(tmp_path)
    text = path.read_text()
    for old, new in names.items():
        shutil.move(tmp_path / "raw" / old, tmp_path / "raw" / new)
        text = text.replace(f'"{old}"', json.dumps(new, ensure_ascii=False))
    path.write_text(text, encoding="utf-8")
    res = runner.invoke(app, ["run", str(path)])
    assert res.exit_code == 0, res.output
    for new in names.values():
        assert (tmp_path / "processed" / "ingest" / new / "steps.csv").exists()
        assert (tmp_path / "processed" / "predict" / new / "prediction.json").exists()
    data = json.loads((tmp_path / "reports" / "example" / "report.json").read_text())
    assert data["fit"]["Phi"] > 0
    assert all(not stale for _, stale, _ in pipe.status(path))


# ------------------------------------------------------------------------------------------ progress
@pytest.mark.slow
def test_each_stage_reports_its_inner_progress(done, tmp_path):
    import contextlib

    path = copy_of(done, tmp_path)
    pl = pipe.load(path)
    stages = {st.name: st for st in pipe.build_stages(pl)}
    lock = pipe.Lock(pl.processed / "pipeline.lock.json")
    seen = {}

    @contextlib.contextmanager
    def progress(stage):
        calls = seen.setdefault(stage, [])
        yield lambda d, t, what=None: calls.append((d, t, what))

    for name in ("ingest:rigid-syringe", "predict:rigid-syringe"):  # one stage each, not what follows
        reports = pipe.execute([stages[name]], lock, pl.root, force=True, say=lambda m: None, progress=progress)
        assert [r.name for r in reports if r.ran] == [name]
        ticks = seen[name]
        assert ticks and ticks[-1][0] == ticks[-1][1] > 0, ticks  # to the end
    assert any("reading" in (w or "") for _, _, w in seen["ingest:rigid-syringe"])  # the logs, in bytes


# ================================================================================== issue 21: the ways round
# Every case hashes every file of the test's folder (the project and what lies beside it) before and after.
def tree(root: Path) -> dict:
    """Every entry under ``root``: a file's sha256, a link's target, a folder's mark."""
    import hashlib

    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            mode = os.lstat(p).st_mode
            if p.is_symlink():
                out[rel] = "link:" + os.readlink(p)
            elif p.is_dir():
                out[rel] = "dir"
            elif stat.S_ISREG(mode):
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
            else:  # a FIFO or device is never opened
                out[rel] = f"special:{stat.S_IFMT(mode)}"
    return out


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    """``ingest`` of the example's rigid run, once: copied by the tests that need an earlier output."""
    out = tmp_path_factory.mktemp("ingested") / "ing"
    res = runner.invoke(app, ["ingest", str(EXAMPLE / "rigid-syringe"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    return out


def refused_unchanged(tmp_path, argv, *needles):
    before = tree(tmp_path)
    err = one_line(runner.invoke(app, [str(a) for a in argv]), *needles)
    assert tree(tmp_path) == before
    return err


def edit_manifest(folder: Path, change) -> None:
    m = json.loads((folder / MANIFEST).read_text())
    change(m)
    (folder / MANIFEST).write_text(json.dumps(m))


# ------------------------------------------------------------------------------------------ links
def test_a_stage_folder_linked_to_the_raw_run_is_refused_before_any_byte(tmp_path):
    path = make_campaign(tmp_path)
    stage = tmp_path / "processed" / "ingest" / "rigid-syringe"
    fileio.make_dirs(stage.parent)  # beadflow's own folders, as an earlier run leaves them
    stage.symlink_to(tmp_path / "raw" / "rigid-syringe", target_is_directory=True)
    refused_unchanged(tmp_path, ["run", path, "--only", "ingest:rigid-syringe", "--force"], stage, "raw data")


@pytest.mark.parametrize("where,to", [
    ("processed/fit", "outside"),            # a stage folder linked out of the project
    ("processed", "raw"),                    # the whole processed folder linked onto the raw data
    ("reports/example", "outside"),          # the report folder linked out of the project
    ("processed/ingest/notes", "raw/rigid-syringe/run.toml"),  # a link inside an output root, to a raw file
    ("processed/ingest/up", ".."),           # a link inside an output root, out of the project
])
def test_links_in_the_pipelines_outputs_are_refused_naming_them(tmp_path, where, to):
    project = tmp_path / "project"
    project.mkdir()
    path = make_campaign(project)
    (tmp_path / "outside").mkdir()
    (tmp_path / "outside" / "theirs.txt").write_text("not beadflow's")
    link = project / where
    if where.startswith("processed/"):
        fileio.make_dirs(link.parent)  # beadflow's own folders, as an earlier run leaves them
    link.parent.mkdir(parents=True, exist_ok=True)
    target = tmp_path / "outside" if to == "outside" else (project / to if to != ".." else tmp_path)
    link.symlink_to(target)
    err = refused_unchanged(tmp_path, ["run", path], "link")
    assert where.split("/")[-1] in err


@pytest.mark.parametrize("how", ["out-is-link", "sub-is-link", "output-file-is-link"])
def test_links_at_or_in_a_cli_output_folder_never_reach_raw_data(ingested, tmp_path, how):
    raw = tmp_path / "data" / "raw" / "example"
    shutil.copytree(EXAMPLE / "rigid-syringe", raw / "rigid-syringe")
    out = tmp_path / "ing"
    if how == "out-is-link":
        out.symlink_to(raw / "rigid-syringe", target_is_directory=True)
    else:
        shutil.copytree(ingested, out, symlinks=True)
        if how == "sub-is-link":
            (out / "sub").symlink_to(raw / "rigid-syringe", target_is_directory=True)
        else:  # an output replaced by a link to a raw file: neither followed nor replaced
            (out / "run.toml").unlink()
            (out / "run.toml").symlink_to(raw / "rigid-syringe" / "run.toml")
    refused_unchanged(tmp_path, ["ingest", EXAMPLE / "rigid-syringe", "--out", out], "link")


# ------------------------------------------------------------------------------------------ forged manifests
FORGERIES = {
    "climbing names": lambda m: m["files"].update({"../../outside/victim.txt": "0" * 64, "../victim2.txt": "0" * 64}),
    "an absolute name": lambda m: m["files"].update({"/etc/hostname": "0" * 64}),
    "an old-format list that climbs": lambda m: m.update(files=sorted(m["files"]) + ["../victim2.txt"]),
    "a name with a backslash": lambda m: m["files"].update({"..\\victim2.txt": "0" * 64}),
    "a hash that is not one": lambda m: m["files"].update({"steps.csv": "rm -rf"}),
    "not a beadflow manifest": lambda m: m.update(written_by="someone"),
}


@pytest.mark.parametrize("name", FORGERIES)
def test_a_forged_manifest_is_refused_and_nothing_is_deleted(ingested, tmp_path, name):
    (tmp_path / "outside").mkdir()
    (tmp_path / "outside" / "victim.txt").write_text("victim")
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "victim2.txt").write_text("victim 2")
    out = tmp_path / "a" / "ing"
    shutil.copytree(ingested, out)
    edit_manifest(out, FORGERIES[name])
    refused_unchanged(tmp_path, ["ingest", EXAMPLE / "rigid-syringe", "--out", out], "damaged or forged")


@pytest.mark.parametrize("damage", ["truncated", "a link", "a folder"])
def test_a_damaged_manifest_is_refused_in_one_line(ingested, tmp_path, damage):
    out = tmp_path / "ing"
    shutil.copytree(ingested, out)
    m = out / MANIFEST
    if damage == "truncated":
        m.write_bytes(m.read_bytes()[:40])
    elif damage == "a link":
        (tmp_path / "elsewhere.json").write_bytes(m.read_bytes())
        m.unlink()
        m.symlink_to(tmp_path / "elsewhere.json")
    else:
        m.unlink()
        m.mkdir()
    refused_unchanged(tmp_path, ["ingest", EXAMPLE / "rigid-syringe", "--out", out], "damaged or forged")


def test_a_listed_file_the_user_changed_is_neither_replaced_nor_removed(ingested, tmp_path):
    out = tmp_path / "ing"
    shutil.copytree(ingested, out)
    (out / "steps.csv").write_text("my edits")
    refused_unchanged(tmp_path, ["ingest", EXAMPLE / "rigid-syringe", "--out", out], "steps.csv was changed")
    (out / "notes.md").write_text("mine")  # a plain name a forger added, with a made-up hash: not removed
    (out / "steps.csv").write_bytes((ingested / "steps.csv").read_bytes())
    edit_manifest(out, lambda m: m["files"].update({"notes.md": "0" * 64}))
    refused_unchanged(tmp_path, ["ingest", EXAMPLE / "rigid-syringe", "--out", out], "notes.md was changed")


@pytest.mark.slow
def test_a_hand_edited_pipeline_lock_is_refused_before_any_stage(done, tmp_path):
    path = copy_of(done, tmp_path)
    lock = path.parent / "processed" / "pipeline.lock.json"
    lock.write_text(lock.read_text().replace('"fit"', '"fit-edited"'))
    refused_unchanged(tmp_path, ["run", path], "pipeline.lock.json was changed")


# ------------------------------------------------------------------------------------------ look-alikes
@pytest.mark.parametrize("cmd,files", [
    (["fit", "{ing}", "--out", "{mine}"], ["fit.json", "fit.png"]),
    (["simulate", EXAMPLE / "rigid-syringe.scene.toml", "--out", "{mine}"], ["truth.json"]),
    (["ingest", EXAMPLE / "rigid-syringe", "--out", "{mine}"], ["ingest.json", "steps.csv"]),
])
def test_a_user_folder_holding_a_file_with_an_output_name_is_not_an_earlier_output(ingested, tmp_path, cmd, files):
    mine = tmp_path / "mydata"
    mine.mkdir()
    for f in files:
        (mine / f).write_text(f"the user's {f}")
    args = [str(a).replace("{ing}", str(ingested)).replace("{mine}", str(mine)) for a in cmd]
    refused_unchanged(tmp_path, args, mine, "beadflow did not create it")


@pytest.mark.parametrize("extra", [[], ["--only", "ingest:rigid-syringe"]])
@pytest.mark.parametrize("lock", [False, True])
def test_processed_in_a_user_folder_is_refused_before_anything_is_written(tmp_path, extra, lock):
    path = make_campaign(tmp_path)
    path.write_text(path.read_text().replace('processed = "processed"', 'processed = "mydata"'))
    (tmp_path / "mydata").mkdir()
    (tmp_path / "mydata" / "thesis.tex").write_text("chapter 1")
    if lock:
        (tmp_path / "mydata" / "pipeline.lock.json").write_text("{}")
    refused_unchanged(tmp_path, ["run", path, *extra], "mydata", "beadflow did not create it")


def test_solve_profile_in_a_user_folder_writes_the_file_and_claims_nothing(tmp_path):
    mine = tmp_path / "mydata"
    mine.mkdir()
    (mine / "thesis.tex").write_text("chapter 1")
    args = ["solve", "--P", "890", "--S", "1e4", "--profile", str(mine / "prof.csv")]
    assert runner.invoke(app, args).exit_code == 0
    assert sorted(p.name for p in mine.iterdir()) == ["prof.csv", "thesis.tex"]  # no .beadflow.json
    one_line(runner.invoke(app, args), "prof.csv", "not written by beadflow")  # so it cannot tell it from a user's
    with pytest.raises(Exception, match="beadflow did not create it"):
        fileio.claim_dir(mine)


def test_a_forged_manifest_claiming_a_user_folder_costs_none_of_its_files(tmp_path):
    mine = tmp_path / "mydata"
    mine.mkdir()
    for name in ("thesis.tex", "truth.json"):
        (mine / name).write_text(f"the user's {name}")
    (mine / MANIFEST).write_text('{"written_by": "beadflow", "created": true, "files": {}}')
    before = {k: v for k, v in tree(tmp_path).items() if k != f"mydata/{MANIFEST}"}
    one_line(runner.invoke(app, ["simulate", str(EXAMPLE / "rigid-syringe.scene.toml"), "--out", str(mine)]),
             "not written by beadflow")  # its outputs would replace the user's files: refused
    assert {k: v for k, v in tree(tmp_path).items() if k != f"mydata/{MANIFEST}"} == before


def test_a_profile_path_that_is_a_link_to_raw_data_is_refused(tmp_path):
    raw = tmp_path / "data" / "raw" / "run"
    raw.mkdir(parents=True)
    (raw / "pressure.txt").write_text("raw bytes")
    out = tmp_path / "out"
    fileio.make_dirs(out)
    (out / "prof.csv").symlink_to(raw / "pressure.txt")
    (tmp_path / "lnk").symlink_to(raw, target_is_directory=True)
    for target in (out / "prof.csv", tmp_path / "lnk" / "prof.csv"):
        refused_unchanged(tmp_path, ["solve", "--P", "890", "--S", "1e4", "--profile", target])


# ------------------------------------------------------------------------------------------ hostile values
def run_copy(tmp_path, change=None) -> Path:
    run = tmp_path / "runs" / "rigid-syringe"
    shutil.copytree(EXAMPLE / "rigid-syringe", run)
    if change:
        change(run)
    return run


def set_toml(run: Path, old: str, new: str) -> None:
    text = (run / "run.toml").read_text()
    assert old in text
    (run / "run.toml").write_text(text.replace(old, new, 1))


@pytest.mark.parametrize("offset", ["1e12 s", "-1e12 s", "1e300 s", "400 d"])
def test_a_clock_offset_beyond_a_year_is_one_line(tmp_path, offset):
    run = run_copy(tmp_path, lambda r: set_toml(r, 'balance_offset = "-2.5 s"', f'balance_offset = "{offset}"'))
    err = refused_unchanged(tmp_path, ["ingest", run, "--out", tmp_path / "out"], "clock.balance_offset")
    assert "internal error" not in err


@pytest.mark.parametrize("run_id", ["$\\\\frac{a$", "50$ and $", "a_b^c $x"])
def test_a_run_id_with_mathtext_is_drawn_as_written(tmp_path, run_id):
    run = run_copy(tmp_path, lambda r: set_toml(r, 'id = "rigid-syringe"', f'id = "{run_id}"'))
    res = runner.invoke(app, ["ingest", str(run), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, (res.output, res.stderr)
    assert (tmp_path / "out" / "qc.png").read_bytes()[:4] == b"\x89PNG"


def test_a_run_id_with_mathtext_is_drawn_as_written_in_the_fit_figure(tmp_path):
    run = run_copy(tmp_path, lambda r: set_toml(r, 'id = "rigid-syringe"', 'id = "$\\\\frac{a$"'))
    assert runner.invoke(app, ["ingest", str(run), "--out", str(tmp_path / "out")]).exit_code == 0
    res = runner.invoke(app, ["fit", str(tmp_path / "out"), "--out", str(tmp_path / "fit"), "--holds", "none"])
    assert res.exit_code == 0, (res.output, res.stderr)
    assert (tmp_path / "fit" / "fit.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("kind", ["fifo", "folder", "device"])
def test_only_regular_files_are_read_as_logs(tmp_path, kind):
    run = run_copy(tmp_path)
    (run / "balance.txt").unlink()
    if kind == "fifo":
        os.mkfifo(run / "balance.txt")
    elif kind == "folder":
        (run / "balance.txt").mkdir()
    else:
        (run / "balance.txt").symlink_to("/dev/zero")
    before = tree(tmp_path)
    res = Proc(subprocess.run(beadflow_cmd("ingest", run, "--out", tmp_path / "out"), capture_output=True, text=True,
                              env=ENV, timeout=300))  # a hang fails here, not forever
    one_line(res, run / "balance.txt", {"fifo": "FIFO", "folder": "a folder", "device": "a device"}[kind])
    assert tree(tmp_path) == before


@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_a_run_toml_that_is_not_a_regular_file_is_refused(tmp_path, kind):
    run = run_copy(tmp_path)
    (run / "run.toml").unlink()
    os.mkfifo(run / "run.toml") if kind == "fifo" else (run / "run.toml").mkdir()
    before = tree(tmp_path)
    res = Proc(subprocess.run(beadflow_cmd("ingest", run, "--out", tmp_path / "out"), capture_output=True, text=True,
                              env=ENV, timeout=300))  # a hang fails here, not forever
    one_line(res, "run.toml", {"fifo": "FIFO", "folder": "a folder"}[kind])
    assert tree(tmp_path) == before


# ------------------------------------------------------------------------------------------ corrupt lines
def corrupt(run: Path, balance=None, pressure=None) -> dict:
    """Replace the reading of the middle balance line (stamp kept) and the read pressure of two samples."""
    lines = {}
    if balance is not None:
        text = (run / "balance.txt").read_bytes().decode().split("\r\n")
        k = len(text) // 2
        text[k] = text[k][:23] + f"    {balance}"
        (run / "balance.txt").write_bytes("\r\n".join(text).encode())
        lines["balance"] = k + 1
    if pressure is not None:
        text = (run / "pressure.txt").read_bytes().decode("latin-1").split("\n")
        header = text[0].split("\t")
        col = next(i for i, h in enumerate(header) if "Ch.  1(Read)" in h)
        for k in (3000, 5000):
            f = text[k].split("\t")
            f[col] = pressure
            text[k] = "\t".join(f)
        (run / "pressure.txt").write_bytes("\n".join(text).encode("latin-1"))
        lines["pressure"] = [3001, 5001]
    return lines


@pytest.mark.parametrize("balance,pressure", [
    ("+ 99999999.000 g", None), ("- 99999999.000 g", None), (None, "inf"), (None, "1e300"), (None, "-inf"),
    ("+ 99999999.000 g", "1e300"),
])
def test_a_corrupt_sample_is_left_out_named_by_its_line_and_never_folded_into_a_flow(ingested, tmp_path, balance,
                                                                                     pressure):
    import pandas as pd

    run = run_copy(tmp_path)
    lines = corrupt(run, balance, pressure)
    res = runner.invoke(app, ["ingest", str(run), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert "RuntimeWarning" not in res.stderr
    if balance:
        assert f"balance.txt: 1 balance readings beyond" in res.stderr and f"line {lines['balance']} " in res.stderr
    if pressure:
        assert "pressure.txt: 2 pressure samples beyond" in res.stderr
        assert "line 3001 " in res.stderr and "line 5001 " in res.stderr
    got, clean = pd.read_csv(tmp_path / "out" / "steps.csv"), pd.read_csv(ingested / "steps.csv")
    assert np.isfinite(got["p_inlet_Pa"]).all() and (got["p_inlet_Pa"] > 0).all()
    assert np.allclose(got["q_m3_per_s"], clean["q_m3_per_s"], rtol=1e-6)  # the reading left no trace in a flow
    assert np.allclose(got["p_inlet_Pa"], clean["p_inlet_Pa"], rtol=1e-3)
    assert (got["steady"] == clean["steady"]).all()


def test_a_nan_pressure_sample_is_refused_naming_its_line(tmp_path):
    run = run_copy(tmp_path)
    corrupt(run, pressure="nan")
    refused_unchanged(tmp_path, ["ingest", run, "--out", tmp_path / "out"], "pressure.txt:3001")


# ------------------------------------------------------------------------------------------ leftovers
def test_user_folders_named_like_leftovers_survive(ingested, tmp_path):
    out = tmp_path / "ing"
    shutil.copytree(ingested, out)
    for name in (".ing.old-backup", ".ing.mycopy.tmp", ".ing.99999999-abc.tmp", ".ing.x-1.tmp", "..ing.a.tmp.b.tmp"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "keep.txt").write_text(name)
    keep = {k: v for k, v in tree(tmp_path).items() if not k.startswith("ing")}
    res = runner.invoke(app, ["ingest", str(EXAMPLE / "rigid-syringe"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert {k: v for k, v in tree(tmp_path).items() if not k.startswith("ing")} == keep


# ------------------------------------------------------------------------------------------ overlapping paths
@pytest.mark.parametrize("edit,needle", [
    (lambda t: t.replace('rigid = ["rigid-syringe"]', 'rigid = ["a/run1"]').replace(
        'flexible = ["silicone-sleeve"]', 'flexible = ["b/run1"]'), "same folder name 'run1'"),
    (lambda t: t.replace('rigid = ["rigid-syringe"]', 'rigid = ["a/run1"]').replace(
        'flexible = ["silicone-sleeve"]', 'flexible = ["b/RUN1"]'), "same folder name"),
    (lambda t: t.replace('processed = "processed"', 'processed = "reports/example"'), "overlap"),
    (lambda t: t.replace('processed = "processed"', 'processed = "reports"').replace('name = "example"', 'name = "fit"'),
     "overlap"),
    (lambda t: t.replace('processed = "processed"', 'processed = "reports"'), "overlap"),
    (lambda t: t.replace('reports = "reports"', 'reports = "processed/reports"'), "overlap"),
])
def test_overlapping_pipeline_paths_are_refused_in_one_line(tmp_path, edit, needle):
    path = make_campaign(tmp_path)
    for sub in ("a/run1", "b/run1", "b/RUN1"):
        shutil.copytree(EXAMPLE / "rigid-syringe", tmp_path / "raw" / sub)
    path.write_text(edit(path.read_text()))
    refused_unchanged(tmp_path, ["run", path], needle)
    one_line(runner.invoke(app, ["status", str(path)]), needle)


# ------------------------------------------------------------------------------------------ bounded work
def test_a_60k_character_token_is_wrapped_into_lines_that_fit():
    from beadflow.report.build import _Pages

    pages = _Pages()
    token = "".join(chr(97 + (i * 7) % 26) for i in range(60000))
    lines = pages.wrap(f"before {token} after", pages.width, 9.0)
    assert "".join(lines) == f"before{token}after" or " ".join(lines).replace(" ", "") == f"before{token}after"
    assert all(pages.text_width(line, 9.0) <= pages.width + 1e-9 for line in lines)
    assert len(lines) < 60000 / 40  # whole lines, not a character each


def test_a_raw_log_changed_while_read_and_then_restored_leaves_the_stage_stale(tmp_path, monkeypatch):
    import beadflow.lab.ingest as ing

    path = make_campaign(tmp_path)
    balance = tmp_path / "raw" / "rigid-syringe" / "balance.txt"
    original = balance.read_bytes()
    real = ing.read_balance

    def read_other_bytes(*args, **kwargs):  # the file changes after the stage hashed it, is read, then restored
        balance.write_bytes(original.replace(b"+    0.002 g", b"+    0.003 g", 1))
        try:
            return real(*args, **kwargs)
        finally:
            balance.write_bytes(original)

    monkeypatch.setattr(ing, "read_balance", read_other_bytes)
    pl = pipe.load(path)
    (stage,) = [st for st in pipe.build_stages(pl) if st.name == "ingest:rigid-syringe"]
    fileio.make_dirs(pl.processed)
    reports = pipe.execute([stage], pipe.Lock(pl.processed / "pipeline.lock.json"), pl.root, say=lambda m: None)
    assert [r.name for r in reports if r.ran] == ["ingest:rigid-syringe"]
    monkeypatch.setattr(ing, "read_balance", real)
    status = dict((n, (s, r)) for n, s, r in pipe.status(path))
    assert status["ingest:rigid-syringe"][0], status  # its outputs came from other bytes than the file holds
    assert any("input changed" in r and "balance.txt" in r for r in status["ingest:rigid-syringe"][1])


def test_a_full_disk_names_the_file_and_leaves_nothing_half_written(tmp_path, monkeypatch):
    import errno

    fileio.write_text(tmp_path / "out" / "a.txt", "old")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(fileio.os, "fsync", full)
    with pytest.raises(OSError) as exc:
        fileio.write_text(tmp_path / "out" / "a.txt", "new")
    message = fileio.os_error_message(exc.value)  # the file, or its folder's manifest written just before it
    assert message in (f"{tmp_path / 'out' / name}: No space left on device; free some space"
                       for name in ("a.txt", MANIFEST)), message
    assert (tmp_path / "out" / "a.txt").read_text() == "old"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [".beadflow.json", "a.txt"]
