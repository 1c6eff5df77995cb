"""Atomic output files, the ownership of output folders, and content hashes.

Every file is written to a temporary file in its folder and renamed into place, so an interrupted
run leaves either the old file or the new one, never half of one.

Ownership. beadflow records the files it writes in a folder's manifest, ``.beadflow.json``
(sorted names, no timestamps). It replaces or deletes only files listed there:

- :func:`atomic_dir` (a folder of outputs written together) writes into a folder it creates, an
  empty one, or one whose manifest says beadflow created it; any other existing folder is refused.
  The outputs are staged in a temporary folder beside it; a new folder then appears whole, an existing
  one gets each file moved into place, and the files it wrote last time and not this time are removed.
  Files a user added stay.
- :func:`write_bytes`, :func:`write_text` and :func:`write_json` (one file) never replace a file
  that no manifest lists.
- Nothing is written under a raw-data root: a folder registered with :func:`protected` (the
  pipeline's ``campaign.raw``), or a run folder (holding a ``run.toml``) that beadflow did not write.
  Single files and :func:`check_raw` also refuse any path with ``data/raw`` in it; a folder output
  may not contain a raw-data root either. No option overrides this.

Leftovers of killed runs (``.<name>.<pid>-*.tmp``, and the older ``..<name>.*.tmp.*.tmp``) are
removed by the next write of the same output once their process is gone.
"""
from __future__ import annotations

import contextlib
import errno
import glob
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

from beadflow.errors import OutputError

#: The manifest of an output folder: the files beadflow wrote there.
MANIFEST = ".beadflow.json"

_staging: set[Path] = set()     # staging folders of this process's open atomic_dir blocks
_protected: list[Path] = []     # raw-data roots registered with protected()
_legacy: set[Path] = set()      # earlier outputs without a manifest, approved by adopt_legacy()


def sha256_file(path) -> str:
    """Hex sha256 of a file's bytes."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _abs(path) -> Path:
    return Path(path).resolve()


# ------------------------------------------------------------------------------------------ manifest
def read_manifest(folder) -> dict | None:
    """The manifest of ``folder`` (``{"created": bool, "files": [...]}``), or None if it has none."""
    p = Path(folder) / MANIFEST
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return None  # unreadable: treated as absent (nothing is then replaced)
    if not isinstance(data, dict) or not isinstance(data.get("files"), list):
        return None
    return data


def _write_manifest(folder: Path, files, created: bool) -> None:
    data = {"written_by": "beadflow", "created": bool(created), "files": sorted(set(files))}
    _atomic_write(folder / MANIFEST, (json.dumps(data, indent=2) + "\n").encode())


def owned_files(folder) -> list[str]:
    """The files (relative paths) that beadflow's manifest lists in ``folder``."""
    m = read_manifest(folder)
    return list(m["files"]) if m else []


def is_owned(folder) -> bool:
    """Whether beadflow created ``folder`` (its manifest says so)."""
    m = read_manifest(folder)
    return bool(m and m.get("created"))


def adopt(folder, files=()) -> None:
    """Record ``folder`` as beadflow's, listing ``files`` (relative paths) as written by it.

    For outputs of an older beadflow that had no manifest, when the caller knows which files it
    wrote (the pipeline's lock lists them).
    """
    folder = Path(folder)
    _write_manifest(folder, set(owned_files(folder)) | {str(f) for f in files}, created=True)


def adopt_legacy(folder) -> None:
    """Let this process treat ``folder`` (an earlier output without a manifest) as beadflow's: files
    it writes again may replace their namesakes there; nothing else is removed."""
    _legacy.add(_abs(folder))


def make_dirs(folder) -> None:
    """Create ``folder`` and its missing parents, each with a manifest saying beadflow created it."""
    folder = Path(folder)
    missing = []
    p = folder
    while not p.exists():
        missing.append(p)
        if p.parent == p:
            break
        p = p.parent
    for d in reversed(missing):
        try:
            d.mkdir()
        except FileExistsError:
            continue
        os.chmod(d, 0o777 & ~_umask())
        if not _in_staging(d):
            _write_manifest(d, [], created=True)


def _in_staging(path) -> bool:
    if not _staging:
        return False
    p = _abs(path)
    return any(s == p or s in p.parents for s in _staging)


# ------------------------------------------------------------------------------------------ raw data
@contextlib.contextmanager
def protected(*roots):
    """Within the block, refuse every write under (or around) the raw-data folders ``roots``."""
    added = [_abs(r) for r in roots]
    _protected.extend(added)
    try:
        yield
    finally:
        for r in added:
            _protected.remove(r)


def _is_raw_run(folder: Path) -> bool:
    """A run folder beadflow did not write: it holds a run.toml that no manifest lists (an ingest
    output, holding a copy beside its ingest.json, is not one)."""
    if not (folder / "run.toml").is_file() or _abs(folder) in _legacy or (folder / "ingest.json").is_file():
        return False
    return "run.toml" not in owned_files(folder)


