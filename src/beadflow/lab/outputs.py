"""Shared by the lab's writers: JSON-ready values and the rule for replacing an output folder."""
from __future__ import annotations

from pathlib import Path


from beadflow import fileio
from beadflow.errors import OutputError
from beadflow.serialize import jsonable  # noqa: F401 (re-exported for the lab's writers)


def check_replaceable(out_dir, marker: str, what: str) -> None:
    """Refuse ``out_dir`` unless it is new, empty, or an earlier output of this kind, and check it can
    be written (before any long work).

    An earlier output is a folder beadflow created (its ``.beadflow.json``) holding ``marker``; one
    written by an older beadflow (``marker`` but no manifest) is accepted too, and then only the files
    written again replace their namesakes. Files a user added stay (:func:`beadflow.fileio.atomic_dir`).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError("exists and is not a folder", path=out)
    fileio.check_raw(out, convention=False)
    if out.is_dir() and any(out.iterdir()):
        files = fileio.owned_files(out)
        if fileio.is_owned(out):
            if files and marker not in files and not (out / marker).exists():
                raise OutputError(f"is a beadflow output but not an earlier {what} (no {marker}); choose another "
                                  "folder", path=out)
        elif (out / marker).exists() and fileio.raw_root(out) is None:
            fileio.adopt_legacy(out)
        else:
            fileio.claim_dir(out, what)  # raises: a folder beadflow did not create
    fileio.probe_writable(out)


def prepare_out_dir(out_dir, marker: str, what: str, inputs, input_kind: str = "input") -> None:
    """Refuse an output folder under or around raw data (``data/raw/``, a run folder), inside or
    around an input folder, or holding other content than an earlier output of the same kind
    (``marker``); check that it can be written."""
    out = Path(out_dir).resolve()
    fileio.check_raw(out_dir)
    for folder in inputs:
        f = Path(folder).resolve()
        if out == f or f in out.parents or out in f.parents:
            raise OutputError(f"the output folder overlaps the {input_kind} folder {f}; choose another --out",
                              path=out_dir)
    check_replaceable(out_dir, marker, what)
