"""Balance logs: Kern classic print lines, MT-SICS-style replies, and CSV exports.

The balance sends no time stamps; the logging PC adds one to every line.

``kern``
    ``<stamp> <18-character reading>``, e.g. ``2025-03-14 10:02:11.250     +  12.345 g``. A reading
    is stable when its unit is present; ``=Overload=``, ``=Underload=`` and ``Error`` lines carry no mass.
``sics``
    ``<stamp> S S      12.345 g`` (stable), ``S D`` (dynamic), ``S I`` (busy), ``S +`` / ``S -``
    (over / under range); ``ES``, ``ET``, ``EL`` are error replies.
``csv``
    A header row naming a time column and a mass column, the unit in the mass header
    (``mass [g]``) or in a unit column (an empty unit marks an unstable Kern reading), optionally a
    status column (``S``/``ST``/``stable`` or ``D``/``US``/``unstable``, ``overload``, ``error``).

Stamps are ISO date-times, ``dd.mm.yyyy hh:mm:ss`` or plain seconds (see
:func:`~beadflow.lab.readers.base.parse_stamps`).
"""
from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pandas as pd

from beadflow.errors import InputError
from beadflow.lab.readers.base import (BUSY, ERROR, MAX_MASS_KG, OVERLOAD, QUOTED, STABLE, STAMP, UNDERLOAD, UNSTABLE,
                                       BalanceLog, RawFile, line_texts, match_column, parse_stamps, read_raw)
from beadflow.units import unit_factor_to_si

_LINE = re.compile(r"^\s*" + STAMP + r"[\s,;]+(?P<rest>.*?)\s*$")
_NUMBER = r"[+-]?\s*(?:\d+(?:\.\d*)?|\.\d+)"
_KERN = re.compile(r"^(?P<value>" + _NUMBER + r")\s*(?P<unit>[^\d\s.+-]\S*)?$")
_SICS = re.compile(r"^S\s+(?P<flag>[SDI+-])(?:\s+(?P<value>" + _NUMBER + r")\s*(?P<unit>\S+))?$")
_SICS_ERROR = re.compile(r"^(?:ES|ET|EL|S\s+[EL])$")
_WORDS = (
    (re.compile(r"^[=\-\s]*(?:overload|over|ol|h)[=\-\s]*$", re.IGNORECASE), OVERLOAD),
    (re.compile(r"^[=\-\s]*(?:underload|under|ul|lo|low|l)[=\-\s]*$", re.IGNORECASE), UNDERLOAD),
    (re.compile(r"^[=\-\s]*err(?:or)?\b.*$", re.IGNORECASE), ERROR),
    (re.compile(r"^[=\-\s]*busy[=\-\s]*$", re.IGNORECASE), BUSY),
)
_STATUS_WORDS = {"s": STABLE, "st": STABLE, "stable": STABLE, "1": STABLE, "true": STABLE, "yes": STABLE,
                 "d": UNSTABLE, "us": UNSTABLE, "unstable": UNSTABLE, "dynamic": UNSTABLE, "0": UNSTABLE,
                 "false": UNSTABLE, "no": UNSTABLE, "i": BUSY, "busy": BUSY, "+": OVERLOAD, "overload": OVERLOAD,
                 "-": UNDERLOAD, "underload": UNDERLOAD, "error": ERROR, "e": ERROR}
_SICS_FLAGS = {"S": STABLE, "D": UNSTABLE, "I": BUSY, "+": OVERLOAD, "-": UNDERLOAD}
DIALECTS = ("kern", "sics", "csv")
_TIME_WORDS = re.compile(r"time|date|stamp|zeit|datum|^t\b", re.IGNORECASE)
_MASS_WORDS = re.compile(r"mass|weight|gewicht|masse|reading|value|net|gross|brutto|netto", re.IGNORECASE)
_UNIT_WORDS = re.compile(r"^\s*(unit|units|einheit)\s*$", re.IGNORECASE)
_STATUS_COL = re.compile(r"^\s*(stable|stability|status|state|flag)\s*$", re.IGNORECASE)
_BRACKET_UNIT = re.compile(r"[\[(]\s*(?P<unit>[^\])]+?)\s*[\])]\s*$")


