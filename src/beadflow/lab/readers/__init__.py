"""Readers for the instrument logs of a run, with dialect detection and ``run.toml`` overrides.

``read_pressure(scene)`` and ``read_balance(scene)`` pick the dialect from (in order) the
``dialect`` argument, the run's ``[dialect]`` table, and detection from the file's first lines.
"""
from __future__ import annotations

from beadflow.errors import InputError
from beadflow.lab.readers import balance as _balance
from beadflow.lab.readers.base import (BUSY, ERROR, OVERLOAD, STABLE, STATUS_NAMES, UNDERLOAD, UNSTABLE, BalanceLog,
                                       PressureLog, RawFile, read_raw)
from beadflow.lab.readers.esi import looks_like_esi, read_esi

PRESSURE_DIALECTS = ("esi",)
BALANCE_DIALECTS = _balance.DIALECTS

__all__ = ["read_pressure", "read_balance", "read_raw", "RawFile", "detect_balance_dialect", "PressureLog", "BalanceLog", "read_esi",
           "STABLE", "UNSTABLE", "OVERLOAD", "UNDERLOAD", "ERROR", "BUSY", "STATUS_NAMES",
           "PRESSURE_DIALECTS", "BALANCE_DIALECTS"]

detect_balance_dialect = _balance.detect


def read_pressure(scene, dialect: str | None = None, *, progress=None) -> PressureLog:
    """The pressure export of ``scene`` (a :class:`~beadflow.lab.scene.Scene`), read channel as in ``[pressure]``.

    The file is read once; the log's ``sha256`` is of the bytes parsed. ``progress(done, total)`` gets
    the bytes parsed so far.
    """
    path = scene.pressure_path
    dialect = dialect or scene.dialect.get("pressure")
    raw = read_raw(path)
    if dialect is None:
        if not looks_like_esi(raw.head(1 << 16)):
            raise InputError("not an Elveflow ESI export (expected a 'Time [s]' column then '<name>(Read)[unit]' "
                             "columns, tab-separated); set [dialect] pressure if it is one", path=path, line=1)
        dialect = "esi"
    if dialect not in PRESSURE_DIALECTS:
        raise InputError(f"unknown pressure dialect {dialect!r}; allowed: {', '.join(PRESSURE_DIALECTS)}",
                         path=scene.source, key="dialect.pressure")
    return read_esi(path, read_column=scene.read_column, target_column=scene.target_column,
                    delimiter=scene.dialect.get("pressure_delimiter", "\t"),
                    decimal=scene.dialect.get("pressure_decimal", "."), raw=raw, progress=progress)


def read_balance(scene, dialect: str | None = None, *, skip_bad_lines: bool = False, progress=None) -> BalanceLog:
    """The balance log of ``scene``, in ``dialect`` (else ``[dialect] balance``, else detected); read once."""
    path = scene.balance_path
    raw = read_raw(path)
    d = scene.dialect
    csv = {k: d[f"balance_{k}"] for k in ("delimiter", "decimal", "time_column", "mass_column")
           if f"balance_{k}" in d}
    return _balance.read_balance(path, dialect or d.get("balance"), raw=raw, skip_bad_lines=skip_bad_lines,
                                 progress=progress, **csv)
