"""Profile-likelihood intervals of ``Phi`` and ``E_s`` (lmfit ``conf_interval``): a ``Delta chi^2``
threshold with trusted errors, lmfit's F-test with rescaled ones."""
from __future__ import annotations

import math
import warnings as _warnings

import numpy as np

from beadflow.fit.model import varied
from beadflow.fit.settings import FitSettings


def _prob_chi2(best, new):
    """Profile probability with trusted errors: ``Delta chi^2`` against the chi-square distribution."""
    from scipy.stats import chi2

    nfix = best.nvarys - new.nvarys
    return chi2.cdf(max(new.chisqr - best.chisqr, 0.0), nfix)


def profile_intervals(result, settings: FitSettings, warnings: list) -> dict:
    """Profile-likelihood intervals of ``Phi`` and ``E_s`` with lmfit's ``conf_interval``."""
    from scipy.special import erf

    levels = sorted(settings.sigmas)
    method = ("profile likelihood, lmfit conf_interval, Delta chi-square threshold (errors trusted)"
              if not settings.scale_covar else "profile likelihood, lmfit conf_interval, F-test (errors rescaled)")
    out = {"method": method, "levels": {f"{s:g}sigma": float(erf(s / math.sqrt(2))) for s in levels}}
    empty = {f"{s:g}sigma": [None, None] for s in levels}
    names = varied(settings.law)
    keys = [("Phi", "Phi", float), ("log10_E_s", "E_s_Pa", lambda v: 10.0 ** v)] + [(v, v, float) for v in names[2:]]
    for _, key, _ in keys:
        out[key] = dict(empty)
    if not levels or result.nfree <= 0 or not result.errorbars:
        out["levels"] = {} if not levels else out["levels"]
        return out
    kw = {} if settings.scale_covar else {"prob_func": _prob_chi2}
    with _warnings.catch_warnings(record=True) as caught:
        _warnings.simplefilter("always")
        try:
            ci = result.conf_interval(p_names=list(names), sigmas=levels, **kw)
        except Exception as exc:  # lmfit raises MinimizerException without sensible errors
            warnings.append(f"profile intervals could not be computed ({exc})")
            return out
    for w in caught:
        if issubclass(w.category, UserWarning):
            warnings.append(f"profile intervals: {w.message}")
    for name, key, f in keys:
        rows = ci[name]
        k = len(levels)
        for i, s in enumerate(levels):
            lo, hi = rows[k - 1 - i][1], rows[k + 1 + i][1]
            out[key][f"{s:g}sigma"] = [f(lo) if np.isfinite(lo) else None, f(hi) if np.isfinite(hi) else None]
    return out


__all__ = ["profile_intervals"]
