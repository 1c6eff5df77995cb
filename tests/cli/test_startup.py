"""Start-up is part of the command line's interface: a command imports only what it needs. Checked by what a
fresh process has imported, not by timing (speed is in benchmarks/bench_cli.py)."""
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(importlib.util.find_spec("beadflow").origin).parents[1]  # the beadflow under test
ENV = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}


PROBE = """
import runpy, sys
sys.argv = ["beadflow", *sys.argv[1:]]
try:
    runpy.run_module("beadflow", run_name="__main__", alter_sys=True)
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
sys.stderr.write("\\nMODULES " + " ".join(sorted(sys.modules)))
"""


def imported(*args) -> set[str]:
    """The modules a fresh ``beadflow ARGS...`` process has imported when it ends."""
    proc = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, env=ENV, timeout=120)
    assert proc.returncode == 0 and "MODULES " in proc.stderr, proc.stderr[-2000:]
    return set(proc.stderr.rsplit("MODULES ", 1)[1].split())


@pytest.mark.parametrize("args", [["--help"], ["--version"], ["solve", "--help"], ["map", "--help"]])
def test_help_and_version_load_no_numpy(args):
    mods = imported(*args)
    assert "click" in mods
    assert not mods & {"numpy", "pydantic", "typer", "rich", "scipy", "pandas"}, sorted(mods & {"numpy", "pydantic"})


def test_solve_loads_its_command_only_and_no_heavy_library():
    mods = imported("solve", "--P", "890", "--S", "1e4")
    assert "numpy" in mods and "beadflow.model.solve" in mods
    assert not {m for m in mods if m.split(".")[0] in ("pydantic", "typer", "rich", "scipy", "pandas", "matplotlib",
                                                         "lmfit", "pint")}
    commands = {m for m in mods if m.startswith("beadflow.cli.cmd_")}
    assert commands == {"beadflow.cli.cmd_solve"}


def test_a_command_defined_in_another_module_is_found():
    mods = imported("status", "--help")  # status lives in cmd_run
    assert "beadflow.cli.cmd_run" in mods


def test_the_cli_process_sets_the_collectors_threshold(monkeypatch):
    import gc

    import beadflow.cli as cli

    seen = []
    monkeypatch.setattr(cli, "app", lambda: seen.append(gc.get_threshold()))
    before = gc.get_threshold()
    try:
        cli.main()
    finally:
        gc.set_threshold(*before)
    assert seen == [(cli.GC_THRESHOLD, *before[1:])]
    assert cli.GC_THRESHOLD > before[0]