def detect(text: str) -> str | None:
    """``"kern"``, ``"sics"`` or ``"csv"`` from the first lines of a balance log; None if unclear."""
    lines = [ln for ln in text.splitlines()[:60] if ln.strip()]
    if not lines:
        return None
    if not _LINE.match(lines[0]) and any(d in lines[0] for d in ",;\t") and _TIME_WORDS.search(lines[0]):
        return "csv"
    votes = {"kern": 0, "sics": 0}
    for ln in lines:
        m = _LINE.match(ln)
        if not m:
            continue
        rest = m["rest"]
        if _SICS.match(rest) or _SICS_ERROR.match(rest):
            votes["sics"] += 1
        elif _KERN.match(rest) or any(rx.match(rest) for rx, _ in _WORDS):
            votes["kern"] += 1
    best = max(votes, key=votes.get)
    return best if votes[best] and votes[best] >= 0.8 * len(lines) else None


def read_balance(path, dialect: str | None = None, *, raw: RawFile | None = None, skip_bad_lines: bool = False,
                 progress=None, **csv_options) -> BalanceLog:
    """Read a balance log in ``dialect`` (detected when None).

    The file is read once (``raw``, else here) and the kern and sics dialects are parsed in pieces,
    so that memory holds the file's bytes and the arrays, not a list of its lines.

    Parameters
    ----------
    path : path-like
        The log.
    dialect : {"kern", "sics", "csv"}, optional
        Overrides detection.
    raw : RawFile, optional
        The file's bytes, when already read.
    skip_bad_lines : bool
        Count unreadable lines as errors instead of stopping at the first one (kern and sics).
    progress : callable, optional
        ``progress(bytes_parsed, bytes_total)``.
    **csv_options
        ``delimiter``, ``decimal``, ``time_column``, ``mass_column`` for the csv dialect.

    Raises
    ------
    InputError
        Unknown dialect, an unreadable or truncated line, an unknown unit, no readings.
    """
    path = Path(path)
    if raw is None:
        raw = read_raw(path)
    if dialect is None:
        dialect = detect(raw.head())
        if dialect is None:
            raise InputError("cannot tell the balance log's dialect (kern, sics or csv); set [dialect] balance "
                             "in run.toml or --balance-dialect", path=path)
    if dialect not in DIALECTS:
        raise InputError(f"unknown balance dialect {dialect!r}; allowed: {', '.join(DIALECTS)}", path=path,
                         key="dialect.balance")
    if dialect == "csv":
        log = _read_csv(path, raw.text(), raw.encoding, **csv_options)
        if progress is not None:
            progress(raw.size, raw.size)
    else:
        log = _read_lines(path, raw, dialect, skip_bad_lines, progress)
    log.sha256, log.size = raw.sha256, raw.size
    _leave_out_implausible(log, raw)
    return log


def _leave_out_implausible(log: BalanceLog, raw: RawFile) -> None:
    """Readings beyond what a balance can read (:data:`~beadflow.lab.readers.base.MAX_MASS_KG`, or not
    finite) become errors without a mass, recorded with their line (a corrupt line, not a beaker)."""
    with np.errstate(invalid="ignore"):
        bad = ((log.status == STABLE) | (log.status == UNSTABLE)) & ~(np.abs(log.mass) <= MAX_MASS_KG)
    if not bad.any():
        return
    idx = np.flatnonzero(bad)
    lines = line_texts(raw, log.line[idx[:QUOTED]])
    log.implausible = [(int(n), lines.get(int(n), "").strip()[:60]) for n in log.line[idx[:QUOTED]]] + \
        [(int(n), "") for n in log.line[idx[QUOTED:]]]
    log.mass = log.mass.copy()
    log.mass[idx] = np.nan
    log.status = log.status.copy()
    log.status[idx] = ERROR


def _read_lines(path, raw, dialect, skip_bad_lines, progress) -> BalanceLog:
    classify = _kern if dialect == "kern" else _sics
    units: dict = {}
    times, masses, codes, numbers = [], [], [], []
    state = {"first": None, "origin": None, "last": None}
    start = 1
    for text in raw.pieces(progress):
        lines = text.splitlines()
        got = _fast_piece(text, lines, start, dialect, units, path, state)
        if got is None:
            got = _slow_piece(lines, start, classify, dialect, units, path, skip_bad_lines, state)
        start += len(lines)
        if got is None:
            continue
        for store, value in zip((times, masses, codes, numbers), got):
            store.append(value)
    if not times:
        raise InputError("no balance readings", path=path)
    return BalanceLog(path=path, dialect=dialect, encoding=raw.encoding, time=np.concatenate(times),
                      mass=np.concatenate(masses), status=np.concatenate(codes), line=np.concatenate(numbers),
                      origin=state["origin"])


