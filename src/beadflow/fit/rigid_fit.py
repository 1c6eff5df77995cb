"""Fit ``Phi`` and ``E_s`` on rigid-wall runs with lmfit (the paper's "Experimental comparison").

Only the reference porosity ``Phi`` and the skeleton modulus ``E_s`` are unknown; everything else comes
from each run's ``run.toml`` (:class:`~beadflow.fit.flow.RunConstants`). The model is the dimensional
steady flow ``Q*(P*; Phi, E_s)`` of :func:`~beadflow.fit.flow.flow_rate`, with ``P = P*/E_s``,
``L = rho g l0/E_s`` and the flow scale ``k_bar E_s r0^2/(mu l0)`` all moving with ``E_s``: the rigid
closed form (Hewitt's large-``S`` limit), or the membrane model with the syringe's own stiffness when
``run.toml`` gives a ``[wall]`` table for a rigid run.

How the fit is done (all with lmfit's own machinery):

* **Data**: the steady steps of each ingest output (``--all-steps``: every step with a flow), weights
  ``1/sigma`` from ``q_stderr_m3_per_s``. Several runs are one joint residual: their steps are stacked
  into one :class:`lmfit.Model` whose independent variables carry each step's run constants, so the
  joint fit keeps ``fit_report``, ``conf_interval``, ``eval_uncertainty`` and ``save_modelresult``.
* **Parameters**: ``Phi`` bounded in (0, 1); ``log10_E_s`` bounded in [1, 9] (``E_s = 10**log10_E_s``
  is an lmfit expression parameter, so its standard error comes from the covariance). ``E_s`` spans
  decades and the flow depends on it only through ratios ``P*/E_s``, ``rho g l0/E_s``: on the log scale
  both parameters are of order one, the scan and the steps of the fit are even across decades,
  positivity needs no bound at zero, and the profile intervals map exactly onto ``E_s`` (the
  correlation with ``Phi`` is the same to first order).
* **Covariance**: ``scale_covar=False`` by default. The per-step standard errors are measured (Huber
  slope widened for AR(1) residuals; ingest's recovery benchmark finds them calibrated), so the
  uncertainties are not rescaled by the reduced chi-square; a reduced chi-square that the chi-square
  distribution makes implausible is reported as a warning (then ``scale_covar=True`` is the honest
  choice: it inflates the errors by the observed scatter). Profile intervals follow the same choice:
  a chi-square threshold (``Delta chi^2``) with trusted errors, lmfit's F-test with rescaled ones.
* **Start**: a coarse grid scan of ``chi^2`` over the plausible range (``Phi`` 0.01-0.7, ``E_s``
  100 Pa-10 MPa, rigid closed form), as the paper did, then Levenberg-Marquardt from the best cell;
  the result does not depend on the guess.
* **Identifiability**: warnings when no step departs from the Darcy line by much more than its error
  (then ``E_s`` cancels out of the data), when the two parameters are nearly degenerate, when the
  covariance cannot be estimated, or a parameter sits on a bound.
* **Posterior** (optional): lmfit's ``emcee`` method, seeded.
"""
from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import warnings as _warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from beadflow.errors import InputError, OptionError
from beadflow.fileio import atomic_dir, sha256_file, write_json, write_text
from beadflow.fit.flow import RunConstants, flow_rate
from beadflow.lab.outputs import jsonable, prepare_out_dir
from beadflow.provenance import git_state, now, versions

SCHEMA = "beadflow.fit/1"
#: The fitted parameters (lmfit names) and the public ones.
VARIED = ("Phi", "log10_E_s")
N_PARAMS = len(VARIED)
#: Bounds of the parameters: Phi in the open interval (0, 1); E_s from 10 Pa to 1 GPa.
PHI_BOUNDS = (1e-6, 1.0 - 1e-6)
LOG10_E_S_BOUNDS = (1.0, 9.0)
#: Independent variables of the lmfit model (arrays over the stacked steps, and the deformable wall).
INDEPENDENT = ("p_inlet", "weight", "conductance", "stiffness", "bending", "wall")
#: Columns a ``steps.csv`` must have (SI units in the names).
REQUIRED = ("step", "p_inlet_Pa", "q_m3_per_s", "q_stderr_m3_per_s", "steady")
#: A used step departs from the fitted Darcy line by at least this many standard errors for ``E_s``
#: to be identified (below: warning).
DARCY_SIGMAS = 5.0
#: Warnings for near-degenerate parameters.
MAX_CORRELATION = 0.999
MAX_REL_STDERR = 0.25
#: Mean acceptance fraction of the sampler outside which a warning is given. The 0.2-0.5 rule of thumb is for
#: many parameters; with two, emcee's stretch move accepts about 0.6-0.75 of its proposals on a Gaussian posterior.
ACCEPTANCE = (0.15, 0.85)
#: Reduced chi-square implausible at this probability (two-sided) under trusted errors.
CHI2_ALPHA = 1e-3
FILES = {"summary": "fit.json", "modelresult": "modelresult.json", "report": "fit_report.txt",
         "steps": "fit_steps.csv", "curve": "fit_curve.csv", "scan": "scan.csv", "posterior": "posterior.csv",
         "figure": "fit.png"}


