"""Atomic output files, the ownership of output folders, and content hashes.

Every file is written to a temporary file in its folder and renamed into place, so an interrupted
run leaves either the old file or the new one, never half of one.

Ownership. beadflow records the files it writes in a folder's manifest, ``.beadflow.json``: each
file's name (a plain relative name inside the folder) and the sha256 of the bytes written (sorted, no
timestamps). The manifest is evidence, not authority: a listed file is replaced or removed only if
it is still a regular file, reached through no link, holding the bytes recorded; a manifest that is
not valid JSON of this form, or lists a name that climbs out (``..``), is absolute or goes through a
link, is refused as damaged or forged and nothing in that folder is touched.

- :func:`atomic_dir` (a folder of outputs written together) writes into a folder it creates, an
  empty one, or one whose manifest says beadflow created it; any other existing folder is refused
  (a folder is beadflow's only by its manifest, never by holding a file with a familiar name).
  The outputs are staged in a temporary folder beside it; a new folder then appears whole, an existing
  one gets each file moved into place, and the files it wrote last time and not this time are removed.
  Files a user added stay.
- :func:`write_bytes`, :func:`write_text` and :func:`write_json` (one file) never replace a file
  that no manifest lists. In a folder beadflow did not create they write the file and no manifest
  (the folder stays the user's, so a second write of the same name there is refused).
- Nothing is written under a raw-data root: a folder registered with :func:`protected` (the
  pipeline's ``campaign.raw``), or a run folder (holding a ``run.toml``) that beadflow did not write.
  Single files and :func:`check_raw` also refuse any path with ``data/raw`` in it; a folder output
  may not contain a raw-data root either. Paths are resolved (links followed) before this check; an
  output folder that is itself a link, or holds a link to raw data (or, with a project, outside it),
  is refused before anything is written. No option overrides this.

Leftovers of killed runs (the staging folders ``.<name>.<pid>-*.tmp``) are recognised by the marker
file beadflow puts in each (:data:`STAGING`), never by their name alone, and removed by the next write
of the same output once their process is gone. A manifest of the previous format (names without
hashes) is read as listing those names with unknown bytes: its files may be replaced or removed as
before if they are plain regular files, and the next write records their hashes.
"""
from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import stat
import tempfile
from pathlib import Path, PurePosixPath

from beadflow.errors import OutputError

#: The manifest of an output folder: the files beadflow wrote there, with their sha256.
MANIFEST = ".beadflow.json"
#: The marker in each of beadflow's staging folders (how a leftover of a killed run is known).
STAGING = ".beadflow-staging.json"
#: Empty placeholder files (version control) that do not make a folder someone's content.
PLACEHOLDERS = (".gitkeep", ".keep")

_staging: set[Path] = set()     # staging folders of this process's open atomic_dir blocks
_protected: list[Path] = []     # raw-data roots registered with protected()


