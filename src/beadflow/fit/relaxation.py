"""The relaxation fit (``beadflow fit --transient``): the permeability prefactor from the relaxations within each hold.

The steady fit assumes the Kozeny-Carman prefactor ``k_bar = r_b^2 / C_KC`` of ``run.toml``. The
relaxation of the flow after each pressure change runs on the time scale ``mu l0^2 / (k_bar E_s)``, so
the within-step flow rates of ingest (``relaxation.csv``, :mod:`beadflow.lab.bins`) measure ``k_bar``
itself. :func:`fit_relaxation` fits a factor ``k_factor`` on the prefactor (``k_bar = k_factor r_b^2 /
C_KC``) together with ``Phi`` and ``E_s``:

* **Model**: the time-dependent model (:func:`beadflow.model.transient.simulate`) through the run's
  measured steps (:func:`~beadflow.fit.holdcheck.run_protocol`: each step at its mean inlet pressure,
  from the steady state at the reservoir head), time unit ``mu l0^2 / (k_factor k_bar E_s)``, flow
  ``Q* = k_factor (k_bar E_s r0^2 / (mu l0)) Q``. Each bin's model rate is the least-squares slope of
  the model's collected volume over the span of the bin's readings (:func:`bin_spans`;
  :func:`~beadflow.fit.holdcheck.window_rates`, the hold check's estimator, which is ingest's), the same
  estimator as the data's.
* **Data**: every usable bin of every run (no excluding flag, a positive standard error), weights
  ``1/sigma``. The bins cover each hold from ``bin_first`` after the change to its end, so the late bins
  carry the steady flow and the early ones its relaxation; the steady steps are not used again.
* **Parameters**: ``Phi``, ``log10_E_s`` and ``log10_k_factor`` (``E_s`` and ``k_factor`` are lmfit
  expressions, their linear errors from the covariance, not rescaled: the bins' standard errors are
  trusted, as in the steady fit), started from the steady fit and ``k_factor = 1``. The fit is
  Levenberg-Marquardt on one Jacobian carried from step to step
  (:meth:`~beadflow.fit.profile.SharedJacobian.least_squares`: forward differences at the start with
  relative steps ``sqrt(epsfcn)``, Broyden-updated after every model run, renewed where a step fails), to
  :data:`FIT_TOL` in chi-square; its covariance is from forward differences at the best fit. No point is
  run twice: the signal's run (:func:`relaxation_signal`) is the fit's first, the bins' and the curve's
  model the best fit's.
* **Intervals**: profile likelihood (:func:`~beadflow.fit.profile.profile_limits`) at 68% and 95%
  (``Delta chi^2`` 0.99 and 3.84) for the factor, ``Phi`` and ``E_s``, next to the linear errors. Every
  profile point (and the verdict's, at 1) is fitted on the fit's Jacobian, carried on from point to point,
  to :data:`PROFILE_TOL` in chi-square: one to five model runs a point where an lmfit fit of the two
  other parameters took about eighteen. ``Phi``
  and the factor are strongly correlated (about -0.997 on six-step runs): along that ridge the chi-square
  is not quadratic and the linear errors are optimistic; the profile follows the ridge.
* **Verdict**: from the profile: the factor is *consistent with 1* when the profile's ``Delta chi^2`` at
  ``k_factor = 1`` (the other two fitted again) is at most 3.84, i.e. 1 lies inside the 95% profile
  interval; the verdict quotes that ``Delta chi^2`` and its p-value.

The result (:class:`RelaxationFit`) reports itself, is saved in the fit folder (``permeability.json``,
``permeability_bins.csv``, ``permeability.png``) and read back with :meth:`RelaxationFit.load`.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from beadflow.errors import InputError, SolverError
from beadflow.fit.checks import on_bounds
from beadflow.fit.holdcheck import model_groups, run_protocol, window_rates
from beadflow.fit.model import LOG10_E_S_BOUNDS, PHI_BOUNDS
from beadflow.fit.profile import SharedJacobian, delta_chi2, profile_limits

#: Bounds of ``log10 k_factor``: the prefactor within a factor 30 of Kozeny-Carman's.
LOG10_K_BOUNDS = (-1.5, 1.5)
#: Samples of the model's collected volume per bin for its least-squares slope.
SAMPLES = 12
#: Coverages of the profile-likelihood intervals, by name.
LEVELS = {"68%": 0.6827, "95%": 0.95}
#: The level whose interval decides the verdict (1 inside it: consistent with 1).
VERDICT_LEVEL = "95%"
#: Reported parameter: (lmfit parameter, map from it to the reported value).
PROFILED = {"k_factor": ("log10_k_factor", lambda v: 10.0 ** v), "Phi": ("Phi", float),
            "E_s_Pa": ("log10_E_s", lambda v: 10.0 ** v)}
#: Most model evaluations of one profile point (a fit of the two other parameters).
PROFILE_NFEV = 60
#: The fit stops where a step gains, or a Gauss-Newton step on a fresh Jacobian promises, less than this in
#: chi-square (:meth:`~beadflow.fit.profile.SharedJacobian.least_squares`): every ``Delta chi^2`` of the
#: profiles is taken from its minimum.
FIT_TOL = 1e-3
#: The same for a profile point: ``1e-2`` in chi-square is ``2.5e-3`` in the signed root ``z`` at the 95%
#: limit, an eighth of the profile's tolerance on ``z`` (:func:`~beadflow.fit.profile.profile_limits`, 0.02).
PROFILE_TOL = 1e-2
#: Fewest standard errors (root sum of squares over the bins) by which the relaxation must lift the bins
#: above the steady flow for the factor to be identified at all.
MIN_SIGNAL = 3.0
FILES = {"summary": "permeability.json", "bins": "permeability_bins.csv", "curve": "permeability_curve.csv",
         "figure": "permeability.png"}
SCHEMA = "beadflow.permeability/1"


@dataclass(frozen=True)
class _Run:
    name: str
    scene: object
    steps: object
    bins: object  # usable bins only
    wall: str


def load_runs(fit) -> list:
    """The runs of a steady fit with their ``relaxation.csv`` (usable bins only)."""
    from beadflow.lab.bins import usable
    from beadflow.lab.ingest import load_bins, load_steps

    runs = []
    for r in fit.runs:
        scene, steps = load_steps(r.folder)
        bins = load_bins(r.folder)
        ok = usable(bins)
        runs.append(_Run(r.name, scene, steps, bins.loc[ok].reset_index(drop=True), r.constants.wall))
    n = sum(len(r.bins) for r in runs)
    if n < 4:
        raise InputError(f"{n} usable within-step bin(s) in relaxation.csv; the transient fit of Phi, E_s and the "
                         f"permeability factor needs at least 4 (longer holds or a higher balance rate)",
                         path=Path(fit.runs[0].folder) / "relaxation.csv")
    return runs


def bin_model(run: _Run, Phi, E_s, k_factor, *, cells=32, rtol=1e-6, gravity=True, samples=SAMPLES):
    """Model rate of every bin of ``run`` (m^3/s): the least-squares slope of the collected volume.

    Parameters
    ----------
    run : _Run
    Phi, E_s, k_factor : float
        Reference porosity, skeleton modulus (Pa) and factor on ``k_bar``.
    cells, rtol : int, float
        Resolution and time tolerance of :func:`beadflow.model.transient.simulate`.
    gravity : bool

    Returns
    -------
    (ndarray, TransientResult, float)
        The bin rates, the model run and its time unit in seconds.
    """
    _, unit, _, _, proto = run_protocol(run.scene, run.steps, E_s, k_factor)
    t0 = float(run.steps["t_change_s"].min())
    ta, tb = bin_spans(run.bins)
    a = (ta - t0) / unit
    b = np.minimum((tb - t0) / unit, proto.t_end)
    slope, r = window_rates(proto, a, b, samples, cells=cells, rtol=rtol,
                            **model_groups(run.scene, E_s, Phi, run.wall, gravity))
    return k_factor * float(run.scene.flow_scale(E_s)) * slope, r, unit


def bin_spans(bins):
    """Per bin, the span ``(first, last)`` of the readings its rate was fitted to (s), where the model's rate is
    taken: ``t_first_s`` and ``t_last_s`` of ``relaxation.csv``, or (a file from before those columns) the
    bin's edges. The readings end one balance interval before ``t_end_s``; a model rate over the edges would
    be taken later in a decaying relaxation than the data's (on generated runs of 0.5 mm beads the factor
    then came out 0.5 standard errors low)."""
    a, b = bins["t_start_s"].to_numpy(float), bins["t_end_s"].to_numpy(float)
    if "t_first_s" in bins and "t_last_s" in bins:
        f, l = bins["t_first_s"].to_numpy(float), bins["t_last_s"].to_numpy(float)
        ok = np.isfinite(f) & np.isfinite(l) & (l > f)
        a, b = np.where(ok, f, a), np.where(ok, l, b)
    return a, b


def relaxation_signal(runs, Phi, E_s, *, cells=32, rtol=1e-6, gravity=True, evaluated=None) -> float:
    """How visible the relaxation is in the bins: ``sqrt(sum(((q_model - q_steady) / sigma)^2))`` at ``k_factor = 1``.

    ``q_steady`` is each bin's step's steady flow (the model's, at the step's pressure): the bins as they
    would be if the bed settled at once. Below :data:`MIN_SIGNAL` the data cannot tell the factor.
    ``evaluated``: the runs' :func:`bin_model` at ``(Phi, E_s, 1)`` when already computed (else run here).
    """
    total = 0.0
    if evaluated is None:
        evaluated = [bin_model(r, Phi, E_s, 1.0, cells=cells, rtol=rtol, gravity=gravity) for r in runs]
    for r, (q, tr, _) in zip(runs, evaluated):
        steps = r.steps.sort_values("t_change_s")["step"].astype(int).tolist()
        q_ss = np.array([tr.holds[steps.index(int(s))]["Q_steady"] for s in r.bins["step"]])
        q_ss = q_ss * float(r.scene.flow_scale(E_s))
        total += float(np.sum(((q - q_ss) / r.bins["q_stderr_m3_per_s"].to_numpy(float)) ** 2))
    return math.sqrt(total)


def permeability_reading(runs, k_factor: float) -> str:
    """The factor read as the bed's permeability constant by each run's scene; one sentence where they agree."""
    readings = {r.name: r.scene.permeability_reading(k_factor) for r in runs}
    if len(set(readings.values())) == 1:
        return next(iter(readings.values()))
    return "; ".join(f"run {name}: {text}" for name, text in readings.items())


@dataclass(frozen=True)
class RelaxationFit:
    """The relaxation fit: ``Phi``, ``E_s`` and the factor on ``k_bar``, their errors, the verdict on 1.

    Attributes
    ----------
    values, stderr : dict
        ``Phi``, ``E_s_Pa``, ``k_factor`` (and the fitted ``log10_E_s``, ``log10_k_factor``); stderr None
        where lmfit could not estimate it.
    correlation : list of list
        Correlation of (``Phi``, ``log10_E_s``, ``log10_k_factor``).
    chi_square, reduced_chi_square : float
    n_bins, dof, nfev : int
    consistent : bool or None
        1 inside the 95% profile interval: the profile's ``Delta chi^2`` at 1 at most 3.84 (None: no profile).
    z : float or None
        ``(k_factor - 1) / stderr``, the linear z-score.
    intervals : dict
        ``method``, ``levels`` (``{"68%": 0.6827, "95%": 0.95}``) and per profiled parameter (``k_factor``,
        ``Phi``, ``E_s_Pa``) ``{level: [lo, hi]}`` (None: beyond a bound, or not bracketed).
    at_one : dict
        The profile at ``k_factor = 1``: ``delta_chi_square``, ``p_value``, ``z`` (its signed root).
    reading : str
        The factor read as the bed's permeability constant (:meth:`beadflow.lab.scene.Scene.permeability_reading`,
        e.g. "f = 3.4 on the paper's r_b^2/150: the bed's k = r_b^2/44, nearest Carman's ..."); one per run
        (named) where the runs' scenes differ in their constant.
    elapsed_s : float
        Wall time of the fit and its profiles.
    evaluations : int
        Model runs of the fit and its profiles, each at a point of its own (``nfev``: of the fit alone, the
        signal's run included).
    bins : pandas.DataFrame
        Per bin: ``run, step, bin, t_change_s, t_start_s, t_end_s, q_m3_per_s, q_stderr_m3_per_s, q_model_m3_per_s,
        residual`` (in standard errors).
    curve : pandas.DataFrame
        The model's outflow at the fitted values: ``run, t_s`` (from the first change), ``q_out_m3_per_s``.
    start : dict
        The steady fit's values the fit started from.
    """

    values: dict
    stderr: dict
    correlation: list
    chi_square: float
    reduced_chi_square: float
    n_bins: int
    dof: int
    nfev: int
    success: bool
    message: str
    consistent: bool | None
    z: float | None
    bins: object
    start: dict
    curve: object = None
    settings: dict = field(default_factory=dict)
    warnings: tuple = ()
    elapsed_s: float = 0.0
    intervals: dict = field(default_factory=dict)
    at_one: dict = field(default_factory=dict)
    evaluations: int = 0
    reading: str = ""

    @property
    def k_factor(self) -> float:
        return self.values["k_factor"]

    def interval(self, name: str = "k_factor", level: str = VERDICT_LEVEL):
        """The profile interval ``[lo, hi]`` of ``name`` at ``level`` (None: not profiled)."""
        return (self.intervals.get(name) or {}).get(level)

    def verdict(self) -> str:
        """One sentence on the factor: consistent with 1 or not, from the profile, with the linear error beside
        it; then the factor read as a permeability constant (:attr:`reading`)."""
        return self._judgement() + (f"; {self.reading}" if self.reading else "")

    def _judgement(self) -> str:
        e = self.stderr.get("k_factor")
        lin = f"linear +/- {e:.2g}" if e is not None else "no linear error"
        if self.consistent is None:
            if e is None:
                return f"k_bar factor {self.k_factor:.4g} (no error estimate: consistency with 1 cannot be judged)"
            return f"k_bar factor {self.k_factor:.4g} ({lin}; no profile: consistency with 1 cannot be judged)"
        word = "consistent with 1" if self.consistent else "NOT consistent with 1"
        span = _span(self.interval())
        d = self.at_one
        return (f"k_bar factor {self.k_factor:.4g}, {VERDICT_LEVEL} profile interval {span} ({lin}): {word} "
                f"(profile Delta chi-square {d['delta_chi_square']:.3g} at 1, p = {d['p_value']:.2g}; Kozeny-Carman's "
                f"prefactor {'holds' if self.consistent else 'does not hold'} for this bed)")

    def brief(self) -> dict:
        """The values and verdict that ``fit.json`` repeats (its ``permeability``)."""
        return {"k_factor": self.k_factor, "k_factor_stderr": self.stderr.get("k_factor"), "Phi": self.values["Phi"],
                "E_s_Pa": self.values["E_s_Pa"], "consistent_with_1": self.consistent, "z": self.z,
                "k_factor_interval": self.interval(), "verdict": self.verdict(),
                "permeability_reading": self.reading, "file": FILES["summary"]}

    def headline(self) -> str:
        def pm(name):
            e = self.stderr.get(name)
            return f"{self.values[name]:.5g} +/- {e:.2g}" if e is not None else f"{self.values[name]:.5g}"

        return (f"transient fit: Phi = {pm('Phi')}, E_s = {pm('E_s_Pa')} Pa, k_bar factor = {pm('k_factor')}; "
                f"chi-square {self.chi_square:.4g} on {self.dof} dof, {self.n_bins} bins")

    def interval_lines(self) -> list:
        """One line per profiled parameter: its profile intervals next to its linear error."""
        out = []
        for name in PROFILED:
            spans = self.intervals.get(name)
            if not spans:
                continue
            e = self.stderr.get(name)
            lin = f"linear +/- {e:.3g}" if e is not None else "no linear error"
            out.append(f"{name:8s} {self.values[name]:.6g}: " + ", ".join(f"{lvl} {_span(v)}" for lvl, v in spans.items())
                       + f" ({lin})")
        return out

    def to_dict(self) -> dict:
        from beadflow.serialize import jsonable

        return jsonable({
            "schema": SCHEMA, "values": self.values, "stderr": self.stderr,
            "correlation": {"parameters": ["Phi", "log10_E_s", "log10_k_factor"], "matrix": self.correlation},
            "chi_square": self.chi_square, "reduced_chi_square": self.reduced_chi_square, "n_bins": self.n_bins,
            "dof": self.dof, "nfev": self.nfev, "success": self.success, "message": self.message,
            "intervals": self.intervals, "at_one": self.at_one,
            "consistent_with_1": self.consistent, "z": self.z, "verdict": self.verdict(),
            "permeability_reading": self.reading,
            "consistency_rule": f"the profile's Delta chi-square at k_factor = 1 at most "
                                f"{delta_chi2(LEVELS[VERDICT_LEVEL]):.3g} (1 inside the {VERDICT_LEVEL} profile interval)",
            "start": self.start, "settings": self.settings, "warnings": list(self.warnings),
            "elapsed_s": self.elapsed_s, "evaluations": self.evaluations,
            "method": "Levenberg-Marquardt on one shared, Broyden-updated Jacobian (beadflow.fit.profile.SharedJacobian), "
                      "errors trusted, covariance from forward differences at the best fit; profile likelihood "
                      "(beadflow.fit.profile, the profile points fitted on the same Jacobian); model: "
                      "beadflow.model.transient through the measured steps, least-squares slope of the collected "
                      "volume per bin",
            "files": FILES,
        })

    def report(self) -> str:
        lines = ["[[Transient fit]] within-step relaxations (relaxation.csv)", f"    {self.headline()}",
                 f"    {self.verdict()}"]
        if self.intervals.get("levels"):
            lines.append(f"    profile-likelihood intervals ({self.intervals['method']}):")
            lines += [f"        {line}" for line in self.interval_lines()]
        lines.append(f"    started from the steady fit: Phi = {self.start['Phi']:.5g}, E_s = {self.start['E_s_Pa']:.5g} Pa")
        for w in self.warnings:
            lines.append(f"    warning: {w}")
        return "\n".join(lines) + "\n"

    def write(self, folder, *, figure: bool = True) -> None:
        """Write the files of :data:`FILES` into ``folder`` (inside the fit folder's atomic write)."""
        from beadflow.fileio import write_json

        folder = Path(folder)
        self.bins.to_csv(folder / FILES["bins"], index=False)
        if self.curve is not None:
            self.curve.to_csv(folder / FILES["curve"], index=False)
        write_json(folder / FILES["summary"], self.to_dict())
        if figure:
            from beadflow.fit.figures import permeability_figure

            permeability_figure(self, folder / FILES["figure"])

    @classmethod
    def load(cls, fit_dir) -> "RelaxationFit":
        """Read the transient fit saved in a fit folder."""
        import pandas as pd

        from beadflow.fileio import read_json

        fit_dir = Path(fit_dir)
        d = read_json(fit_dir / FILES["summary"], SCHEMA, "no permeability.json (the fit was run without --transient)")
        bins = pd.read_csv(fit_dir / FILES["bins"])
        curve = pd.read_csv(fit_dir / FILES["curve"]) if (fit_dir / FILES["curve"]).exists() else None
        return cls(values=d["values"], stderr=d["stderr"], correlation=d["correlation"]["matrix"],
                   chi_square=d["chi_square"], reduced_chi_square=d["reduced_chi_square"], n_bins=d["n_bins"],
                   dof=d["dof"], nfev=d["nfev"], success=d["success"], message=d["message"],
                   consistent=d["consistent_with_1"], z=d["z"], bins=bins, start=d["start"], curve=curve,
                   settings=d.get("settings", {}), warnings=tuple(d.get("warnings", [])),
                   elapsed_s=d.get("elapsed_s", 0.0), intervals=d.get("intervals", {}), at_one=d.get("at_one", {}),
                   evaluations=d.get("evaluations", 0), reading=d.get("permeability_reading", ""))


def fit_relaxation(fit, *, cells: int = 32, rtol: float = 1e-6, epsfcn: float = 1e-5, max_nfev: int = 200,
                   profiles=tuple(PROFILED), progress=None) -> RelaxationFit:
    """Fit ``Phi``, ``E_s`` and the factor on ``k_bar`` to the within-step flow rates of ``fit``'s runs.

    Parameters
    ----------
    fit : beadflow.fit.result.RigidFit
        The steady fit (its runs' ingest folders must hold ``relaxation.csv``); its values start the fit.
    cells, rtol : int, float
        Resolution and time tolerance of the time-dependent model at each evaluation.
    epsfcn : float
        The first Jacobian's forward differences: relative steps ``sqrt(epsfcn)`` in ``Phi``, ``E_s`` and the
        factor, well above the integrator's noise ``rtol`` (MINPACK's convention; the Jacobian at the best
        fit, for the covariance and the profiles, steps a third of each standard error).
    max_nfev : int
        Most model evaluations of the fit (each profile point has :data:`PROFILE_NFEV`).
    profiles : sequence of str
        Parameters (of ``k_factor``, ``Phi``, ``E_s_Pa``) whose profile-likelihood intervals are computed;
        the profile at ``k_factor = 1`` that decides the verdict is always computed.
    progress : callable, optional
        ``progress(done, total)`` after each evaluation (``total`` an estimate that can grow).

    Returns
    -------
    RelaxationFit

    Raises
    ------
    InputError
        No ``relaxation.csv``, too few usable bins, or bins that do not resolve the relaxation
        (:func:`relaxation_signal` below :data:`MIN_SIGNAL`); a steady fit of a power law (the relaxation
        fit runs the paper's closure only).
    SolverError
        The time-dependent model failed at the start values, or the fit did not converge.
    """
    import lmfit

    if fit.law != "mackenzie":
        raise InputError(f"the relaxation fit takes a steady fit of the paper's closure (fit --law mackenzie); "
                         f"this one fitted the {fit.law} law, whose exponents it would have to fit too, which it "
                         f"does not do yet")
    import pandas as pd


    t_start = _time.perf_counter()
    runs = load_runs(fit)
    gravity = bool(fit.settings.gravity)
    q = np.concatenate([r.bins["q_m3_per_s"].to_numpy(float) for r in runs])
    sigma = np.concatenate([r.bins["q_stderr_m3_per_s"].to_numpy(float) for r in runs])
    params = lmfit.Parameters()
    params.add("Phi", value=float(np.clip(fit.Phi, 0.02, 0.9)), min=PHI_BOUNDS[0], max=PHI_BOUNDS[1])
    params.add("log10_E_s", value=math.log10(fit.E_s), min=LOG10_E_S_BOUNDS[0], max=LOG10_E_S_BOUNDS[1])
    params.add("log10_k_factor", value=0.0, min=LOG10_K_BOUNDS[0], max=LOG10_K_BOUNDS[1])
    params.add("E_s", expr="10**log10_E_s")
    params.add("k_factor", expr="10**log10_k_factor")
    count = [0]
    runs_at = {}  # (Phi, E_s, k_factor) -> the runs' bin_model there: no point is run twice

    def evaluate(Phi, E_s, k):
        key = (float(Phi), float(E_s), float(k))
        if key not in runs_at:
            count[0] += 1
            runs_at[key] = [bin_model(r, Phi, E_s, k, cells=cells, rtol=rtol, gravity=gravity) for r in runs]
        return runs_at[key]

    def values_of(p):
        return p["Phi"].value, 10.0 ** p["log10_E_s"].value, 10.0 ** p["log10_k_factor"].value

    def residual(p):
        try:
            m = np.concatenate([qb for qb, _, _ in evaluate(*values_of(p))])
        except SolverError:
            m = np.zeros_like(q)  # a region of parameters where the model fails is penalised, not undefined
        if progress is not None:
            progress(count[0], max(count[0] + 4, 40))
        return (q - m) / sigma

    Phi0, E_s0 = values_of(params)[:2]  # the fit's first point: the signal's run is its first evaluation
    try:
        signal = relaxation_signal(runs, Phi0, E_s0, evaluated=evaluate(Phi0, E_s0, 1.0))
    except SolverError as exc:
        raise SolverError(f"the time-dependent model failed at the steady fit's values (Phi = {fit.Phi:.4g}, E_s = "
                          f"{fit.E_s:.4g} Pa): {exc}", regime="transient fit",
                          hint="check the steady fit first, or fit without --transient") from None
    if signal < MIN_SIGNAL:
        first = runs[0].bins["t_start_s"].iloc[0] - runs[0].bins["t_change_s"].iloc[0]
        raise InputError(f"the within-step rates do not resolve the relaxation: at the steady fit's values it lifts "
                         f"the bins above the steady flow by {signal:.2g} standard errors in all (root sum of squares; "
                         f"at least {MIN_SIGNAL:g} needed), so the permeability factor is not identified; the "
                         f"relaxation is over before the first bin ({first:g} s after each change) or drowned in the "
                         f"balance noise. Ingest with a smaller --bin-first, or run slower beds or a faster, quieter "
                         f"balance", path=Path(fit.runs[0].folder) / "relaxation.csv")
    h = math.sqrt(epsfcn)
    steps = {"Phi": h * params["Phi"].value, "log10_E_s": h / math.log(10.0), "log10_k_factor": h / math.log(10.0)}
    fitter, res = SharedJacobian.least_squares(residual, params, steps=steps, tol=FIT_TOL, max_nfev=max_nfev,
                                               profile_tol=PROFILE_TOL, profile_nfev=PROFILE_NFEV)
    keys = {"Phi": "Phi", "E_s_Pa": "E_s", "k_factor": "k_factor", "log10_E_s": "log10_E_s",
            "log10_k_factor": "log10_k_factor"}  # reported name: lmfit parameter
    values = {key: res.params[name].value for key, name in keys.items()}
    stderr = {}
    for key, name in keys.items():
        e = res.params[name].stderr
        stderr[key] = float(e) if e is not None and np.isfinite(e) and e > 0 else None
    corr = None
    if res.covar is not None:
        c = np.asarray(res.covar, dtype=float)
        d = np.sqrt(np.diag(c))
        corr = (c / np.outer(d, d)).tolist()
    warnings = []
    if not res.success:
        warnings.append(f"the fit did not converge: {res.message}")
    if stderr["k_factor"] is None:
        warnings.append("the covariance could not be estimated: the relaxations do not constrain the three "
                        "parameters (holds much longer than the relaxation, or too few bins)")
    warnings += on_bounds(res.params, {"log10_k_factor": LOG10_K_BOUNDS, "log10_E_s": LOG10_E_S_BOUNDS}, rel=1e-3)
    if res.nfree > 0:
        from scipy.stats import chi2

        p_value = float(chi2.sf(res.chisqr, res.nfree))
        if p_value < 1e-3:
            warnings.append(f"reduced chi-square {res.redchi:.3g} (p = {p_value:.2g}): the within-step rates scatter "
                            f"more than their standard errors say, or the model misses something within the holds "
                            f"(an overshoot of the controller, drops); the errors are not rescaled")
    z = None
    if stderr["k_factor"] is not None:
        z = (values["k_factor"] - 1.0) / stderr["k_factor"]
    fit_nfev = count[0]
    intervals, at_one = _profiles(residual, res, fitter, profiles, warnings)
    consistent = None if not at_one else bool(at_one["delta_chi_square"] <= delta_chi2(LEVELS[VERDICT_LEVEL]))
    Phi, E_s, k = values_of(res.params)
    best = evaluate(Phi, E_s, k)
    final = np.concatenate([qb for qb, _, _ in best])
    curves = [pd.DataFrame({"run": r.name, "t_s": tr.t * unit, "q_out_m3_per_s": tr.Q_out * k * float(r.scene.flow_scale(E_s))})
              for r, (_, tr, unit) in zip(runs, best)]
    table = pd.concat([r.bins.assign(run=r.name) for r in runs], ignore_index=True)
    table = table[["run", "step", "bin", "t_change_s", "t_start_s", "t_end_s", "q_m3_per_s", "q_stderr_m3_per_s"]]
    table = table.assign(q_model_m3_per_s=final, residual=(q - final) / sigma)
    return RelaxationFit(
        values={k: float(v) for k, v in values.items()}, stderr=stderr, correlation=corr,
        chi_square=float(res.chisqr), reduced_chi_square=float(res.redchi), n_bins=int(q.size), dof=int(res.nfree),
        nfev=int(fit_nfev), success=bool(res.success), message=str(res.message), consistent=consistent, z=z,
        bins=table, start={"Phi": fit.Phi, "E_s_Pa": fit.E_s}, curve=pd.concat(curves, ignore_index=True),
        settings={"cells": cells, "rtol": rtol, "epsfcn": epsfcn, "samples_per_bin": SAMPLES, "gravity": gravity},
        warnings=tuple(warnings), elapsed_s=_time.perf_counter() - t_start, intervals=intervals, at_one=at_one,
        evaluations=count[0], reading=permeability_reading(runs, values["k_factor"]))


def _profiles(residual, res, fitter, names, warnings):
    """The profile intervals of ``names`` and the profile at ``k_factor = 1`` (see :func:`fit_relaxation`):
    every profile point fitted on the fit's Jacobian (:class:`~beadflow.fit.profile.SharedJacobian`); the fit
    at 1 starts on the line through the best fit and the factor's profile point nearest 1."""
    from scipy.stats import chi2

    intervals = {"method": "profile likelihood, Delta chi-square against chi-square(1), errors trusted "
                           "(beadflow.fit.profile)", "levels": dict(LEVELS)}
    starts = [(res.params["log10_k_factor"].value, res.params)]
    for key in names:
        name, to_value = PROFILED[key]
        try:
            out = profile_limits(residual, res, name, LEVELS.values(), fitter=fitter)
        except SolverError as exc:
            warnings.append(f"the profile of {key} could not be computed ({exc})")
            continue
        intervals[key] = {lvl: [None if v is None else float(to_value(v)) for v in out["limits"][level]]
                          for lvl, level in LEVELS.items()}
        if key == "k_factor":
            starts = out["nuisance"]
        for lvl, (lo, hi) in intervals[key].items():
            if lo is None or hi is None:
                warnings.append(f"the {lvl} profile interval of {key} is open on the "
                                f"{'low' if lo is None else 'high'} side (the profile stays below the level up to "
                                f"the parameter's bound): the data do not bound it there")
                break
    chi1, _ = fitter.fit("log10_k_factor", 0.0, _toward(starts, res.params, "log10_k_factor", 0.0))
    if chi1 < res.chisqr - 0.05:
        warnings.append(f"the profile at k_factor = 1 found a lower chi-square ({chi1:.4g}) than the fit "
                        f"({res.chisqr:.4g}): the fit stopped short of its minimum")
    d = max(chi1 - float(res.chisqr), 0.0)
    at_one = {"delta_chi_square": d, "p_value": float(chi2.sf(d, 1)),
              "z": math.copysign(math.sqrt(d), res.params["log10_k_factor"].value)}
    return intervals, at_one


def _toward(points, best, name: str, x: float) -> dict:
    """Start values of the parameters other than ``name`` at ``name = x``: on the line through the best fit
    and the profile point (``points``: ``(x, Parameters)``) nearest ``x`` (that point's values where it is
    the best fit)."""
    x_hat = best[name].value
    near_x, near = min(points, key=lambda p: abs(p[0] - x))
    others = [n for n, par in best.items() if par.vary and n != name]
    if near_x == x_hat:
        return {n: near[n].value for n in others}
    w = (x - near_x) / (near_x - x_hat)
    return {n: near[n].value + w * (near[n].value - best[n].value) for n in others}


def _span(v) -> str:
    if not v:
        return "n/a"
    lo, hi = v
    return f"[{'n/a' if lo is None else f'{lo:.4g}'}, {'n/a' if hi is None else f'{hi:.4g}'}]"


__all__ = ["fit_relaxation", "RelaxationFit", "bin_model", "bin_spans", "permeability_reading", "load_runs", "relaxation_signal", "FILES", "LEVELS",
           "VERDICT_LEVEL", "MIN_SIGNAL"]
