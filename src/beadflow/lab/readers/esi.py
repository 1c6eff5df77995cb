"""Elveflow ESI-style pressure-controller exports.

Tab-delimited, one header row, every line ending in a tab (an empty last column); latin-1 /
cp1252 text (the micro sign is the single byte ``0xB5``). The first column is ``Time [s]``; channel
columns are named by the user, with irregular spacing, as ``<name>(Read)[mbar]`` and
``<name>(Target) [mbar]``; flow-sensor columns such as ``<name>(Read)[µl/min]`` may be present.
Units always come from the brackets.
"""
from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pandas as pd

from beadflow.errors import InputError
from beadflow.lab.readers.base import PressureLog, match_column, normalise_name, read_text
from beadflow.units import unit_factor_to_si

_TIME = re.compile(r"^\s*Time\s*\[(?P<unit>[^\]]*)\]\s*$", re.IGNORECASE)
_CHANNEL = re.compile(r"^(?P<name>.*?)\s*\(\s*(?P<kind>Read|Target)\s*\)\s*\[(?P<unit>[^\]]*)\]\s*$", re.IGNORECASE)


def looks_like_esi(text: str) -> bool:
    """True when the first line is an ESI header (``Time [..]`` then ``(Read)``/``(Target)`` columns)."""
    first = text.split("\n", 1)[0].rstrip("\r")
    fields = [f for f in first.split("\t") if f.strip()]
    return bool(fields) and bool(_TIME.match(fields[0])) and any(_CHANNEL.match(f) for f in fields[1:])


def read_esi(path, *, read_column: str, target_column: str | None = None, delimiter: str = "\t",
             decimal: str = ".", pair_target: bool = True, text: str | None = None,
             encoding: str | None = None) -> PressureLog:
    """Read one channel of an ESI export.

    Parameters
    ----------
    path : path-like
        The export.
    read_column : str
        Pattern for the ``(Read)`` pressure column (see :func:`~beadflow.lab.readers.base.match_column`).
    target_column : str, optional
        Pattern for the ``(Target)`` column; by default the target of the same channel, if present.
    delimiter, decimal : str
        Field separator (tab) and decimal mark (``.``).
    pair_target : bool
        Look for the read channel's ``(Target)`` column when ``target_column`` is not given.
    text, encoding : str, optional
        The file's decoded text, when already read.

    Returns
    -------
    PressureLog
        Times in s, pressures in Pa.

    Raises
    ------
    InputError
        Missing or ambiguous columns, units that are not a time or a pressure, unreadable, truncated
        or out-of-order lines, or no data.
    """
    path = Path(path)
    if text is None:
        text, encoding = read_text(path)
    lines = text.splitlines()
    names = [h.strip() for h in lines[0].split(delimiter)]
    trailing = len(names) > 1 and names[-1] == ""
    if trailing:
        names = names[:-1]
    if not names or not _TIME.match(names[0]):
        raise InputError(f"the first column must be 'Time [s]' (an Elveflow ESI export), found {names[0]!r}",
                         path=path, line=1)
    t_factor = unit_factor_to_si(_TIME.match(names[0])["unit"], "[time]", path=path, line=1)
    kinds = {n: _CHANNEL.match(n) for n in names[1:]}
    reads = [n for n, m in kinds.items() if m and m["kind"].lower() == "read"]
    targets = [n for n, m in kinds.items() if m and m["kind"].lower() == "target"]
    read = match_column(names, read_column, what="(Read)", path=path, key="pressure.read_column", among=reads)
    target = None
    if target_column is not None:
        target = match_column(names, target_column, what="(Target)", path=path, key="pressure.target_column",
                              among=targets)
    elif pair_target:
        channel = normalise_name(kinds[read]["name"]).lower()
        same = [n for n in targets if normalise_name(kinds[n]["name"]).lower() == channel]
        target = same[0] if len(same) == 1 else None
    used = [names[0], read] + ([target] if target else [])
    factors = [t_factor] + [unit_factor_to_si(kinds[n]["unit"], "[pressure]", path=path, line=1,
                                              key="pressure.target_column" if n == target else "pressure.read_column")
                            for n in used[1:]]
    idx = [names.index(n) for n in used]
    if len(lines) < 2 or not any(ln.strip() for ln in lines[1:]):
        raise InputError("no data lines after the header", path=path)
    data, line_no = _parse(text, lines, names, idx, trailing, delimiter, decimal, path)
    t = data[:, 0] * factors[0]
    _check_time(t, line_no, path)
    return PressureLog(path=path, dialect="esi", encoding=encoding, t=t, read=data[:, 1] * factors[1],
                       target=data[:, 2] * factors[2] if target else None,
                       columns={"time": names[0], "read": read, "target": target}, header=names)


def _parse(text, lines, names, idx, trailing, delimiter, decimal, path):
    """The used columns as floats (rows = data lines) and the 1-based line number of each row."""
    width = len(names) + (1 if trailing else 0)
    if any(ln.count(delimiter) >= width for ln in lines[1:]):
        _scan(lines, names, idx, trailing, delimiter, decimal, path)
    try:
        df = pd.read_csv(io.StringIO(text), sep=delimiter, header=0, usecols=idx, dtype=float, decimal=decimal,
                         skip_blank_lines=False, engine="c", index_col=False)
    except (ValueError, pd.errors.ParserError):
        _scan(lines, names, idx, trailing, delimiter, decimal, path)
        raise InputError("unreadable export", path=path) from None
    values = df[[df.columns[sorted(idx).index(i)] for i in idx]].to_numpy(dtype=float)
    line_no = np.arange(2, len(values) + 2)
    blank = np.array([not lines[i - 1].strip() for i in line_no]) if len(values) else np.zeros(0, bool)
    nan_rows = np.isnan(values).any(axis=1) & ~blank
    if nan_rows.any():
        _scan(lines, names, idx, trailing, delimiter, decimal, path)
        i = int(np.flatnonzero(nan_rows)[0])
        raise InputError("truncated line: a value is missing", path=path, line=int(line_no[i]))
    keep = ~blank
    if not keep.any():
        raise InputError("no data lines after the header", path=path)
    return values[keep], line_no[keep]


def _scan(lines, names, idx, trailing, delimiter, decimal, path):
    """Find the first bad line and raise an InputError naming it (used when the fast reader fails)."""
    width = len(names) + (1 if trailing else 0)
    for n, raw in enumerate(lines[1:], start=2):
        if not raw.strip():
            continue
        fields = raw.split(delimiter)
        if len(fields) > width and any(f.strip() for f in fields[width:]):
            raise InputError(f"{len(fields)} fields but the header has {width}; corrupt line", path=path, line=n)
        for i in idx:
            if i >= len(fields) or not fields[i].strip():
                raise InputError(f"truncated line: no value for {names[i]!r}", path=path, line=n)
            try:
                float(fields[i].strip().replace(decimal, "."))
            except ValueError:
                raise InputError(f"cannot read {fields[i].strip()!r} as a number in column {names[i]!r}",
                                 path=path, line=n) from None


def _check_time(t, line, path):
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise InputError("time is not a finite number", path=path, line=int(line[i]))
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise InputError(f"time {t[i]:g} s does not increase (previous line {t[i - 1]:g} s); "
                         f"corrupt or concatenated export", path=path, line=int(line[i]))