# ------------------------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class FitSettings:
    """How :func:`fit_rigid` fits.

    Attributes
    ----------
    all_steps : bool
        Use every step with a positive flow, not only the steady ones.
    wall : {"auto", "rigid", "membrane", "coupled"}
        Model of the rigid runs (see :func:`beadflow.fit.flow.model_wall`): ``auto`` is the rigid closed
        form, or the membrane model with the syringe's stiffness when ``run.toml`` has a ``[wall]``.
    gravity, bending : bool
        Effects of the model (the bed's weight; finite bending layers): the pipeline sets them from the
        effects ledger. Off: ``L = 0``; the ``T -> 0`` limit.
    scale_covar : bool
        Rescale the covariance by the reduced chi-square (default False: the standard errors are trusted).
    scan : bool
        Start from the best cell of a coarse chi-square grid (default); False starts from the guess.
    guess_Phi, guess_E_s : float
        Start without the scan (``E_s`` in Pa).
    scan_Phi, scan_E_s : tuple of float
        Range of the scan (``E_s`` in Pa; log-spaced), the "plausible range".
    scan_points : tuple of int
        Grid cells along ``Phi`` and ``E_s``.
    sigmas : tuple of float
        Levels of the profile-likelihood intervals (lmfit ``conf_interval``); empty: none.
    posterior : bool
        Also sample the posterior with lmfit's ``emcee`` method (uniform priors within the bounds).
    seed : int, optional
        Seed of the sampler (the fit itself is deterministic).
    walkers, steps, burn, thin : int
        emcee settings.
    """

    all_steps: bool = False
    wall: str = "auto"
    gravity: bool = True
    bending: bool = True
    scale_covar: bool = False
    scan: bool = True
    guess_Phi: float = 0.2
    guess_E_s: float = 1e4
    scan_Phi: tuple = (0.01, 0.7)
    scan_E_s: tuple = (1e2, 1e7)
    scan_points: tuple = (48, 51)
    sigmas: tuple = (1.0, 2.0)
    posterior: bool = False
    seed: int | None = None
    walkers: int = 24
    steps: int = 2000
    burn: int = 300
    thin: int = 10

    def __post_init__(self):
        from beadflow.fit.flow import WALLS

        if self.wall not in WALLS:
            raise OptionError("wall", self.wall, WALLS)
        if not PHI_BOUNDS[0] < self.guess_Phi < PHI_BOUNDS[1]:
            raise OptionError("guess_Phi", self.guess_Phi, message=f"the Phi guess must be in (0, 1), got {self.guess_Phi!r}")
        if not (10.0 ** LOG10_E_S_BOUNDS[0] <= self.guess_E_s <= 10.0 ** LOG10_E_S_BOUNDS[1]):
            raise OptionError("guess_E_s", self.guess_E_s, message=f"the E_s guess must be between 10 Pa and 1 GPa, "
                              f"got {self.guess_E_s!r} Pa")
        lo, hi = self.scan_Phi
        if not PHI_BOUNDS[0] <= lo < hi <= PHI_BOUNDS[1]:
            raise OptionError("scan_Phi", self.scan_Phi, message=f"the Phi scan range must lie in (0, 1), got {self.scan_Phi}")
        lo, hi = self.scan_E_s
        if not 10.0 ** LOG10_E_S_BOUNDS[0] <= lo < hi <= 10.0 ** LOG10_E_S_BOUNDS[1]:
            raise OptionError("scan_E_s", self.scan_E_s, message=f"the E_s scan range must lie in 10 Pa-1 GPa, got {self.scan_E_s}")
        if min(self.scan_points) < 3:
            raise OptionError("scan_points", self.scan_points, message="the scan needs at least 3 cells a side")
        if any(not s > 0 for s in self.sigmas):
            raise OptionError("sigmas", self.sigmas, message=f"interval levels must be positive, got {self.sigmas}")
        for name in ("walkers", "steps", "thin"):
            if getattr(self, name) < 1:
                raise OptionError(name, getattr(self, name), message=f"{name} must be at least 1")
        if not 0 <= self.burn < self.steps:
            raise OptionError("burn", self.burn, message=f"burn must be in [0, steps={self.steps}), got {self.burn}")
        if self.walkers < 2 * N_PARAMS:
            raise OptionError("walkers", self.walkers, message=f"emcee needs at least {2 * N_PARAMS} walkers")


# ------------------------------------------------------------------------------------------ data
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

    @classmethod
    def stack(cls, runs, wall: str = "auto") -> "Design":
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
                   wall="coupled" if wall == "coupled" else "membrane")

    def independent(self, p=None, run=None) -> dict:
        """Keyword arguments of the model for the stacked steps (or pressures ``p`` of run index ``run``)."""
        if p is None:
            return dict(p_inlet=self.p, weight=self.weight, conductance=self.conductance, stiffness=self.stiffness,
                        bending=self.bending, wall=self.wall)
        p = np.asarray(p, dtype=float)
        first = int(np.flatnonzero(self.run == run)[0])
        return dict(p_inlet=p, **{k: np.full(p.shape, getattr(self, k)[first])
                                  for k in ("weight", "conductance", "stiffness", "bending")}, wall=self.wall)


