"""What a fit is checked for: convergence, the covariance, bounds, the chi-square, and whether the data
identify both parameters (a departure from the Darcy line well beyond the errors, no near-degeneracy)."""
from __future__ import annotations

import math

import numpy as np

from beadflow.fit.data import Design
from beadflow.fit.model import bounds

#: A used step departs from the fitted Darcy line by at least this many standard errors for ``E_s``
#: to be identified (below: warning).
DARCY_SIGMAS = 5.0
#: Warnings for near-degenerate parameters.
MAX_CORRELATION = 0.999
MAX_REL_STDERR = 0.25
#: Reduced chi-square implausible at this probability (two-sided) under trusted errors.
CHI2_ALPHA = 1e-3


def on_bounds(params, bounds: dict, rel: float = 1e-6) -> list:
    """A warning for every parameter within ``rel`` of the width of its bounds ``{name: (lo, hi)}``."""
    out = []
    for name, (lo, hi) in bounds.items():
        v = params[name].value
        if min(v - lo, hi - v) < rel * (hi - lo):
            out.append(f"{name} = {v:.6g} sits on its bound [{lo:g}, {hi:g}]")
    return out


def check_fit(fit, design: Design) -> list:
    """Convergence, covariance, bounds and the chi-square against its distribution, as warnings.

    ``fit`` is the :class:`~beadflow.fit.result.RigidFit` being made (its lmfit result, settings and steps).
    """
    res = fit.result
    out = []
    if not res.success:
        out.append(f"the least-squares fit did not converge ({res.message})")
    if not res.errorbars or fit.covariance is None:
        out.append("lmfit could not estimate the covariance (singular Jacobian): the data do not determine both "
                   "Phi and E_s; no standard errors")
    out += on_bounds(res.params, bounds(fit.settings.law))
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


def diagnostics(fit, design: Design) -> dict:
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


def identifiability(fit) -> list:
    """Warnings when the data cannot identify both parameters (from :func:`diagnostics`)."""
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


__all__ = ["DARCY_SIGMAS", "MAX_CORRELATION", "MAX_REL_STDERR", "CHI2_ALPHA", "check_fit", "diagnostics",
           "identifiability"]