def raw_root(path, *, folder: bool = True, convention: bool = True) -> Path | None:
    """The raw-data root that ``path`` lies under (or, for a folder output, contains), or None.

    Roots: folders registered with :func:`protected`; run folders beadflow did not write; any
    ``data/raw`` folder (``convention=False`` allows writing under one, not replacing it).
    """
    p = _abs(path)
    for r in _protected:
        if p == r or r in p.parents or (folder and p in r.parents):
            return r
    chain = [p, *p.parents]
    if convention:
        for a in chain:
            if a.name == "raw" and a.parent.name == "data":
                return a
    if folder and ((p / "data" / "raw").is_dir() or (p.name == "data" and (p / "raw").is_dir())):
        return p / "raw" if p.name == "data" else p / "data" / "raw"
    for a in chain if folder else chain[1:]:
        if a.is_dir() and _is_raw_run(a):
            return a
    return None


def check_raw(path, *, folder: bool = True, convention: bool = True) -> None:
    """Refuse ``path`` as an output if it is under a raw-data root or (a folder) contains one."""
    r = raw_root(path, folder=folder, convention=convention)
    if r is None:
        return
    p = _abs(path)
    if p == r or r in p.parents:
        if r.name == "raw" and r.parent.name == "data" and r not in _protected:
            msg = "refusing to write under data/raw/ (raw data are read-only); choose another --out"
        else:
            msg = f"refusing to write into the raw data at {r} (raw data are read-only); choose another output folder"
    else:
        msg = f"refusing to write: this folder contains the raw data at {r}; choose another output folder"
    raise OutputError(msg, path=path)


# ------------------------------------------------------------------------------------------ checks
def probe_writable(path) -> None:
    """Check that ``path`` (a folder to write, existing or not) can be written, before long work.

    Creates and removes a temporary file in ``path`` if it exists and in the folder where it (or
    its staging folder) would be created; a permission or disk problem is an error naming the folder.
    """
    p = Path(path)
    where = [p] if p.is_dir() else []
    q = p.parent
    while not q.exists() and q.parent != q:
        q = q.parent
    where.append(q)
    for w in where:
        try:
            with tempfile.TemporaryFile(dir=w, prefix=".beadflow-probe."):
                pass
        except OSError as exc:
            raise OutputError(f"cannot write here ({exc.strerror or exc}); choose another output folder or "
                              "fix its permissions", path=w) from None


def claim_dir(path, what: str = "output") -> None:
    """Refuse ``path`` as a folder output unless it is new, empty, or beadflow's own (or an approved
    earlier output)."""
    p = Path(path)
    if not p.exists() and not p.is_symlink():
        return
    if not p.is_dir():
        raise OutputError("exists and is not a folder", path=p)
    if _in_staging(p) or is_owned(p) or _abs(p) in _legacy:
        return
    if any(p.iterdir()):
        raise OutputError(f"exists, is not empty and is not an earlier {what} (beadflow did not create it: no "
                          f"{MANIFEST}); beadflow writes only into folders it created, so choose a new or empty "
                          "folder", path=p)


def _clean_leftovers(path: Path) -> None:
    """Remove the staging folders and temporary files that killed runs left beside ``path``."""
    parent = path.parent
    if not parent.is_dir():
        return
    name = glob.escape(path.name)
    for pattern in (f".{name}.*.tmp", f"..{name}.*.tmp*", f".{name}.old-*"):
        for p in parent.glob(pattern):
            if _abs(p) in _staging or _alive(p.name[len(path.name) + 2:]):
                continue
            with contextlib.suppress(OSError):
                shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()


def _alive(tail: str) -> bool:
    """Whether the process whose id starts ``tail`` (``<pid>-...``) still runs."""
    head = tail.split("-", 1)[0]
    if not head.isdigit():
        return False
    pid = int(head)
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ------------------------------------------------------------------------------------------ files
def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it owner-only; outputs follow the umask
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _claim_file(path: Path) -> None:
    check_raw(path, folder=False)
    folder = path.parent
    if not folder.exists():
        make_dirs(folder)
        return
    if not folder.is_dir():
        raise OutputError("is not a folder", path=folder)
    _clean_leftovers(path)
    if (path.exists() or path.is_symlink()) and path.name not in owned_files(folder) and _abs(folder) not in _legacy:
        raise OutputError("exists and was not written by beadflow (its folder's .beadflow.json does not list it); "
                          "it is not replaced: move it away or choose another name", path=path)


