"""Within-step flow rates: each hold cut into bins that lengthen after the pressure change.

Ingest's steady flow is the slope of the collected mass over a window that opens ``settle`` seconds
after each change; what happens before, the relaxation of the flow to its new steady value, is what
``beadflow fit --transient`` needs. :func:`step_bins` cuts a hold into bins whose edges are
``t_change + first * ratio**k`` (1, 2, 4, 8, ... s after the change by default), the last ending at the
hold's end (a last bin shorter than half the one before is merged into it); :func:`bin_rates` fits the
mass-time slope of every bin with :func:`beadflow.lab.steps.fit_rate` (Huber, one intercept per beaker
segment), its standard error from the run's pooled noise (the balance's scatter is the instrument's,
the same in every bin; a bin of ten readings estimates it poorly). The table is ingest's
``relaxation.csv``.

A bin's rate is the least-squares slope of the mass over the bin, not its mean flow: for a flow that
changes within the bin the two differ, so a model compared with it must take the slope of its own
collected volume over the same bin (:func:`ls_slope`).
"""
from __future__ import annotations

import numpy as np

#: Columns of ``relaxation.csv``.
COLUMNS = ("step", "bin", "t_change_s", "t_start_s", "t_end_s", "q_m3_per_s", "q_stderr_m3_per_s", "n_samples",
           "flags", "t_first_s", "t_last_s")
#: Flags that keep a bin out of a fit.
EXCLUDING = ("too-few", "beaker-emptied", "overload")


def step_bins(t_change: float, t_end: float, *, first: float = 1.0, ratio: float = 2.0) -> np.ndarray:
    """Edges of the bins of one hold, s: ``t_change + first * ratio**k`` up to ``t_end``.

    Parameters
    ----------
    t_change, t_end : float
        The pressure change and the end of the hold, s.
    first : float
        Start of the first bin after the change, s (also the first bin's length when ``ratio = 2``).
    ratio : float
        Ratio of successive edge offsets (> 1).

    Returns
    -------
    ndarray
        Increasing edges; empty when the hold is shorter than ``first``.
    """
    span = t_end - t_change
    if not span > first:
        return np.zeros(0)
    k = int(np.floor(np.log(span / first) / np.log(ratio)))
    offsets = first * ratio ** np.arange(k + 1)
    offsets = offsets[offsets < span * (1 - 1e-12)]
    offsets = np.append(offsets, span)
    if offsets.size > 2 and offsets[-1] - offsets[-2] < 0.5 * (offsets[-2] - offsets[-3]):
        offsets = np.delete(offsets, -2)
    return t_change + offsets


def bin_rates(steps, t_balance, mass, stitched, status_overload, rho, *, first: float = 1.0, ratio: float = 2.0,
              min_samples: int = 5):
    """The rows of ``relaxation.csv``: one per bin of every step.

    Parameters
    ----------
    steps : beadflow.lab.steps.Steps
        The run's steps (``t_change``, ``t_stop``).
    t_balance, mass : ndarray
        Balance times on the pressure clock (s) and raw masses (kg).
    stitched : beadflow.lab.steps.Stitched
        The readings' segment labels (-1: unusable) and the beaker emptyings.
    status_overload : ndarray of bool
        Balance readings in overload.
    rho : float
        Fluid density, kg/m^3.
    first, ratio : float
        Bin edges (:func:`step_bins`).
    min_samples : int
        Fewest usable readings for a rate (fewer: flag ``too-few``, no rate). Standard errors are from the
        run's pooled residual variance and median lag-1 factor (:func:`_pool_noise`).

    Returns
    -------
    list of dict
        Keys :data:`COLUMNS`; ``q`` in m^3/s (NaN without a rate); ``t_first_s``, ``t_last_s``: the first and
        last reading the rate used (the span a model's rate must be taken over to match it: readings are
        taken from ``t_start_s`` up to, not including, ``t_end_s``).
    """
    from beadflow.lab.steps import fit_rate

    rows, noise = [], []
    for k in range(len(steps)):
        t_change, t_end = float(steps.t_change[k]), float(steps.t_stop[k])
        edges = step_bins(t_change, t_end, first=first, ratio=ratio)
        for j, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            i0, i1 = np.searchsorted(t_balance, a, "left"), np.searchsorted(t_balance, b, "left")
            seg = stitched.segment[i0:i1]
            use = seg >= 0
            n = int(use.sum())
            flags = []
            q = se = np.nan
            span = t_balance[i0:i1][use]
            labels = np.unique(seg[use])
            if n >= min_samples and n > labels.size + 1:
                tt, mm, ss = span, mass[i0:i1][use], seg[use]
                fit = fit_rate(tt, mm, ss)
                q, se = fit.slope / rho, fit.stderr / rho
                noise.append((len(rows), fit))
            else:
                flags.append("too-few")
            if stitched.emptied(seg[use], a, b):
                flags.append("beaker-emptied")
            if np.any(status_overload[i0:i1]):
                flags.append("overload")
            rows.append(dict(step=k + 1, bin=j + 1, t_change_s=t_change, t_start_s=float(a), t_end_s=float(b),
                             q_m3_per_s=q, q_stderr_m3_per_s=se, n_samples=n, flags=";".join(flags),
                             t_first_s=float(span[0]) if n else np.nan, t_last_s=float(span[-1]) if n else np.nan))
    if noise:
        _pool_noise(rows, noise)
    return rows


