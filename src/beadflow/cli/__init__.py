"""The ``beadflow`` command line.

Each command lives in a module ``beadflow/cli/cmd_<name>.py`` that registers itself with
:func:`command`; every command is one library call. A :class:`~beadflow.errors.BeadflowError`
becomes one line on stderr and exit code 2, never a traceback.
"""
from __future__ import annotations

import functools
import importlib
import os
import pkgutil
import sys

# The CLI, not the library, sets the process-wide choices (the caller's environment wins):
# - single-threaded BLAS: the kernels work on many small matrices, where threads only add contention
#   (measured: a 129x129 complex LU takes 0.6 ms on one thread and 160 ms with two on a busy 2-core
#   machine); set before numpy loads. A library caller can ask for the same with threadpoolctl.
# - a non-interactive matplotlib backend for the commands that draw.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import typer

from beadflow.errors import BeadflowError

app = typer.Typer(
    name="beadflow",
    help="Flow through soft porous media: solve the reduced model, ingest lab logs, fit, predict, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)


def fail(message: str, code: int = 2):
    """Print ``beadflow: error: message`` on one line to stderr and exit with ``code``."""
    text = " ".join(str(message).split())
    typer.echo(f"beadflow: error: {text}", err=True)
    raise typer.Exit(code)


def command(*args, **kwargs):
    """Like ``app.command`` but turns errors into one readable line and a non-zero exit code."""

    def decorate(fn):
        @functools.wraps(fn)
        def wrapper(*a, **k):
            try:
                return fn(*a, **k)
            except (typer.Exit, typer.Abort):
                raise
            except BeadflowError as exc:
                fail(str(exc), exc.exit_code)
            except KeyboardInterrupt:
                fail("interrupted; outputs are written atomically, so rerun to continue", 130)
            except Exception as exc:  # a bug: still one line, but say so
                fail(f"internal error ({type(exc).__name__}: {exc}); please report it", 1)

        return app.command(*args, **kwargs)(wrapper)

    return decorate


def _load_commands() -> None:
    for mod in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if mod.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{mod.name}")


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", is_eager=True),
):
    if version:
        from beadflow._version import __version__

        typer.echo(f"beadflow {__version__}")
        raise typer.Exit(0)


_load_commands()


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except BeadflowError as exc:  # raised outside a command (e.g. while loading)
        typer.echo(f"beadflow: error: {exc}", err=True)
        sys.exit(exc.exit_code)
