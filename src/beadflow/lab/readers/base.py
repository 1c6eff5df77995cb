"""What every reader returns, and the text handling they share.

A pressure reader returns a :class:`PressureLog`; a balance reader a :class:`BalanceLog`. Times,
pressures and masses are SI floats; balance readings keep their status (stable, unstable,
overload, ...) so that only stable ones enter a fit while the others are counted.
"""
from __future__ import annotations

import codecs
import datetime as dt
import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from beadflow.errors import InputError
from beadflow.fileio import read_regular

#: Balance reading status codes.
STABLE, UNSTABLE, OVERLOAD, UNDERLOAD, ERROR, BUSY = range(6)
STATUS_NAMES = ("stable", "unstable", "overload", "underload", "error", "busy")
#: Bytes parsed between two progress reports (and the size of the pieces long logs are parsed in).
CHUNK = 8 << 20
#: Largest mass a balance can read, kg (beyond any bench or floor balance): a reading past it is a corrupt
#: line, left out and named, never taken for a beaker filling or emptying.
MAX_MASS_KG = 1000.0
#: Largest pressure a controller can read or set, Pa (100 bar, ten times the largest bench controllers):
#: a non-finite or larger sample is a corrupt line, left out and named.
MAX_PRESSURE_PA = 1e7
#: Lines quoted in a note about left-out readings.
QUOTED = 5


@dataclass
class PressureLog:
    """A pressure-controller export.

    Attributes
    ----------
    t : ndarray
        Seconds since the start of recording (the pressure clock).
    read, target : ndarray
        Read and target pressure of the chosen channel, Pa (``target`` None without a target column).
    columns : dict
        Header names used: ``{"time": ..., "read": ..., "target": ...}``.
    """

    path: Path
    dialect: str
    encoding: str
    t: np.ndarray
    read: np.ndarray
    target: np.ndarray | None
    columns: dict
    header: list = field(default_factory=list)
    sha256: str | None = None
    size: int | None = None
    #: ``(line, text)`` of the samples left out as beyond what a controller can read (non-finite or
    #: above :data:`MAX_PRESSURE_PA` in magnitude)
    implausible: list = field(default_factory=list)

    def note(self) -> str | None:
        """A warning naming the left-out samples' lines, or None."""
        return implausible_note(self.path, self.implausible, f"pressure samples beyond {MAX_PRESSURE_PA:g} Pa or "
                                "not finite (no controller reads them)")


@dataclass
class BalanceLog:
    """A balance log: one entry per line that carries a reading or a status.

    Attributes
    ----------
    time : ndarray
        Time stamps, seconds after ``origin`` (absolute stamps) or as logged (relative stamps,
        ``origin`` None).
    mass : ndarray
        Mass in kg, NaN where the line carries none (overload, error, busy).
    status : ndarray of int
        One of :data:`STABLE`, :data:`UNSTABLE`, :data:`OVERLOAD`, :data:`UNDERLOAD`, :data:`ERROR`,
        :data:`BUSY`.
    line : ndarray of int
        1-based line numbers in the file.
    """

    path: Path
    dialect: str
    encoding: str
    time: np.ndarray
    mass: np.ndarray
    status: np.ndarray
    line: np.ndarray
    origin: dt.datetime | None
    sha256: str | None = None
    size: int | None = None
    #: ``(line, text)`` of the readings left out (status :data:`ERROR`) as beyond what a balance can read
    implausible: list = field(default_factory=list)

    def note(self) -> str | None:
        """A warning naming the left-out readings' lines, or None."""
        return implausible_note(self.path, self.implausible, f"balance readings beyond {MAX_MASS_KG:g} kg or not "
                                "finite (no balance reads them)")

    def counts(self) -> dict:
        """Number of lines of each status, by name."""
        return {name: int(np.sum(self.status == code)) for code, name in enumerate(STATUS_NAMES)}


def implausible_note(path, found, what: str) -> str | None:
    """``<file>: N <what> left out: line 12 (reading), ...`` for the ``(line, text)`` pairs ``found``."""
    if not found:
        return None
    shown = ", ".join(f"line {n} ({v})" for n, v in found[:QUOTED])
    more = f" and {len(found) - QUOTED} more" if len(found) > QUOTED else ""
    return f"{Path(path).name}: {len(found)} {what} left out: {shown}{more}"


