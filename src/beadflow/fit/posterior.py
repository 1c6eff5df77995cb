"""The optional posterior of ``(Phi, E_s)``: lmfit's ``emcee`` method, seeded (:class:`Posterior`)."""
from __future__ import annotations

import contextlib
import io
import logging
import warnings as _warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

from beadflow.errors import InputError
from beadflow.fit.data import Design
from beadflow.fit.model import LOG10_E_S_BOUNDS, PHI_BOUNDS, VARIED
from beadflow.fit.settings import FitSettings

#: Mean acceptance fraction of the sampler outside which a warning is given. The 0.2-0.5 rule of thumb is for
#: many parameters; with two, emcee's stretch move accepts about 0.6-0.75 of its proposals on a Gaussian posterior.
ACCEPTANCE = (0.15, 0.85)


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


def sample_posterior(model, design: Design, result, settings: FitSettings, warnings: list, *,
                     iter_cb=None) -> Posterior:
    """Sample the posterior of ``(Phi, log10_E_s)`` with lmfit's ``emcee`` method (uniform priors within
    the bounds, seeded); sampler problems are appended to ``warnings``; ``iter_cb`` is lmfit's, called
    at each evaluation of the model."""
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
                       scale_covar=False, iter_cb=iter_cb, **design.independent())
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


__all__ = ["ACCEPTANCE", "Posterior", "sample_posterior"]
