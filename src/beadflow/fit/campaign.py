"""A campaign's fit, as the CLI and the pipeline run it: the steady fit, its holds checked, the relaxation fit.

:func:`fit_campaign` fits ``Phi`` and ``E_s`` (:func:`~beadflow.fit.rigid_fit.fit_rigid`), runs the
time-dependent model through every run's measured steps at the fitted values
(:func:`~beadflow.fit.holdcheck.check_holds`) and decides the ``transient`` effect from the window bias of
the flow (:func:`~beadflow.lab.effects.transient_decision`). With the effect on, the model the data are
compared with is the time-dependent model's window flow ``q_ss(Phi, E_s) (1 + b(Phi, E_s))`` instead of
the steady flow: the fit is repeated with the factors ``1 + b`` of the last values until they change by
less than ``factor_tol`` (a fixed point; the Jacobian leaves out ``db/dtheta``, which is second order in
the bias). With the effect off the fit stays steady, and steps whose window opened before the flow had
settled are named in the warnings (so in the report). The table of every step (settling times, hold,
settle window, bias, factor, whether it entered the fit) is the :class:`~beadflow.fit.holdcheck.HoldCheck`
(``holds.csv``). Asked for, the relaxation fit (:func:`~beadflow.fit.relaxation.fit_relaxation`) follows.
The result is one :class:`~beadflow.fit.result.CampaignFit`.
"""
from __future__ import annotations

import math

import numpy as np

from beadflow.errors import InputError, OptionError
from beadflow.fit.holdcheck import (HoldCheck, check_holds, decision_rows, short_hold_warnings,
                                    window_factors)
from beadflow.fit.relaxation import fit_relaxation
from beadflow.fit.result import CampaignFit
from beadflow.fit.rigid_fit import fit_rigid
from beadflow.fit.settings import FitSettings

#: Stop the fixed-point iteration when no factor changes by more than this.
FACTOR_TOL = 1e-5
MAX_ITER = 6
#: Combined standard errors between the relaxation fit's Phi or E_s and the steady fit's beyond which the
#: steady values are called biased (a warning).
BIAS_SIGMAS = 2.0
HOLDS = ("auto", "on", "off", "none")


def fit_campaign(out_dirs, settings: FitSettings | None = None, *, holds: str = "auto", tolerance: float = 1e-3,
                 hold_cells: int = 96, factor_tol: float = FACTOR_TOL, max_iter: int = MAX_ITER,
                 relaxation: bool = False, relaxation_options: dict | None = None, progress=None,
                 relaxation_progress=None, steady=None) -> CampaignFit:
    """Fit ``Phi`` and ``E_s`` with every hold checked against the time-dependent model, then (asked for)
    the relaxation fit.

    Parameters
    ----------
    out_dirs, settings
        As :func:`~beadflow.fit.rigid_fit.fit_rigid`. Short holds make ingest flag steps ``drifting``
        (not steady); with the effect on, ``FitSettings(all_steps=True)`` uses them.
    holds : {"auto", "on", "off", "none"}
        The ``transient`` effect: ``auto`` keeps it when some step's window flow differs from its steady
        flow by more than ``SAFETY * tolerance`` at the fitted values; ``none``: no hold check at all.
    tolerance : float
        The effects' tolerance on Q.
    hold_cells : int
        Cells of the time-dependent model in the hold check.
    relaxation : bool
        Also fit the factor on ``k_bar`` to the within-step rates (:func:`~beadflow.fit.relaxation.fit_relaxation`,
        with ``relaxation_options``). Where the data cannot tell the factor (an :class:`InputError`), the
        campaign is returned without it and the error in ``relaxation_error``.
    progress, relaxation_progress : callable, optional
        ``progress(done, total)`` of every steady fit (its total grows with each refit) and of the relaxation fit.
    steady : RigidFit, optional
        The steady fit of ``out_dirs`` with exactly ``settings``, if the caller has made it already (it is
        not made again; a fit with other settings is refused).

    Returns
    -------
    CampaignFit
    """
    from beadflow.lab.effects import transient_decision

    if holds not in HOLDS:
        raise OptionError("holds", holds, HOLDS)
    settings = settings or FitSettings()
    if steady is not None and steady.settings != settings:
        raise ValueError("fit_campaign: the steady fit given was made with other settings")
    steady = steady if steady is not None else fit_rigid(out_dirs, settings, progress=progress)
    check = None
    warnings = []
    if holds != "none":
        checked = check_holds(steady, cells=hold_cells)
        decision = transient_decision(decision_rows(checked, steady.E_s), holds, tolerance, unit="s")
        iterations, change = 0, 0.0
        if decision.used:
            prev = window_factors(checked)
            for iterations in range(1, max_iter + 1):
                steady = fit_rigid(out_dirs, settings, factors=prev, progress=progress)
                checked = check_holds(steady, cells=hold_cells)
                f = window_factors(checked)
                change = float(np.max(np.abs(f - prev)))
                prev = f
                if change <= factor_tol:
                    break
            else:
                warnings.append(f"the window-mean factors still changed by {change:.2g} after {max_iter} fits; the "
                                f"values may be off by about that fraction")
        else:
            warnings += short_hold_warnings(checked, steady)
        check = HoldCheck.from_tables(checked, decision, iterations, change)
    campaign = CampaignFit(steady, holds=check, warnings=tuple(steady.warnings) + tuple(warnings))
    if not relaxation:
        return campaign
    try:
        fitted = fit_relaxation(steady, progress=relaxation_progress, **(relaxation_options or {}))
    except InputError as exc:  # the steady fit stands: the data cannot tell the factor
        return CampaignFit(steady, holds=check, warnings=campaign.warnings, relaxation_error=exc)
    return CampaignFit(steady, holds=check, relaxation=fitted,
                       warnings=campaign.warnings + tuple(relaxation_bias(steady, fitted)))


def relaxation_bias(steady, relaxation) -> list:
    """A warning when the relaxation fit's ``Phi`` or ``E_s`` is more than :data:`BIAS_SIGMAS` combined standard
    errors from the steady fit's: the steady values are biased for the model with the relaxations (the
    steady fit takes every window as settled and the factor on ``k_bar`` as 1); it says which values
    predict uses."""
    parts = []
    for name, key, v, e in (("Phi", "Phi", steady.Phi, steady.Phi_stderr),
                            ("E_s", "E_s_Pa", steady.E_s, steady.E_s_stderr)):
        r, er = relaxation.values[key], relaxation.stderr.get(key)
        if e is None or er is None:
            continue
        z = (r - v) / math.hypot(e, er)
        if abs(z) > BIAS_SIGMAS:
            unit = " Pa" if key == "E_s_Pa" else ""
            parts.append(f"{name} = {v:.5g}{unit} against {r:.5g}{unit} ({abs(z):.3g} standard errors apart)")
    if not parts:
        return []
    return [f"the relaxation fit says the steady fit's values are biased: {'; '.join(parts)} (the steady fit takes "
            f"the flow in every window as settled and the permeability factor as 1; the relaxation fit's factor is "
            f"{relaxation.k_factor:.4g}); predict uses the steady fit's values (Phi = {steady.Phi:.5g}, "
            f"E_s = {steady.E_s:.5g} Pa)"]


__all__ = ["fit_campaign", "relaxation_bias", "FACTOR_TOL", "MAX_ITER", "BIAS_SIGMAS", "HOLDS"]
