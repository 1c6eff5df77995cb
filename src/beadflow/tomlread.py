"""Typed reading of a TOML file against a schema, with errors that name the file, line and key.

A schema maps each table (dotted for nested tables, ``"simulate.artefacts"``) to its known keys,
``True`` for required and ``False`` for optional. :class:`TomlReader` checks on construction that
every table of the schema is present (unless listed as optional) and that no table holds an unknown
key (with a "did you mean" hint); its methods then read one dotted key each with a type check
(:meth:`~TomlReader.text`, :meth:`~TomlReader.boolean`, :meth:`~TomlReader.integer`,
:meth:`~TomlReader.datetime`, and quantities through a unit converter the caller gives).
Every error is an :class:`~beadflow.errors.InputError` with ``path``, ``key`` and, when the
source text is known, the ``line`` of the key.

This module sits at the bottom of the package (it imports only :mod:`beadflow.errors`), so any
layer may use it; unit parsing is passed in (``units=beadflow.units.to_si``) rather than imported.

>>> r = TomlReader.load("run.toml", {"bed": {"height": True}}, units=to_si)   # doctest: +SKIP
>>> r.positive("bed.height", "[length]")                                      # doctest: +SKIP
0.091
"""
from __future__ import annotations

import datetime as dt
import difflib
import re
import tomllib
from pathlib import Path

from beadflow.errors import InputError

_HEADER = re.compile(r"^\s*\[\s*(?P<name>[^\[\]]+?)\s*\]\s*(?:#.*)?$")
_ARRAY_HEADER = re.compile(r"^\s*\[\[\s*(?P<name>[^\[\]]+?)\s*\]\]\s*(?:#.*)?$")
_ASSIGN = re.compile(r"^\s*(?P<key>(?:[A-Za-z0-9_-]+|\"(?:[^\"\\]|\\.)*\"|'[^']*')"
                     r"(?:\s*\.\s*(?:[A-Za-z0-9_-]+|\"(?:[^\"\\]|\\.)*\"|'[^']*'))*)\s*=")
_PART = re.compile(r"[A-Za-z0-9_-]+|\"(?:[^\"\\]|\\.)*\"|'[^']*'")
_TOML_LINE = re.compile(r"at line (\d+)")


def _parts(dotted: str) -> tuple:
    out = []
    for p in _PART.findall(dotted):
        out.append(p[1:-1] if p[:1] in "\"'" else p)
    return tuple(out)


def key_line(text: str, key: str) -> int | None:
    """1-based line of ``key`` (dotted, ``"table.sub.name"``) in the TOML ``text``; None if not found.

    Finds ``name = ...`` under the header ``[table.sub]`` (or a dotted ``sub.name = ...`` under
    ``[table]``), or the header line itself when ``key`` names a table. Multi-line strings are
    skipped. A key written as an inline table is not found (None).
    """
    want = tuple(key.split("."))
    table: tuple = ()
    in_string = None
    for n, line in enumerate(text.splitlines(), start=1):
        if in_string:
            if in_string in line:
                in_string = None
            continue
        m = _ARRAY_HEADER.match(line) or _HEADER.match(line)
        if m:
            table = _parts(m["name"])
            if table == want:
                return n
            continue
        m = _ASSIGN.match(line)
        if m:
            if table + _parts(m["key"]) == want:
                return n
            rest = line[m.end():]
            for quote in ('"""', "'''"):
                if rest.count(quote) == 1:
                    in_string = quote
    return None