# ------------------------------------------------------------------------------------------ model
def rigid_flow_model(p_inlet, Phi, E_s, weight, conductance, stiffness, bending, wall="membrane"):
    """The fit's model: :func:`~beadflow.fit.flow.flow_rate` (m^3/s), with no flow where no steady state exists.

    lmfit introspects the arguments: ``Phi`` and ``E_s`` are the parameters, the others independent
    variables (Pa, m^3 s^-1 Pa^-1, Pa, -, wall name). A deformable step without a steady state counts as
    zero flow, so that region of parameters is penalised rather than left undefined.
    """
    q = flow_rate(p_inlet, Phi, E_s, weight, conductance, stiffness, bending, wall=wall)
    return np.where(np.isfinite(q), q, 0.0)


def make_model():
    """The lmfit :class:`~lmfit.Model` of :func:`rigid_flow_model`, with ``Phi`` bounded in (0, 1) and
    ``E_s = 10**log10_E_s``."""
    import lmfit

    model = lmfit.Model(rigid_flow_model, independent_vars=list(INDEPENDENT), name="rigid_flow")
    model.set_param_hint("Phi", min=PHI_BOUNDS[0], max=PHI_BOUNDS[1])
    model.set_param_hint("log10_E_s", value=4.0, min=LOG10_E_S_BOUNDS[0], max=LOG10_E_S_BOUNDS[1])
    model.set_param_hint("E_s", expr="10**log10_E_s")
    return model


@dataclass
class Scan:
    """The coarse chi-square grid that starts the fit (rigid closed form for every run)."""

    Phi: np.ndarray
    E_s: np.ndarray
    chi_square: np.ndarray  # (len(Phi), len(E_s))

    @property
    def best(self) -> tuple:
        i, j = np.unravel_index(np.nanargmin(self.chi_square), self.chi_square.shape)
        return float(self.Phi[i]), float(self.E_s[j])

    @property
    def on_edge(self) -> bool:
        i, j = np.unravel_index(np.nanargmin(self.chi_square), self.chi_square.shape)
        return i in (0, len(self.Phi) - 1) or j in (0, len(self.E_s) - 1)

    def describe(self) -> dict:
        Phi, E_s = self.best
        return {"Phi_range": [float(self.Phi[0]), float(self.Phi[-1])], "E_s_Pa_range": [float(self.E_s[0]),
                float(self.E_s[-1])], "shape": list(self.chi_square.shape), "best_Phi": Phi, "best_E_s_Pa": E_s,
                "best_chi_square": float(np.nanmin(self.chi_square)), "on_edge": self.on_edge,
                "model": "rigid closed form"}

    def table(self) -> pd.DataFrame:
        P, E = np.meshgrid(self.Phi, self.E_s, indexing="ij")
        return pd.DataFrame({"Phi": P.ravel(), "E_s_Pa": E.ravel(), "chi_square": self.chi_square.ravel()})


def scan_chi_square(design: Design, Phi_range=(0.01, 0.7), E_s_range=(1e2, 1e7), shape=(48, 51)) -> Scan:
    """Chi-square of the rigid closed form on a log-spaced ``Phi x E_s`` grid (one vectorised evaluation)."""
    Phi = np.geomspace(*Phi_range, shape[0])
    E_s = np.geomspace(*E_s_range, shape[1])
    q = flow_rate(design.p, Phi[:, None, None], E_s[None, :, None], design.weight, design.conductance)
    chi2 = np.sum(((design.q - q) / design.sigma) ** 2, axis=-1)
    return Scan(Phi=Phi, E_s=E_s, chi_square=np.where(np.isfinite(chi2), chi2, np.nan))


# ------------------------------------------------------------------------------------------ result
@dataclass
class Posterior:
    """A posterior sample of ``(Phi, E_s)`` from lmfit's emcee method."""

    samples: pd.DataFrame  # Phi, log10_E_s, E_s_Pa
    acceptance: float
    autocorr: dict | None
    settings: dict

    def describe(self) -> dict:
        q = (2.5, 16.0, 50.0, 84.0, 97.5)
        out = {"n_samples": int(len(self.samples)), "acceptance_fraction": self.acceptance,
               "autocorrelation_time": self.autocorr, "settings": self.settings}
        for name in ("Phi", "E_s_Pa"):
            v = self.samples[name].to_numpy()
            out[name] = {"median": float(np.median(v)), "mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)),
                         "percentiles": dict(zip([f"{x:g}" for x in q], np.percentile(v, q).tolist()))}
        out["correlation"] = float(np.corrcoef(self.samples["Phi"], self.samples["log10_E_s"])[0, 1])
        return out


