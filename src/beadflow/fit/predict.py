"""Predict a run's flow curve from the rigid-wall fit, with a sampled band, and compare it with the data.

With the fitted ``Phi`` and ``E_s`` and the run's own scene (for the silicone sleeve ``E_b, t_w, nu_b, r0,
l0``, hence ``S = E_b t_w/(E_s r0)`` and ``T``) the membrane model (or the coupled one) is solved at the
run's measured inlet pressures and on a log-spaced grid, with no further fitting (the paper's
"Experimental comparison"). The band comes from the fit's covariance: ``n_samples`` seeded
multivariate-normal draws of ``(Phi, log10_E_s)`` (the fitted parametrisation, truncated to the bounds),
or draws from the fit's emcee posterior, evaluated with the best fit by :func:`beadflow.model.solve.solve`
in vectorised slices of :data:`SOLVE_SLICE` points (each reported to ``progress``): every draw solved, or
with many draws a checked quadratic surrogate through 9 solves a pressure (:func:`_best_and_draws`). Samples without a steady state are counted per pressure (``n_band_failed``) and
left out of that pressure's percentiles; a best-fit point without one has no ``q_pred`` and says why
in ``status``.

The plateau verdict (:func:`plateau_verdict`) reads the curve's shape, not the solver's point labels.
"""
from __future__ import annotations

import contextlib
import math
import time
import warnings as _warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from beadflow.errors import InputError, OptionError
from beadflow.fileio import atomic_dir, write_json
from beadflow.fit.data import RunData, load_run, pressure_grid
from beadflow.fit.model import LOG10_E_S_BOUNDS, PHI_BOUNDS
from beadflow.fit.result import RigidFit
from beadflow.lab.outputs import jsonable, prepare_out_dir
from beadflow.provenance import git_state, now, versions

SCHEMA = "beadflow.predict/1"
KINDS = ("flexible", "rigid")
BANDS = ("covariance", "posterior")
#: Verdict rule: slope ``d ln q / d ln(P* + rho g l0)`` over the upper half of the (log) load range.
PLATEAU_SLOPE = 0.25
DARCY_SLOPE_TOL = 0.1
MIN_POINTS = 3
#: ``auto`` uses the coupled wall where the chi-phi coupling changes Q by more than this at the fitted
#: values (the effects rule of :func:`beadflow.lab.effects.decide_effects`).
COUPLING_TOLERANCE = 1e-3
FILES = {"table": "prediction.csv", "summary": "prediction.json", "figure": "prediction.png"}


@dataclass(frozen=True)
class PredictSettings:
    """How :func:`predict` predicts.

    Attributes
    ----------
    kind : {"flexible", "rigid"}
        The run to predict: a flexible (sleeve) run, or a rigid one (the fitted curve, or another syringe).
    wall : {"auto", "rigid", "membrane", "coupled"}
        Model. ``auto``: for a flexible run the membrane model, or the coupled one where the chi-phi
        coupling changes Q by more than 1e-3 at the fitted values and the run's pressures (the effects
        rule); for a rigid run the fit's rule.
    n_samples : int
        Draws of ``(Phi, E_s)`` for the band (0: no band).
    seed : int
        Seed of the draws.
    level : float
        Central probability of the band (0.95: the 2.5 and 97.5 percentiles).
    n_grid : int
        Log-spaced pressures of the dense curve (from 0.8x the lowest to 1.05x the highest step).
    band_grid : int
        How many of the grid pressures the draws are solved at (spread evenly, ends included); the band
        at the other grid pressures is interpolated (``band_interpolated``). The steps are always sampled.
    band : {"covariance", "posterior"}
        Draw from the fit's covariance (multivariate normal in ``Phi, log10_E_s``) or its emcee sample.
    all_steps : bool
        Compare every step with a flow, not only the steady ones.
    compare_walls : bool
        Also solve the other deformable wall (coupled for membrane and back) at the best fit.
    rtol : float
        Relative accuracy of the solves (1e-6 is far below any band).
    gravity, bending : bool
        Effects of the model (the bed's weight; finite bending layers), set by the pipeline from the
        effects ledger; off: ``L = 0``, the ``T -> 0`` limit.
    """

    kind: str = "flexible"
    wall: str = "auto"
    n_samples: int = 200
    seed: int = 0
    level: float = 0.95
    n_grid: int = 120
    band_grid: int = 32
    band: str = "covariance"
    all_steps: bool = False
    compare_walls: bool = False
    rtol: float = 1e-6
    gravity: bool = True
    bending: bool = True

    def __post_init__(self):
        from beadflow.fit.flow import WALLS

        if self.kind not in KINDS:
            raise OptionError("kind", self.kind, KINDS)
        if self.wall not in WALLS:
            raise OptionError("wall", self.wall, WALLS)
        if self.band not in BANDS:
            raise OptionError("band", self.band, BANDS)
        if self.n_samples < 0:
            raise OptionError("n_samples", self.n_samples, message="n_samples must be >= 0")
        if not 0 < self.level < 1:
            raise OptionError("level", self.level, message=f"the band level must be in (0, 1), got {self.level!r}")
        if self.n_grid < 2 or self.band_grid < 2:
            raise OptionError("n_grid", self.n_grid, message="the dense curve and its band need at least 2 pressures")


