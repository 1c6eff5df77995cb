"""The ``beadflow`` command line.

Each command lives in a module ``beadflow/cli/cmd_<name>.py`` that registers itself with
:func:`command`; every command is one library call. A :class:`~beadflow.errors.BeadflowError`, a
permission or disk problem (with the path) and a bad option or argument each become one line on
stderr and exit code 2, never a traceback. Anything else is a bug: one line and exit code 1, and
with ``--debug`` (or ``BEADFLOW_DEBUG=1``) its traceback too.
"""
from __future__ import annotations

import errno
import functools
import importlib
import os
import pkgutil
import sys
import traceback

# The CLI, not the library, sets the process-wide choices (the caller's environment wins):
# - single-threaded BLAS: the kernels work on many small matrices, where threads only add contention
#   (measured: a 129x129 complex LU takes 0.6 ms on one thread and 160 ms with two on a busy 2-core
#   machine); set before numpy loads. A library caller can ask for the same with threadpoolctl.
# - a non-interactive matplotlib backend for the commands that draw.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import typer
from typer.core import TyperGroup

from beadflow.errors import BeadflowError

# click's exception classes, wherever this typer keeps them (its own copy of click, or click)
_UsageError = typer.BadParameter.__mro__[1]
_ClickException = _UsageError.__mro__[1]
_NoArgsIsHelp = getattr(sys.modules[_UsageError.__module__], "NoArgsIsHelpError", ())

_debug = False


def debugging() -> bool:
    """Whether internal errors show their traceback (``--debug`` or ``BEADFLOW_DEBUG=1``)."""
    return _debug or os.environ.get("BEADFLOW_DEBUG", "").strip().lower() not in ("", "0", "false", "no", "off")


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _quiet_stdout() -> None:
    """The reader of stdout went away (``beadflow status | head -1``): drop the rest of the output."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


class _Group(TyperGroup):
    """The command group, with click's usage errors (a bad number, an unknown option) as one line."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var, standalone_mode=False,
                              **extra)
            code = rv if isinstance(rv, int) and not isinstance(rv, bool) else 0
        except _NoArgsIsHelp as exc:
            exc.show()
            code = exc.exit_code
        except _UsageError as exc:
            ctx = getattr(exc, "ctx", None)
            hint = f" (see: {ctx.command_path} --help)" if ctx is not None else ""
            typer.echo(f"beadflow: error: {_one_line(exc.format_message())}{hint}", err=True)
            code = 2
        except _ClickException as exc:
            typer.echo(f"beadflow: error: {_one_line(exc.format_message())}", err=True)
            code = exc.exit_code
        except typer.Abort:
            typer.echo("beadflow: error: aborted", err=True)
            code = 1
        except BeadflowError as exc:  # raised outside a command (e.g. while loading)
            typer.echo(f"beadflow: error: {exc}", err=True)
            code = exc.exit_code
        except BrokenPipeError:
            _quiet_stdout()
            code = 141
        if standalone_mode:
            sys.exit(code)
        return code


def _print_version(value: bool):
    if value:
        from beadflow._version import __version__

        typer.echo(f"beadflow {__version__}")
        raise typer.Exit(0)


app = typer.Typer(
    name="beadflow",
    cls=_Group,
    help="Flow through soft porous media: solve the reduced model, ingest lab logs, fit, predict, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # click's plain help: rich's panels cost 0.2 s of import at every --help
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
            except OSError as exc:
                if isinstance(exc, BrokenPipeError) or exc.errno == errno.EPIPE:
                    _quiet_stdout()
                    raise typer.Exit(141) from None
                from beadflow.fileio import os_error_message

                message = os_error_message(exc)
                if message is None:
                    _internal(exc)
                fail(message, 2)
            except Exception as exc:  # a bug: still one line, but say so
                _internal(exc)

        return app.command(*args, **kwargs)(wrapper)

    return decorate


def _internal(exc: BaseException):
    if debugging():
        traceback.print_exception(exc, file=sys.stderr)
        fail(f"internal error ({type(exc).__name__}: {exc}); please report it with the traceback above", 1)
    fail(f"internal error ({type(exc).__name__}: {exc}); please report it (rerun with --debug or BEADFLOW_DEBUG=1 "
         "for the traceback)", 1)


def _load_commands() -> None:
    for mod in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if mod.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{mod.name}")


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", is_eager=True,
                                 callback=_print_version, expose_value=False),
    debug: bool = typer.Option(False, "--debug", help="Show the traceback of an internal error (also: BEADFLOW_DEBUG=1)."),
):
    global _debug
    _debug = debug


_load_commands()


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except BeadflowError as exc:  # raised outside a command (e.g. while loading)
        typer.echo(f"beadflow: error: {exc}", err=True)
        sys.exit(exc.exit_code)