class TomlReader:
    """Reads dotted keys of parsed TOML against a schema.

    Parameters
    ----------
    data : dict
        The parsed TOML (:func:`tomllib.loads`).
    source : path-like or str, optional
        The file, for error messages.
    schema : dict
        ``{table: {key: required}}``; nested tables are dotted (``"a.b"``). A key of a table may
        itself be a table when that dotted name is in the schema.
    optional : sequence of str
        Tables that may be left out.
    defaults : dict, optional
        ``{"table.key": value}`` used when the key is absent.
    text : str, optional
        The source text, used to find the line of a key for error messages.
    units : callable, optional
        ``units(value, dimension, key=, path=, line=) -> float`` (e.g. :func:`beadflow.units.to_si`),
        needed by :meth:`quantity`, :meth:`positive` and :meth:`nonnegative`.
    check_tables : bool
        Check presence and unknown keys on construction (default True).

    Raises
    ------
    InputError
        A required table is missing, a table is not a table, or a key is unknown.
    """

    def __init__(self, data: dict, source, schema: dict, *, optional=(), defaults=None, text: str | None = None,
                 units=None, check_tables: bool = True):
        self.data, self.source, self.schema = data, source, schema
        self.defaults = dict(defaults or {})
        self.source_text = text
        self.units = units
        if not isinstance(data, dict):
            raise InputError("expected TOML tables", path=source)
        if check_tables:
            self._check(optional)

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_text(cls, text: str, source, schema: dict, **kwargs) -> "TomlReader":
        """Parse ``text`` and build a reader; a TOML syntax error names its line."""
        return cls(parse(text, source), source, schema, text=text, **kwargs)

    @classmethod
    def load(cls, path, schema: dict, **kwargs) -> "TomlReader":
        """Read and parse the UTF-8 file ``path`` (bytes read once) and build a reader."""
        text = read_toml_text(path)
        return cls.from_text(text, path, schema, **kwargs)

    def _check(self, optional) -> None:
        for table, known in self.schema.items():
            found = self.table(table)
            if found is None:
                if table not in optional:
                    raise InputError(f"missing table [{table}]", path=self.source, key=table)
                continue
            if not isinstance(found, dict):
                raise self.error(f"[{table}] must be a table", table)
            for k, v in found.items():
                if k not in known and not (isinstance(v, dict) and f"{table}.{k}" in self.schema):
                    near = difflib.get_close_matches(k, known, n=1)
                    hint = f"; did you mean '{near[0]}'?" if near else f"; known keys: {', '.join(known)}"
                    raise self.error(f"unknown key{hint}", f"{table}.{k}")

    # ---------------------------------------------------------------- errors
    def line(self, key: str) -> int | None:
        """Line of ``key`` in the source text (None without text or when not found)."""
        return key_line(self.source_text, key) if self.source_text is not None else None

    def error(self, message: str, key: str) -> InputError:
        """An :class:`InputError` naming the file, the line of ``key`` and ``key``."""
        return InputError(message, path=self.source, line=self.line(key), key=key)

    # ---------------------------------------------------------------- values
    def table(self, name: str):
        """The table (or value) at dotted ``name``, or None."""
        node = self.data
        for part in name.split("."):
            if not isinstance(node, dict) or part not in node:
                return None
            node = node[part]
        return node

    def has(self, key: str) -> bool:
        """True when ``key`` is present in the file (defaults do not count)."""
        return self.table(key) is not None

    def raw(self, key: str, required: bool = True):
        """The value at ``key`` as parsed (else its default; None if optional and absent)."""
        table, _, name = key.rpartition(".")
        found = self.table(table) if table else self.data
        value = found.get(name) if isinstance(found, dict) else None
        if value is None and key in self.defaults:
            value = self.defaults[key]
        if value is None and required:
            raise InputError("missing required key", path=self.source, key=key)
        return value

    def text(self, key: str, required: bool = True):
        """A non-empty string (a TOML date is given back in ISO form)."""
        v = self.raw(key, required)
        if v is None:
            return None
        if isinstance(v, (dt.date, dt.datetime)):
            return v.isoformat()
        if not isinstance(v, str) or not v.strip():
            raise self.error(f"expected a non-empty string, got {v!r}", key)
        return v

    def boolean(self, key: str, required: bool = True):
        """``true`` or ``false``."""
        v = self.raw(key, required)
        if v is None:
            return None
        if not isinstance(v, bool):
            raise self.error(f"expected true or false, got {v!r}", key)
        return v

    def integer(self, key: str, required: bool = True, *, minimum: int | None = None):
        """An integer (not a boolean), at least ``minimum`` when given."""
        v = self.raw(key, required)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(f"expected an integer, got {v!r}", key)
        if minimum is not None and v < minimum:
            raise self.error(f"must be at least {minimum}, got {v!r}", key)
        return v

    def datetime(self, key: str, required: bool = True):
        """A local date-time (TOML date-time or an ISO 8601 string); a time zone is dropped."""
        v = self.raw(key, required)
        if v is None:
            return None
        if isinstance(v, dt.datetime):
            return v.replace(tzinfo=None)
        if isinstance(v, str):
            try:
                return dt.datetime.fromisoformat(v.strip()).replace(tzinfo=None)
            except ValueError:
                pass
        raise self.error(f"expected an ISO 8601 local time such as '2025-03-14T10:02:00', got {v!r}", key)

    def quantity(self, key: str, dimension: str, required: bool = True):
        """A value with units (``"91 mm"``) as an SI float, through the ``units`` converter."""
        v = self.raw(key, required)
        if v is None:
            return None
        if self.units is None:
            raise TypeError("this TomlReader has no unit converter (pass units=beadflow.units.to_si)")
        return self.units(v, dimension, key=key, path=self.source, line=self.line(key))

    def positive(self, key: str, dimension: str, required: bool = True):
        """A quantity that must be > 0."""
        v = self.quantity(key, dimension, required)
        if v is not None and not v > 0:
            raise self.error(f"must be positive, got {self.raw(key)!r}", key)
        return v

    def nonnegative(self, key: str, dimension: str, required: bool = True):
        """A quantity that must be >= 0."""
        v = self.quantity(key, dimension, required)
        if v is not None and v < 0:
            raise self.error(f"must not be negative, got {self.raw(key)!r}", key)
        return v


def read_toml_text(path) -> str:
    """The UTF-8 text of a TOML file (read once).

    Raises
    ------
    InputError
        The file does not exist, is not a regular file (a folder, a FIFO, a device), or is not UTF-8.
    """
    from beadflow.fileio import read_regular

    path = Path(path)
    data = read_regular(path, "a TOML file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path.name} must be UTF-8 text", path=path) from None


def parse(text: str, source=None) -> dict:
    """:func:`tomllib.loads` with a syntax error as an InputError naming the file and line."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = _TOML_LINE.search(str(exc))
        raise InputError(f"malformed TOML: {exc}", path=source, line=int(m.group(1)) if m else None) from None


__all__ = ["TomlReader", "key_line", "parse", "read_toml_text"]