# ------------------------------------------------------------------------------------------ verdict
def plateau_verdict(p_inlet, q, weight, sigma=None) -> dict:
    """Plateau / no-plateau verdict from a curve's shape.

    Rule: with the load ``x = ln(P* + rho g l0)`` (inlet pressure plus the bed's weight, the load an
    undeformable bed's Darcy flow is proportional to) and ``y = ln q``, the slope ``s`` of ``y`` against
    ``x`` is fitted (weighted least squares, ``sigma(ln q) = sigma/q``) over the upper half of the ``x``
    range (points with ``x >= (x_min + x_max)/2``), and ``s_low`` over the lower half.

    * ``"plateau"``: ``s < 0.25`` (the flow grows by less than 19% per doubling of the load);
    * ``"darcy"``: ``|s - 1| < 0.1`` and ``|s_low - 1| < 0.1``: the curve has not left the Darcy line, so
      it cannot tell;
    * ``"no plateau"``: otherwise (the flow keeps rising);
    * ``"undetermined"``: fewer than 3 points in either half.

    Parameters
    ----------
    p_inlet : array_like
        Inlet pressures, Pa.
    q : array_like
        Flow rates, m^3/s (non-finite points are left out).
    weight : float
        ``rho g l0`` of the run, Pa.
    sigma : array_like, optional
        Standard errors of ``q`` (default: equal weights).

    Returns
    -------
    dict
        ``verdict``, ``slope_upper`` (+ ``_stderr``), ``slope_lower``, the pressure range used, ``n_upper``,
        ``n_lower``, and the ``rule`` in words.
    """
    p, q = np.asarray(p_inlet, dtype=float), np.asarray(q, dtype=float)
    s = np.ones_like(q) if sigma is None else np.asarray(sigma, dtype=float) / q
    ok = np.isfinite(p) & np.isfinite(q) & (q > 0) & np.isfinite(s) & (s > 0)
    x, y, s = np.log(p[ok] + weight), np.log(q[ok]), s[ok]
    out = {"rule": f"slope s of ln q against ln(p_inlet + rho g l0) over the upper half of the log-load range: "
                   f"plateau if s < {PLATEAU_SLOPE:g}; darcy (cannot tell) if |s - 1| < {DARCY_SLOPE_TOL:g} in both "
                   f"halves; no plateau otherwise", "n_points": int(ok.sum())}
    if x.size < 2 * MIN_POINTS - 1:
        return {**out, "verdict": "undetermined", "reason": f"fewer than {2 * MIN_POINTS - 1} points"}
    mid = 0.5 * (x.min() + x.max())
    up, low = x >= mid, x <= mid
    if up.sum() < MIN_POINTS or low.sum() < MIN_POINTS:
        return {**out, "verdict": "undetermined", "reason": f"fewer than {MIN_POINTS} points in a half of the range"}
    s_up, e_up = _slope(x[up], y[up], s[up])
    s_lo, e_lo = _slope(x[low], y[low], s[low])
    if sigma is None:  # a model curve: no errors to propagate
        e_up = e_lo = None
    if s_up < PLATEAU_SLOPE:
        verdict = "plateau"
    elif abs(s_up - 1.0) < DARCY_SLOPE_TOL and abs(s_lo - 1.0) < DARCY_SLOPE_TOL:
        verdict = "darcy"
    else:
        verdict = "no plateau"
    return {**out, "verdict": verdict, "slope_upper": s_up, "slope_upper_stderr": e_up, "slope_lower": s_lo,
            "slope_lower_stderr": e_lo, "n_upper": int(up.sum()), "n_lower": int(low.sum()),
            "upper_from_Pa": float(math.exp(mid) - weight), "p_range_Pa": [float(p[ok].min()), float(p[ok].max())]}


def _slope(x, y, s):
    w = 1.0 / s**2
    xm = np.sum(w * x) / np.sum(w)
    sxx = np.sum(w * (x - xm) ** 2)
    slope = float(np.sum(w * (x - xm) * y) / sxx)
    return slope, float(1.0 / math.sqrt(sxx))