def sha256_file(path) -> str:
    """Hex sha256 of a file's bytes."""
    with os.fdopen(os.open(path, os.O_RDONLY), "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _abs(path) -> Path:
    return Path(path).resolve()


def _real(path) -> Path:
    """``path`` with its folder resolved (links followed) and its last name kept as given."""
    p = Path(path)
    return Path(os.path.realpath(p.parent)) / p.name if p.name else _abs(p)


# ------------------------------------------------------------------------------------------ manifest
def _damaged(folder, why: str) -> OutputError:
    return OutputError(f"its {MANIFEST} is damaged or forged ({why}); beadflow replaces and removes nothing "
                       "here: move the folder away, or delete it to rebuild it", path=folder)


def plain_name(name) -> bool:
    """Whether ``name`` is a plain relative name inside a folder: no absolute path, no ``..``, ``.`` or
    empty part, no backslash or control character, not the manifest itself."""
    if not isinstance(name, str) or not name or "\\" in name or any(ord(c) < 32 for c in name):
        return False
    p = PurePosixPath(name)
    return (not p.is_absolute() and all(part not in ("", ".", "..") for part in name.split("/"))
            and name not in (MANIFEST, STAGING))


def read_manifest(folder) -> dict | None:
    """The manifest of ``folder`` as ``{"created": bool, "files": {name: hashes}}``, or None if it has none.

    ``hashes`` is a frozenset of sha256 (one; two while a file is being replaced: a kill then leaves
    either), or None for a manifest of the previous format (names only).

    Raises
    ------
    OutputError
        The manifest is a link, unreadable, not of beadflow's form, or lists a name that is not plain.
    """
    folder = Path(folder)
    p = folder / MANIFEST
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return None
    if not stat.S_ISREG(st.st_mode):
        raise _damaged(folder, "it is not a regular file")
    try:
        data = json.loads(p.read_bytes().decode("utf-8"))
    except (OSError, ValueError) as exc:
        raise _damaged(folder, f"not readable JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("written_by", "beadflow") != "beadflow" \
            or not isinstance(data.get("created", False), bool):
        raise _damaged(folder, "not a beadflow manifest")
    files = data.get("files")
    if isinstance(files, list):
        files = {f: None for f in files} if all(isinstance(f, str) for f in files) else None
    elif isinstance(files, dict):
        files = {f: _hashes(h) for f, h in files.items()}
        files = None if any(h is None for h in files.values()) else files
    else:
        files = None
    if files is None:
        raise _damaged(folder, "its file list is not names with sha256 hashes")
    bad = [f for f in files if not plain_name(f)]
    if bad:
        raise _damaged(folder, f"it lists {bad[0]!r}, not a plain name inside the folder")
    return {"created": bool(data.get("created", False)), "files": files}


def _hashes(h) -> frozenset | None:
    """A manifest entry's hashes: one sha256, or (while a file is being replaced) the old and the new."""
    hs = [h] if isinstance(h, str) else h if isinstance(h, list) and 1 <= len(h) <= 2 else None
    if hs is None or not all(isinstance(x, str) and len(x) == 64 and all(c in "0123456789abcdef" for c in x)
                             for x in hs):
        return None
    return frozenset(hs)


def _entry(h):
    if h is None or isinstance(h, str):
        return h
    return next(iter(h)) if len(h) == 1 else sorted(h)


def _both(old, new: str):
    """The entry of a file being replaced: its recorded bytes or the new ones (a kill mid-way leaves either)."""
    return None if old is None else frozenset(old) | {new}  # (unknown bytes, previous format, stay unknown)


def _write_manifest(folder: Path, files: dict, created: bool) -> None:
    data = {"written_by": "beadflow", "created": bool(created),
            "files": {k: _entry(v) for k, v in sorted(files.items())}}
    _atomic_write(folder / MANIFEST, (json.dumps(data, indent=2) + "\n").encode())


def owned_files(folder) -> list[str]:
    """The files (relative paths) that beadflow's manifest lists in ``folder``."""
    m = read_manifest(folder)
    return sorted(m["files"]) if m else []


def is_owned(folder) -> bool:
    """Whether beadflow created ``folder`` (its manifest says so)."""
    m = read_manifest(folder)
    return bool(m and m["created"])


def _through_link(folder: Path, rel: str) -> Path | None:
    """The first part of ``folder/rel`` below ``folder`` that is a link (or not a folder where one is
    needed), or None."""
    p = folder
    parts = rel.split("/")
    for i, part in enumerate(parts):
        p = p / part
        try:
            st = os.lstat(p)
        except (FileNotFoundError, NotADirectoryError):
            return None
        if stat.S_ISLNK(st.st_mode) or (i < len(parts) - 1 and not stat.S_ISDIR(st.st_mode)):
            return p
    return None


def _check_listed(folder: Path, manifest: dict, names) -> None:
    """Refuse unless each listed name in ``names`` that exists is a regular file reached through no
    link and holds the bytes the manifest records."""
    for rel in sorted(names):
        if rel not in manifest["files"]:
            continue
        link = _through_link(folder, rel)
        if link is not None:
            raise OutputError(f"{rel} is listed in {MANIFEST} but {link} is a link or not a folder; beadflow "
                              "does not write or delete through links: remove the link, then rerun", path=folder)
        p = folder / rel
        try:
            st = os.lstat(p)
        except FileNotFoundError:
            continue
        recorded = manifest["files"][rel]
        if not stat.S_ISREG(st.st_mode) or (recorded is not None and sha256_file(p) not in recorded):
            raise OutputError(f"{rel} was changed after beadflow wrote it (not the bytes {MANIFEST} records), so "
                              "it is neither replaced nor removed: move it away, then rerun", path=folder)


def verify_dir(folder) -> None:
    """Check an existing output folder's manifest and every file it lists (see :func:`_check_listed`)."""
    folder = Path(folder)
    m = read_manifest(folder)
    if m is not None:
        _check_listed(folder, m, m["files"])


def make_dirs(folder) -> None:
    """Create ``folder`` and its missing parents, each with a manifest saying beadflow created it."""
    folder = Path(folder)
    missing = []
    p = folder
    while not p.exists():
        if p.is_symlink():
            raise OutputError("is a link to nothing; beadflow does not write through links", path=p)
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
            _write_manifest(d, {}, created=True)


def own_dir(folder, what: str = "output folder") -> None:
    """Make ``folder`` beadflow's: create it (:func:`make_dirs`), or take an existing empty one (a manifest
    saying beadflow created it); a folder of someone else's is refused (:func:`claim_dir`)."""
    folder = Path(folder)
    claim_dir(folder, what)
    if folder.is_dir() and read_manifest(folder) is None:
        _write_manifest(folder, {}, created=True)
    make_dirs(folder)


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
    return (folder / "run.toml").is_file() and "run.toml" not in owned_files(folder)  # a damaged one: refused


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
        if _abs(path) != _real(path):
            msg = f"is a link to {p}: " + msg
    else:
        msg = f"refusing to write: this folder contains the raw data at {r}; choose another output folder"
    raise OutputError(msg, path=path)


def _refuse_link(path: Path) -> None:
    """An output folder that is itself a link is refused, naming where it points."""
    if path.is_symlink():
        raise OutputError(f"is a link (to {os.path.realpath(path)}); beadflow does not write through links: "
                          "give the real folder", path=path)


def check_links(root, project=None) -> None:
    """Refuse an output root that is a link, or that holds a link reaching raw data (or, given a
    ``project`` folder, reaching outside it); the refusal names the link. Nothing is written."""
    root = Path(root)
    _refuse_link(root)
    if not root.is_dir():
        return
    base = _abs(project) if project is not None else None
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            if not p.is_symlink():
                continue
            target = _abs(p)
            if raw_root(target, folder=False) is not None or (target.is_dir() and raw_root(target) is not None):
                raise OutputError(f"is a link into the raw data ({target}); beadflow writes nothing through it: "
                                  "remove the link", path=p)
            if base is not None and target != base and base not in target.parents:
                raise OutputError(f"is a link to {target}, outside the project {base}; beadflow writes nothing "
                                  "through it: remove the link", path=p)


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


def _empty(folder: Path) -> bool:
    """No entries but empty placeholder files (``.gitkeep``)."""
    for p in folder.iterdir():
        if p.name not in PLACEHOLDERS or p.is_symlink() or not p.is_file() or p.stat().st_size:
            return False
    return True


def claim_dir(path, what: str = "output", *, verify: bool = True) -> None:
    """Refuse ``path`` as a folder output unless it is new, empty, or beadflow's own (its manifest),
    with a manifest that checks out (and, with ``verify``, every listed file as written:
    :func:`verify_dir`); a link is refused too. Nothing is written."""
    p = Path(path)
    _refuse_link(p)
    if not p.exists():
        return
    if not p.is_dir():
        raise OutputError("exists and is not a folder", path=p)
    if _in_staging(p):
        return
    if is_owned(p):
        if verify:
            verify_dir(p)
        return
    if not _empty(p):
        raise OutputError(f"exists, is not empty and is not an earlier {what} (beadflow did not create it: no "
                          f"{MANIFEST} saying so); beadflow writes only into folders it created, so choose a new "
                          "or empty folder", path=p)


def _marker(tmp: Path, target: str) -> None:
    data = {"written_by": "beadflow", "staging_for": target, "pid": os.getpid()}
    with open(tmp / STAGING, "x", encoding="utf-8") as fh:
        json.dump(data, fh)


def _leftover_of(p: Path, name: str) -> bool:
    """Whether ``p`` is a staging folder of ``name`` left by a beadflow process that is gone."""
    if p.is_symlink() or not p.is_dir():
        return False
    m = p / STAGING
    if m.is_symlink() or not m.is_file():
        return False
    try:
        data = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    if not isinstance(data, dict) or data.get("written_by") != "beadflow" or data.get("staging_for") != name:
        return False
    pid = data.get("pid")
    return isinstance(pid, int) and not isinstance(pid, bool) and not _alive(pid)


def _clean_leftovers(path: Path) -> None:
    """Remove the staging folders that killed runs left beside ``path`` (known by their marker)."""
    parent = path.parent
    if not parent.is_dir() or parent.is_symlink():
        return
    prefix = f".{path.name}."
    for p in parent.iterdir():
        if not (p.name.startswith(prefix) and p.name.endswith(".tmp")) or _abs(p) in _staging:
            continue
        if _leftover_of(p, path.name):
            with contextlib.suppress(OSError):
                shutil.rmtree(p)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` (not this one) still runs."""
    if pid == os.getpid() or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _named(exc: OSError, path: Path) -> OSError:
    """``exc`` with ``path`` as its file name when it has none (a full disk on write(2) names no file)."""
    if exc.filename is None:
        exc.filename = str(path)
    return exc


# ------------------------------------------------------------------------------------------ files
def _stage_dir(path: Path) -> Path:
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.{os.getpid()}-", suffix=".tmp", dir=path.parent))
    _marker(tmp, path.name)
    return tmp


def _atomic_write(path: Path, data: bytes) -> None:
    try:
        tmp = _stage_dir(path)
    except OSError as exc:
        raise _named(exc, path) from None
    try:
        f = tmp / path.name
        with os.fdopen(os.open(f, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(f, 0o666 & ~_umask())
        os.replace(f, path)
    except OSError as exc:
        raise _named(exc, path) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _claim_file(path: Path) -> dict | None:
    """Check that ``path`` may be written; the folder's manifest (None if it has none)."""
    check_raw(path, folder=False)
    folder = path.parent
    if not folder.exists():
        make_dirs(folder)
        return read_manifest(folder)
    if not folder.is_dir():
        raise OutputError("is not a folder", path=folder)
    _clean_leftovers(path)
    _clean_leftovers(folder / MANIFEST)
    m = read_manifest(folder)
    if m is None and _empty(folder):
        m = {"created": True, "files": {}}  # an empty folder is taken, as by atomic_dir
    if path.exists() or path.is_symlink():
        if m is None or path.name not in m["files"]:
            raise OutputError("exists and was not written by beadflow (its folder's .beadflow.json does not list "
                              "it); it is not replaced: move it away or choose another name", path=path)
        _check_listed(folder, m, [path.name])
    return m


def check_regular(path, expected: str = "a log file") -> None:
    """Refuse anything but an existing regular file (a FIFO would block a reader forever, a device never
    end, a folder mislead it).

    Raises
    ------
    InputError
        Naming the path and what it is instead (``expected`` says what was wanted).
    """
    from beadflow.errors import InputError

    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise InputError("no such file", path=path) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", path=path) from None
    if stat.S_ISREG(mode):
        return
    what = ("a folder" if stat.S_ISDIR(mode) else "a FIFO (named pipe)" if stat.S_ISFIFO(mode)
            else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode)
            else "not a regular file")
    raise InputError(f"is {what}, expected {expected} (only regular files are read)", path=path)


def read_regular(path, expected: str = "a log file") -> bytes:
    """The bytes of a regular file (:func:`check_regular`), opened without blocking and checked again, so
    that one swapped in after the check is refused too."""
    from beadflow.errors import InputError

    path = Path(path)
    check_regular(path, expected)
    try:
        with open(path, "rb", opener=lambda p, f: os.open(p, f | os.O_NONBLOCK)) as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise InputError(f"is not a regular file, expected {expected}", path=path)
            return fh.read()
    except PermissionError:
        raise InputError("cannot be read (permission denied)", path=path) from None


def read_text(path, expected: str, not_text: str) -> str:
    """:func:`read_regular`, decoded as UTF-8 (a BOM allowed); binary bytes (a NUL, or not UTF-8) are refused
    with ``not_text``, which says what the file should hold."""
    from beadflow.errors import InputError

    data = read_regular(path, expected)
    try:
        if b"\0" in data:
            raise UnicodeDecodeError("utf-8", data, 0, 1, "NUL byte")
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(not_text, path=Path(path)) from None


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (refused under raw data or over a file beadflow did not write)."""
    given = Path(path)
    staged = _in_staging(given)
    path = given if staged else _real(given)
    m = None if staged else _claim_file(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h = sha256_bytes(data)
    if m is not None:  # (a folder beadflow did not create gets no manifest)
        files = dict(m["files"])
        files[path.name] = _both(files.get(path.name), h) if path.name in files else frozenset({h})
        _write_manifest(path.parent, files, created=m["created"])  # a kill from here on: old or new bytes
    _atomic_write(path, data)
    if m is not None:
        _write_manifest(path.parent, {**m["files"], path.name: frozenset({h})}, created=m["created"])
    return given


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
def _files_in(folder: Path) -> dict:
    """``{relative name: sha256}`` of the files staged in ``folder`` (links are refused)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.name in (MANIFEST, STAGING) and p.parent == folder:
            continue
        if p.is_symlink():
            raise OutputError("a link was staged as an output; beadflow writes only regular files", path=p)
        if p.is_file():
            out[str(p.relative_to(folder).as_posix())] = sha256_file(p)
    return out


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
    a link, be under or around raw data (a new folder under ``data/raw/`` is allowed: simulated runs),
    or hold a link into raw data. A new or empty ``path`` appears whole; an existing one has each file
    moved into place, then the files it held from the last write and not this one are removed. Files
    beadflow did not write stay. Inside an open :func:`atomic_dir`, a nested one for its own staging
    folder simply yields it.
    """
    path = Path(path)
    if _in_staging(path):
        yield path
        return
    check_raw(path, convention=False)
    claim_dir(path)
    path = _real(path)
    check_links(path)
    _clean_leftovers(path)
    _clean_leftovers(path / MANIFEST)
    make_dirs(path.parent)
    probe_writable(path)
    tmp = _stage_dir(path)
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
        (tmp / STAGING).unlink()
        _write_manifest(tmp, {f: frozenset({h}) for f, h in new.items()}, created=True)
        os.replace(tmp, path)  # rename(2) may replace an empty folder
        return
    manifest = read_manifest(path) or {"created": True, "files": {}}
    old = manifest["files"]
    for f in new:
        link = _through_link(path, f)
        if link is not None:
            raise OutputError(f"{link} is a link or not a folder; beadflow does not write through links: remove "
                              "it, then rerun", path=path)
        t = path / f
        if (t.exists() or t.is_symlink()) and f not in old:
            raise OutputError(f"{f} exists and was not written by beadflow; it would be replaced, so move it away "
                              "or choose another folder", path=path)
    _check_listed(path, manifest, set(old))  # every listed file, replaced or removed, is as written
    during = {**old, **{f: _both(old.get(f), h) if f in old else frozenset({h}) for f, h in new.items()}}
    _write_manifest(path, during, created=True)  # a kill from here on leaves only listed files, old or new
    for f in new:
        (path / f).parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / f, path / f)
    for f in sorted(set(old) - set(new)):
        with contextlib.suppress(FileNotFoundError, IsADirectoryError, NotADirectoryError):
            (path / f).unlink()
        _remove_empty_dirs(path, f)
    _write_manifest(path, {f: frozenset({h}) for f, h in new.items()}, created=True)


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
