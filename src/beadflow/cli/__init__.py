"""The ``beadflow`` command line.

Each command lives in a module ``beadflow/cli/cmd_<name>.py`` that registers itself with
:func:`command`; every command is one library call. Its options are declared in the function's
signature (``P: float = Option(..., "--P", help=...)``, ``Argument`` likewise) and become a
:mod:`click` command. A :class:`~beadflow.errors.BeadflowError`, a permission or disk problem (with the
path) and a bad option or argument each become one line on stderr and exit code 2, never a traceback.
Anything else is a bug: one line and exit code 1, and with ``--debug`` (or ``BEADFLOW_DEBUG=1``) its
traceback too.

Start-up is part of the interface (``beadflow solve`` for one point is a whole process): the group loads
only the module of the command it runs (``cmd_<name>``, or all of them for ``--help`` and for a command
defined elsewhere), and each module imports its libraries inside the command. Click directly, not
typer: typer coerces every value through pydantic, about 0.1 s of imports at every call.
"""
from __future__ import annotations

import errno
import functools
import importlib
import os
import sys
from pathlib import Path

# The CLI, not the library, sets the process-wide choices (the caller's environment wins):
# - single-threaded BLAS: the kernels work on many small matrices, where threads only add contention
#   (measured: a 129x129 complex LU takes 0.6 ms on one thread and 160 ms with two on a busy 2-core
#   machine); set before numpy loads. A library caller can ask for the same with threadpoolctl.
# - a non-interactive matplotlib backend for the commands that draw.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import click

from beadflow.errors import BeadflowError

echo = click.echo
Exit = click.exceptions.Exit
Abort = click.Abort

_debug = False
_REQUIRED = ...


class Option:
    """An option declared as a command parameter's default: ``out: Path = Option(..., "--out", "-o", help=...)``.

    Parameters
    ----------
    default
        The value when the option is not given; ``...`` makes it required.
    *names : str
        The option's spellings (default ``--<parameter-name>`` with dashes).
    help : str, optional
        One or more sentences for ``--help`` (the default value is added to it).
    metavar : str, optional
        The value's placeholder in ``--help`` (default: its type, ``FLOAT``, ``PATH``...).
    min, max : number, optional
        Bounds of a number, checked by click (a usage error names them).
    """

    def __init__(self, default=_REQUIRED, *names: str, help: str | None = None, metavar: str | None = None,
                 min=None, max=None):
        self.default, self.names, self.help, self.metavar, self.min, self.max = default, names, help, metavar, min, max


class Argument(Option):
    """A positional argument declared as a parameter's default (``Argument(..., metavar="SCENE", help=...)``);
    a ``list[...]`` annotation takes one or more (``RUN_DIR...``)."""

    def __init__(self, default=_REQUIRED, *, help: str | None = None, metavar: str | None = None):
        super().__init__(default, help=help, metavar=metavar)


_TYPES = {float: click.FLOAT, int: click.INT, str: click.STRING, Path: click.Path(path_type=Path)}


def _click_param(name: str, decl: Option, annotation) -> click.Parameter:
    """The click parameter for one declared parameter of a command function."""
    many = getattr(annotation, "__origin__", None) is list
    kind = annotation.__args__[0] if many else annotation
    required = decl.default is _REQUIRED
    default = {} if required else {"default": decl.default}  # click: an explicit default of None counts as given
    if kind is bool:
        return click.Option([*decl.names, name], is_flag=True, default=bool(decl.default), help=decl.help)
    ptype = _TYPES[kind]
    if decl.min is not None or decl.max is not None:
        ptype = (click.IntRange if kind is int else click.FloatRange)(decl.min, decl.max)
    if isinstance(decl, Argument):
        return click.Argument([name], type=ptype, required=required, nargs=-1 if many else 1, metavar=decl.metavar,
                              help=decl.help, **default)
    names = decl.names or ("--" + name.replace("_", "-"),)
    return click.Option([*names, name], type=ptype, required=required, metavar=decl.metavar, help=decl.help,
                        show_default=True, multiple=many, **default)


def _click_params(fn) -> list[click.Parameter]:
    import inspect
    import typing

    hints = typing.get_type_hints(fn)
    return [_click_param(name, p.default, hints[name]) for name, p in inspect.signature(fn).parameters.items()]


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


def _load(name: str | None = None) -> None:
    """Import the module of command ``name`` (``cmd_<name>``), or every command module (``None``)."""
    if name is not None:
        module = f"{__name__}.cmd_{name.replace('-', '_')}"
        try:
            importlib.import_module(module)
            return
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
    import pkgutil

    for mod in pkgutil.iter_modules(__path__):
        if mod.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{mod.name}")