def _pool_noise(rows, noise):
    """One noise level per run: each bin's standard error is the run's pooled noise times the bin's own design
    factor. :func:`~beadflow.lab.steps.fit_rate` gives a bin ``sqrt(s2 (X'X)^-1 a)`` with its own Huber variance
    ``s2 = sum psi^2 / dof / (inside / n)^2`` and lag-1 factor ``a``; here ``s2`` is pooled over the bins (their
    sums of ``psi^2``, degrees of freedom, points inside the Huber corner and points) and ``a`` is the bins'
    median. A bin of ten readings estimates its own scatter to some 25% (and its Huber corner's share in steps of
    a tenth): weights that noisy let a fit chase the bins whose scatter happened to come out small, and make
    its chi-square and profile too large."""
    fits = [fit for _, fit in noise]
    psi2, inside, points, dof = (np.array([getattr(f, k) for f in fits], dtype=float) for k in ("psi2", "inside", "n", "dof"))
    s2_pool = psi2.sum() / dof.sum() / (inside.sum() / points.sum()) ** 2
    ar = [(1 + f.rho) / (1 - f.rho) for f in fits]
    ar_pool = float(np.median(ar))
    for (i, fit), a in zip(noise, ar):
        if fit.s2 > 0 and s2_pool > 0:
            rows[i]["q_stderr_m3_per_s"] *= float(np.sqrt(s2_pool / fit.s2 * ar_pool / a))


def usable(table) -> np.ndarray:
    """Bins of a ``relaxation.csv`` table that a fit can use: a positive standard error and no excluding flag."""
    flags = table["flags"].fillna("").astype(str)
    bad = np.zeros(len(table), dtype=bool)
    for f in EXCLUDING:
        bad |= flags.str.contains(f, regex=False).to_numpy()
    q, se = table["q_m3_per_s"].to_numpy(float), table["q_stderr_m3_per_s"].to_numpy(float)
    return ~bad & np.isfinite(q) & np.isfinite(se) & (se > 0)


def ls_slope(t, V, groups: int) -> np.ndarray:
    """Least-squares slopes of ``V(t)`` over consecutive groups of equally many samples.

    Parameters
    ----------
    t, V : ndarray
        Times and values, ``groups * m`` of each, group after group.
    groups : int

    Returns
    -------
    ndarray
        One slope per group, ``sum (t - t_bar)(V - V_bar) / sum (t - t_bar)^2``.
    """
    t = np.asarray(t, dtype=float).reshape(groups, -1)
    V = np.asarray(V, dtype=float).reshape(groups, -1)
    dt = t - t.mean(axis=1, keepdims=True)
    return np.sum(dt * (V - V.mean(axis=1, keepdims=True)), axis=1) / np.sum(dt * dt, axis=1)


__all__ = ["COLUMNS", "EXCLUDING", "step_bins", "bin_rates", "usable", "ls_slope"]
