"""The results of a fit: the steady fit (:class:`RigidFit`: values, errors and correlation, its checks) and
the campaign's fit (:class:`CampaignFit`: the steady fit, the hold check and the relaxation fit), which
reports itself and writes the fit folder (``fit.json``, lmfit's ``modelresult.json``, tables, figures) and
reads it back. Both are immutable once made: what a later stage adds makes a new :class:`CampaignFit`.
"""
from __future__ import annotations

import json
import math
import warnings as _warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from beadflow.errors import InputError
from beadflow.fileio import atomic_dir, read_json, sha256_file, write_json, write_text
from beadflow.fit.data import Design, RunData, pressure_grid
from beadflow.fit.flow import RunConstants, flow_rate
from beadflow.fit.holdcheck import HoldCheck
from beadflow.fit.model import FUNCDEFS, LAWS, VARIED, law_names, law_specs, varied
from beadflow.fit.posterior import Posterior
from beadflow.fit.relaxation import RelaxationFit
from beadflow.fit.scan import Scan
from beadflow.fit.settings import FitSettings
from beadflow.lab.outputs import jsonable, prepare_out_dir

SCHEMA = "beadflow.fit/1"
FILES = {"summary": "fit.json", "modelresult": "modelresult.json", "report": "fit_report.txt",
         "steps": "fit_steps.csv", "curve": "fit_curve.csv", "scan": "scan.csv", "posterior": "posterior.csv",
         "figure": "fit.png"}
HOLDS_FILE = "holds.csv"
#: The model's outflow of the hold check (:meth:`beadflow.fit.holdcheck.HoldCheck.flow_table`).
HOLDS_FLOW_FILE = "holds_flow.csv"