def _slow_piece(lines, start, classify, dialect, units, path, skip_bad_lines, state):
    """Line by line: every reading and status form of the dialect, and the exact message for a bad line."""
    stamps, mass, status, line_no = [], [], [], []
    last = state["last"]
    for n, text in enumerate(lines, start=start):
        if not text.strip():
            continue
        m = _LINE.match(text)
        got = classify(m["rest"], units, path, n) if m else None
        if got is None:
            if not (skip_bad_lines and (m or last is not None)):
                what = "no time stamp" if not m else f"not a {dialect} reading: {m['rest']!r}"
                raise InputError(f"unreadable line ({what}); truncated or corrupt?", path=path, line=n)
            got = (np.nan, ERROR)
        last = m["stamp"] if m else last
        stamps.append(last)
        mass.append(got[0])
        status.append(got[1])
        line_no.append(n)
    state["last"] = last
    if not stamps:
        return None
    line_no = np.asarray(line_no, dtype=int)
    first = stamps[0] if state["first"] is None else state["first"]
    fast = _fast_stamps(stamps, first, state["origin"])
    t, found = fast if fast is not None else parse_stamps(stamps, line_no, path, first=first, origin=state["origin"])
    state["first"] = first
    state["origin"] = found if state["origin"] is None else state["origin"]
    return t, np.asarray(mass, dtype=float), np.asarray(status, dtype=np.int8), line_no


_ISO_MS = re.compile(r"^\d{4}-\d{2}-\d{2}[ T]\d{2}:\d{2}:\d{2}\.\d{1,6}$")
_KERN_UNIT = re.compile(r"^[^\d\s.+-]\S*$")
_DECIMAL = re.compile(r"^\d+(?:\.\d*)?$|^\.\d+$")


def _fast_stamps(stamps, first, origin):
    """Seconds for ISO stamps with a decimal fraction, all in the form of ``first``, parsed by pandas in C;
    None (use :func:`parse_stamps`) for any other form or any stamp that does not parse."""
    if not _ISO_MS.match(first):
        return None
    fmt = "%Y-%m-%dT%H:%M:%S.%f" if first[10] == "T" else "%Y-%m-%d %H:%M:%S.%f"
    try:
        ts = pd.to_datetime(pd.Series(stamps, dtype=object), format=fmt, errors="coerce")
    except (ValueError, TypeError, OverflowError):
        return None
    if ts.isna().any():
        return None
    if origin is None:
        origin = ts.iloc[0].to_pydatetime().replace(hour=0, minute=0, second=0, microsecond=0)
    return (ts - pd.Timestamp(origin)).dt.total_seconds().to_numpy(dtype=float), origin


def _decimal(values) -> np.ndarray:
    """Which strings of an object array are plain decimals (digits with at most one point), in C loops."""
    v = np.asarray(values, dtype=str)
    digits = np.char.replace(v, ".", "", count=1)
    return np.char.isdigit(digits) & (np.char.str_len(digits) > 0)


def _matches(values, rx) -> np.ndarray:
    """``rx.match`` over an object array, evaluated once per distinct value."""
    uniq, inv = np.unique(values.astype(str), return_inverse=True)
    return np.array([bool(rx.match(u)) for u in uniq], dtype=bool)[inv] if len(uniq) else np.zeros(0, bool)


