"""The command line's error contract: a user's mistake is one line and exit 2, a bug says so and can show its
traceback, and the small breaks of issue 10 (--version, a bad number, a closed pipe) stay fixed."""
import errno
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from beadflow.cli import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
SRC = Path(importlib.util.find_spec("beadflow").origin).parents[1]  # the beadflow under test
ENV = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def one_line(res, code=2):
    assert res.exit_code == code, (res.exit_code, res.output)
    err = res.stderr
    assert err.startswith("beadflow: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_version_is_listed_and_works():
    res = runner.invoke(app, ["--help"])
    assert "--version" in res.stdout
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.stdout.startswith("beadflow ") and res.stdout.count("\n") == 1


@pytest.mark.parametrize("args,needle", [
    (["solve", "--P", "abc"], "'--P'"),
    (["solve", "--P", "1", "--bogus"], "--bogus"),
    (["solve"], "--P"),
    (["nosuchcommand"], "nosuchcommand"),
])
def test_a_usage_error_is_one_line_and_exit_2(args, needle):
    err = one_line(runner.invoke(app, args))
    assert needle in err and "--help" in err and "─" not in err


def _boom(*a, **k):
    raise ZeroDivisionError("a bug")


def test_an_internal_error_shows_its_traceback_only_when_asked(monkeypatch):
    import beadflow.model.solve

    monkeypatch.setattr(beadflow.model.solve, "solve", _boom)
    monkeypatch.delenv("BEADFLOW_DEBUG", raising=False)
    err = one_line(runner.invoke(app, ["solve", "--P", "1"]), code=1)
    assert "internal error (ZeroDivisionError: a bug)" in err and "--debug" in err
    for args, env in ((["--debug", "solve", "--P", "1"], {}), (["solve", "--P", "1"], {"BEADFLOW_DEBUG": "1"})):
        res = runner.invoke(app, args, env=env)
        assert res.exit_code == 1
        assert "Traceback (most recent call last)" in res.stderr and "_boom" in res.stderr
        assert res.stderr.rstrip().splitlines()[-1].startswith("beadflow: error: internal error (ZeroDivisionError")


@pytest.mark.parametrize("code,needle", [(errno.EROFS, "Read-only file system"), (errno.ENOSPC, "No space left"),
                                         (errno.EACCES, "Permission denied")])
def test_a_permission_or_disk_problem_is_a_user_error_naming_the_path(monkeypatch, tmp_path, code, needle):
    import beadflow.model.solve

    where = tmp_path / "out" / ".prof.csv.123-x.tmp"

    def fail(*a, **k):
        raise OSError(code, os.strerror(code), str(where))

    monkeypatch.setattr(beadflow.model.solve, "solve", fail)
    err = one_line(runner.invoke(app, ["solve", "--P", "1"]))
    assert f"{tmp_path / 'out'}: {needle}" in err and "internal error" not in err


def test_a_closed_pipe_is_not_an_internal_error():
    # `true` exits without reading, so beadflow's first line meets a closed pipe (as after `| head -1`)
    for cmd in ("--help", f"status {ROOT / 'pipeline.toml'}"):
        proc = subprocess.run(f"{sys.executable} -m beadflow {cmd} | true", shell=True, capture_output=True, text=True,
                              env=ENV, cwd=ROOT, timeout=120)
        assert proc.stderr == "", proc.stderr


def test_help_is_plain_text_and_says_what_auto_does():
    """--help is click's plain text (no rich panels: they cost 0.2 s of import at every call), and
    predict's --wall auto is described by the rule the code applies (the coupling's effect on Q)."""
    from beadflow.fit.predict import COUPLING_TOLERANCE

    res = runner.invoke(app, ["predict", "--help"], terminal_width=200)
    assert res.exit_code == 0 and "─" not in res.stdout and "╭" not in res.stdout
    text = " ".join(res.stdout.split())
    stated = re.search(r"changes Q by more than (\S+) at", text)
    assert stated and float(stated.group(1)) == COUPLING_TOLERANCE, text
