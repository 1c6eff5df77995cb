"""Profile-likelihood intervals of ``Phi`` and ``E_s``: a ``Delta chi^2`` threshold with trusted errors
(:func:`beadflow.fit.profile.profile_limits`, as the relaxation fit's), lmfit's F-test (``conf_interval``)
with rescaled ones.

With trusted errors each limit is the root of ``Delta chi^2(x) = c`` on the profile (``c`` = 1, 4 for the
1 and 2 sigma levels), found by the secant method on the profile's signed root from the linear estimate,
every profile point a fit of the other parameters on one Broyden-updated Jacobian
(:class:`~beadflow.fit.profile.SharedJacobian`): some twenty model evaluations for both parameters and
levels. lmfit's ``conf_interval`` took about 500 and, its inner fits stopping short of the profile in the
narrow valley of two strongly correlated parameters, put some limits inside it: on the example syringe
(correlation -0.98) its 2 sigma lower limit of ``E_s`` had ``Delta chi^2 = 3.19`` instead of 4 (a full
lmfit minimisation at each limit is the check; these limits have 1 and 4 to 1e-5).
"""
from __future__ import annotations

import math
import warnings as _warnings

import numpy as np

from beadflow.fit.model import varied
from beadflow.fit.settings import FitSettings

#: Accept a profile point whose signed root ``z`` is within this of the level's (``Delta chi^2`` to about
#: ``2 z`` times it).
PROFILE_TOL = 1e-3


def profile_intervals(result, settings: FitSettings, warnings: list) -> dict:
    """Profile-likelihood intervals of the fitted parameters of ``result`` (an lmfit ``ModelResult``) at
    ``settings.sigmas``; its model evaluations reach ``result.iter_cb`` (the fit's progress)."""
    from scipy.special import erf

    levels = sorted(settings.sigmas)
    method = ("profile likelihood, Delta chi-square threshold (errors trusted), secant on the profile's signed "
              "root (beadflow.fit.profile)" if not settings.scale_covar
              else "profile likelihood, lmfit conf_interval, F-test (errors rescaled)")
    out = {"method": method, "levels": {f"{s:g}sigma": float(erf(s / math.sqrt(2))) for s in levels}}
    empty = {f"{s:g}sigma": [None, None] for s in levels}
    names = varied(settings.law)
    keys = [("Phi", "Phi", float), ("log10_E_s", "E_s_Pa", lambda v: 10.0 ** v)] + [(v, v, float) for v in names[2:]]
    for _, key, _ in keys:
        out[key] = dict(empty)
    if not levels or result.nfree <= 0 or not result.errorbars:
        out["levels"] = {} if not levels else out["levels"]
        return out
    try:
        limits = (_lmfit_limits if settings.scale_covar else _profile_limits)(result, names, levels, warnings)
    except Exception as exc:  # lmfit raises MinimizerException without sensible errors
        warnings.append(f"profile intervals could not be computed ({exc})")
        return out
    for name, key, f in keys:
        for s in levels:
            out[key][f"{s:g}sigma"] = [None if v is None or not np.isfinite(v) else f(v) for v in limits[name][s]]
        for s in levels:
            lo, hi = out[key][f"{s:g}sigma"]
            if lo is None or hi is None:
                warnings.append(f"the {s:g}sigma profile interval of {key} is open on the "
                                f"{'low' if lo is None else 'high'} side (the profile stays below the level up to "
                                f"the parameter's bound, or the search did not reach it)")
                break
    return out


def _profile_limits(result, names, levels, warnings) -> dict:
    """``{name: {sigma: [lo, hi]}}`` by :func:`beadflow.fit.profile.profile_limits`, one search per level."""
    from scipy.special import erf

    from beadflow.fit.profile import SharedJacobian, profile_limits

    cb = result.iter_cb

    def residual(params):
        r = result.userfcn(params, *result.userargs, **result.userkws)
        if cb is not None:
            cb(params, 0, r)
        return r

    fitter = SharedJacobian(residual, result)
    out = {}
    for name in names:
        out[name] = {}
        for s in levels:
            coverage = float(erf(s / math.sqrt(2)))
            out[name][s] = profile_limits(residual, result, name, [coverage], fitter=fitter,
                                          tol=PROFILE_TOL)["limits"][coverage]
    return out


def _lmfit_limits(result, names, levels, warnings) -> dict:
    """``{name: {sigma: [lo, hi]}}`` by lmfit's ``conf_interval`` (its F-test: errors rescaled)."""
    with _warnings.catch_warnings(record=True) as caught:
        _warnings.simplefilter("always")
        ci = result.conf_interval(p_names=list(names), sigmas=levels)
    for w in caught:
        if issubclass(w.category, UserWarning):
            warnings.append(f"profile intervals: {w.message}")
    k = len(levels)
    return {name: {s: [ci[name][k - 1 - i][1], ci[name][k + 1 + i][1]] for i, s in enumerate(levels)}
            for name in names}


__all__ = ["profile_intervals", "PROFILE_TOL"]