def _fast_piece(text, lines, start, dialect, units, path, state):
    """A piece read by pandas' C tokenizer and numpy, for the plain reading lines of kern and sics
    (``<stamp> [+|-] <value> [<unit>]``, ``<stamp> S S|D <value> <unit>``) with ISO stamps; status lines
    (overload, busy, error) go to the line classifier one by one. None (read the piece line by line, which
    gives the same result more slowly) when the piece holds anything else: another stamp form, a line the
    tokenizer splits differently, a reading in another form, a bad line, or several units."""
    import csv

    first_line = next((ln for ln in lines if ln.strip()), None)
    m = _LINE.match(first_line) if first_line is not None else None
    if m is None or not _ISO_MS.match(m["stamp"]):
        return None
    k = len(m["stamp"].split())
    width = k + 5
    try:
        df = pd.read_csv(io.StringIO(text), sep=r"\s+", header=None, names=list(range(width)), dtype=str,
                         engine="c", index_col=False, skip_blank_lines=False, na_filter=False, quoting=csv.QUOTE_NONE)
    except (ValueError, pd.errors.ParserError):
        return None
    if len(df) != len(lines):
        return None
    cols = [df[i].to_numpy(dtype=object) for i in range(width)]
    stamp = cols[0] if k == 1 else cols[0] + " " + cols[1]
    a, b, c, d, e = (cols[k + i] for i in range(5))
    blank = cols[0] == ""
    if dialect == "kern":
        signed = (a == "+") | (a == "-")
        value = np.where(signed, b, a)
        unit = np.where(signed, c, b)
        extra = np.where(signed, d, c)
        sign = np.where(a == "-", -1.0, 1.0)
        unsigned = value
        if not signed.all():  # a sign written onto the number ("+12.345 g")
            lead = np.array([v[:1] for v in value[~signed]], dtype=object)
            unsigned = value.copy()
            unsigned[~signed] = [v.lstrip("+-") for v in value[~signed]]
            sign[~signed] = np.where(lead == "-", -1.0, 1.0)
        plain = ~blank & (extra == "") & (e == "") & _decimal(unsigned) & _matches(unit, re.compile(
            r"^$|" + _KERN_UNIT.pattern))
        number = pd.to_numeric(pd.Series(np.where(plain, unsigned, "0"), dtype=object)).to_numpy(dtype=float)
    else:
        value, unit = c, d
        sign = np.ones(len(df))
        plain = ~blank & (a == "S") & ((b == "S") | (b == "D")) & (unit != "") & (e == "") & \
            (cols[width - 1] == "") & _decimal(np.array([v[1:] if v[:1] in "+-" else v for v in value], dtype=object))
        number = pd.to_numeric(pd.Series(np.where(plain, value, "0"), dtype=object)).to_numpy(dtype=float)
    units_seen = sorted(set(unit[plain].tolist()) - {""})
    if len(units_seen) > 1:
        return None
    classify = _kern if dialect == "kern" else _sics
    mass = np.full(len(df), np.nan)
    status = np.full(len(df), STABLE, dtype=np.int8)
    for i in np.flatnonzero(~plain & ~blank):
        mm = _LINE.match(lines[i])
        got = classify(mm["rest"], {}, path, start + int(i)) if mm else None
        if got is None or np.isfinite(got[0]):
            return None
        mass[i], status[i] = got
        stamp[i] = mm["stamp"]
    previous = units.get("_last", 1e-3)
    factor = None
    if units_seen:
        at = int(np.flatnonzero(plain & (unit == units_seen[0]))[0])
        factor = _factor(units_seen[0], units, path, start + at)
    if dialect == "kern":
        has_unit = unit != ""
        f = np.full(len(df), previous)
        stable_at = np.flatnonzero(plain & has_unit)
        if stable_at.size:
            f[stable_at[0]:] = factor
        mass[plain] = (sign * number * f)[plain]
        status[plain] = np.where(has_unit[plain], STABLE, UNSTABLE)
    elif factor is not None:
        mass[plain] = (number * factor)[plain]
        status[plain] = np.where(b[plain] == "D", UNSTABLE, STABLE)
    keep = ~blank
    if not keep.any():
        return None
    stamps = stamp[keep]
    first = stamps[0] if state["first"] is None else state["first"]
    fast = _fast_stamps(stamps, first, state["origin"])
    if fast is None:
        if factor is not None:
            units["_last"] = previous  # undo: the piece is read again line by line
        return None
    t, found = fast
    state.update(first=first, origin=found if state["origin"] is None else state["origin"], last=stamps[-1])
    return t, mass[keep], status[keep], np.arange(start, start + len(df))[keep]


def _kern(rest, units, path, n):
    m = _KERN.match(rest)
    if m:
        value = float(m["value"].replace(" ", ""))
        unit = m["unit"]
        if unit is None:
            return value * _last_factor(units), UNSTABLE
        return value * _factor(unit, units, path, n), STABLE
    for rx, code in _WORDS:
        if rx.match(rest):
            return np.nan, code
    return None


def _sics(rest, units, path, n):
    m = _SICS.match(rest)
    if m:
        code = _SICS_FLAGS[m["flag"]]
        if m["value"] is None:
            return np.nan, code
        return float(m["value"].replace(" ", "")) * _factor(m["unit"], units, path, n), code
    if _SICS_ERROR.match(rest):
        return np.nan, ERROR
    return None


def _factor(unit, units, path, n):
    if unit not in units:
        units[unit] = unit_factor_to_si(unit, "[mass]", path=path, line=n)
    units["_last"] = units[unit]
    return units[unit]


def _last_factor(units):
    """Unit-less (unstable) Kern readings are in the unit of the last stable reading (grams before any)."""
    return units.get("_last", 1e-3)


