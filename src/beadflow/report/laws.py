"""Which law do the rigid runs support? The paper's closure against the fitted power law, for the report.

:func:`compare` takes the steady fits of the same steps under several laws (``beadflow fit --law``:
``mackenzie``, ``power``, ``power-both``) and tabulates, per law, the chi-square, its degrees of
freedom, ``AIC = chi^2 + 2 k`` and ``BIC = chi^2 + k ln N`` (``k`` fitted parameters, ``N`` steps; the
forms for measured standard errors, which the fit trusts), and the fitted exponents. The laws are nested
(``n = 1`` with Kozeny-Carman is the paper's closure), so the verdict is the likelihood-ratio test of the
paper's closure against the richest law: ``Delta chi^2`` against the chi-square distribution with as
many degrees of freedom as added exponents. The data tell the laws apart when that test rejects the
paper's closure at :data:`ALPHA` (and say so with AIC and BIC); otherwise they cannot, and the paper's
closure, with fewer parameters, is kept.

:func:`laws_section` is the report's section: when the fit stage fitted a law other than the paper's, it
refits the paper's closure on the same steps with the same settings (a cross-check of the stage's
answer, about a second) and shows the table, the verdict and :func:`residual_figure`.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from beadflow.plotting import subplots

#: Significance of the likelihood-ratio test that rejects the paper's closure.
ALPHA = 0.01
#: Law names as the report prints them.
LABELS = {"mackenzie": "paper's closure (Mackenzie, Kozeny-Carman)", "power": "power-law stiffness",
          "power-both": "power-law stiffness and permeability"}


def rows(fits) -> list:
    """One dict per fit: law, closure spelling, parameters, chi-square, dof, AIC, BIC, exponents (+/- s.e.)."""
    out = []
    for f in fits:
        res = f.result
        k, N = int(res.nvarys), int(res.ndata)
        chi2 = float(res.chisqr)
        err = f.exponent_stderr
        out.append({"law": f.law, "closure": f"{f.laws['elastic_law']}, {f.laws['permeability_law']}",
                    "parameters": k, "steps": N, "chi_square": chi2, "dof": int(res.nfree),
                    "AIC": chi2 + 2.0 * k, "BIC": chi2 + k * math.log(N),
                    "exponents": {n: [v, err[n]] for n, v in f.exponents.items()}})
    return out


def compare(fits) -> dict:
    """The law comparison of steady fits of the same steps (the first the paper's closure).

    Returns
    -------
    dict
        ``rows`` (:func:`rows`), ``delta_chi_square``, ``added`` (exponents), ``p_value`` of the
        likelihood-ratio test of the paper's closure against the richest law, ``delta_AIC``,
        ``delta_BIC`` (richest minus paper's: negative favours the richer law), ``distinguishable`` and
        the sentence ``verdict``.
    """
    from scipy.stats import chi2 as chi2_dist

    fits = list(fits)
    if len(fits) < 2 or fits[0].law != "mackenzie":
        raise ValueError("compare needs the paper's closure first and at least one other law")
    n_steps = {f.n_steps for f in fits}
    if len(n_steps) != 1:
        raise ValueError(f"the fits are of different steps ({sorted(n_steps)}); compare fits of the same data")
    r = rows(fits)
    base, rich = r[0], max(r[1:], key=lambda x: x["parameters"])
    added = rich["parameters"] - base["parameters"]
    d = max(base["chi_square"] - rich["chi_square"], 0.0)
    p = float(chi2_dist.sf(d, added))
    dA, dB = rich["AIC"] - base["AIC"], rich["BIC"] - base["BIC"]
    apart = p < ALPHA
    pv = f"p = {p:.2g}" if p > 0 else "p < 1e-300"
    ex = ", ".join(f"{n} = {v:.4g}" + (f" +/- {e:.2g}" if e is not None else "") for n, (v, e) in rich["exponents"].items())
    if apart:
        words = (f"The data tell the laws apart: the {LABELS[rich['law']]} ({ex}) lowers the chi-square by {d:.4g} "
                 f"for {added} more parameter(s) (likelihood-ratio {pv} < {ALPHA:g}; AIC {dA:+.4g}, BIC {dB:+.4g}): "
                 f"the paper's closure does not describe these runs.")
    else:
        words = (f"The data cannot tell the laws apart: the {LABELS[rich['law']]} ({ex}) lowers the chi-square by only "
                 f"{d:.4g} for {added} more parameter(s) (likelihood-ratio {pv} >= {ALPHA:g}; AIC {dA:+.4g}, BIC "
                 f"{dB:+.4g}): the paper's closure, with fewer parameters, is kept.")
    return {"rows": r, "delta_chi_square": d, "added": added, "p_value": p, "delta_AIC": dA, "delta_BIC": dB,
            "alpha": ALPHA, "distinguishable": apart, "verdict": words}


def residual_figure(fits, units):
    """Each law's residuals (data minus model, in standard errors) against the inlet pressure, one panel per
    law, the same axes; dashed: +/- 2. ``units``: the report's :class:`~beadflow.report.format.DisplayUnits`."""
    fits = list(fits)
    fig, axes = subplots(1, len(fits), figsize=(4.2 * len(fits), 3.2), layout="margins", sharey=True, squeeze=False)
    top = 2.5
    for ax, f in zip(axes[0], fits):
        t = f.steps_table()
        p = np.asarray(units.pressure(t["p_inlet_Pa"].to_numpy(float)), dtype=float)
        res = t["residual_sigma"].to_numpy(float)
        top = max(top, float(np.nanmax(np.abs(res))) * 1.1)
        ax.axhline(0.0, color="k", lw=0.8)
        for y in (-2.0, 2.0):
            ax.axhline(y, color="k", lw=0.8, ls="--")
        ax.plot(p, res, "o", ms=4)
        ax.set_xscale("log")
        ax.set_xlabel(f"inlet pressure [{units.pressure_unit}]".replace("$", r"\$"))
        ax.set_title(f"{f.law}: chi-square {f.result.chisqr:.4g} on {f.result.nfree} dof", fontsize=9)
    axes[0][0].set_ylabel("residual [standard errors]")
    axes[0][0].set_ylim(-top, top)
    return fig


def refit_paper_closure(fit):
    """The paper's closure fitted on the steps of ``fit`` (a law's :class:`~beadflow.fit.result.RigidFit`) with
    the same settings (no intervals, no posterior)."""
    from beadflow.fit.rigid_fit import fit_rigid

    settings = dataclasses.replace(fit.settings, law="mackenzie", sigmas=(), posterior=False)
    return fit_rigid([r.folder for r in fit.runs], settings)


def laws_section(c):
    """The report's law comparison (None when the fit stage fitted the paper's closure)."""
    from beadflow.fit.result import RigidFit
    from beadflow.report.build import Section, Text, figure_from_matplotlib, table
    from beadflow.report.format import number

    if c.fit.get("law", "mackenzie") == "mackenzie":
        return None
    fitted = RigidFit.load(c.fit_out)
    paper = refit_paper_closure(fitted)
    cmp = compare([paper, fitted])
    sec = Section("Which law? The paper's closure against the fitted law (rigid runs)", anchor="laws")
    sec.add(Text(cmp["verdict"]))
    shown = [{"law": LABELS[r["law"]], "closure": r["closure"], "parameters": r["parameters"],
              "chi-square": number(r["chi_square"], 5), "dof": r["dof"], "AIC": number(r["AIC"], 5),
              "BIC": number(r["BIC"], 5),
              "exponents": ", ".join(f"{n} = {number(v, 4)}" + (f" +/- {number(e, 2)}" if e is not None else "")
                                     for n, (v, e) in r["exponents"].items()) or "n = 1 (fixed)"} for r in cmp["rows"]]
    sec.add(table(shown, left=("law", "closure", "exponents")))
    sec.add(Text(f"AIC = chi-square + 2k and BIC = chi-square + k ln N ({cmp['rows'][0]['steps']} steps, k fitted "
                 f"parameters) with the measured standard errors; the laws are nested (n = 1 is the paper's "
                 f"stiffness), so the verdict is the likelihood-ratio test at {ALPHA:g}. The paper's closure was refitted "
                 f"here on the same steps and settings, without the hold check's window factors."))
    sec.add(figure_from_matplotlib(residual_figure([paper, fitted], c.units), "laws",
                                   "Residuals of each law's fit (data minus model, in standard errors) against the inlet "
                                   "pressure; dashed: +/- 2 standard errors."))
    c.data["laws"] = {k: v for k, v in cmp.items() if k != "verdict"} | {"verdict": cmp["verdict"]}
    return sec


__all__ = ["ALPHA", "LABELS", "rows", "compare", "residual_figure", "refit_paper_closure", "laws_section"]
