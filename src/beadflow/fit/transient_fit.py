"""The fit with the holds checked: each step's settling against its hold, and the ``transient`` effect.

:func:`fit_with_holds` fits ``Phi`` and ``E_s`` (:func:`~beadflow.fit.rigid_fit.fit_rigid`), runs the
time-dependent model through every run's measured steps at the fitted values
(:func:`~beadflow.fit.transient.hold_check`) and decides the ``transient`` effect from the window-mean
bias of the flow (:func:`~beadflow.lab.effects.transient_decision`). With the effect on, the model the
data are compared with is the time-dependent model's window-mean flow ``q_ss(Phi, E_s) (1 + b(Phi, E_s))``
instead of the steady flow: the fit is repeated with the factors ``1 + b`` of the last values until they
change by less than ``factor_tol`` (a fixed point; the Jacobian leaves out ``db/dtheta``, which is second
order in the bias). With the effect off the fit stays steady, and steps whose window opened before the
flow had settled are named in the fit's warnings (so in its report). The table of every step (settling
times, hold, settle window, bias, factor, whether it entered the fit) is ``fit.holds`` and ``holds.csv``.
"""
from __future__ import annotations

import numpy as np

from beadflow.errors import OptionError
from beadflow.fit.rigid_fit import fit_rigid
from beadflow.fit.settings import FitSettings
from beadflow.fit.transient import BIAS_LIMIT, hold_check

#: Stop the fixed-point iteration when no factor changes by more than this.
FACTOR_TOL = 1e-5
MAX_ITER = 6


def _rows(table, scene, E_s):
    """hold_check's table as the rows of :func:`beadflow.lab.effects.transient_decision` (seconds)."""
    return [dict(step=int(r.step), P=float(scene.P(r.p_inlet_Pa, E_s)), hold=float(r.hold_s), settle=float(r.settle_s),
                 settling_1pct=float(r.settling_1pct_s), settling_01pct=float(r.settling_01pct_s),
                 window_bias=float(r.window_bias)) for r in table.itertuples()]


def check_holds(fit, *, cells: int = 96):
    """Per run of ``fit``, :func:`hold_check` at the fitted ``Phi`` and ``E_s``: list of (run, table)."""
    from beadflow.lab.ingest import load_steps

    out = []
    for r in fit.runs:
        scene, steps = load_steps(r.folder)
        table = hold_check(scene, steps, fit.E_s, fit.Phi, wall=r.constants.wall, gravity=fit.settings.gravity,
                           cells=cells)
        out.append((r, scene, table))
    return out


def _factors(fit, checked):
    f = []
    for r, _, table in checked:
        by_step = dict(zip(table["step"].astype(int), 1.0 + table["window_bias"].to_numpy(float)))
        f.append([by_step[int(s)] for s in r.steps["step"]])
    return np.concatenate(f)


def fit_with_holds(out_dirs, settings: FitSettings | None = None, *, transient: str = "auto", tolerance: float = 1e-3,
                   cells: int = 96, factor_tol: float = FACTOR_TOL, max_iter: int = MAX_ITER, progress=None):
    """Fit ``Phi`` and ``E_s`` with every hold checked against the time-dependent model.

    Parameters
    ----------
    out_dirs, settings
        As :func:`~beadflow.fit.rigid_fit.fit_rigid`. Short holds make ingest flag steps ``drifting``
        (not steady); with the effect on, ``FitSettings(all_steps=True)`` uses them.
    transient : {"auto", "on", "off"}
        The ``transient`` effect: ``auto`` keeps it when some step's window-mean flow differs from its
        steady flow by more than ``SAFETY * tolerance`` at the fitted values.
    tolerance : float
        The effects' tolerance on Q.
    progress : callable, optional
        Passed to every :func:`fit_rigid` (its total grows with each refit).

    Returns
    -------
    RigidFit
        With ``.holds``: ``effect`` (the ledger row, decided at the steady fit's values), ``iterations``,
        ``max_factor_change`` and ``steps`` (per run and step: hold_check's columns, ``factor`` and
        ``used_in_fit``).
    """
    from beadflow.lab.effects import transient_decision

    if transient not in ("auto", "on", "off"):
        raise OptionError("transient", transient, ("auto", "on", "off"))
    settings = settings or FitSettings()
    fit = fit_rigid(out_dirs, settings, progress=progress)
    checked = check_holds(fit, cells=cells)
    rows = [row for r, scene, table in checked for row in _rows(table, scene, fit.E_s)]
    decision = transient_decision(rows, transient, tolerance, unit="s")
    iterations, change = 0, 0.0
    warnings = []
    if decision.used:
        prev = _factors(fit, checked)
        for iterations in range(1, max_iter + 1):
            fit = fit_rigid(out_dirs, settings, factors=prev, progress=progress)
            checked = check_holds(fit, cells=cells)
            f = _factors(fit, checked)
            change = float(np.max(np.abs(f - prev)))
            prev = f
            if change <= factor_tol:
                break
        else:
            warnings.append(f"the window-mean factors still changed by {change:.2g} after {max_iter} fits; the values "
                            f"may be off by about that fraction")
    steps = []
    for r, _, table in checked:
        used = set(int(s) for s in r.steps["step"])
        for row in table.to_dict("records"):
            row = {"run": r.name, **row, "factor": 1.0 + row["window_bias"] if decision.used else 1.0,
                   "used_in_fit": int(row["step"]) in used}
            steps.append({k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in row.items()})
        short = table.loc[table["flag"] == "short hold"]
        if len(short) and not decision.used:
            w = short.iloc[int(np.argmax(np.abs(short["window_bias"].to_numpy())))]
            st = f"{w.settling_01pct_s:.3g} s" if np.isfinite(w.settling_01pct_s) else "longer than the hold"
            warnings.append(f"the holds were short in run {r.name}: {len(short)} step(s) had not settled when the "
                            f"averaging window opened (window-mean flow off the steady flow by up to "
                            f"{abs(w.window_bias):.2g} > {BIAS_LIMIT:g}; step {int(w.step)}: settling to 0.1% {st}, window "
                            f"opens {w.settle_s:.3g} s after the step, hold {w.hold_s:.3g} s); the fit takes them as "
                            f"steady (the transient effect is off)")
    fit.warnings = list(fit.warnings) + warnings
    fit.holds = {"effect": decision.to_dict(), "iterations": iterations, "max_factor_change": change,
                 "method": "fixed point on the window-mean factors" if decision.used else "steady",
                 "steps": steps}
    return fit


__all__ = ["fit_with_holds", "check_holds", "FACTOR_TOL"]