# ------------------------------------------------------------------------------------------ result
@dataclass
class Prediction:
    """A predicted curve with its band, compared with the run's data.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per measured step (``point = "step"``) and per grid pressure (``"grid"``), sorted by
        pressure: ``p_inlet_Pa, P, q_pred_m3_per_s, q_lo_m3_per_s, q_hi_m3_per_s, n_band, n_band_failed``,
        ``q_meas_m3_per_s, q_meas_stderr_m3_per_s, residual_sigma, rel_residual`` (steps), the Darcy
        line and plateau level, and the best fit's ``status, regime, max_strain, valid_small_strain,
        contact_ok, compacted``.
    verdicts : dict
        ``data``, ``model`` (at the steps' pressures) and ``model_grid`` (:func:`plateau_verdict`).
    residuals, validity : dict
        Summaries of the comparison and of the flags along the curve.
    """

    run: RunData
    kind: str
    wall: str
    settings: PredictSettings
    table: pd.DataFrame
    verdicts: dict
    residuals: dict
    validity: dict
    n_samples: int
    samples: np.ndarray
    fit_info: dict
    fit_steps: pd.DataFrame | None = None
    fit_curve: pd.DataFrame | None = None
    warnings: list = field(default_factory=list)
    created_utc: str = ""
    elapsed_s: float = 0.0
    solve_s: float = 0.0
    n_solves: int = 0
    band_method: str = "every draw solved"
    versions: dict = field(default_factory=dict)
    git: dict = field(default_factory=dict)

    @property
    def steps(self) -> pd.DataFrame:
        return self.table[self.table["point"] == "step"].reset_index(drop=True)

    def summary(self) -> dict:
        """The readable summary written as ``prediction.json``.

        No timestamp and no timings (they stay on the object: :attr:`created_utc`, :attr:`elapsed_s`,
        :attr:`solve_s`): a rerun on the same inputs writes the same bytes, so the report built on it is
        not made stale.
        """
        return jsonable({
            "schema": SCHEMA, "kind": self.kind, "wall": self.wall,
            "run": self.run.describe(), "fit": self.fit_info,
            "band": {"source": self.settings.band, "n_samples": self.n_samples, "level": self.settings.level,
                     "seed": self.settings.seed, "parametrisation": "Phi, log10_E_s",
                     "n_solves": self.n_solves, "method": self.band_method},
            "verdicts": self.verdicts, "residuals": self.residuals, "validity": self.validity,
            "warnings": self.warnings, "settings": asdict(self.settings),
            "versions": self.versions, "git": self.git,
            "files": dict(FILES),
        })

    def headline(self) -> str:
        v = self.verdicts
        r = self.residuals
        rms = f"{r['rms_rel_residual']:.2%}" if r.get("rms_rel_residual") is not None else "n/a"
        return (f"{self.kind} prediction ({self.wall}) for {self.run.name}: data '{v['data']['verdict']}', model "
                f"'{v['model']['verdict']}'; {r['n']} steps, rms relative residual {rms}, "
                f"{r['inside_band']} of {r['n']} within band + 2 s.e.")

    def save(self, out_dir, *, figure: bool = True) -> Path:
        """Write ``prediction.csv``, ``prediction.json`` and ``prediction.png`` into ``out_dir`` atomically."""
        out_dir = Path(out_dir)
        inputs = [self.run.folder] + ([self.fit_info["source"]] if self.fit_info.get("source") else [])
        prepare_out_dir(out_dir, FILES["summary"], "prediction output", inputs)
        with atomic_dir(out_dir) as tmp:
            self.table.to_csv(tmp / FILES["table"], index=False)
            if figure:
                from beadflow.fit.figures import prediction_figure

                prediction_figure(self, tmp / FILES["figure"])
            write_json(tmp / FILES["summary"], self.summary())
        return out_dir


# ------------------------------------------------------------------------------------------ predict
#: Points per solve call of a prediction: the progress callback hears after each (the solver's own chunks
#: are 8192 points, which left a bar still for most of a prediction; with the band's surrogate a sleeve's
#: prediction is some 800 points, two slices). The solver iterates a slice's points together, so fewer,
#: larger slices cost less: the example sleeve's 788 coupled-wall points take 0.83 s in slices of 512
#: against 0.96 s in slices of 256 (and 0.89 s in one).
SOLVE_SLICE = 512
_SOLVED = ("Q", "status", "regime", "max_strain", "valid_small_strain", "contact_ok", "compacted")


#: The band's draws are evaluated on a quadratic surrogate when there are at least this many of them
#: (fewer: each draw is solved, which is then as cheap).
SURROGATE_MIN_DRAWS = 30
#: The surrogate is kept at a pressure where it agrees with direct solves at the check draws to this
#: relative accuracy in the flow rate (ten times the default solve accuracy); elsewhere every draw is solved.
SURROGATE_TOL = 1e-7
SURROGATE_CHECKS = 4
_NODES = np.array([-1.0, 0.0, 1.0])


def _points(x, p) -> tuple:
    """``(p_inlet, Phi, E_s)`` of every parameter row of ``x`` (``(m, 2)``: Phi, E_s) at every pressure ``p``."""
    return np.tile(p, x.shape[0]), np.repeat(x[:, 0], p.size), np.repeat(x[:, 1], p.size)