def _read_csv(path, text, encoding, delimiter=None, decimal=None, time_column=None, mass_column=None) -> BalanceLog:
    header = text.splitlines()[0]
    if delimiter is None:
        delimiter = max(",;\t", key=header.count)
        if not header.count(delimiter):
            raise InputError("no delimiter (',', ';' or tab) in the header line", path=path, line=1)
    if decimal is None:
        decimal = "," if delimiter == ";" and re.search(r"\d,\d", text[len(header):len(header) + 4000]) else "."
    try:
        df = pd.read_csv(io.StringIO(text), sep=delimiter, dtype=str, skip_blank_lines=False, keep_default_na=False,
                         engine="c", index_col=False)
    except (ValueError, pd.errors.ParserError) as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise InputError("corrupt line (more fields than the header)", path=path,
                         line=int(m.group(1)) if m else None) from None
    df.columns = [str(c).strip() for c in df.columns]
    names = [c for c in df.columns if c and not c.startswith("Unnamed:")]
    tcol = (match_column(names, time_column, what="time", path=path, key="dialect.balance_time_column")
            if time_column else _first(names, _TIME_WORDS, "time", path))
    mcol = (match_column(names, mass_column, what="mass", path=path, key="dialect.balance_mass_column")
            if mass_column else _first([c for c in names if c != tcol], _MASS_WORDS, "mass", path))
    ucol = next((c for c in names if _UNIT_WORDS.match(c)), None)
    scol = next((c for c in names if _STATUS_COL.match(c)), None)
    line_no = np.arange(2, len(df) + 2)
    raw_lines = text.splitlines()
    blank = np.array([not raw_lines[i - 1].strip() if i - 1 < len(raw_lines) else True for i in line_no], dtype=bool)
    df, line_no = df[~blank], line_no[~blank]
    if not len(df):
        raise InputError("no balance readings after the header", path=path)
    tvals = df[tcol].str.strip()
    if (tvals == "").any():
        i = int(np.flatnonzero((tvals == "").to_numpy())[0])
        raise InputError(f"truncated line: no value for {tcol!r}", path=path, line=int(line_no[i]))
    bracket = _BRACKET_UNIT.search(mcol)
    mvals = df[mcol].str.strip()
    number = pd.to_numeric(mvals.str.replace(decimal, ".", regex=False) if decimal != "." else mvals, errors="coerce")
    mass = number.to_numpy(dtype=float)
    status = np.full(len(df), STABLE, dtype=np.int8)
    units: dict = {}
    if ucol is not None:
        unit_text = df[ucol].str.strip().to_numpy()
        factor = np.empty(len(df))
        for i, u in enumerate(unit_text):
            factor[i] = _factor(u, units, path, int(line_no[i])) if u else _last_factor(units)
            if not u:
                status[i] = UNSTABLE
        mass = mass * factor
    elif bracket:
        mass = mass * unit_factor_to_si(bracket["unit"], "[mass]", path=path, line=1)
    else:
        raise InputError(f"no unit for the mass column {mcol!r}: write it as 'mass [g]' or add a 'unit' column",
                         path=path, line=1)
    if scol is not None:
        for i, word in enumerate(df[scol].str.strip().str.lower().to_numpy()):
            if word and status[i] == STABLE:
                if word not in _STATUS_WORDS:
                    raise InputError(f"unknown status {word!r} in column {scol!r}", path=path, line=int(line_no[i]))
                status[i] = _STATUS_WORDS[word]
    for i in np.flatnonzero(np.isnan(mass)):
        word = mvals.iloc[i]
        code = next((c for rx, c in _WORDS if word and rx.match(word)), None)
        if code is None and status[i] in (STABLE, UNSTABLE):
            what = "truncated line: no mass" if not word else f"cannot read {word!r} as a mass"
            raise InputError(what, path=path, line=int(line_no[i]))
        if code is not None:
            status[i] = code
    tnum = pd.to_numeric(tvals.str.replace(decimal, ".", regex=False) if decimal != "." else tvals, errors="coerce")
    if tnum.notna().all():
        tb = _BRACKET_UNIT.search(tcol)
        factor = unit_factor_to_si(tb["unit"], "[time]", path=path, line=1) if tb else 1.0
        time, origin = tnum.to_numpy(dtype=float) * factor, None
    else:
        time, origin = parse_stamps(tvals.to_list(), line_no, path)
    return BalanceLog(path=path, dialect="csv", encoding=encoding, time=time, mass=mass, status=status,
                      line=line_no, origin=origin)


def _first(names, rx, what, path):
    hit = next((c for c in names if rx.search(c)), None)
    if hit is None:
        raise InputError(f"no {what} column in the header ({', '.join(map(repr, names))}); name it in "
                         f"[dialect] balance_{what}_column", path=path, line=1)
    return hit
