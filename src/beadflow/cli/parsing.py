"""Option values that are lists of numbers: one reader for every command, one line naming the option.

``--sigmas "1, 2"``, ``--transects 1,1e4``, ``--scan-E-s "100 Pa, 10 MPa"`` (with a converter that reads
units), ``--range 1e-5,1e6``: the values are separated by commas, blanks around them are ignored, and a
value that cannot be read is an :class:`~beadflow.errors.OptionError` (exit 2) that names the option and
quotes what was given.
"""
from __future__ import annotations

from beadflow.errors import BeadflowError, OptionError


def parse_floats(text: str | None, name: str, *, convert=float, example: str = "0.1,10,1e4") -> tuple:
    """``"0.1, 10, 1e4"`` to a tuple of floats; None or blank text gives ``()``.

    Parameters
    ----------
    text : str or None
        The option's value.
    name : str
        The option as the user typed it (``"--transects"``), for the message.
    convert : callable
        Reads one item (default :class:`float`; e.g. ``lambda v: to_si(v, "[pressure]")`` for units). A
        :class:`~beadflow.errors.BeadflowError` it raises is passed on as it is.
    example : str
        Shown in the message.

    Raises
    ------
    OptionError
        An item that ``convert`` cannot read.
    """
    if text is None or not text.strip():
        return ()
    try:
        return tuple(convert(v.strip()) for v in text.split(",") if v.strip())
    except BeadflowError:
        raise
    except (TypeError, ValueError):
        raise OptionError(name, text, message=f"{name}={text!r}; expected comma-separated numbers such as "
                                              f"{example}") from None


def parse_pair(text: str | None, name: str, *, convert=float, example: str = "1e-5,1e6") -> tuple | None:
    """``"LOW,HIGH"`` to two floats (None stays None); ``convert`` as in :func:`parse_floats`.

    Raises
    ------
    OptionError
        Not exactly two values, or a value ``convert`` cannot read.
    """
    if text is None:
        return None
    values = parse_floats(text, name, convert=convert, example=example)
    if len(values) != 2:
        raise OptionError(name, text, message=f"{name}={text!r}; expected LOW,HIGH such as {example}")
    return values


__all__ = ["parse_floats", "parse_pair"]


def check_out(out) -> None:
    """Before any work: refuse an output folder under or around raw data, or one that cannot be written
    (one line naming it, exit 2), so that a long computation never ends in an unwritable folder."""
    from beadflow.fileio import check_raw, probe_writable

    check_raw(out)
    probe_writable(out)