def read_text(path) -> tuple[str, str]:
    """Decode a log file: UTF-8 if it is valid UTF-8, else latin-1 (cp1252 exports; ``0xB5`` is the micro sign).

    Raises
    ------
    InputError
        The file does not exist, is a folder, or is empty.
    """
    path = Path(path)
    data = read_regular(path, "a log file")
    if not data.strip():
        raise InputError("the file is empty", path=path)
    head = data[:4096]
    control = sum(1 for b in head if b < 32 and b not in (9, 10, 13))
    if control > 0.1 * len(head):
        raise InputError("looks like a binary file, expected a text log", path=path)
    try:
        return data.decode("utf-8-sig"), "utf-8"
    except UnicodeDecodeError:
        return data.decode("latin-1"), "latin-1"


@dataclass(frozen=True)
class RawFile:
    """A log file's bytes, read once: what is parsed is what :attr:`sha256` describes.

    Attributes
    ----------
    path : Path
    data : bytes
        The whole file.
    sha256 : str
        Hex digest of ``data``.
    encoding : str
        ``"utf-8"`` when ``data`` is valid UTF-8 (a byte-order mark is skipped), else ``"latin-1"``.
    start : int
        Offset of the text in ``data`` (3 after a UTF-8 byte-order mark, else 0).
    """

    path: Path
    data: bytes = field(repr=False)
    sha256: str
    encoding: str
    start: int = 0

    @property
    def size(self) -> int:
        return len(self.data)

    def text(self) -> str:
        """The whole file decoded (for short files and error reports)."""
        return self.data[self.start:].decode(self.encoding)

    def head(self, n: int = 1 << 16) -> str:
        """The first ``n`` bytes decoded (a cut character at the end is dropped)."""
        return self.data[self.start:self.start + n].decode(self.encoding, errors="ignore")

    def chunks(self, progress=None, size: int | None = None):
        """Yield ``(first_line_number, lines)`` over pieces of about ``size`` bytes (default :data:`CHUNK`),
        cut after a line end, with line numbers as ``text().splitlines()`` counts them. ``progress(done,
        total)`` is called with the bytes parsed after each piece."""
        line = 1
        for text in self.pieces(progress, size):
            lines = text.splitlines()
            yield line, lines
            line += len(lines)

    def pieces(self, progress=None, size: int | None = None):
        """Yield the decoded text of consecutive pieces of about ``size`` bytes, each ending with a line end
        (but the last), calling ``progress(done, total)`` after each."""
        size = CHUNK if size is None else size
        data, n, pos = self.data, len(self.data), self.start
        while pos < n:
            end = data.find(b"\n", min(pos + size, n) - 1)
            end = n if end < 0 else end + 1
            text = data[pos:end].decode(self.encoding)
            pos = end
            yield text
            if progress is not None:
                progress(pos, n)


def read_raw(path) -> RawFile:
    """Read a log file once: its bytes, their sha256 and the encoding (UTF-8 if valid, else latin-1).

    Raises
    ------
    InputError
        The file does not exist, is a folder, cannot be read, is empty, or looks binary.
    """
    path = Path(path)
    data = read_regular(path, "a log file")
    if not data[:1 << 16].strip() and not data.strip():
        raise InputError("the file is empty", path=path)
    head = data[:4096]
    control = sum(1 for b in head if b < 32 and b not in (9, 10, 13))
    if control > 0.1 * len(head):
        raise InputError("looks like a binary file, expected a text log", path=path)
    start = 3 if data.startswith(codecs.BOM_UTF8) else 0
    decoder = codecs.getincrementaldecoder("utf-8")()
    encoding = "utf-8"
    view = memoryview(data)
    try:
        for i in range(start, len(data), CHUNK):
            decoder.decode(view[i:i + CHUNK])
        decoder.decode(b"", final=True)
    except UnicodeDecodeError:
        encoding, start = "latin-1", 0
    return RawFile(path=path, data=data, sha256=hashlib.sha256(data).hexdigest(), encoding=encoding, start=start)


def line_texts(raw: RawFile, wanted) -> dict:
    """The text of the lines numbered ``wanted`` (1-based) of ``raw``."""
    wanted = sorted(set(int(w) for w in wanted))
    out, i = {}, 0
    for first, lines in raw.chunks():
        while i < len(wanted) and wanted[i] < first + len(lines):
            out[wanted[i]] = lines[wanted[i] - first]
            i += 1
        if i == len(wanted):
            break
    return out