def _record(path: Path) -> None:
    folder = path.parent
    m = read_manifest(folder)
    if m is None:
        others = [p for p in folder.iterdir() if p.name not in (MANIFEST, path.name) and not p.name.startswith(".")]
        _write_manifest(folder, [path.name], created=not others)
    elif path.name not in m["files"]:
        _write_manifest(folder, m["files"] + [path.name], created=m.get("created", False))


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (refused under raw data or over a file beadflow did not write)."""
    path = Path(path)
    staged = _in_staging(path)
    if not staged:
        _claim_file(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(path, data)
    if not staged:
        _record(path)
    return path


def write_text(path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically."""
    return write_bytes(path, text.encode(encoding))


def read_json(path, schema: str, missing: str) -> dict:
    """Read a JSON file beadflow wrote and check its ``schema``; ``missing`` is the message when it is absent.

    Raises
    ------
    InputError
        No such file (``missing``), not JSON, or another schema (all naming the file).
    """
    from beadflow.errors import InputError

    path = Path(path)
    if not path.exists():
        raise InputError(missing, path=path.parent)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise InputError(f"unreadable {path.name}: {exc}", path=path) from None
    if not isinstance(d, dict) or d.get("schema") != schema:
        found = d.get("schema") if isinstance(d, dict) else None
        raise InputError(f"schema {found!r}, expected {schema!r}", path=path)
    return d


def write_json(path, obj, **kwargs) -> Path:
    """Write ``obj`` as indented JSON, atomically; NaN and infinity are refused."""
    kwargs.setdefault("indent", 2)
    kwargs.setdefault("sort_keys", False)
    return write_text(path, json.dumps(obj, allow_nan=False, **kwargs) + "\n")


# ------------------------------------------------------------------------------------------ folders
def _files_in(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")
                  if (p.is_file() or p.is_symlink()) and p.name != MANIFEST)


def _remove_empty_dirs(folder: Path, rel: str) -> None:
    d = (folder / rel).parent
    while d != folder and folder in d.parents:
        try:
            d.rmdir()
        except OSError:
            return
        d = d.parent


@contextlib.contextmanager
def atomic_dir(path):
    """Yield a temporary folder whose files, on success, become the outputs in ``path``.

    ``path`` must be new, empty, or a folder beadflow created (see the module notes); it may not be
    under or around raw data (a new folder under ``data/raw/`` is allowed: simulated runs). A new or
    empty ``path`` appears whole; an existing one has each file moved into place, then the files it
    held from the last write and not this one are removed. Files beadflow did not write stay.
    Inside an open :func:`atomic_dir`, a nested one for its own staging folder simply yields it.
    """
    path = Path(path)
    if _in_staging(path):
        yield path
        return
    check_raw(path, convention=False)
    claim_dir(path)
    _clean_leftovers(path)
    make_dirs(path.parent)
    probe_writable(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.{os.getpid()}-", suffix=".tmp", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    key = _abs(tmp)
    _staging.add(key)
    try:
        yield tmp
        _staging.discard(key)
        _commit(tmp, path)
    finally:
        _staging.discard(key)
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _commit(tmp: Path, path: Path) -> None:
    for m in tmp.rglob(MANIFEST):
        m.unlink()
    new = _files_in(tmp)
    if not path.exists() or (path.is_dir() and not any(path.iterdir())):
        _write_manifest(tmp, new, created=True)
        os.replace(tmp, path)  # rename(2) may replace an empty folder
        return
    old = set(owned_files(path))
    legacy = _abs(path) in _legacy
    for f in new:
        t = path / f
        if (t.exists() or t.is_symlink()) and f not in old and not legacy:
            raise OutputError(f"{f} exists and was not written by beadflow; it would be replaced, so move it away "
                              "or choose another folder", path=path)
    _write_manifest(path, old | set(new), created=True)  # a kill from here on leaves only listed files
    for f in new:
        (path / f).parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / f, path / f)
    for f in sorted(old - set(new)):
        with contextlib.suppress(FileNotFoundError, IsADirectoryError):
            (path / f).unlink()
        _remove_empty_dirs(path, f)
    _write_manifest(path, new, created=True)


def os_error_message(exc: OSError) -> str | None:
    """One line for a permission or disk problem (``path: what``), or None for other OS errors."""
    user = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.ENOTDIR, errno.EISDIR,
            errno.ENAMETOOLONG, errno.EMFILE, errno.EFBIG}
    if exc.errno not in user:
        return None
    name = exc.filename
    if name is not None:
        p = Path(os.fsdecode(name))
        if p.name.startswith(".") and (p.name.endswith(".tmp") or ".tmp" in p.name):
            p = p.parent  # a staging file: name the folder the user chose
        name = str(p)
    what = exc.strerror or str(exc)
    hint = {errno.ENOSPC: "free some space", errno.EDQUOT: "free some space",
            errno.EROFS: "choose a writable output folder", errno.EACCES: "check its permissions",
            errno.EPERM: "check its permissions"}.get(exc.errno)
    text = f"{name}: {what}" if name else what
    return text + (f"; {hint}" if hint else "")
