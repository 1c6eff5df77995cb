"""The data of a fit: the steps of an ingest output (:class:`RunData`, :func:`load_run`, checked with
the file and line of a bad value), their hashes, and the steps of several runs stacked (:class:`Design`)."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from beadflow.errors import InputError
from beadflow.fileio import sha256_file
from beadflow.fit.flow import RunConstants

#: Columns a ``steps.csv`` must have (SI units in the names).
REQUIRED = ("step", "p_inlet_Pa", "q_m3_per_s", "q_stderr_m3_per_s", "steady")


@dataclass
class RunData:
    """The steps of one ingest output that enter a fit or a comparison.

    Attributes
    ----------
    name : str
        The run id (``[run] id``).
    folder : str
        The ingest output folder.
    run_wall : str
        ``rigid`` or ``flexible`` (``[run] wall``).
    constants : RunConstants
        The run's ``Phi``/``E_s``-free constants and its model wall.
    steps : pandas.DataFrame
        The used steps: ``step, p_inlet_Pa, q_m3_per_s, q_stderr_m3_per_s`` (SI).
    n_total : int
        Steps in ``steps.csv``.
    excluded : dict
        Steps left out, by reason (``not steady: flags``, ``no flow``).
    hashes : dict
        sha256 of ``steps.csv``, ``run.toml`` and ``ingest.json`` in the folder, and of the raw inputs
        recorded in ``ingest.json``.
    scene : Scene or None
        The run's scene (None for a run reloaded from a fit folder).
    """

    name: str
    folder: str
    run_wall: str
    constants: RunConstants
    steps: pd.DataFrame
    n_total: int
    excluded: dict
    hashes: dict
    scene: object = None

    def describe(self) -> dict:
        return {"name": self.name, "folder": self.folder, "run_wall": self.run_wall,
                "model_wall": self.constants.wall, "n_steps": int(len(self.steps)), "n_total": self.n_total,
                "steps_used": [int(s) for s in self.steps["step"]], "excluded": self.excluded,
                "constants": self.constants.describe(), "hashes": self.hashes}


def load_run(out_dir, *, all_steps: bool = False, wall: str = "auto", gravity: bool = True,
             bending: bool = True) -> RunData:
    """Read and check one ingest output folder (``steps.csv`` + ``run.toml``) for fitting or comparison.

    Parameters
    ----------
    out_dir : path-like
        A ``beadflow ingest`` output folder.
    all_steps : bool
        Use every step with a flow rate, not only the steady ones.
    wall : str
        Model wall (see :func:`beadflow.fit.flow.model_wall`).
    gravity, bending : bool
        Effects (see :meth:`beadflow.fit.flow.RunConstants.from_scene`).

    Raises
    ------
    InputError
        Not an ingest output, columns without SI units, no usable step, a used step with a flow rate
        that is not positive, or a standard error that is not positive (naming ``steps.csv`` and its line).
    """
    from beadflow.lab.ingest import load_steps

    folder = Path(out_dir)
    if not folder.is_dir():
        raise InputError("no such folder (expected a beadflow ingest output)", path=folder)
    path = folder / "steps.csv"
    if path.exists():
        _check_columns(path)
    scene, table = load_steps(folder)
    constants = RunConstants.from_scene(scene, wall, gravity=gravity, bending=bending)
    n_total = len(table)
    steady = table["steady"].astype(str).str.lower().isin(("true", "1"))
    have_q = np.isfinite(table["q_m3_per_s"].to_numpy(float))
    use = (have_q if all_steps else steady.to_numpy()) & np.isfinite(table["p_inlet_Pa"].to_numpy(float))
    excluded = {}
    bad = table.loc[~steady & have_q if all_steps else ~steady]
    if len(bad) and not all_steps:
        excluded["not steady"] = {str(int(r.step)): r.flags or "" for r in bad.itertuples()}
    noq = table.loc[~have_q]
    if len(noq) and all_steps:
        excluded["no flow"] = [int(s) for s in noq["step"]]
    if not use.any():
        if n_total == 0:
            raise InputError("steps.csv has no steps", path=path)
        reasons = _flag_counts(table.loc[~steady])
        raise InputError(f"all {n_total} steps are flagged not steady ({reasons}); nothing to fit or compare; "
                         f"--all-steps uses them anyway", path=path)
    used = table.loc[use]
    lines = used.index.to_numpy() + 2  # header is line 1
    for col, what in (("q_m3_per_s", "flow rate"), ("q_stderr_m3_per_s", "standard error of the flow rate")):
        v = used[col].to_numpy(float)
        wrong = ~(np.isfinite(v) & (v > 0))
        if wrong.any():
            i = int(np.flatnonzero(wrong)[0])
            raise InputError(f"step {int(used['step'].iloc[i])}: {col} = {v[i]:g}; the {what} of a used step must "
                             f"be positive (a reversed or stalled outflow, a sign error, or a failed slope fit)",
                             path=path, line=int(lines[i]))
    p = used["p_inlet_Pa"].to_numpy(float)
    if (p < 0).any():
        i = int(np.flatnonzero(p < 0)[0])
        raise InputError(f"step {int(used['step'].iloc[i])}: p_inlet_Pa = {p[i]:g}; the inlet pressure above the "
                         f"outlet must not be negative", path=path, line=int(lines[i]))
    steps = pd.DataFrame({"step": used["step"].astype(int).to_numpy(), "p_inlet_Pa": p,
                          "q_m3_per_s": used["q_m3_per_s"].to_numpy(float),
                          "q_stderr_m3_per_s": used["q_stderr_m3_per_s"].to_numpy(float)})
    return RunData(name=scene.run_id, folder=str(folder), run_wall=scene.wall, constants=constants, steps=steps,
                   n_total=n_total, excluded=excluded, hashes=data_hashes(folder), scene=scene)


#: The SI columns of ``steps.csv`` that a fit reads, and the stem a column in other units would share.
_SI_COLUMNS = {"p_inlet_Pa": "p_inlet", "q_m3_per_s": "q", "q_stderr_m3_per_s": "q_stderr"}


def _check_columns(path: Path) -> None:
    """The used columns must be there with their SI unit suffix; name a column in other units plainly."""
    from beadflow.lab.ingest import COLUMNS

    header = pd.read_csv(path, nrows=0).columns.tolist()
    missing = [c for c in REQUIRED if c not in header]
    if not missing:
        return
    stems = _SI_COLUMNS.values()
    for c in missing:
        stem = _SI_COLUMNS.get(c)
        if stem is None:
            continue
        longer = [s for s in stems if s != stem and s.startswith(stem)]
        other = [h for h in header if h not in COLUMNS and h.startswith(stem + "_")
                 and not any(h.startswith(s + "_") for s in longer)]
        if other:
            raise InputError(f"column '{other[0]}' is not in the units beadflow expects: '{c}' (SI); steps written "
                             f"by beadflow ingest are in SI, so convert the column or re-ingest", path=path)
    raise InputError(f"missing column(s) {', '.join(missing)} (not a beadflow ingest steps.csv?)", path=path)


def _flag_counts(rows: pd.DataFrame) -> str:
    counts: dict = {}
    for flags in rows["flags"]:
        for f in (flags or "unflagged").split(";"):
            counts[f] = counts.get(f, 0) + 1
    return ", ".join(f"{k}: {v}" for k, v in sorted(counts.items()))


def data_hashes(folder) -> dict:
    """sha256 of an ingest output's ``steps.csv``, ``run.toml``, ``ingest.json`` and of the raw inputs it records."""
    folder = Path(folder)
    out = {name: sha256_file(folder / name) for name in ("steps.csv", "run.toml", "ingest.json")
           if (folder / name).exists()}
    try:
        inputs = json.loads((folder / "ingest.json").read_text(encoding="utf-8")).get("inputs", {})
        out["raw"] = {k: v.get("sha256") for k, v in inputs.items() if isinstance(v, dict)}
    except (OSError, ValueError):
        pass
    return out


