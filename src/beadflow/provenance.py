"""Where a result came from: package and dependency versions, git state, platform.

Everything here is plain data (JSON-ready). Timestamps live only under the key ``"when"`` so that
reruns can be compared with it left out (:func:`strip_volatile`).
"""
from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path


DEPENDENCIES = ("numpy", "scipy", "lmfit", "pandas", "pint", "matplotlib", "click", "rich")
OPTIONAL = ("emcee", "dask", "distributed")

#: Keys whose values legitimately change between identical reruns.
VOLATILE_KEYS = ("when", "created_utc", "elapsed_s", "seconds", "git")


def package_version() -> str:
    from beadflow._version import __version__

    return __version__


@functools.cache
def code_hash() -> str:
    """sha256 of the beadflow package's sources (every ``.py`` file, by relative path and bytes).

    Part of every pipeline stage's cache key, so that a change to the code reruns the stages even
    when the version string stays the same. Computed once per process (about 100 small files).
    """
    pkg = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(pkg.rglob("*.py")):
        h.update(p.relative_to(pkg).as_posix().encode() + b"\0")
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def versions(extra=()) -> dict:
    """Versions of beadflow, Python and the dependencies that are installed."""
    out = {"beadflow": package_version(), "python": sys.version.split()[0]}
    for name in DEPENDENCIES + OPTIONAL + tuple(extra):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            if name in DEPENDENCIES:
                out[name] = "missing"
    return out


def machine() -> dict:
    return {"platform": platform.platform(), "machine": platform.machine(), "python_implementation": platform.python_implementation()}


def git_state(path=None) -> dict:
    """Commit and dirty flag of the git work tree holding ``path`` (or of the package); ``{}`` outside git."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    where = where if where.is_dir() else where.parent

    def git(*args):
        return subprocess.run(["git", *args], cwd=where, capture_output=True, text=True, timeout=10)

    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0:
            return {}
        status = git("status", "--porcelain", "--untracked-files=no")
        return {"commit": head.stdout.strip(), "dirty": bool(status.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {}


def now() -> str:
    """UTC timestamp, ISO 8601."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def record(path=None, **extra) -> dict:
    """A provenance record: versions, machine, git state, timestamp, and anything in ``extra``."""
    rec = {"versions": versions(), "machine": machine(), "git": git_state(path), "when": now()}
    rec.update(extra)
    return rec


def strip_volatile(obj):
    """A copy of a JSON-like object without the keys that change between identical reruns."""
    if isinstance(obj, dict):
        return {k: strip_volatile(v) for k, v in obj.items() if k not in VOLATILE_KEYS}
    if isinstance(obj, list):
        return [strip_volatile(v) for v in obj]
    return obj