class _Group(click.Group):
    """The command group: loads only the command it runs, and turns click's usage errors (a bad number, an
    unknown option) into one line."""

    def get_command(self, ctx, cmd_name):
        if cmd_name not in self.commands:
            _load(cmd_name)
            if cmd_name not in self.commands:
                _load()
        return self.commands.get(cmd_name)

    def list_commands(self, ctx):
        _load()
        return sorted(self.commands)

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var, standalone_mode=False,
                              **extra)
            code = rv if isinstance(rv, int) and not isinstance(rv, bool) else 0
        except click.exceptions.NoArgsIsHelpError as exc:
            exc.show()
            code = exc.exit_code
        except click.UsageError as exc:
            ctx = getattr(exc, "ctx", None)
            hint = f" (see: {ctx.command_path} --help)" if ctx is not None else ""
            echo(f"beadflow: error: {_one_line(exc.format_message())}{hint}", err=True)
            code = 2
        except click.ClickException as exc:
            echo(f"beadflow: error: {_one_line(exc.format_message())}", err=True)
            code = exc.exit_code
        except click.Abort:
            echo("beadflow: error: aborted", err=True)
            code = 1
        except BeadflowError as exc:  # raised outside a command (e.g. while loading)
            echo(f"beadflow: error: {exc}", err=True)
            code = exc.exit_code
        except BrokenPipeError:
            _quiet_stdout()
            code = 141
        if standalone_mode:
            sys.exit(code)
        return code


def _print_version(ctx, param, value):
    if value and not ctx.resilient_parsing:
        from beadflow._version import __version__

        echo(f"beadflow {__version__}")
        ctx.exit(0)


def _root(debug: bool):
    global _debug
    _debug = debug


app = _Group(
    name="beadflow",
    callback=_root,
    no_args_is_help=True,
    help="Flow through soft porous media: solve the reduced model, ingest lab logs, fit, predict, report.",
    params=[
        click.Option(["--version"], is_flag=True, expose_value=False, is_eager=True, callback=_print_version,
                     help="Print the version and exit."),
        click.Option(["--debug"], is_flag=True, help="Show the traceback of an internal error (also: BEADFLOW_DEBUG=1)."),
    ],
)


def fail(message: str, code: int = 2):
    """Print ``beadflow: error: message`` on one line to stderr and exit with ``code``."""
    echo(f"beadflow: error: {_one_line(message)}", err=True)
    raise Exit(code)


def command(name: str, *, help: str, no_args_is_help: bool = False):
    """Register ``fn`` as the command ``name``; its errors become one readable line and a non-zero exit code.

    Parameters
    ----------
    name : str
        The command's name (its module is ``cmd_<name>``, or the group loads every module to find it).
    help : str
        The command's help text; its first sentence is the line in ``beadflow --help``.
    no_args_is_help : bool
        Show the help, not an error, when the command is given nothing.
    """

    def decorate(fn):
        @functools.wraps(fn)
        def wrapper(*a, **k):
            try:
                return fn(*a, **k)
            except (Exit, Abort):
                raise
            except BeadflowError as exc:
                fail(str(exc), exc.exit_code)
            except KeyboardInterrupt:
                fail("interrupted; outputs are written atomically, so rerun to continue", 130)
            except OSError as exc:
                if isinstance(exc, BrokenPipeError) or exc.errno == errno.EPIPE:
                    _quiet_stdout()
                    raise Exit(141) from None
                from beadflow.fileio import os_error_message

                message = os_error_message(exc)
                if message is None:
                    _internal(exc)
                fail(message, 2)
            except Exception as exc:  # a bug: still one line, but say so
                _internal(exc)

        app.add_command(click.Command(name, callback=wrapper, params=_click_params(fn), help=help,
                                 no_args_is_help=no_args_is_help))
        return wrapper

    return decorate


def _internal(exc: BaseException):
    if debugging():
        import traceback

        traceback.print_exception(exc, file=sys.stderr)
        fail(f"internal error ({type(exc).__name__}: {exc}); please report it with the traceback above", 1)
    fail(f"internal error ({type(exc).__name__}: {exc}); please report it (rerun with --debug or BEADFLOW_DEBUG=1 "
         "for the traceback)", 1)


#: The collector's first threshold in a ``beadflow`` process (Python's default is 700). A campaign holds a
#: large heap (pandas, matplotlib, lmfit); at the default, full collections of it (some 0.1 s each) and
#: frequent young ones cost about 0.8 s CPU of the example's ``run`` (measured with ``gc.callbacks``), at this
#: one about 0.3 s. Cyclic garbage is still collected, a little later.
GC_THRESHOLD = 10_000


def main() -> None:
    """Console-script entry point (the process is the CLI's: it sets the garbage collector's threshold,
    :data:`GC_THRESHOLD`)."""
    import gc

    gc.set_threshold(GC_THRESHOLD, *gc.get_threshold()[1:])
    app()
