"""Errors that beadflow reports to its users.

Every error a user can cause or meet is a :class:`BeadflowError`; the CLI prints its message
as one line and exits with :attr:`BeadflowError.exit_code` (2). Anything else is a bug. Every one
pickles whole (message, hint, path...), so an error raised in a worker process reaches the caller as
it was raised.
"""
from __future__ import annotations


class BeadflowError(Exception):
    """Base class: a problem the user can act on, with a one-line message."""

    exit_code = 2

    def __str__(self) -> str:  # one line, whatever the message held
        return " ".join(super().__str__().split())

    def __reduce__(self):
        # the subclasses take keyword arguments that their message already holds: rebuild from the message
        # and the attributes, not by calling __init__ again
        return _rebuild, (type(self), self.args), self.__dict__


def _rebuild(cls, args):
    exc = cls.__new__(cls)
    exc.args = args
    return exc


class InputError(BeadflowError):
    """Bad input: a file, line or key that cannot be used.

    Parameters
    ----------
    message : str
        What is wrong and, where possible, what would be accepted.
    path : str or os.PathLike, optional
        The file concerned.
    line : int, optional
        1-based line number in ``path``.
    key : str, optional
        Dotted key (``"bed.height"``) in a TOML file.
    """

    def __init__(self, message: str, *, path=None, line: int | None = None, key: str | None = None):
        self.path, self.line, self.key = path, line, key
        where = []
        if path is not None:
            where.append(str(path) + (f":{line}" if line is not None else ""))
        elif line is not None:
            where.append(f"line {line}")
        if key is not None:
            where.append(f"key '{key}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class OutputError(InputError):
    """An output that may not or cannot be written: a folder beadflow did not create, a file it did
    not write, raw data, or a folder without write permission or space (names the path)."""


class SolverError(BeadflowError):
    """A solve that could not be done: says which regime failed and what to try."""

    def __init__(self, message: str, *, regime: str | None = None, hint: str | None = None, params=None):
        self.regime, self.hint, self.params = regime, hint, params
        text = message
        if regime:
            text = f"{regime}: {text}"
        if hint:
            text = f"{text}; try: {hint}"
        super().__init__(text)


class OptionError(BeadflowError):
    """An option or setting with a value that is not allowed; lists what is."""

    def __init__(self, name: str, value, allowed=None, *, message: str | None = None):
        self.name, self.value, self.allowed = name, value, allowed
        text = message or f"{name}={value!r} is not allowed"
        if allowed is not None:
            text += "; allowed: " + ", ".join(map(str, allowed))
        super().__init__(text)
