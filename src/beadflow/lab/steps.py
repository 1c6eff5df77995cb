"""From logs to per-step flow rates: step finding, windows, stitching, robust slopes, hydrostatic head.

All functions take and return plain SI floats and numpy arrays (s, Pa, kg, m).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from beadflow.errors import InputError

#: Huber tuning constant (95% efficiency for normal errors).
HUBER_C = 1.345
#: Fewest balance readings a window needs for a slope.
MIN_SAMPLES = 10


# ------------------------------------------------------------------------------------------ steps
@dataclass
class Steps:
    """Pressure steps on the pressure clock.

    Attributes
    ----------
    start, stop : ndarray of int
        Index range ``[start, stop)`` of each step in the pressure log.
    t_change : ndarray
        Time of each change (the first sample at the new level; ``t[0]`` for the first step), s.
    t_stop : ndarray
        Start of the next step (the end of the log for the last), s.
    p_set : ndarray
        Target pressure (or the read level when stepping was found from the read pressure), Pa.
    source : str
        ``"target"`` or ``"read"``.
    """

    start: np.ndarray
    stop: np.ndarray
    t_change: np.ndarray
    t_stop: np.ndarray
    p_set: np.ndarray
    source: str

    def __len__(self) -> int:
        return len(self.start)


def find_steps(t, read, target=None, *, min_step: float = 100.0, smooth: float = 1.0, min_hold: float = 2.0,
               source: str = "auto", path=None) -> Steps:
    """Find the pressure steps of a log.

    From the target column where there is one (a change of target starts a step), else from the
    read pressure: a change of the median level over ``smooth`` seconds by more than half of
    ``min_step`` (and well above the noise) starts a step at the first sample past the midpoint;
    changes closer than ``min_hold`` seconds are one step; neighbouring levels closer than
    ``min_step`` are merged.

    Parameters
    ----------
    t, read : array_like
        Time (s) and read pressure (Pa).
    target : array_like, optional
        Target pressure (Pa).
    min_step : float
        Smallest pressure change that starts a step, Pa.
    smooth, min_hold : float
        Median window and shortest step, s.
    source : {"auto", "target", "read"}
        Where steps come from; ``auto`` uses the target when it changes at all.

    Raises
    ------
    InputError
        The pressure never changes (no steps).
    """
    t = np.asarray(t, dtype=float)
    read = np.asarray(read, dtype=float)
    use_target = target is not None and source in ("auto", "target")
    if source == "target" and target is None:
        raise InputError("steps from the target column were asked for, but the export has none", path=path)
    if use_target:
        target = np.asarray(target, dtype=float)
        tol = max(1e-9 * float(np.max(np.abs(target))), 1e-6)
        change = np.flatnonzero(np.abs(np.diff(target)) > tol) + 1
        if change.size or source == "target":
            if not change.size:
                raise InputError(f"no pressure steps: the target stays at {target[0] / 100:g} mbar", path=path)
            start = np.concatenate([[0], change])
            return _steps(t, start, target[start], "target")
    change = _changes_from_read(t, read, min_step, smooth, min_hold)
    if not change.size:
        level = float(np.median(read))
        raise InputError(f"no pressure steps: the read pressure stays near {level / 100:g} mbar "
                         f"(no change of {min_step / 100:g} mbar or more)", path=path)
    start = np.concatenate([[0], change])
    stop = np.concatenate([change, [len(t)]])
    levels = np.array([np.median(read[(a + b) // 2:b]) for a, b in zip(start, stop)])
    return _steps(t, start, levels, "read")


def _steps(t, start, p_set, source) -> Steps:
    stop = np.concatenate([start[1:], [len(t)]])
    t_stop = np.concatenate([t[start[1:]], [t[-1]]])
    return Steps(start=start, stop=stop, t_change=t[start], t_stop=t_stop, p_set=np.asarray(p_set, float), source=source)


def _changes_from_read(t, x, min_step, smooth, min_hold):
    n = len(x)
    if n < 8:
        return np.zeros(0, dtype=int)
    dt = float(np.median(np.diff(t)))
    w = int(max(3, round(smooth / dt)))
    s = pd.Series(x)
    med = s.rolling(w).median()
    left = med.shift(1).to_numpy()
    right = med.shift(-(w - 1)).to_numpy()
    d = right - left
    dx = np.diff(x)
    sigma = 1.4826 * np.median(np.abs(dx - np.median(dx))) / np.sqrt(2.0)
    thr = max(0.5 * min_step, 8.0 * sigma * np.sqrt(2.0 / w))
    big = np.abs(d) > thr
    big[~np.isfinite(d)] = False
    if not big.any():
        return np.zeros(0, dtype=int)
    edges = np.diff(np.concatenate([[0], big.astype(np.int8), [0]]))
    lo, hi = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    changes = []
    for a, b in zip(lo, hi):
        k = a + int(np.argmax(np.abs(d[a:b])))
        before, after = left[k], right[k]
        mid = 0.5 * (before + after)
        sign = np.sign(after - before)
        i0, i1 = max(0, k - w), min(n, k + w)
        past = np.flatnonzero(sign * (x[i0:i1] - mid) > 0)
        changes.append(i0 + int(past[0]) if past.size else k)
    changes = np.unique(changes)
    keep = []
    for c in changes:
        if c <= 0 or c >= n:
            continue
        if keep and t[c] - t[keep[-1]] < min_hold:
            continue
        keep.append(c)
    # merge neighbours whose levels do not differ by min_step
    while True:
        start = np.concatenate([[0], keep]).astype(int)
        stop = np.concatenate([keep, [n]]).astype(int)
        levels = np.array([np.median(x[(a + b) // 2:b]) for a, b in zip(start, stop)])
        small = np.flatnonzero(np.abs(np.diff(levels)) < min_step)
        if not small.size:
            return np.asarray(keep, dtype=int)
        keep.pop(int(small[0]))


# ------------------------------------------------------------------------------------------ beaker
@dataclass
class Stitched:
    """Balance readings made into one cumulative outflow across beaker emptyings.

    Attributes
    ----------
    segment : ndarray of int
        Per reading: the on-pan segment it belongs to, or -1 (not stable, off the pan, a glitch).
    cumulative : ndarray
        Per reading: mass collected since the first usable reading, stitched across emptyings, kg
        (NaN where ``segment`` is -1).
    events : list of dict
        One per emptying: ``t_start``, ``t_end`` (s), ``mass_before``, ``mass_after`` (kg), ``lost``
        (kg estimated to have dripped while the beaker was away).
    """

    segment: np.ndarray
    cumulative: np.ndarray
    events: list = field(default_factory=list)
    glitches: int = 0


def stitch(t, mass, usable, *, threshold: float = 1e-3, span: float = 10.0) -> Stitched:
    """Split stable readings at abrupt changes (beaker emptying) and stitch the cumulative outflow.

    A fall of more than ``threshold`` (kg) between consecutive usable readings starts a new
    segment; a stretch that starts with such a fall and ends with a rise of more than
    ``threshold`` is the pan without its beaker and is left out, as are stretches of fewer than
    three readings (glitches). Each new segment is offset so that the cumulative outflow runs on
    at the local rate (fitted over ``span`` seconds either side) across the gap.
    """
    t = np.asarray(t, dtype=float)
    mass = np.asarray(mass, dtype=float)
    idx = np.flatnonzero(np.asarray(usable, dtype=bool) & np.isfinite(mass))
    segment = np.full(len(t), -1, dtype=int)
    cumulative = np.full(len(t), np.nan)
    if idx.size == 0:
        return Stitched(segment, cumulative)
    glitches = 0
    for _ in range(3):
        bounds = _split(mass[idx], threshold)
        tiny = [(a, b) for a, b in bounds if b - a < 3]
        if not tiny or len(bounds) == 1:
            break
        drop = np.concatenate([np.arange(a, b) for a, b in tiny])
        glitches += len(drop)
        idx = np.delete(idx, drop)
    bounds = _split(mass[idx], threshold)
    m = mass[idx]
    on = []
    for j, (a, b) in enumerate(bounds):
        fell = j > 0 and m[a] < m[a - 1]
        rises = j + 1 < len(bounds) and m[b] > m[b - 1]
        if not (fell and rises and j > 0):
            on.append((a, b))
    events = []
    offset = 0.0
    base = m[on[0][0]]
    for j, (a, b) in enumerate(on):
        if j:
            pa, pb = on[j - 1]
            ta, tb = t[idx[pb - 1]], t[idx[a]]
            mid = 0.5 * (ta + tb)
            before = _edge(t[idx[pa:pb]], m[pa:pb], tail=True, span=span)
            after = _edge(t[idx[a:b]], m[a:b], tail=False, span=span)
            tt = np.concatenate([before[0], after[0]])
            yy = np.concatenate([before[1], after[1]])
            seg = np.concatenate([np.zeros(len(before[0]), int), np.ones(len(after[0]), int)])
            fit = fit_rate(tt, yy, seg)
            jump = fit.intercepts[0] - fit.intercepts[1]
            previous = offset
            offset += jump
            lost = max(0.0, fit.slope * (tb - ta))
            events.append(dict(t_start=float(ta), t_end=float(tb), mass_before=float(m[pb - 1]),
                               mass_after=float(m[a]), lost=lost, offset=float(offset - previous)))
        segment[idx[a:b]] = j
        cumulative[idx[a:b]] = m[a:b] + offset - base
    return Stitched(segment, cumulative, events, glitches)


def _split(m, threshold):
    jumps = np.flatnonzero(np.abs(np.diff(m)) > threshold) + 1
    cuts = np.concatenate([[0], jumps, [len(m)]])
    return list(zip(cuts[:-1], cuts[1:]))


def _edge(t, y, *, tail: bool, span: float):
    if tail:
        keep = t >= t[-1] - span
    else:
        keep = t <= t[0] + span
    if keep.sum() < 3:
        keep = slice(-3, None) if tail else slice(0, 3)
    return t[keep], y[keep]


# ------------------------------------------------------------------------------------------ slopes
@dataclass
class RateFit:
    """A robust straight-line fit ``y = slope (t - t_mid) + intercept[segment]``.

    ``stderr`` is a heteroscedasticity- and autocorrelation-consistent (Newey-West) standard error
    of ``slope``; ``intercepts`` are at ``t = 0`` (not ``t_mid``).
    """

    slope: float
    stderr: float
    intercepts: np.ndarray
    n: int
    scale: float
    lags: int


def fit_rate(t, y, segment=None, *, c: float = HUBER_C, max_iter: int = 30) -> RateFit:
    """Huber-robust slope of ``y(t)`` with one intercept per segment, and its HAC standard error.

    Parameters
    ----------
    t, y : array_like
        Times (s) and values (e.g. kg), at least three.
    segment : array_like of int, optional
        Segment label per point (a beaker emptying between segments); default one segment.
    c : float
        Huber constant, in units of the MAD scale of the residuals.

    Returns
    -------
    RateFit
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(t)
    seg = np.zeros(n, dtype=int) if segment is None else np.asarray(segment)
    labels, inv = np.unique(seg, return_inverse=True)
    t0 = t.mean()
    X = np.zeros((n, 1 + len(labels)))
    X[:, 0] = t - t0
    X[np.arange(n), 1 + inv] = 1.0
    p = X.shape[1]
    if n <= p:
        raise ValueError("too few points for a slope")
    w = np.ones(n)
    scale = 0.0
    for _ in range(max_iter):
        sw = np.sqrt(w)
        beta = np.linalg.lstsq(X * sw[:, None], y * sw, rcond=None)[0]
        r = y - X @ beta
        scale = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        if scale <= 0 or not np.isfinite(scale):
            break
        a = np.abs(r) / (c * scale)
        w_new = np.where(a <= 1.0, 1.0, 1.0 / np.maximum(a, 1e-300))
        if np.max(np.abs(w_new - w)) < 1e-8:
            w = w_new
            break
        w = w_new
    sw = np.sqrt(w)
    beta = np.linalg.lstsq(X * sw[:, None], y * sw, rcond=None)[0]
    r = y - X @ beta
    B = X.T @ (X * w[:, None])
    Binv = np.linalg.pinv(B)
    u = X * (w * r)[:, None]
    lags = _bandwidth(u[:, 0], n)
    Smat = u.T @ u
    for lag in range(1, min(lags, n - 1) + 1):
        g = u[lag:].T @ u[:-lag]
        Smat += (1.0 - lag / (lags + 1.0)) * (g + g.T)
    V = Binv @ Smat @ Binv * n / (n - p)
    stderr = float(np.sqrt(max(V[0, 0], 0.0)))
    intercepts = beta[1:] - beta[0] * t0
    return RateFit(slope=float(beta[0]), stderr=stderr, intercepts=intercepts, n=n, scale=scale, lags=lags)


