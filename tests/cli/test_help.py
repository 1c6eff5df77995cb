"""Every command's --help is plain text in click's usual style: no markup left over from another renderer
(rich's ``\\[``, a doubled ``%%``, typer's ``{ARG}`` braces), arguments named as in ``RUN_DIR...``."""
import re

import pytest
from click.testing import CliRunner

from beadflow.cli import app

runner = CliRunner()
COMMANDS = app.list_commands(None)


def test_every_command_is_listed():
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    listed = re.findall(r"^  (\S+)\s", res.stdout.split("Commands:")[1], flags=re.M)
    assert listed == COMMANDS and {"solve", "map", "ingest", "fit", "run", "status", "report"} <= set(listed)


@pytest.mark.parametrize("name", [None, *COMMANDS])
def test_help_has_no_markup_residue(name):
    res = runner.invoke(app, ["--help"] if name is None else [name, "--help"], terminal_width=100)
    assert res.exit_code == 0, res.output
    text = res.stdout
    for residue in ("\\[", "%%", "{", "}", "─", "╭"):
        assert residue not in text, (name, residue, text)
    usage = text.splitlines()[0]
    # positional arguments are upper case (SCENE, [PIPELINE], RUN_DIR...), options come first
    args = usage.split("[OPTIONS]", 1)[1].split()
    assert all(re.fullmatch(r"\[?[A-Z_]+\]?(\.\.\.)?", a) for a in args), usage


def test_a_variadic_argument_reads_as_one_or_more():
    res = runner.invoke(app, ["ingest", "--help"])
    assert res.stdout.splitlines()[0].endswith("[OPTIONS] RUN_DIR...")
    assert "Positional arguments:" in res.stdout and "RUN_DIR...  Run folders" in res.stdout


def test_defaults_and_bounds_are_shown_and_enforced():
    res = runner.invoke(app, ["bench", "--help"], terminal_width=200)
    assert "[default: 5; x>=1]" in res.stdout and "[default: bench-out]" in res.stdout
    res = runner.invoke(app, ["bench", "--repeats", "0"])
    assert res.exit_code == 2 and "0 is not in the range x>=1" in res.stderr
