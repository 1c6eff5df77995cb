"""Shared by the lab's writers: JSON-ready values and the rule for replacing an output folder."""
from __future__ import annotations

from pathlib import Path


from beadflow import fileio
from beadflow.errors import OutputError
from beadflow.serialize import jsonable  # noqa: F401 (re-exported for the lab's writers)


def check_replaceable(out_dir, marker: str, what: str) -> None:
    """Refuse ``out_dir`` unless it is new, empty, or an earlier output of this kind, and check it can
    be written (before any long work); nothing is written.

    An earlier output is a folder beadflow created (its ``.beadflow.json``, whose listed files check out)
    listing ``marker``; a folder merely holding a file named ``marker`` is the user's. Files a user added
    to an earlier output stay (:func:`beadflow.fileio.atomic_dir`).
    """
    out = Path(out_dir)
    fileio.check_raw(out, convention=False)
    fileio.claim_dir(out, what)  # a link, a file, someone else's folder or a damaged manifest: refused
    fileio.check_links(out)
    files = fileio.owned_files(out) if out.is_dir() else []
    if files and marker not in files:
        raise OutputError(f"is a beadflow output but not an earlier {what} (no {marker}); choose another "
                          "folder", path=out)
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