def _bandwidth(score, n):
    """Bartlett-kernel lag count: Andrews' (1991) AR(1) plug-in rule, at least Newey-West's ``4 (n/100)^(2/9)``."""
    nw = max(1, int(np.floor(4.0 * (n / 100.0) ** (2.0 / 9.0))))
    a, b = score[1:], score[:-1]
    denom = float(b @ b)
    rho = float(a @ b) / denom if denom > 0 else 0.0
    rho = min(max(rho, -0.97), 0.97)
    alpha = 4.0 * rho**2 / ((1.0 - rho) ** 2 * (1.0 + rho) ** 2)
    andrews = int(np.floor(1.1447 * (alpha * n) ** (1.0 / 3.0)))
    return int(min(max(nw, andrews), n - 1))


# ------------------------------------------------------------------------------------------ head
def reservoir_level(t, t_balance, cumulative, *, level0: float, area: float, rho: float, refilled: bool):
    """Water level above the bed top (m) at times ``t``: ``level0 - V(t)/area``, ``V`` the collected volume.

    ``V(t)`` is interpolated in the stitched cumulative outflow (kg, at ``t_balance``) and counted
    from ``t = 0`` of the pressure clock; a refilled reservoir keeps ``level0``.
    """
    t = np.asarray(t, dtype=float)
    if refilled:
        return np.full(t.shape, float(level0))
    ok = np.isfinite(cumulative)
    tb, cb = np.asarray(t_balance)[ok], np.asarray(cumulative)[ok]
    if not tb.size:
        return np.full(t.shape, float(level0))
    m0 = np.interp(0.0, tb, cb)
    volume = (np.interp(t, tb, cb) - m0) / rho
    return level0 - volume / area