@dataclass(frozen=True)
class Design:
    """The used steps of all runs, stacked: the data and the lmfit model's independent variables."""

    run: np.ndarray
    p: np.ndarray
    q: np.ndarray
    sigma: np.ndarray
    weight: np.ndarray
    conductance: np.ndarray
    stiffness: np.ndarray
    bending: np.ndarray
    wall: str = "membrane"
    rtol: float = 1e-8

    @classmethod
    def stack(cls, runs, wall: str = "auto", rtol: float = 1e-8) -> "Design":
        parts = {k: [] for k in ("run", "p", "q", "sigma", "weight", "conductance", "stiffness", "bending")}
        for i, r in enumerate(runs):
            n = len(r.steps)
            c = r.constants
            parts["run"].append(np.full(n, i))
            parts["p"].append(r.steps["p_inlet_Pa"].to_numpy(float))
            parts["q"].append(r.steps["q_m3_per_s"].to_numpy(float))
            parts["sigma"].append(r.steps["q_stderr_m3_per_s"].to_numpy(float))
            for k in ("weight", "conductance", "stiffness", "bending"):
                parts[k].append(np.full(n, getattr(c, k)))
        return cls(**{k: np.concatenate(v) for k, v in parts.items()},
                   wall="coupled" if wall == "coupled" else "membrane", rtol=rtol)

    def independent(self, p=None, run=None) -> dict:
        """Keyword arguments of the model for the stacked steps (or pressures ``p`` of run index ``run``)."""
        if p is None:
            return dict(p_inlet=self.p, weight=self.weight, conductance=self.conductance, stiffness=self.stiffness,
                        bending=self.bending, wall=self.wall, rtol=self.rtol)
        p = np.asarray(p, dtype=float)
        first = int(np.flatnonzero(self.run == run)[0])
        return dict(p_inlet=p, **{k: np.full(p.shape, getattr(self, k)[first])
                                  for k in ("weight", "conductance", "stiffness", "bending")}, wall=self.wall,
                    rtol=self.rtol)


def pressure_grid(p, n: int) -> np.ndarray:
    """``n`` log-spaced pressures (Pa) from just below to just above the pressures ``p``."""
    p = np.asarray(p, dtype=float)
    lo = max(float(np.min(p)), 1.0) / 1.25
    return np.geomspace(lo, float(np.max(p)) * 1.05, n)


__all__ = ["REQUIRED", "RunData", "load_run", "data_hashes", "Design", "pressure_grid"]