def _solve_blocks(c, blocks, rtol: float, progress=None) -> list:
    """Solve the blocks of ``(p_inlet, Phi, E_s)`` points in one sliced call (:func:`_solve_in_slices`); per
    block the solved fields, with ``q`` the flow rate in m^3/s."""
    sizes = [np.size(b[0]) for b in blocks]
    p, Phi, E_s = (np.concatenate([np.asarray(b[k], dtype=float) for b in blocks]) for k in range(3))
    r = _solve_in_slices(c.groups(p, Phi, E_s), p.size, rtol, progress)
    r["q"] = r["Q"] * c.conductance * E_s
    cuts = np.cumsum([0] + sizes)
    return [{k: v[a:b] for k, v in r.items()} for a, b in zip(cuts[:-1], cuts[1:])]


def _surrogate_stencil(draws: np.ndarray):
    """The 3 x 3 stencil in ``x = (Phi, log10 E_s)`` that spans the draws, as ``(Phi, E_s)`` rows, and each
    draw's coordinates ``u`` in ``[-1, 1]^2`` on it."""
    x = np.column_stack([draws[:, 0], np.log10(draws[:, 1])])
    centre = 0.5 * (x.min(axis=0) + x.max(axis=0))
    half = 0.5 * (x.max(axis=0) - x.min(axis=0))
    half = np.where(half > 0, half, 1e-9 * np.maximum(np.abs(centre), 1.0))
    st = np.array([[centre[0] + a * half[0], centre[1] + b * half[1]] for a in _NODES for b in _NODES])
    return np.column_stack([st[:, 0], 10.0 ** st[:, 1]]), (x - centre) / half


def _lagrange(t):
    """``(n, 3)``: the quadratic Lagrange basis on the nodes -1, 0, 1 at ``t``."""
    return np.column_stack([0.5 * t * (t - 1.0), 1.0 - t * t, 0.5 * t * (t + 1.0)])