@dataclass(frozen=True)
class RigidFit:
    """The steady fit (:func:`~beadflow.fit.rigid_fit.fit_rigid`): lmfit's ModelResult plus the data,
    intervals and checks.

    Immutable: :func:`~beadflow.fit.rigid_fit.fit_rigid` makes it whole. It reports itself
    (:meth:`report`); :meth:`save` writes a fit folder holding it alone and :meth:`load` reads the steady
    fit of any fit folder (:class:`CampaignFit` for the whole folder).

    Attributes
    ----------
    result : lmfit.model.ModelResult
    runs : tuple of RunData
    settings : FitSettings
    intervals, diagnostics : dict
        Profile-likelihood intervals; the Darcy departure and conditioning (:mod:`beadflow.fit.checks`).
    warnings : tuple of str
        The fit's checks (read from a folder: every warning the folder records).
    scan, posterior : Scan or None, Posterior or None
    created_utc : str
    versions, git : dict
    source : Path or None
        The fit folder it was read from (None for a fit made in this process).
    hashes : dict or None
        sha256 of that folder's ``fit.json`` and ``modelresult.json``.
    """

    result: object  # lmfit.model.ModelResult
    runs: tuple
    settings: FitSettings
    intervals: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)
    warnings: tuple = ()
    scan: Scan | None = None
    posterior: Posterior | None = None
    created_utc: str = ""
    versions: dict = field(default_factory=dict)
    git: dict = field(default_factory=dict)
    source: Path | None = None
    hashes: dict | None = None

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
    def law(self) -> str:
        """The fitted law (:data:`beadflow.fit.model.LAWS`): ``mackenzie``, ``power`` or ``power-both``."""
        return self.settings.law

    @property
    def exponents(self) -> dict:
        """The fitted exponents of the law: ``{}``, ``{"n": ...}`` or ``{"n": ..., "m": ...}``."""
        return {k: float(self._param(k).value) for k in LAWS[self.law]}

    @property
    def exponent_stderr(self) -> dict:
        """Standard errors of :attr:`exponents` (None where not estimated)."""
        return {k: _stderr(self._param(k)) for k in LAWS[self.law]}

    @property
    def laws(self) -> dict:
        """The fitted closure in the solver's spelling: ``{"elastic_law": ..., "permeability_law": ...}``."""
        return law_names(**self.exponents)

    @property
    def law_specs(self) -> dict:
        """The fitted closure as :func:`beadflow.solve` takes it (law objects; the paper's: None)."""
        return law_specs(**self.exponents)

    @property
    def correlations(self) -> dict | None:
        """Correlation matrix of every fitted parameter (``{"parameters": [...], "matrix": [[...]]}``), or None."""
        covar = getattr(self.result, "covar", None)
        if covar is None:
            return None
        names = list(self.result.var_names)
        v = varied(self.law)
        c = np.asarray(covar, dtype=float)[np.ix_([names.index(n) for n in v], [names.index(n) for n in v])]
        d = np.sqrt(np.diag(c))
        if not np.all(d > 0):
            return None
        return {"parameters": ["E_s" if x == "log10_E_s" else x for x in v], "matrix": (c / np.outer(d, d)).tolist()}

    @property
    def best_values(self) -> np.ndarray:
        """``(Phi, log10_E_s)`` at the optimum."""
        return np.array([float(self._param(n).value) for n in VARIED])

    @property
    def n_steps(self) -> int:
        return int(self.result.ndata)

    @property
    def design(self) -> Design:
        return Design.stack(self.runs, self.settings.wall, self.settings.rtol)

    # ---------------------------------------------------------------- evaluation
    def evaluate(self, p_inlet, constants: RunConstants, Phi=None, E_s=None):
        """Model flow (m^3/s) at inlet pressures ``p_inlet`` (Pa) for a run's constants (default: the fit)."""
        Phi = self.Phi if Phi is None else Phi
        E_s = self.E_s if E_s is None else E_s
        return flow_rate(p_inlet, Phi, E_s, constants.weight, constants.conductance, constants.stiffness,
                         constants.bending, wall="coupled" if constants.wall == "coupled" else "membrane",
                         rtol=self.settings.rtol, **self.law_specs)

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
                                     "q_plateau_m3_per_s": self.plateau_flow(r.constants)}))
        return pd.concat(out, ignore_index=True)

    def plateau_flow(self, constants: RunConstants) -> float:
        """The rigid tube's compaction plateau ``W(Phi) * conductance * E_s`` (m^3/s) of the fitted law; NaN
        for a law without one (its ``W`` diverges as the porosity goes to 0: the flow grows without bound)."""
        if self.law == "mackenzie":
            return constants.plateau_flow(self.Phi, self.E_s)
        from beadflow.model.asymptotics import Q_plateau
        from beadflow.model.laws import make_closure

        specs = self.law_specs
        closure = make_closure(specs["elastic_law"], specs["permeability_law"])
        with np.errstate(all="ignore"):
            w = float(Q_plateau(self.Phi, closure))
        return w * constants.conductance * self.E_s if np.isfinite(w) and w > 0 else float("nan")

    # ---------------------------------------------------------------- reporting
    def summary(self, warnings=None) -> dict:
        """The readable summary of the steady fit (``fit.json`` without the hold check and relaxation fit).

        It holds no timestamp (the time of the fit is :attr:`created_utc`, the file's own date): a rerun on
        the same inputs writes the same bytes, so what depends on the fit is not made stale by it.
        ``warnings`` replaces the fit's own (a campaign reports all of its warnings here).
        """
        res = self.result
        cov = self.covariance
        nfree = int(res.nfree)
        return jsonable({
            "schema": SCHEMA,
            "Phi": self.Phi, "Phi_stderr": self.Phi_stderr,
            "E_s_Pa": self.E_s, "E_s_Pa_stderr": self.E_s_stderr,
            "log10_E_s": float(self._param("log10_E_s").value), "log10_E_s_stderr": self.log10_E_s_stderr,
            "correlation": self.correlation,
            "covariance": {"parameters": list(VARIED), "matrix": None if cov is None else cov.tolist()},
            "law": self.law, **self.laws,
            **({"exponents": self.exponents, "exponents_stderr": self.exponent_stderr,
                "correlations": self.correlations} if self.law != "mackenzie" else {}),
            "intervals": self.intervals,
            "chi_square": float(res.chisqr), "reduced_chi_square": float(res.redchi), "dof": nfree,
            "chi_square_p_value": _chi2_sf(float(res.chisqr), nfree),
            "n_steps": self.n_steps, "n_runs": len(self.runs), "scale_covar": bool(self.settings.scale_covar),
            "success": bool(res.success), "message": str(res.message), "nfev": int(res.nfev),
            "method": "lmfit Model.fit, leastsq (Levenberg-Marquardt), weights 1/q_stderr",
            "scan": None if self.scan is None else self.scan.describe(),
            "diagnostics": self.diagnostics,
            "warnings": list(self.warnings if warnings is None else warnings),
            "posterior": None if self.posterior is None else self.posterior.describe(),
            "runs": [r.describe() for r in self.runs],
            "settings": asdict(self.settings),
            "versions": self.versions, "git": self.git,
            "files": {k: v for k, v in FILES.items() if k != "posterior" or self.posterior is not None},
        })

    def report(self, warnings=None) -> str:
        """lmfit's ``fit_report``, the profile intervals, the posterior summary and the warnings (``warnings``
        replaces the fit's own), as text."""
        lines = [self.result.fit_report(), ""]
        if self.intervals.get("levels"):
            lines.append("[[Profile-likelihood intervals]] (" + self.intervals["method"] + ")")
            for name in ("Phi", "E_s_Pa") + LAWS[self.law]:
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
        warnings = self.warnings if warnings is None else warnings
        for w in warnings:
            lines.append(f"    warning: {w}")
        if not warnings:
            lines.append("    no warnings")
        return "\n".join(lines) + "\n"

    def headline(self) -> str:
        """One line: the values, errors, correlation and chi-square."""
        def pm(v, e):
            return f"{v:.5g} +/- {e:.2g}" if e is not None else f"{v:.5g} (no error estimate)"

        corr = f"{self.correlation:.3f}" if self.correlation is not None else "n/a"
        err = self.exponent_stderr
        law = "".join(f", {k} = {pm(v, err[k])}" for k, v in self.exponents.items())
        return (f"Phi = {pm(self.Phi, self.Phi_stderr)}, E_s = {pm(self.E_s, self.E_s_stderr)} Pa{law} "
                f"(correlation {corr}); chi-square {self.result.chisqr:.4g} on {self.result.nfree} dof, "
                f"{self.n_steps} steps from {len(self.runs)} run(s)")

    # ---------------------------------------------------------------- files
    def save(self, out_dir, *, figure: bool = True) -> Path:
        """Write a fit folder holding this steady fit alone (:meth:`CampaignFit.save`)."""
        return CampaignFit(self).save(out_dir, figure=figure)

    @classmethod
    def load(cls, fit_dir) -> "RigidFit":
        """The steady fit of a fit folder written by :meth:`CampaignFit.save`, with every warning the folder
        records, its :attr:`source` and :attr:`hashes` (lmfit ``load_modelresult`` plus ``fit.json``)."""
        return CampaignFit.load(fit_dir).steady

    def write(self, folder, *, figure: bool = True) -> None:
        """Write the steady fit's files (not ``fit.json`` or the report) into ``folder`` (inside a fit folder's
        atomic write)."""
        folder = Path(folder)
        write_text(folder / FILES["modelresult"], modelresult_json(self.result))
        steps = self.steps_table()
        steps.to_csv(folder / FILES["steps"], index=False)
        curve = self.curve()
        curve.to_csv(folder / FILES["curve"], index=False)
        if self.scan is not None:
            self.scan.table().to_csv(folder / FILES["scan"], index=False)
        if self.posterior is not None:
            self.posterior.samples.to_csv(folder / FILES["posterior"], index=False)
        if figure:
            from beadflow.fit.figures import fit_figure

            fit_figure(self, steps, curve, folder / FILES["figure"])

    @classmethod
    def read(cls, fit_dir, s: dict, warnings) -> "RigidFit":
        """The steady fit from a fit folder and its ``fit.json`` summary ``s``."""
        from lmfit.model import load_modelresult

        fit_dir = Path(fit_dir)
        mr_path = fit_dir / FILES["modelresult"]
        if not mr_path.exists():
            raise InputError("no modelresult.json (the lmfit result of the fit)", path=fit_dir)
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")
            result = load_modelresult(str(mr_path), funcdefs=dict(FUNCDEFS))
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
        for k in ("scan_Phi", "scan_E_s", "scan_points", "sigmas", "scan_n", "scan_m"):
            if k in settings:
                settings[k] = tuple(settings[k])
        posterior = None
        if s.get("posterior") and (fit_dir / FILES["posterior"]).exists():
            p = s["posterior"]
            posterior = Posterior(samples=pd.read_csv(fit_dir / FILES["posterior"]), acceptance=p["acceptance_fraction"],
                                  autocorr=p["autocorrelation_time"], settings=p["settings"])
        scan = None
        if s.get("scan") and (fit_dir / FILES["scan"]).exists():
            scan = Scan.from_table(pd.read_csv(fit_dir / FILES["scan"]))
        return cls(result=result, runs=tuple(runs), settings=FitSettings(**settings), intervals=s["intervals"],
                   diagnostics=s["diagnostics"], warnings=tuple(warnings), scan=scan, posterior=posterior,
                   created_utc=s.get("created_utc", ""), versions=s["versions"], git=s.get("git") or {},
                   source=fit_dir, hashes={name: sha256_file(fit_dir / name)
                                           for name in (FILES["summary"], FILES["modelresult"])})


