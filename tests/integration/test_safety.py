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
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

import beadflow.pipeline.cache
from beadflow import pipeline as pipe
from beadflow.cli import app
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
    """A campaign run once: a copy of the example with its stage outputs and report."""
    path = make_campaign(tmp_path_factory.mktemp("done"))
    res = runner.invoke(app, ["run", str(path)])
    assert res.exit_code == 0, res.output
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
    lock = json.loads((path.parent / "processed" / "pipeline.lock.json").read_text())
    del lock["fit"]
    (path.parent / "processed" / "pipeline.lock.json").write_text(json.dumps(lock))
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
    for stage in ("ingest:silicone-sleeve", "fit", "predict:silicone-sleeve", "report"):
        lines = kill_inside(path, stage, env=ENV)
        assert f"{stage}: running" in "".join(lines)  # it had not run to the end before
    res = runner.invoke(app, ["run", str(path)])
    assert res.exit_code == 0, res.output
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