def _surrogate(q_stencil, u) -> np.ndarray:
    """``q`` at the draws ``u`` from the stencil's flow rates (``(9, n_p)``): ``ln q`` interpolated by the
    tensor-product quadratic (exact at the stencil, NaN where a stencil point has none)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        ln = np.log(q_stencil).reshape(3, 3, -1)
        return np.exp(np.einsum("na,nb,abp->np", _lagrange(u[:, 0]), _lagrange(u[:, 1]), ln))


def _best_and_draws(c, p, p_band, fit: RigidFit, draws: np.ndarray, rtol: float, progress=None):
    """The best fit at every pressure ``p`` and the flow rate of every draw at ``p_band``.

    Returns ``(best-fit fields, draws' q (n_draws, p_band.size) in m^3/s, how the draws were evaluated,
    points solved)``. Fewer than :data:`SURROGATE_MIN_DRAWS` draws: each is solved. More: ``ln q`` is
    interpolated in the fitted parametrisation ``(Phi, log10 E_s)`` by the tensor-product quadratic through a
    3 x 3 stencil spanning the draws (9 solves a pressure instead of one per draw); the
    :data:`SURROGATE_CHECKS` draws farthest from the stencil's centre are solved too and keep their solved
    values, and at a pressure where the surrogate misses one of them by more than :data:`SURROGATE_TOL`
    (or a stencil point has no steady state) every draw is solved.
    """
    best = np.column_stack([[fit.Phi], [fit.E_s]])
    n_d = draws.shape[0]
    if n_d < SURROGATE_MIN_DRAWS:
        r, d = _solve_blocks(c, [_points(best, p), _points(draws, p_band)], rtol, progress)
        how = "every draw solved" if n_d else "no band"
        return r, d["q"].reshape(n_d, p_band.size), how, int(p.size + d["q"].size)
    stencil, u = _surrogate_stencil(draws)
    check = np.argsort(-np.max(np.abs(u), axis=1), kind="stable")[:SURROGATE_CHECKS]
    r, st, ck = _solve_blocks(c, [_points(best, p), _points(stencil, p_band), _points(draws[check], p_band)], rtol,
                              progress)
    n = p.size + st["q"].size + ck["q"].size
    q = _surrogate(st["q"].reshape(9, p_band.size), u)
    q_check = ck["q"].reshape(check.size, p_band.size)
    with np.errstate(invalid="ignore", divide="ignore"):
        miss = np.max(np.abs(q[check] / q_check - 1.0), axis=0)
    bad = ~(miss <= SURROGATE_TOL)  # NaN (a stencil or check point without a steady state) is bad too
    q[check] = q_check
    how = (f"quadratic surrogate in (Phi, log10_E_s) through a 3 x 3 stencil, checked against {check.size} draws "
           f"solved directly (largest miss {_sci(np.nanmax(miss))}, {SURROGATE_TOL:g} required)")
    if bad.any():
        rest = np.setdiff1d(np.arange(n_d), check)
        (d,) = _solve_blocks(c, [_points(draws[rest], p_band[bad])], rtol)
        q[np.ix_(rest, np.flatnonzero(bad))] = d["q"].reshape(rest.size, int(bad.sum()))
        n += d["q"].size
        how += f"; every draw solved at {int(bad.sum())} of {p_band.size} pressures"
    return r, q, how, int(n)


def _sci(x) -> str:
    return "n/a" if not np.isfinite(x) else f"{x:.1e}"


def _solve_in_slices(groups: dict, n: int, rtol: float, progress=None) -> dict:
    """:func:`beadflow.model.solve.solve` of the ``n`` points of ``groups`` in slices of :data:`SOLVE_SLICE`,
    calling ``progress(done, n)`` after each; the fields a prediction reads, as flat arrays.

    With more than one slice, the later half of the slices is solved in a forked child (:mod:`beadflow.forked`:
    a second core's worth) while this process solves the first half: the same slices, so the same answers bit
    for bit (and where forking is not safe, all of them here); ``progress`` hears of the child's slices when
    they are back."""
    from beadflow import forked

    slices = [slice(a, min(a + SOLVE_SLICE, n)) for a in range(0, n, SOLVE_SLICE)]
    half = (len(slices) + 1) // 2
    mine, theirs = slices[:half], slices[half:]
    done = 0

    def tick(sl):
        nonlocal done
        done += sl.stop - sl.start
        if progress is not None:
            progress(done, n)

    # the child is stopped if this process fails; one slice is solved here alone
    child = forked.running(_solve_slices, groups, n, theirs, rtol) if theirs else contextlib.nullcontext(list)
    with child as other:
        parts = dict(zip((sl.start for sl in mine), _solve_slices(groups, n, mine, rtol, tick)))
        parts.update(zip((sl.start for sl in theirs), other()))
    for sl in theirs:
        tick(sl)
    out = {name: np.concatenate([np.atleast_1d(parts[sl.start][name]) for sl in slices]) for name in _SOLVED}
    out["Q"] = out["Q"].astype(float)
    return out


def _solve_slices(groups: dict, n: int, slices, rtol: float, tick=None) -> list:
    """The fields a prediction reads of each slice of the ``n`` points of ``groups``, one solve each."""
    from beadflow.model.solve import solve

    out = []
    for sl in slices:
        part = {k: v[sl] if isinstance(v, np.ndarray) and v.shape == (n,) else v for k, v in groups.items()}
        r = solve(**part, rtol=rtol, errors="flag", profiles=False)
        out.append({name: np.asarray(getattr(r, name)) for name in _SOLVED})
        if tick is not None:
            tick(sl)
    return out


def predict(fit, out_dir, settings: PredictSettings | None = None, *, progress=None, **overrides) -> Prediction:
    """Predict the flow curve of an ingested run from a rigid-wall fit, with a band, and compare.

    Parameters
    ----------
    fit : RigidFit or path-like
        The fit, or a fit folder written by ``beadflow fit``.
    out_dir : path-like
        The ingest output of the run to predict (flexible for ``kind="flexible"``).
    settings : PredictSettings, optional
        ``overrides`` replace its fields (``predict(fit, d, kind="rigid", n_samples=100)``).
    progress : callable, optional
        Called as ``progress(points_done, points_total)`` after each slice of :data:`SOLVE_SLICE` points.

    Returns
    -------
    Prediction

    Raises
    ------
    InputError
        The run is of the other kind, a flexible scene has no wall properties, the fit has no
        covariance (use ``n_samples=0``) or no posterior for ``band="posterior"``, bad steps; the fit
        fitted a power law (its band would have to draw the exponents too: not built yet).
    """
    t0 = time.perf_counter()
    settings = replace(settings or PredictSettings(), **overrides)
    if not isinstance(fit, RigidFit):
        fit = RigidFit.load(fit)
    if fit.law != "mackenzie":
        exps = ", ".join(f"{k} = {v:.4g}" for k, v in fit.exponents.items())
        raise InputError(f"predict takes a fit of the paper's closure (fit --law mackenzie); this fit fitted "
                         f"the {fit.law} law ({exps}), whose band would have to draw the exponents too, which "
                         f"predict does not do yet: refit with --law mackenzie to predict")
    run = _load(fit, out_dir, settings)
    warnings = []
    c = run.constants
    p_steps = run.steps["p_inlet_Pa"].to_numpy(float)
    p = np.r_[p_steps, pressure_grid(p_steps, settings.n_grid)]
    n_s = p_steps.size
    # the draws are evaluated at the steps and at up to band_grid of the grid pressures; the best fit everywhere
    sampled = np.r_[np.arange(n_s), n_s + _subset(settings.n_grid, settings.band_grid)]
    draws = _draws(fit, settings)
    t1 = time.perf_counter()
    r, q_draws, band_method, n_solves = _best_and_draws(c, p, p[sampled], fit, draws, settings.rtol, progress)
    q_best = r["q"]
    solve_s = time.perf_counter() - t1
    band = _band(p, q_best, q_draws, sampled, settings.level)
    fields = {name: r[name] for name in
              ("status", "regime", "max_strain", "valid_small_strain", "contact_ok", "compacted")}
    table = _table(run, fit, settings, p, q_best, band, fields)
    if settings.compare_walls and c.wall != "rigid":
        from beadflow.model.solve import solve

        other = "coupled" if c.wall == "membrane" else "membrane"
        ro = solve(**{**c.groups(p, fit.Phi, fit.E_s), "wall": other}, rtol=settings.rtol, errors="flag",
                            profiles=False)
        table[f"q_{other}_m3_per_s"] = np.asarray(ro.Q, dtype=float) * c.conductance * fit.E_s
    table = table.sort_values(["p_inlet_Pa", "point"], kind="stable").reset_index(drop=True)
    steps = table[table["point"] == "step"]
    grid = table[table["point"] == "grid"]
    verdicts = {
        "data": plateau_verdict(steps["p_inlet_Pa"], steps["q_meas_m3_per_s"], c.weight,
                                steps["q_meas_stderr_m3_per_s"]),
        "model": plateau_verdict(steps["p_inlet_Pa"], steps["q_pred_m3_per_s"], c.weight),
        "model_grid": plateau_verdict(grid["p_inlet_Pa"], grid["q_pred_m3_per_s"], c.weight),
    }
    residuals = _residual_summary(steps, settings)
    validity = _validity(table)
    warnings += _warn(table, validity, settings, draws.shape[0])
    if fit.warnings:
        warnings += [f"fit: {w}" for w in fit.warnings]
    fit_steps = fit_curve = None
    if settings.kind == "flexible":
        fit_steps, fit_curve = fit.steps_table(), fit.curve(100)
    return Prediction(run=run, kind=settings.kind, wall=c.wall, settings=settings, table=table, verdicts=verdicts,
                      residuals=residuals, validity=validity, n_samples=int(draws.shape[0]), samples=draws,
                      fit_info=_fit_info(fit), fit_steps=fit_steps, fit_curve=fit_curve, warnings=warnings,
                      created_utc=now(), elapsed_s=time.perf_counter() - t0, solve_s=solve_s, n_solves=n_solves,
                      band_method=band_method, versions=versions(), git=git_state())


def _load(fit: RigidFit, out_dir, settings: PredictSettings) -> RunData:
    from beadflow.lab.scene import Scene

    scene = Scene.load(Path(out_dir) / "run.toml") if (Path(out_dir) / "run.toml").exists() else None
    if scene is not None:
        if settings.kind == "flexible" and scene.wall != "flexible":
            raise InputError(f"run '{scene.run_id}' is a rigid run; predict it with --rigid", path=scene.source,
                             key="run.wall")
        if settings.kind == "rigid" and scene.wall != "rigid":
            raise InputError(f"run '{scene.run_id}' is a flexible run; predict it with --flexible", path=scene.source,
                             key="run.wall")
        if scene.wall == "flexible":
            scene.groups(fit.E_s)  # a flexible scene without [wall] stops here, naming the key
    wall = settings.wall
    if settings.kind == "flexible":
        if wall == "rigid":
            raise OptionError("wall", wall, ("auto", "membrane", "coupled"),
                              message="a flexible run is predicted with a deformable wall")
        if wall == "auto":
            wall = "membrane"
    elif wall == "auto":
        wall = fit.settings.wall
    run = load_run(out_dir, all_steps=settings.all_steps, wall=wall, gravity=settings.gravity, bending=settings.bending)
    c = run.constants
    if settings.kind == "flexible" and settings.wall == "auto":
        run.constants = replace(c, wall=auto_wall(c, run.steps["p_inlet_Pa"].to_numpy(float), fit.Phi, fit.E_s))
    return run


def auto_wall(constants, p_inlet, Phi, E_s) -> str:
    """The wall ``wall="auto"`` predicts a flexible run with: ``constants.wall`` (the membrane), or the
    coupled wall where the chi-phi coupling changes Q by more than :data:`COUPLING_TOLERANCE` at ``Phi``,
    ``E_s`` (Pa) and the inlet pressures ``p_inlet`` (Pa) (the effects rule); finite bending needed."""
    c = constants
    if c.wall == "rigid" or not c.bending > 0:
        return c.wall
    from beadflow.lab.effects import decide_effects

    p = np.asarray(p_inlet, dtype=float)
    ledger = decide_effects(p / E_s, c.weight / E_s, c.stiffness / E_s, c.bending, Phi,
                            policy={"wall_compliance": "on", "gravity": "on", "bending": "on"},
                            tolerance=COUPLING_TOLERANCE)
    return "coupled" if ledger.used("coupling") else c.wall


def _draws(fit: RigidFit, settings: PredictSettings) -> np.ndarray:
    """``(n, 2)`` draws of ``(Phi, E_s)``: truncated multivariate normal in ``(Phi, log10_E_s)``, or the posterior."""
    n = settings.n_samples
    rng = np.random.default_rng(settings.seed)
    if n == 0:
        return np.empty((0, 2))
    if settings.band == "posterior":
        if fit.posterior is None:
            raise InputError("the fit has no posterior sample (fit with --posterior), so --band posterior cannot be used")
        s = fit.posterior.samples
        idx = rng.choice(len(s), size=n, replace=len(s) < n)
        return np.column_stack([s["Phi"].to_numpy()[idx], s["E_s_Pa"].to_numpy()[idx]])
    cov = fit.covariance
    if cov is None or not np.all(np.isfinite(cov)):
        raise InputError("the fit has no covariance (see its warnings), so no band can be drawn; use --samples 0 for "
                         "the best-fit curve alone")
    mean = fit.best_values
    out = np.empty((0, 2))
    for _ in range(100):
        x = rng.multivariate_normal(mean, cov, size=n, method="cholesky" if _posdef(cov) else "svd")
        keep = ((x[:, 0] > PHI_BOUNDS[0]) & (x[:, 0] < PHI_BOUNDS[1]) & (x[:, 1] > LOG10_E_S_BOUNDS[0])
                & (x[:, 1] < LOG10_E_S_BOUNDS[1]))
        out = np.vstack([out, x[keep]])
        if len(out) >= n:
            break
    else:
        raise InputError("the fit's covariance puts almost all draws outside the bounds (0 < Phi < 1); no band")
    out = out[:n]
    return np.column_stack([out[:, 0], 10.0 ** out[:, 1]])


def _posdef(cov) -> bool:
    try:
        np.linalg.cholesky(cov)
        return True
    except np.linalg.LinAlgError:
        return False


def _subset(n: int, m: int) -> np.ndarray:
    """``m`` indices spread evenly over ``range(n)``, both ends included (all of them when ``m >= n``)."""
    if m >= n:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, m)).astype(int))


def _band(p, best, draws, sampled, level) -> dict:
    """Percentile band of the draws at the sampled pressures; at the other (grid) pressures the band's
    relative offsets from the best fit are interpolated linearly in ``ln p`` between sampled grid points."""
    n_d = draws.shape[0]
    n_ok = np.isfinite(draws).sum(axis=0)
    lo = np.full(p.size, np.nan)
    hi = np.full(p.size, np.nan)
    if n_d:
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore", RuntimeWarning)
            lo[sampled] = np.where(n_ok > 0, np.nanpercentile(draws, 50.0 * (1.0 - level), axis=0), np.nan)
            hi[sampled] = np.where(n_ok > 0, np.nanpercentile(draws, 50.0 * (1.0 + level), axis=0), np.nan)
    interpolated = np.ones(p.size, dtype=bool)
    interpolated[sampled] = False
    n_band = np.full(p.size, -1)
    n_band[sampled] = n_ok
    if interpolated.any() and n_d:
        grid_pts = sampled
        x = np.log(p)
        with np.errstate(invalid="ignore", divide="ignore"):
            for edge in (lo, hi):
                rel = np.log(edge[grid_pts] / best[grid_pts])
                ok = np.isfinite(rel)
                if ok.sum() >= 2:
                    order = np.argsort(x[grid_pts][ok])
                    xs, ys = x[grid_pts][ok][order], rel[ok][order]
                    edge[interpolated] = best[interpolated] * np.exp(np.interp(x[interpolated], xs, ys))
    return {"lo": lo, "hi": hi, "n_band": n_band, "n_failed": np.where(n_band >= 0, n_d - n_band, -1),
            "interpolated": interpolated & bool(n_d)}


def _table(run: RunData, fit: RigidFit, settings: PredictSettings, p, best, band, fields) -> pd.DataFrame:
    c = run.constants
    steps = run.steps
    n_steps = len(steps)
    meas = np.full(p.size, np.nan)
    meas_se = np.full(p.size, np.nan)
    meas[:n_steps] = steps["q_m3_per_s"].to_numpy(float)
    meas_se[:n_steps] = steps["q_stderr_m3_per_s"].to_numpy(float)
    from scipy.stats import norm

    lo, hi = band["lo"], band["hi"]
    band_sd = (hi - lo) / (2.0 * norm.ppf(0.5 + 0.5 * settings.level))
    total_se = np.sqrt(meas_se**2 + np.where(np.isfinite(band_sd), band_sd, 0.0) ** 2)

    def counts(v):
        return pd.array([int(x) if x >= 0 else pd.NA for x in v], dtype="Int64")

    return pd.DataFrame({
        "point": ["step"] * n_steps + ["grid"] * (p.size - n_steps),
        "step": pd.array(list(steps["step"].astype(int)) + [pd.NA] * (p.size - n_steps), dtype="Int64"),
        "p_inlet_Pa": p, "P": p / fit.E_s,
        "q_pred_m3_per_s": best, "q_lo_m3_per_s": lo, "q_hi_m3_per_s": hi,
        "n_band": counts(band["n_band"]), "n_band_failed": counts(band["n_failed"]),
        "band_interpolated": band["interpolated"],
        "q_meas_m3_per_s": meas, "q_meas_stderr_m3_per_s": meas_se,
        "residual_sigma": (meas - best) / total_se, "rel_residual": meas / best - 1.0,
        "q_darcy_m3_per_s": c.darcy_flow(p, fit.Phi), "q_plateau_m3_per_s": c.plateau_flow(fit.Phi, fit.E_s),
        "status": fields["status"].astype(object), "regime": fields["regime"].astype(object),
        "max_strain": fields["max_strain"].astype(float), "valid_small_strain": fields["valid_small_strain"].astype(bool),
        "contact_ok": fields["contact_ok"].astype(bool), "compacted": fields["compacted"].astype(bool),
    })


def _residual_summary(steps: pd.DataFrame, settings: PredictSettings) -> dict:
    r = steps["residual_sigma"].to_numpy(float)
    rel = steps["rel_residual"].to_numpy(float)
    ok = np.isfinite(r)
    q, se = steps["q_meas_m3_per_s"].to_numpy(float), steps["q_meas_stderr_m3_per_s"].to_numpy(float)
    lo, hi = steps["q_lo_m3_per_s"].to_numpy(float), steps["q_hi_m3_per_s"].to_numpy(float)
    inside = (q + 2 * se >= lo) & (q - 2 * se <= hi)
    return {"n": int(len(steps)), "n_compared": int(ok.sum()),
            "chi_square": float(np.sum(r[ok] ** 2)) if ok.any() else None,
            "rms_rel_residual": float(np.sqrt(np.mean(rel[ok] ** 2))) if ok.any() else None,
            "max_abs_rel_residual": float(np.max(np.abs(rel[ok]))) if ok.any() else None,
            "max_abs_residual_sigma": float(np.max(np.abs(r[ok]))) if ok.any() else None,
            "inside_band": int(np.sum(inside)),
            "meaning": "residual_sigma = (q_meas - q_pred) / sqrt(q_meas_stderr^2 + band_sd^2), band_sd = band width "
                       f"/ (2 z_{settings.level:g}); no parameter was fitted to these data"}


def _validity(table: pd.DataFrame) -> dict:
    out = {}
    for point in ("step", "grid"):
        t = table[table["point"] == point]
        ok = t["status"] == "ok"
        out[point] = {
            "n": int(len(t)), "no_steady_state": int(np.sum(t["status"] == "no-steady-state")),
            "not_converged": int(np.sum(t["status"] == "not-converged")),
            "strain_above_limit": int(np.sum(ok & ~t["valid_small_strain"])),
            "contact_lost": int(np.sum(ok & ~t["contact_ok"])),
            "not_compacted": int(np.sum(ok & ~t["compacted"])),
            "max_strain": float(np.nanmax(t["max_strain"])) if ok.any() else None,
            "band_points_without_steady_state": int((t["n_band_failed"].fillna(0) > 0).sum()),
            "first_invalid_strain_Pa": _first(t, ok & ~t["valid_small_strain"]),
        }
    return out


def _first(t, mask):
    return float(t["p_inlet_Pa"][mask].min()) if mask.any() else None


def _warn(table, validity, settings: PredictSettings, n_draws: int) -> list:
    out = []
    for point, what in (("step", "measured pressures"), ("grid", "grid pressures")):
        v = validity[point]
        if v["no_steady_state"] or v["not_converged"]:
            out.append(f"the best-fit model has no steady state at {v['no_steady_state']} and did not converge at "
                       f"{v['not_converged']} of the {v['n']} {what} (no q_pred there)")
        if v["band_points_without_steady_state"]:
            t = table[table["point"] == point]
            worst = int(t["n_band_failed"].max())
            out.append(f"{v['band_points_without_steady_state']} of the {v['n']} {what} have band samples without a "
                       f"steady state (up to {worst} of {n_draws}); the band there uses the others")
        if v["strain_above_limit"]:
            out.append(f"the model's strain exceeds the small-strain limit at {v['strain_above_limit']} of the "
                       f"{v['n']} {what} (from {v['first_invalid_strain_Pa']:.4g} Pa): outside the model's validity")
        if v["contact_lost"]:
            out.append(f"the wall loses contact with the bed at {v['contact_lost']} of the {v['n']} {what}")
    return out


def _fit_info(fit: RigidFit) -> dict:
    return {"source": str(getattr(fit, "source", "")) or None, "hashes": getattr(fit, "hashes", None),
            "Phi": fit.Phi, "Phi_stderr": fit.Phi_stderr, "E_s_Pa": fit.E_s, "E_s_Pa_stderr": fit.E_s_stderr,
            "correlation": fit.correlation,
            "covariance": None if fit.covariance is None else fit.covariance.tolist(),
            "runs": [r.name for r in fit.runs], "warnings": list(fit.warnings)}


__all__ = ["PredictSettings", "Prediction", "predict", "plateau_verdict"]