@dataclass(frozen=True)
class CampaignFit:
    """A campaign's fit: the steady fit, the check of its holds and the relaxation fit, as one folder.

    Made by :func:`~beadflow.fit.campaign.fit_campaign` (or around a steady fit alone: ``CampaignFit(fit)``);
    reports itself (:meth:`report`, :meth:`summary`), writes the fit folder (:meth:`save`) and reads it back
    (:meth:`load`).

    Attributes
    ----------
    steady : RigidFit
        The steady fit of ``Phi`` and ``E_s`` (with the hold check's window factors when its effect is on):
        the values predict uses.
    holds : HoldCheck or None
        Every hold against the time-dependent model (None: not checked).
    relaxation : RelaxationFit or None
        The relaxation fit of ``Phi``, ``E_s`` and the factor on ``k_bar`` (None: not made).
    warnings : tuple of str or None
        Every warning of the campaign: the steady fit's, the hold check's, and where the hold check or the
        relaxation fit says the steady values are biased (None: the steady fit's own).
    relaxation_error : BeadflowError or None
        Why the relaxation fit asked for was not made (the data cannot tell the factor); not written.
    """

    steady: RigidFit
    holds: HoldCheck | None = None
    relaxation: RelaxationFit | None = None
    warnings: tuple | None = None
    relaxation_error: Exception | None = None

    def __post_init__(self):
        if self.warnings is None:
            object.__setattr__(self, "warnings", tuple(self.steady.warnings))

    @property
    def runs(self):
        return self.steady.runs

    def headline(self) -> str:
        return self.steady.headline()

    def summary(self) -> dict:
        """``fit.json``: the steady fit's summary with every warning, the hold check and the relaxation fit's
        values and verdict."""
        s = self.steady.summary(self.warnings)
        files = s.pop("files")
        if self.holds is not None:
            s["holds"] = jsonable(self.holds.to_dict())
        if self.relaxation is not None:
            s["permeability"] = jsonable(self.relaxation.brief())
        s["files"] = files
        return s

    def report(self) -> str:
        """The steady fit's report with every warning, then the relaxation fit's (``fit_report.txt``)."""
        text = self.steady.report(self.warnings)
        return text if self.relaxation is None else text + "\n" + self.relaxation.report()

    def save(self, out_dir, *, figure: bool = True) -> Path:
        """Write the fit folder atomically (replacing an earlier fit folder, never other content).

        Files: ``fit.json`` (summary), ``modelresult.json`` (lmfit's ``ModelResult.dumps``, see
        :func:`modelresult_json`), ``fit_report.txt``, ``fit_steps.csv`` (data, fit, residuals),
        ``fit_curve.csv`` (dense curve with its 1-sigma band), ``scan.csv``, ``posterior.csv`` (with a
        posterior), ``fit.png``; ``holds.csv`` and ``holds_flow.csv`` (the model's outflow) with the hold check; the
        relaxation fit's files with it.
        """
        out_dir = Path(out_dir)
        prepare_out_dir(out_dir, FILES["summary"], "fit output", [r.folder for r in self.runs])
        with atomic_dir(out_dir) as tmp:
            self.steady.write(tmp, figure=figure)
            if self.holds is not None:
                self.holds.table().to_csv(tmp / HOLDS_FILE, index=False)
                flows = self.holds.flow_table()
                if flows is not None:
                    flows.to_csv(tmp / HOLDS_FLOW_FILE, index=False, float_format="%.17g")
            if self.relaxation is not None:
                self.relaxation.write(tmp, figure=figure)
            write_text(tmp / FILES["report"], self.report())
            write_json(tmp / FILES["summary"], self.summary())
        return out_dir

    @classmethod
    def load(cls, fit_dir) -> "CampaignFit":
        """Read a fit folder written by :meth:`save`."""
        fit_dir = Path(fit_dir)
        s = read_json(fit_dir / FILES["summary"], SCHEMA, "no fit.json (not a beadflow fit output folder?)")
        steady = RigidFit.read(fit_dir, s, s["warnings"])
        holds = None
        if s.get("holds") is not None:
            flow = fit_dir / HOLDS_FLOW_FILE
            holds = HoldCheck.from_dict(s["holds"], pd.read_csv(flow) if flow.is_file() else None)
        relaxation = RelaxationFit.load(fit_dir) if s.get("permeability") is not None else None
        return cls(steady, holds=holds, relaxation=relaxation, warnings=tuple(s["warnings"]))