def normalise_name(name: str) -> str:
    """Header name with runs of white space collapsed, for matching user patterns."""
    return " ".join(str(name).split())


def match_column(names, pattern: str, *, what: str, path, key: str | None = None, among=None) -> str:
    """The one header name matching ``pattern``.

    A pattern with ``*``, ``?`` or ``[`` is a shell-style glob of the whole name; otherwise it
    matches as a case-insensitive substring. White space runs count as one space on both sides.

    Raises
    ------
    InputError
        No column or several columns match.
    """
    import fnmatch

    pat = normalise_name(pattern).lower()
    pool = list(names if among is None else among)
    glob = any(c in pattern for c in "*?[")
    hits = [n for n in pool if (fnmatch.fnmatchcase(normalise_name(n).lower(), pat) if glob
                                else pat in normalise_name(n).lower())]
    if len(hits) == 1:
        return hits[0]
    listed = ", ".join(repr(n) for n in pool)
    if not hits:
        raise InputError(f"no {what} column matches {pattern!r}; columns: {listed}", path=path, key=key)
    raise InputError(f"{pattern!r} matches several {what} columns ({', '.join(map(repr, hits))}); "
                     f"make the pattern more specific", path=path, key=key)


_ISO = re.compile(r"^\d{4}-\d{2}-\d{2}[ T]\d{2}:\d{2}:\d{2}(?:[.,]\d+)?$")
_DOTTED = re.compile(r"^\d{2}\.\d{2}\.\d{4} \d{2}:\d{2}:\d{2}(?:[.,]\d+)?$")
#: A time stamp at the start of a line: ISO date-time, dd.mm.yyyy date-time, or seconds.
STAMP = (r"(?P<stamp>\d{4}-\d{2}-\d{2}[ T]\d{2}:\d{2}:\d{2}(?:[.,]\d+)?"
         r"|\d{2}\.\d{2}\.\d{4} \d{2}:\d{2}:\d{2}(?:[.,]\d+)?|\d+(?:\.\d+)?)")


def parse_stamps(stamps, lines, path, first: str | None = None,
                 origin: dt.datetime | None = None) -> tuple[np.ndarray, dt.datetime | None]:
    """Turn time-stamp strings into seconds.

    Date-times (``2025-03-14 10:02:11.250``, ``14.03.2025 10:02:11``) become seconds after the
    midnight before the first stamp, returned as ``origin``; plain numbers are seconds as logged
    (``origin`` None). All stamps of a file must have the form of the first. A file parsed in
    pieces passes the file's ``first`` stamp and the ``origin`` found for its first piece.
    """
    import pandas as pd

    stamps = list(stamps)
    first = stamps[0] if first is None else first
    rx = _ISO if _ISO.match(first) else _DOTTED if _DOTTED.match(first) else None
    if rx is None:
        try:
            return np.array(stamps, dtype=float), None
        except ValueError:
            bad = next(i for i, s in enumerate(stamps) if not _is_float(s))
            _odd_stamp(stamps, lines, bad, path, first)
    bad = next((i for i, s in enumerate(stamps) if not rx.match(s)), None)
    if bad is not None:
        _odd_stamp(stamps, lines, bad, path, first)
    if rx is _DOTTED:
        stamps = [f"{s[6:10]}-{s[3:5]}-{s[0:2]}{s[10:]}" for s in stamps]
    iso = pd.Series([s.replace("T", " ", 1).replace(",", ".") for s in stamps])
    try:
        ts = pd.to_datetime(iso, format="ISO8601")
    except (ValueError, OverflowError):
        for i, s in enumerate(iso):
            try:
                pd.Timestamp(s)
            except (ValueError, OverflowError):
                raise InputError(f"time stamp {stamps[i]!r} is not a valid date and time",
                                 path=path, line=int(lines[i])) from None
        raise
    if origin is None:
        origin = ts.iloc[0].to_pydatetime().replace(hour=0, minute=0, second=0, microsecond=0)
    secs = (ts - pd.Timestamp(origin)).dt.total_seconds().to_numpy(dtype=float)
    return secs, origin


def _odd_stamp(stamps, lines, i, path, first=None):
    raise InputError(f"time stamp {stamps[i]!r} is not in the form of the first line's ({first or stamps[0]!r})",
                     path=path, line=int(lines[i]))


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False
