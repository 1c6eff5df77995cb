"""The stage cache: a stage's key (content hashes of its inputs, its settings, the code), the lock file
``<processed>/pipeline.lock.json`` and why a stage is stale.

A stage is skipped when the content hash of its inputs (file bytes), the settings that reach it, the
package version and the hash of the package's sources (:func:`beadflow.provenance.code_hash`) equal
those recorded in the lock, and its outputs (the files beadflow wrote there) are intact.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from beadflow.errors import InputError
from beadflow.fileio import MANIFEST, read_manifest, sha256_file, write_json
from beadflow.provenance import code_hash, package_version, strip_volatile


# ------------------------------------------------------------------------------------------- stages
@dataclass
class Stage:
    """A unit of work: its inputs (files), settings, output folder, and the function that fills it."""

    name: str
    kind: str
    inputs: list
    params: dict
    out: Path
    body: Callable[[Path], None]
    after: list = field(default_factory=list)
    #: ``read(staging_folder) -> {input path: sha256}``: the hashes of the bytes the body parsed (they, not
    #: the hashes taken before it ran, key the cache: a file changed while it was read and later restored
    #: then makes the stage stale)
    read: Callable[[Path], dict] | None = None
    #: modules its body imports: imported before it is forked beside another stage (see ``engine.execute``)
    warm: tuple = ()

    def key(self, input_hashes: dict) -> str:
        blob = json.dumps({"stage": self.name, "inputs": input_hashes, "params": self.params,
                           "version": package_version(), "code": code_hash()}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()


def _files_of(folder: Path) -> list[Path]:
    """The output files in ``folder``: those its manifest lists (files a user added are not outputs),
    or, in a folder without one, every file not hidden."""
    m = read_manifest(folder)
    if m is not None:
        return sorted(folder / f for f in m["files"] if (folder / f).is_file() and not (folder / f).is_symlink())
    return sorted(p for p in folder.rglob("*") if p.is_file() and not p.name.startswith(".") and p.name != MANIFEST)


class Lock:
    """``pipeline.lock.json``: per stage, the key, input hashes, settings and output hashes last run."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self.data = json.loads(path.read_text()) if path.exists() else {}
        except (json.JSONDecodeError, OSError):
            self.data = {}  # a damaged lock only costs a rerun

    def get(self, name):
        return self.data.get(name)

    def set(self, name, entry):
        self.data[name] = entry
        write_json(self.path, self.data, sort_keys=True)


def _hash_inputs(stage: Stage, base: Path) -> dict:
    out = {}
    for f in stage.inputs:
        f = Path(f)
        files = _files_of(f) if f.is_dir() else [f]
        for p in files:
            if not p.exists():
                raise InputError(f"input of stage {stage.name} is missing (run the stages before it)", path=p)
            out[_rel(p, base)] = content_hash(p)
    return out


def content_hash(path: Path) -> str:
    """sha256 of what a file says: its bytes, or for a JSON file its data without the keys that change
    between identical reruns (timestamps, git state: ``provenance.VOLATILE_KEYS``) and in sorted key order,
    so that a rerun that only refreshed a timestamp does not make the stages after it stale."""
    if path.suffix == ".json":
        try:
            data = json.loads(path.read_bytes())
        except (ValueError, UnicodeDecodeError):
            return sha256_file(path)
        text = json.dumps(strip_volatile(data), sort_keys=True, separators=(",", ":"), allow_nan=True)
        return "json:" + hashlib.sha256(text.encode()).hexdigest()
    return sha256_file(path)


def _rel(p: Path, base: Path) -> str:
    try:
        return str(Path(p).resolve().relative_to(base))
    except ValueError:
        return str(Path(p).resolve())


def staleness(stage: Stage, lock: Lock, base: Path) -> tuple[bool, list[str], dict]:
    """Whether ``stage`` must run, the reasons, and its current input hashes."""
    try:
        inputs = _hash_inputs(stage, base)
    except InputError:
        return True, ["its inputs do not exist yet"], {}
    entry = lock.get(stage.name)
    if entry is None:
        return True, ["never run"], inputs
    reasons = []
    if entry.get("version") != package_version():
        reasons.append(f"package version changed ({entry.get('version')} -> {package_version()})")
    elif entry.get("code") != code_hash():
        reasons.append("code changed (the beadflow sources differ from the last run)")
    old_in = entry.get("inputs", {})
    changed = sorted(k for k in inputs if old_in.get(k) != inputs[k] and k in old_in)
    added = sorted(set(inputs) - set(old_in))
    removed = sorted(set(old_in) - set(inputs))
    if changed:
        reasons.append("input changed: " + ", ".join(changed[:5]) + (" ..." if len(changed) > 5 else ""))
    if added:
        reasons.append("new input: " + ", ".join(added[:5]))
    if removed:
        reasons.append("input gone: " + ", ".join(removed[:5]))
    old_p = entry.get("params", {})
    diff = sorted(_flat_diff(old_p, stage.params))
    if diff:
        reasons.append("settings changed: " + ", ".join(diff))
    outs = entry.get("outputs", {})
    if not stage.out.exists() or not outs:
        reasons.append("outputs missing")
    else:
        now = {_rel(p, base): sha256_file(p) for p in _files_of(stage.out)}
        if now != outs:
            reasons.append("outputs modified or incomplete")
    return bool(reasons), reasons, inputs


def _flat_diff(a: dict, b: dict, prefix="") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _flat_diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}")
    return out