def modelresult_json(result) -> str:
    """lmfit's ``ModelResult.dumps()`` in canonical form: every JSON object in sorted key order, also the
    parameters, which lmfit stores as a JSON string.

    lmfit writes ``Parameters.unique_symbols`` in the order of a set of names, which changes with the
    interpreter's string hashing: the same fit gave different bytes in every process. Canonical, the file
    depends on the fit alone; :func:`lmfit.model.load_modelresult` reads it as before.
    """
    def canon(x):
        if isinstance(x, dict):
            return {k: canon(v) for k, v in x.items()}
        if isinstance(x, list):
            return [canon(v) for v in x]
        if isinstance(x, str) and x[:1] in "{[":
            try:
                return json.dumps(canon(json.loads(x)), sort_keys=True)
            except ValueError:
                return x
        return x

    return json.dumps(canon(json.loads(result.dumps())), sort_keys=True)


def _stderr(par) -> float | None:
    e = par.stderr
    return float(e) if e is not None and np.isfinite(e) else None


def _chi2_sf(x: float, dof: int) -> float | None:
    from scipy.stats import chi2

    return float(chi2.sf(x, dof)) if dof > 0 else None


__all__ = ["SCHEMA", "FILES", "HOLDS_FILE", "HOLDS_FLOW_FILE", "RigidFit", "CampaignFit", "modelresult_json"]
