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
from beadflow.lab.readers import base
from beadflow.lab.readers.base import PressureLog, RawFile, match_column, normalise_name, read_raw
from beadflow.units import unit_factor_to_si

_TIME = re.compile(r"^\s*Time\s*\[(?P<unit>[^\]]*)\]\s*$", re.IGNORECASE)
_CHANNEL = re.compile(r"^(?P<name>.*?)\s*\(\s*(?P<kind>Read|Target)\s*\)\s*\[(?P<unit>[^\]]*)\]\s*$", re.IGNORECASE)


def looks_like_esi(text: str) -> bool:
    """True when the first line is an ESI header (``Time [..]`` then ``(Read)``/``(Target)`` columns)."""
    first = text.split("\n", 1)[0].rstrip("\r")
    fields = [f for f in first.split("\t") if f.strip()]
    return bool(fields) and bool(_TIME.match(fields[0])) and any(_CHANNEL.match(f) for f in fields[1:])


def read_esi(path, *, read_column: str, target_column: str | None = None, delimiter: str = "\t",
             decimal: str = ".", pair_target: bool = True, raw: RawFile | None = None, progress=None) -> PressureLog:
    """Read one channel of an ESI export.

    The file is read once (``raw``, else read here); the data lines are parsed in pieces by pandas' C
    reader, only the columns used are kept, so that memory stays a few times the columns' size.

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
    raw : RawFile, optional
        The file's bytes, when already read.
    progress : callable, optional
        ``progress(bytes_parsed, bytes_total)``.

    Returns
    -------
    PressureLog
        Times in s, pressures in Pa; ``sha256`` of the bytes parsed.

    Raises
    ------
    InputError
        Missing or ambiguous columns, units that are not a time or a pressure, unreadable, truncated
        or out-of-order lines, or no data.
    """
    path = Path(path)
    if raw is None:
        raw = read_raw(path)
    data = raw.data
    end = data.find(b"\n", raw.start)
    end = len(data) if end < 0 else end + 1
    first = data[raw.start:end].decode(raw.encoding).rstrip("\r\n")
    names = [h.strip() for h in first.split(delimiter)]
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
    if not _NONBLANK.search(data, end):
        raise InputError("no data lines after the header", path=path)
    data_, line_no = _parse(raw, end, names, idx, trailing, delimiter, decimal, path, progress)
    t = data_[:, 0] * factors[0]
    _check_time(t, line_no, path)
    p = data_[:, 1:] * np.asarray(factors[1:])
    with np.errstate(invalid="ignore"):
        bad = ~np.all(np.abs(p) <= base.MAX_PRESSURE_PA, axis=1)
    implausible = []
    if bad.any():  # a corrupt sample (inf, 1e300): left out and named, never averaged into a step
        idx = np.flatnonzero(bad)
        texts = base.line_texts(raw, set(int(n) for n in line_no[idx[:base.QUOTED]]))
        implausible = [(int(n), texts.get(int(n), "").strip()[:60]) for n in line_no[idx[:base.QUOTED]]] + \
            [(int(n), "") for n in line_no[idx[base.QUOTED:]]]
        if bad.all():
            raise InputError(f"no usable pressure samples: every one is beyond {base.MAX_PRESSURE_PA:g} Pa or not "
                             "finite", path=path, line=int(line_no[0]))
        t, p = t[~bad], p[~bad]
    return PressureLog(path=path, dialect="esi", encoding=raw.encoding, t=t, read=p[:, 0],
                       target=p[:, 1] if target else None,
                       columns={"time": names[0], "read": read, "target": target}, header=names, sha256=raw.sha256,
                       size=raw.size, implausible=implausible)


_NONBLANK = re.compile(rb"\S")


def _parse(raw, body, names, idx, trailing, delimiter, decimal, path, progress):
    """The used columns as floats (rows = data lines) and the 1-based line number of each row."""
    width = len(names) + (1 if trailing else 0)
    if _too_many_fields(raw.data, body, delimiter, width):
        _scan(raw, names, idx, trailing, delimiter, decimal, path)
    total = raw.size
    line_bytes = max(8, (body - raw.start))  # the header is about as long as a data line, or longer
    rows = max(100, base.CHUNK // line_bytes)
    n_lines = max(1, raw.data.count(b"\n", body) + 1)
    done = 0
    handle = io.BytesIO(raw.data)
    handle.seek(raw.start)
    pieces = []
    try:
        reader = pd.read_csv(handle, sep=delimiter, header=0, usecols=idx, dtype=float, decimal=decimal,
                             skip_blank_lines=False, engine="c", index_col=False, encoding=raw.encoding,
                             chunksize=rows)
        with reader:
            for chunk in reader:
                pieces.append(chunk[[chunk.columns[sorted(idx).index(i)] for i in idx]].to_numpy(dtype=float))
                done += len(chunk)
                if progress is not None:
                    progress(min(total, int(total * done / n_lines)), total)
    except (ValueError, pd.errors.ParserError):
        _scan(raw, names, idx, trailing, delimiter, decimal, path)
        raise InputError("unreadable export", path=path) from None
    if progress is not None:
        progress(total, total)
    values = np.concatenate(pieces) if pieces else np.zeros((0, len(idx)))
    del pieces
    line_no = np.arange(2, len(values) + 2)
    nan_rows = np.flatnonzero(np.isnan(values).any(axis=1))
    blank = np.zeros(len(values), dtype=bool)
    if nan_rows.size:
        texts = base.line_texts(raw, line_no[nan_rows])
        blank[nan_rows] = [not texts.get(int(n), "").strip() for n in line_no[nan_rows]]
        bad = nan_rows[~blank[nan_rows]]
        if bad.size:
            _scan(raw, names, idx, trailing, delimiter, decimal, path)
            raise InputError("truncated line: a value is missing", path=path, line=int(line_no[bad[0]]))
    keep = ~blank
    if not keep.any():
        raise InputError("no data lines after the header", path=path)
    if blank.any():
        return values[keep], line_no[keep]
    return values, line_no


def _too_many_fields(data, start, delimiter, width) -> bool:
    """True when some line holds ``width`` or more delimiters (counted with numpy, piece by piece)."""
    sep = delimiter.encode("latin-1")
    if len(sep) != 1:
        return True  # let the exact scan decide
    n = len(data)
    pos = start
    code = sep[0]
    while pos < n:
        end = data.find(b"\n", min(pos + base.CHUNK, n) - 1)
        end = n if end < 0 else end + 1
        arr = np.frombuffer(data, dtype=np.uint8, count=end - pos, offset=pos)
        breaks = np.flatnonzero(arr == 10)
        seps = np.flatnonzero(arr == code)
        bounds = np.concatenate([[0], breaks + 1, [len(arr)]])
        counts = np.diff(np.searchsorted(seps, bounds))
        if counts.size and counts.max() >= width:
            return True
        pos = end
    return False


def _scan(raw, names, idx, trailing, delimiter, decimal, path):
    """Find the first bad line and raise an InputError naming it (used when the fast reader fails)."""
    width = len(names) + (1 if trailing else 0)
    for first, lines in raw.chunks():
        for n, text in enumerate(lines, start=first):
            if n == 1 or not text.strip():
                continue
            fields = text.split(delimiter)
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