@dataclass
class RigidFit:
    """The result of :func:`fit_rigid`: lmfit's ModelResult plus the data, intervals and checks.

    It reports itself (:meth:`report`), writes a folder (:meth:`save`) and reads it back (:meth:`load`).
    """

    result: object  # lmfit.model.ModelResult
    runs: list
    settings: FitSettings
    intervals: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    scan: Scan | None = None
    posterior: Posterior | None = None
    created_utc: str = ""
    versions: dict = field(default_factory=dict)
    git: dict = field(default_factory=dict)

    # ---------------------------------------------------------------- values
    def _param(self, name):
        return self.result.params[name]

    @property
    def Phi(self) -> float:
        """Fitted reference porosity."""
        return float(self._param("Phi").value)

    @property
    def E_s(self) -> float:
        """Fitted skeleton Young's modulus, Pa."""
        return float(self._param("E_s").value)

    @property
    def Phi_stderr(self) -> float | None:
        return _stderr(self._param("Phi"))

    @property
    def E_s_stderr(self) -> float | None:
        """Standard error of ``E_s`` (Pa), ``ln(10) E_s * stderr(log10_E_s)`` to first order."""
        return _stderr(self._param("E_s"))

    @property
    def log10_E_s_stderr(self) -> float | None:
        return _stderr(self._param("log10_E_s"))

    @property
    def covariance(self) -> np.ndarray | None:
        """Covariance of ``(Phi, log10_E_s)`` (the fitted parametrisation), or None."""
        covar = getattr(self.result, "covar", None)
        if covar is None:
            return None
        names = list(self.result.var_names)
        idx = [names.index(n) for n in VARIED]
        return np.asarray(covar, dtype=float)[np.ix_(idx, idx)]

    @property
    def correlation(self) -> float | None:
        """Correlation of ``Phi`` and ``E_s`` (that of ``Phi`` and ``log10_E_s``; the map is monotonic)."""
        c = self.covariance
        if c is None or not np.all(np.diag(c) > 0):
            return None
        return float(c[0, 1] / math.sqrt(c[0, 0] * c[1, 1]))

    @property
    def best_values(self) -> np.ndarray:
        """``(Phi, log10_E_s)`` at the optimum."""
        return np.array([float(self._param(n).value) for n in VARIED])

    @property
    def n_steps(self) -> int:
        return int(self.result.ndata)

    @property
    def design(self) -> Design:
        return Design.stack(self.runs, self.settings.wall)

    # ---------------------------------------------------------------- evaluation
    def evaluate(self, p_inlet, constants: RunConstants, Phi=None, E_s=None):
        """Model flow (m^3/s) at inlet pressures ``p_inlet`` (Pa) for a run's constants (default: the fit)."""
        Phi = self.Phi if Phi is None else Phi
        E_s = self.E_s if E_s is None else E_s
        return flow_rate(p_inlet, Phi, E_s, constants.weight, constants.conductance, constants.stiffness,
                         constants.bending, wall="coupled" if constants.wall == "coupled" else "membrane")

    def steps_table(self) -> pd.DataFrame:
        """The used steps of every run with the fitted flow and the normalised residual."""
        rows = []
        for r in self.runs:
            q_fit = self.evaluate(r.steps["p_inlet_Pa"], r.constants)
            t = r.steps.copy()
            t.insert(0, "run", r.name)
            t["q_fit_m3_per_s"] = q_fit
            t["residual_sigma"] = (t["q_m3_per_s"] - q_fit) / t["q_stderr_m3_per_s"]
            t["q_darcy_m3_per_s"] = r.constants.darcy_flow(t["p_inlet_Pa"], self.Phi)
            rows.append(t)
        return pd.concat(rows, ignore_index=True)

    def curve(self, n: int = 200) -> pd.DataFrame:
        """The fitted curve of each run on ``n`` log-spaced pressures spanning its steps, with lmfit's
        ``eval_uncertainty`` (1 sigma) and the Darcy line and plateau level."""
        design = self.design
        out = []
        for i, r in enumerate(self.runs):
            p = pressure_grid(r.steps["p_inlet_Pa"], n)
            kw = design.independent(p, i)
            q = self.evaluate(p, r.constants)
            try:
                with _warnings.catch_warnings():
                    _warnings.simplefilter("ignore")
                    dq = self.result.eval_uncertainty(sigma=1, **kw)
            except Exception:  # no covariance: no band
                dq = np.full(p.shape, np.nan)
            out.append(pd.DataFrame({"run": r.name, "p_inlet_Pa": p, "q_fit_m3_per_s": q,
                                     "q_fit_stderr_m3_per_s": np.asarray(dq, dtype=float),
                                     "q_darcy_m3_per_s": r.constants.darcy_flow(p, self.Phi),
                                     "q_plateau_m3_per_s": r.constants.plateau_flow(self.Phi, self.E_s)}))
        return pd.concat(out, ignore_index=True)

    # ---------------------------------------------------------------- reporting
    def summary(self) -> dict:
        """The readable summary written as ``fit.json``."""
        res = self.result
        cov = self.covariance
        nfree = int(res.nfree)
        return jsonable({
            "schema": SCHEMA,
            "created_utc": self.created_utc,
            "Phi": self.Phi, "Phi_stderr": self.Phi_stderr,
            "E_s_Pa": self.E_s, "E_s_Pa_stderr": self.E_s_stderr,
            "log10_E_s": float(self._param("log10_E_s").value), "log10_E_s_stderr": self.log10_E_s_stderr,
            "correlation": self.correlation,
            "covariance": {"parameters": list(VARIED), "matrix": None if cov is None else cov.tolist()},
            "intervals": self.intervals,
            "chi_square": float(res.chisqr), "reduced_chi_square": float(res.redchi), "dof": nfree,
            "chi_square_p_value": _chi2_sf(float(res.chisqr), nfree),
            "n_steps": self.n_steps, "n_runs": len(self.runs), "scale_covar": bool(self.settings.scale_covar),
            "success": bool(res.success), "message": str(res.message), "nfev": int(res.nfev),
            "method": "lmfit Model.fit, leastsq (Levenberg-Marquardt), weights 1/q_stderr",
            "scan": None if self.scan is None else self.scan.describe(),
            "diagnostics": self.diagnostics,
            "warnings": list(self.warnings),
            "posterior": None if self.posterior is None else self.posterior.describe(),
            "runs": [r.describe() for r in self.runs],
            "settings": asdict(self.settings),
            "versions": self.versions, "git": self.git,
            "files": {k: v for k, v in FILES.items() if k != "posterior" or self.posterior is not None},
        })

    def report(self) -> str:
        """lmfit's ``fit_report``, the profile intervals, the posterior summary and the warnings, as text."""
        lines = [self.result.fit_report(), ""]
        if self.intervals.get("levels"):
            lines.append("[[Profile-likelihood intervals]] (" + self.intervals["method"] + ")")
            for name in ("Phi", "E_s_Pa"):
                spans = ", ".join(f"{lvl}: [{lo:.6g}, {hi:.6g}]" if lo is not None and hi is not None else f"{lvl}: n/a"
                                  for lvl, (lo, hi) in self.intervals[name].items())
                lines.append(f"    {name:7s} {spans}")
            lines.append("")
        if self.posterior is not None:
            d = self.posterior.describe()
            lines.append(f"[[Posterior]] emcee, {d['n_samples']} samples, acceptance {d['acceptance_fraction']:.2f}")
            for name in ("Phi", "E_s_Pa"):
                pc = d[name]["percentiles"]
                lines.append(f"    {name:7s} median {d[name]['median']:.6g}, 68% [{pc['16']:.6g}, {pc['84']:.6g}]")
            lines.append("")
        dg = self.diagnostics
        lines.append("[[Checks]]")
        lines.append(f"    largest shortfall of the fitted flow below the Darcy line: "
                     f"{dg.get('darcy_departure', float('nan')):.1%} of it, or "
                     f"{dg.get('darcy_departure_sigma', float('nan')):.3g} standard errors (E_s is identified by these)")
        for w in self.warnings:
            lines.append(f"    warning: {w}")
        if not self.warnings:
            lines.append("    no warnings")
        return "\n".join(lines) + "\n"

    def headline(self) -> str:
        """One line: the values, errors, correlation and chi-square."""
        def pm(v, e):
            return f"{v:.5g} +/- {e:.2g}" if e is not None else f"{v:.5g} (no error estimate)"

        corr = f"{self.correlation:.3f}" if self.correlation is not None else "n/a"
        return (f"Phi = {pm(self.Phi, self.Phi_stderr)}, E_s = {pm(self.E_s, self.E_s_stderr)} Pa "
                f"(correlation {corr}); chi-square {self.result.chisqr:.4g} on {self.result.nfree} dof, "
                f"{self.n_steps} steps from {len(self.runs)} run(s)")

    # ---------------------------------------------------------------- files
    def save(self, out_dir, *, figure: bool = True) -> Path:
        """Write the fit folder atomically (replacing an earlier fit folder, never other content).

        Files: ``fit.json`` (summary), ``modelresult.json`` (lmfit ``save_modelresult``), ``fit_report.txt``,
        ``fit_steps.csv`` (data, fit, residuals), ``fit_curve.csv`` (dense curve with its 1-sigma band),
        ``scan.csv``, ``posterior.csv`` (with a posterior) and ``fit.png``.
        """
        from lmfit.model import save_modelresult

        out_dir = Path(out_dir)
        prepare_out_dir(out_dir, FILES["summary"], "fit output", [r.folder for r in self.runs])
        with atomic_dir(out_dir) as tmp:
            save_modelresult(self.result, str(tmp / FILES["modelresult"]))
            steps = self.steps_table()
            steps.to_csv(tmp / FILES["steps"], index=False)
            curve = self.curve()
            curve.to_csv(tmp / FILES["curve"], index=False)
            if self.scan is not None:
                self.scan.table().to_csv(tmp / FILES["scan"], index=False)
            if self.posterior is not None:
                self.posterior.samples.to_csv(tmp / FILES["posterior"], index=False)
            write_text(tmp / FILES["report"], self.report())
            if figure:
                from beadflow.fit.figures import fit_figure

                fit_figure(self, steps, curve, tmp / FILES["figure"])
            write_json(tmp / FILES["summary"], self.summary())
        return out_dir

    @classmethod
    def load(cls, fit_dir) -> "RigidFit":
        """Read a fit folder written by :meth:`save` (lmfit ``load_modelresult`` plus ``fit.json``)."""
        from lmfit.model import load_modelresult

        fit_dir = Path(fit_dir)
        summary_path = fit_dir / FILES["summary"]
        if not summary_path.exists():
            raise InputError("no fit.json (not a beadflow fit output folder?)", path=fit_dir)
        try:
            s = json.loads(summary_path.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise InputError(f"unreadable fit.json: {exc}", path=summary_path) from None
        if s.get("schema") != SCHEMA:
            raise InputError(f"schema {s.get('schema')!r}, expected {SCHEMA!r}", path=summary_path)
        mr_path = fit_dir / FILES["modelresult"]
        if not mr_path.exists():
            raise InputError("no modelresult.json (the lmfit result of the fit)", path=fit_dir)
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")
            result = load_modelresult(str(mr_path), funcdefs={"rigid_flow_model": rigid_flow_model})
        steps = pd.read_csv(fit_dir / FILES["steps"])
        runs = []
        for d in s["runs"]:
            c = d["constants"]
            consts = RunConstants(weight=c["weight_Pa"], conductance=c["conductance_m3_per_s_Pa"],
                                  stiffness=np.inf if c["stiffness_Pa"] is None else c["stiffness_Pa"],
                                  bending=c["bending_T"], wall=c["wall"])
            t = steps.loc[steps["run"].astype(str) == d["name"],
                          ["step", "p_inlet_Pa", "q_m3_per_s", "q_stderr_m3_per_s"]].reset_index(drop=True)
            runs.append(RunData(name=d["name"], folder=d["folder"], run_wall=d["run_wall"], constants=consts,
                                steps=t, n_total=d["n_total"], excluded=d["excluded"], hashes=d["hashes"]))
        settings = dict(s["settings"])
        for k in ("scan_Phi", "scan_E_s", "scan_points", "sigmas"):
            settings[k] = tuple(settings[k])
        posterior = None
        if s.get("posterior") and (fit_dir / FILES["posterior"]).exists():
            p = s["posterior"]
            posterior = Posterior(samples=pd.read_csv(fit_dir / FILES["posterior"]), acceptance=p["acceptance_fraction"],
                                  autocorr=p["autocorrelation_time"], settings=p["settings"])
        fit = cls(result=result, runs=runs, settings=FitSettings(**settings), intervals=s["intervals"],
                  diagnostics=s["diagnostics"], warnings=s["warnings"], posterior=posterior,
                  created_utc=s["created_utc"], versions=s["versions"], git=s.get("git") or {})
        fit.source = fit_dir
        fit.hashes = {name: sha256_file(fit_dir / name) for name in (FILES["summary"], FILES["modelresult"])}
        return fit


def _stderr(par) -> float | None:
    e = par.stderr
    return float(e) if e is not None and np.isfinite(e) else None


def _chi2_sf(x: float, dof: int) -> float | None:
    from scipy.stats import chi2

    return float(chi2.sf(x, dof)) if dof > 0 else None


def pressure_grid(p, n: int) -> np.ndarray:
    """``n`` log-spaced pressures (Pa) from just below to just above the pressures ``p``."""
    p = np.asarray(p, dtype=float)
    lo = max(float(np.min(p)), 1.0) / 1.25
    return np.geomspace(lo, float(np.max(p)) * 1.05, n)


# ------------------------------------------------------------------------------------------ the fit
def fit_rigid(out_dirs, settings: FitSettings | None = None) -> RigidFit:
    """Fit ``Phi`` and ``E_s`` on one or several rigid-wall ingest outputs.

    Parameters
    ----------
    out_dirs : path-like or sequence of path-like
        ``beadflow ingest`` output folders of rigid runs (each with ``steps.csv`` and ``run.toml``).
    settings : FitSettings, optional

    Returns
    -------
    RigidFit
        ``.Phi``, ``.E_s`` (Pa), their standard errors and correlation, profile intervals, the lmfit
        ``ModelResult`` (``.result``), checks and warnings; ``.save(folder)`` writes it.

    Raises
    ------
    InputError
        A folder that is not an ingest output, a flexible run, fewer usable steps than parameters,
        all steps flagged, flow rates or standard errors that are not positive, columns not in SI units.
    """
    settings = settings or FitSettings()
    dirs = [out_dirs] if isinstance(out_dirs, (str, Path)) else list(out_dirs)
    if not dirs:
        raise InputError("no ingest output folders given")
    runs = [load_run(d, all_steps=settings.all_steps, wall=settings.wall, gravity=settings.gravity,
                     bending=settings.bending) for d in dirs]
    for r in runs:
        if r.run_wall != "rigid":
            raise InputError(f"run '{r.name}' is a flexible run ([run] wall = \"{r.run_wall}\"); Phi and E_s are "
                             f"fitted on rigid-wall runs, then 'beadflow predict --flexible' predicts this one",
                             path=Path(r.folder) / "run.toml", key="run.wall")
    names = [r.name for r in runs]
    if len(set(names)) < len(names):
        for i, r in enumerate(runs):
            r.name = f"{r.name}#{i + 1}"
    design = Design.stack(runs, settings.wall)
    n = design.p.size
    if n < N_PARAMS:
        where = ", ".join(f"{r.name}: {len(r.steps)}" for r in runs)
        raise InputError(f"{n} usable step(s) ({where}) is fewer than the {N_PARAMS} fitted parameters (Phi, E_s); "
                         f"a fit needs at least {N_PARAMS} (and a pressure ladder reaching beyond the Darcy regime)")
    warnings = []
    scan = None
    if settings.scan:
        scan = scan_chi_square(design, settings.scan_Phi, settings.scan_E_s, settings.scan_points)
        start = scan.best
        if scan.on_edge:
            warnings.append(f"the chi-square scan's best cell (Phi = {start[0]:.3g}, E_s = {start[1]:.3g} Pa) lies on "
                            f"the edge of the scanned range; the optimum may lie outside the plausible range")
    else:
        start = (settings.guess_Phi, settings.guess_E_s)
    model = make_model()
    params = model.make_params(Phi=dict(value=start[0]), log10_E_s=dict(value=math.log10(start[1])))
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore", RuntimeWarning)
        result = model.fit(design.q, params, weights=1.0 / design.sigma, scale_covar=settings.scale_covar,
                           **design.independent())
    fit = RigidFit(result=result, runs=runs, settings=settings, scan=scan, created_utc=now(), git=git_state(),
                   versions=versions())
    warnings += _check_fit(fit, design)
    fit.intervals = _intervals(result, settings, warnings)
    fit.diagnostics = _diagnostics(fit, design)
    warnings += _identifiability(fit)
    if settings.posterior:
        fit.posterior = _posterior(model, design, result, settings, warnings)
    fit.warnings = warnings
    return fit


def _check_fit(fit: RigidFit, design: Design) -> list:
    res = fit.result
    out = []
    if not res.success:
        out.append(f"the least-squares fit did not converge ({res.message})")
    if not res.errorbars or fit.covariance is None:
        out.append("lmfit could not estimate the covariance (singular Jacobian): the data do not determine both "
                   "Phi and E_s; no standard errors")
    for name, (lo, hi) in (("Phi", PHI_BOUNDS), ("log10_E_s", LOG10_E_S_BOUNDS)):
        v = res.params[name].value
        if min(v - lo, hi - v) < 1e-6 * (hi - lo):
            out.append(f"{name} = {v:.6g} sits on its bound [{lo:g}, {hi:g}]")
    nfree = int(res.nfree)
    if nfree <= 0:
        out.append(f"as many steps as parameters ({fit.n_steps}): no degrees of freedom to check the fit; no "
                   "profile intervals")
    elif not fit.settings.scale_covar:
        from scipy.stats import chi2

        lo, hi = chi2.cdf(res.chisqr, nfree), chi2.sf(res.chisqr, nfree)
        if hi < CHI2_ALPHA / 2:
            out.append(f"reduced chi-square {res.redchi:.3g} on {nfree} dof is implausibly large for the stated "
                       f"standard errors (p = {hi:.2g}): the scatter exceeds them or the model misses the data; the "
                       f"uncertainties are too small, consider --scale-covar")
        elif lo < CHI2_ALPHA / 2:
            out.append(f"reduced chi-square {res.redchi:.3g} on {nfree} dof is implausibly small (p = {lo:.2g}): the "
                       f"standard errors of the flow seem overestimated")
    return out


def _prob_chi2(best, new):
    """Profile probability with trusted errors: ``Delta chi^2`` against the chi-square distribution."""
    from scipy.stats import chi2

    nfix = best.nvarys - new.nvarys
    return chi2.cdf(max(new.chisqr - best.chisqr, 0.0), nfix)


def _intervals(result, settings: FitSettings, warnings: list) -> dict:
    """Profile-likelihood intervals of ``Phi`` and ``E_s`` with lmfit's ``conf_interval``."""
    from scipy.special import erf

    levels = sorted(settings.sigmas)
    method = ("profile likelihood, lmfit conf_interval, Delta chi-square threshold (errors trusted)"
              if not settings.scale_covar else "profile likelihood, lmfit conf_interval, F-test (errors rescaled)")
    out = {"method": method, "levels": {f"{s:g}sigma": float(erf(s / math.sqrt(2))) for s in levels}}
    empty = {f"{s:g}sigma": [None, None] for s in levels}
    out["Phi"], out["E_s_Pa"] = dict(empty), dict(empty)
    if not levels or result.nfree <= 0 or not result.errorbars:
        out["levels"] = {} if not levels else out["levels"]
        return out
    kw = {} if settings.scale_covar else {"prob_func": _prob_chi2}
    with _warnings.catch_warnings(record=True) as caught:
        _warnings.simplefilter("always")
        try:
            ci = result.conf_interval(p_names=list(VARIED), sigmas=levels, **kw)
        except Exception as exc:  # lmfit raises MinimizerException without sensible errors
            warnings.append(f"profile intervals could not be computed ({exc})")
            return out
    for w in caught:
        if issubclass(w.category, UserWarning):
            warnings.append(f"profile intervals: {w.message}")
    for name, key, f in (("Phi", "Phi", float), ("log10_E_s", "E_s_Pa", lambda v: 10.0 ** v)):
        rows = ci[name]
        k = len(levels)
        for i, s in enumerate(levels):
            lo, hi = rows[k - 1 - i][1], rows[k + 1 + i][1]
            out[key][f"{s:g}sigma"] = [f(lo) if np.isfinite(lo) else None, f(hi) if np.isfinite(hi) else None]
    return out


def _diagnostics(fit: RigidFit, design: Design) -> dict:
    """How far the data leave the Darcy line, and the conditioning of the two parameters."""
    q_fit = fit.result.best_fit
    q_d = np.concatenate([r.constants.darcy_flow(r.steps["p_inlet_Pa"], fit.Phi) for r in fit.runs])
    dep = 1.0 - q_fit / q_d
    dep_sigma = (q_d - q_fit) / design.sigma
    k = int(np.argmax(dep_sigma))
    cov = fit.covariance
    cond = None
    if fit.correlation is not None:
        r = abs(fit.correlation)
        cond = (1.0 + r) / (1.0 - r) if r < 1 else None
    return {"darcy_departure": float(np.max(dep)), "darcy_departure_sigma": float(dep_sigma[k]),
            "darcy_departure_at_Pa": float(design.p[k]),
            "P_max": float(np.max(design.p) / fit.E_s), "correlation_condition_number": cond,
            "covariance_available": cov is not None}


def _identifiability(fit: RigidFit) -> list:
    out = []
    d = fit.diagnostics
    if d["darcy_departure_sigma"] < DARCY_SIGMAS:
        out.append(f"no step departs from the Darcy line by more than {DARCY_SIGMAS:g} standard errors (largest: "
                   f"{d['darcy_departure']:.2%}, {d['darcy_departure_sigma']:.2g} sigma): in the Darcy regime the flow "
                   f"does not depend on E_s, so the data cannot identify both parameters; add steps at higher pressure")
    corr = fit.correlation
    if corr is not None and abs(corr) > MAX_CORRELATION:
        out.append(f"Phi and E_s are almost degenerate (correlation {corr:.4f}): the data constrain one combination")
    rel = fit.log10_E_s_stderr
    if rel is not None and rel * math.log(10.0) > MAX_REL_STDERR:
        out.append(f"E_s is poorly determined (relative standard error {rel * math.log(10.0):.0%})")
    return out


def _posterior(model, design: Design, result, settings: FitSettings, warnings: list) -> Posterior:
    try:
        import emcee  # noqa: F401
    except ImportError:
        raise InputError("--posterior needs the optional package emcee (pip install 'beadflow[mcmc]')") from None
    params = result.params.copy()
    kws = dict(nwalkers=settings.walkers, steps=settings.steps, burn=settings.burn, thin=settings.thin,
               is_weighted=True, seed=settings.seed, progress=False)
    printed = io.StringIO()
    with _warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(printed):
        _warnings.simplefilter("always")
        mc = model.fit(design.q, params, weights=1.0 / design.sigma, method="emcee", fit_kws=kws,
                       scale_covar=False, **design.independent())
    chain = mc.flatchain[list(VARIED)].reset_index(drop=True)
    chain["E_s_Pa"] = 10.0 ** chain["log10_E_s"]
    acc = float(np.mean(mc.acceptance_fraction))
    if not ACCEPTANCE[0] <= acc <= ACCEPTANCE[1]:
        warnings.append(f"posterior: mean acceptance fraction {acc:.2f} is outside {ACCEPTANCE[0]:g}-{ACCEPTANCE[1]:g}")
    emcee_log = logging.getLogger("emcee")
    level = emcee_log.level
    emcee_log.setLevel(logging.ERROR)  # it logs the short-chain case; it becomes a warning below
    try:
        tau = np.atleast_1d(mc.sampler.get_autocorr_time(discard=settings.burn, quiet=True))
    finally:
        emcee_log.setLevel(level)
    acor = {n: float(t) for n, t in zip(VARIED, tau)}
    n_kept = settings.steps - settings.burn
    if np.any(~np.isfinite(tau)) or n_kept < 50 * np.max(tau):
        warnings.append(f"posterior: the chain ({n_kept} steps after burn-in) is shorter than 50 autocorrelation "
                        f"times (tau = {np.max(tau):.3g} steps); run more --mcmc-steps for a reliable sample")
    for w in caught:
        if issubclass(w.category, UserWarning) and "autocorr" not in str(w.message).lower():
            warnings.append(f"posterior: {str(w.message).splitlines()[0]}")
    return Posterior(samples=chain, acceptance=acc, autocorr=acor,
                     settings={"walkers": settings.walkers, "steps": settings.steps, "burn": settings.burn,
                               "thin": settings.thin, "seed": settings.seed, "is_weighted": True,
                               "priors": {"Phi": list(PHI_BOUNDS), "log10_E_s": list(LOG10_E_S_BOUNDS)}})


__all__ = ["FitSettings", "RunData", "Design", "Scan", "Posterior", "RigidFit", "fit_rigid", "load_run",
           "make_model", "rigid_flow_model", "scan_chi_square", "data_hashes", "pressure_grid"]
