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
#: Level-shift threshold of :func:`level_shifts`, in standard errors of the shift (the largest of all
#: split points: a scan statistic, so higher than a single test's 3); calibrated on clean generated runs
#: (benchmarks/recovery_ingest.py reports the false-alarm rate).
SHIFT_Z = 6.0
#: Largest clock offset or gap between the two logs' clocks, s (one year): beyond it a setting is a typo,
#: refused with its key before any date arithmetic overflows.
MAX_CLOCK_S = 365.25 * 86400


# ------------------------------------------------------------------------------------------ clocks
def align_clock(time, origin, *, pressure_start, balance_start=None, offset: float = 0.0, path=None) -> np.ndarray:
    """Balance times (s) on the pressure clock: seconds since the export's ``Time [s] = 0``.

    Parameters
    ----------
    time : array_like
        Balance stamps in seconds after ``origin`` (a datetime), or relative seconds (``origin`` None),
        which then count from ``balance_start`` (default ``pressure_start``).
    pressure_start : datetime.datetime
        Local time of the pressure export's zero (``[clock] pressure_start``).
    offset : float
        ``[clock] balance_offset``, added to every balance stamp, s.
    path : path-like, optional
        The run.toml, named in errors.

    Raises
    ------
    InputError
        ``offset``, or the gap between the clocks' starts, beyond :data:`MAX_CLOCK_S` (or not finite).
    """
    if not abs(offset) <= MAX_CLOCK_S:
        raise InputError(f"{offset:g} s is beyond one year ({MAX_CLOCK_S:g} s); the balance clock's offset is "
                         "seconds or minutes (e.g. '-2.5 s')", path=path, key="clock.balance_offset")
    base = origin if origin is not None else (balance_start or pressure_start)
    gap = (base - pressure_start).total_seconds()
    if not abs(gap) <= MAX_CLOCK_S:
        raise InputError(f"the balance clock starts {gap:g} s from the pressure clock, beyond one year; check the "
                         "dates", path=path, key="clock.balance_start" if origin is None else "clock.pressure_start")
    return np.asarray(time, dtype=float) + gap + offset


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
                raise InputError(f"no pressure steps: the target stays at {target[0] / 100:.4g} mbar", path=path)
            start = np.concatenate([[0], change])
            return _steps(t, start, target[start], "target")
    change = _changes_from_read(t, read, min_step, smooth, min_hold)
    if not change.size:
        level = float(np.median(read))
        raise InputError(f"no pressure steps: the read pressure stays near {level / 100:.4g} mbar "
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

    def emptied(self, segments, t_start: float, t_end: float) -> bool:
        """Whether the beaker was emptied within ``[t_start, t_end)``: the readings used there (their
        ``segments``) span two on-pan segments, or an emptying overlaps the interval."""
        return len(np.unique(segments)) > 1 or any(t_start < e["t_end"] and e["t_start"] < t_end for e in self.events)


def stitch(t, mass, usable, *, threshold: float = 1e-3, span: float = 10.0) -> Stitched:
    """Split stable readings at beaker emptyings and stitch the cumulative outflow across them.

    A fall of more than ``threshold`` (kg) between consecutive usable readings starts a new
    segment (outflow only ever adds mass). Readings after a fall that stay below the level the
    balance shows after the next rise of more than ``threshold`` are the pan without its beaker and
    are left out; so are stretches of fewer than three readings, and a left-out stretch with no net fall
    across it is a glitch, not an emptying. Each new segment is
    offset so that the cumulative outflow runs on across the gap at the local rate, fitted over
    ``span`` seconds either side.
    """
    t = np.asarray(t, dtype=float)
    mass = np.asarray(mass, dtype=float)
    idx = np.flatnonzero(np.asarray(usable, dtype=bool) & np.isfinite(mass))
    segment = np.full(len(t), -1, dtype=int)
    cumulative = np.full(len(t), np.nan)
    if idx.size == 0:
        return Stitched(segment, cumulative)
    m = mass[idx]
    keep = np.ones(len(m), dtype=bool)
    d = np.diff(m)
    falls = np.flatnonzero(d < -threshold) + 1
    for j, f in enumerate(falls):
        nxt = falls[j + 1] if j + 1 < len(falls) else len(m)
        rises = np.flatnonzero(d[f:nxt - 1] > threshold)
        if rises.size:
            e = f + int(rises[0]) + 1
            if m[f:e].max() < m[e] - threshold:
                keep[f:e] = False
    cuts = np.concatenate([[0], falls, [len(m)]])
    pieces = [np.flatnonzero(keep[a:b]) + a for a, b in zip(cuts[:-1], cuts[1:])]
    short = [p for p in pieces if len(p) < 3]
    pieces = [p for p in pieces if len(p) >= 3]
    merged = []
    for p in pieces:  # no net fall across a left-out stretch: a glitch, not an emptying
        if merged and m[p[0]] >= m[merged[-1][-1]] - threshold:
            merged[-1] = np.concatenate([merged[-1], p])
        else:
            merged.append(p)
    pieces = merged
    inside = sum(int(np.sum(~keep[p[0]:p[-1] + 1])) for p in pieces)
    glitches = sum(len(p) for p in short) + inside
    if not pieces:
        return Stitched(segment, cumulative, glitches=glitches)
    events = []
    offset = 0.0
    base = m[pieces[0][0]]
    for j, piece in enumerate(pieces):
        if j:
            prev = pieces[j - 1]
            ta, tb = t[idx[prev[-1]]], t[idx[piece[0]]]
            before = _edge(t[idx[prev]], m[prev], tail=True, span=span)
            after = _edge(t[idx[piece]], m[piece], tail=False, span=span)
            tt = np.concatenate([before[0], after[0]])
            yy = np.concatenate([before[1], after[1]])
            labels = np.concatenate([np.zeros(len(before[0]), int), np.ones(len(after[0]), int)])
            fit = fit_rate(tt, yy, labels)
            jump = float(fit.intercepts[0] - fit.intercepts[1])
            offset += jump
            events.append(dict(t_start=float(ta), t_end=float(tb), mass_before=float(m[prev[-1]]),
                               mass_after=float(m[piece[0]]), lost=max(0.0, fit.slope * (tb - ta)), offset=jump))
        segment[idx[piece]] = j
        cumulative[idx[piece]] = m[piece] + offset - base
    return Stitched(segment, cumulative, events, glitches)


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
    """A robust straight-line fit ``y = slope t + intercepts[segment]``.

    Attributes
    ----------
    slope, stderr : float
        The slope and its standard error (units of ``y`` per second).
    intercepts : ndarray
        One per segment (at ``t = 0``).
    n : int
        Points used.
    scale : float
        Robust (MAD) scale of the residuals.
    rho : float
        Lag-1 autocorrelation of the residuals, which widens ``stderr`` by ``sqrt((1 + rho)/(1 - rho))``.
    psi2, inside, dof : float, int, int
        The pieces of the noise variance ``s2 = psi2 / dof / max(inside / n, 1 / n)^2``: the sum of the clipped
        residuals' squares, the points inside the Huber corner and ``n`` less the fitted parameters (a zero
        scale: the plain sum of squares, every point inside). :func:`beadflow.lab.bins.bin_rates` pools them.
    s2 : float
        That noise variance (``stderr^2 = s2 (X'X)^-1 (1 + rho)/(1 - rho)``).
    """

    slope: float
    stderr: float
    intercepts: np.ndarray
    n: int
    scale: float
    rho: float
    psi2: float
    inside: int
    dof: int
    s2: float


def fit_rate(t, y, segment=None, *, c: float = HUBER_C, max_iter: int = 50) -> RateFit:
    """Huber-robust slope of ``y(t)`` with one intercept per segment, and its standard error.

    The fit is iteratively reweighted least squares with Huber weights on the MAD scale of the
    residuals. The standard error is Huber's asymptotic one, ``s^2 mean(psi^2) / mean(psi')^2 (X'X)^-1``,
    widened for serially correlated residuals (drops landing, balance filtering) by the AR(1)
    long-run factor ``(1 + rho)/(1 - rho)`` (never narrowed: ``rho`` is taken as at least 0, at most 0.95).

    Parameters
    ----------
    t, y : array_like
        Times (s) and values (e.g. kg), in time order; more points than segments + 1.
    segment : array_like of int, optional
        Segment label per point (a beaker emptying between segments); default one segment.
    c : float
        Huber constant, in units of the residuals' MAD scale.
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
    beta = _weighted_ls(X, y, w)
    r = y - X @ beta
    scale = _mad(r)
    for _ in range(max_iter):
        if scale <= 0:
            break
        w_new = np.minimum(1.0, c * scale / np.maximum(np.abs(r), 1e-300))
        beta = _weighted_ls(X, y, w_new)
        r = y - X @ beta
        done = np.max(np.abs(w_new - w)) < 1e-10
        w = w_new
        if done:
            break
    e = np.clip(r, -c * scale, c * scale) if scale > 0 else r
    inside = int(np.sum(np.abs(r) <= c * scale)) if scale > 0 else n
    psi2 = float(e @ e)
    s2 = psi2 / (n - p) / max(inside / n, 1.0 / n) ** 2
    cov = np.linalg.pinv(X.T @ X)
    rho = _lag1(e, inv)
    stderr = float(np.sqrt(max(s2 * cov[0, 0] * (1.0 + rho) / (1.0 - rho), 0.0)))
    intercepts = beta[1:] - beta[0] * t0
    return RateFit(slope=float(beta[0]), stderr=stderr, intercepts=intercepts, n=n, scale=scale, rho=rho, psi2=psi2,
                   inside=inside, dof=n - p, s2=s2)


def _weighted_ls(X, y, w):
    """Weighted least squares through the normal equations (a slope on centred time and one indicator per
    segment: a small, well-conditioned system), falling back to ``lstsq`` if it is singular."""
    Xw = X * w[:, None]
    try:
        return np.linalg.solve(X.T @ Xw, Xw.T @ y)
    except np.linalg.LinAlgError:
        sw = np.sqrt(w)
        return np.linalg.lstsq(X * sw[:, None], y * sw, rcond=None)[0]


def _mad(r) -> float:
    return 1.4826 * float(np.median(np.abs(r - np.median(r))))


def _lag1(e, seg) -> float:
    """Lag-1 autocorrelation of ``e`` within segments, with a first-order small-sample bias correction
    (residuals of a fitted trend are less correlated than the errors), clipped to [0, 0.95]."""
    same = seg[1:] == seg[:-1]
    a, b = e[1:][same], e[:-1][same]
    denom = float(e @ e)
    if denom <= 0 or not a.size:
        return 0.0
    rho = float(a @ b) / denom
    rho += (1.0 + 4.0 * rho) / len(e)
    return float(min(max(rho, 0.0), 0.95))


# ------------------------------------------------------------------------------------------ level shifts
def level_shifts(t, y, fit: RateFit, segment=None, *, z: float = SHIFT_Z, margin: int = 5) -> list:
    """The most significant level shift in ``y(t)`` about a rate fit, if any: a change-point test.

    For every split point of every segment (``margin`` points kept on each side), the residuals of
    ``fit`` (a common slope, one intercept per segment) are regressed on a step at that point with the
    segment's own line and parabola projected out (a smooth bend of the flow, such as the falling
    reservoir level gives over a long hold, is not a jump); the shift's estimate is ``-S_k / D_k`` with
    ``S_k`` the cumulative projected residual and ``D_k`` the step's norm after projection. At the best
    split the window is refitted with one more intercept (:func:`fit_rate`: Huber weights, AR(1)
    widening), and the shift counts when its estimate exceeds ``z`` of its standard error
    ``sigma_lr / sqrt(D_k)``, with the long-run residual scale ``sigma_lr`` of the refit (so the shift
    does not inflate its own noise estimate). ``size_kg`` is the refit's jump.

    Parameters
    ----------
    t, y : array_like
        Times (s) and values (kg) of the window, in time order.
    fit : RateFit
        The window's fit, ``y ~ slope t + intercepts[segment]``.
    segment : array_like of int, optional
        Segment label per point (as given to :func:`fit_rate`).
    z : float
        Threshold in standard errors.

    Returns
    -------
    list of dict
        Empty, or one dict: ``index`` (first point after the shift), ``t_s`` (midway between the two
        readings), ``size_kg``, ``z``, ``labels`` (segment labels with the split, for a refit).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    seg = np.zeros(len(t), dtype=int) if segment is None else np.asarray(segment, dtype=int)
    labels, inv = np.unique(seg, return_inverse=True)
    r = y - fit.slope * t - np.asarray(fit.intercepts)[inv]
    best = None
    for j in range(len(labels)):
        idx = np.flatnonzero(inv == j)
        n = len(idx)
        if n < 2 * margin + 4:
            continue
        tc = t[idx] - t[idx].mean()
        rs = r[idx] - r[idx].mean()
        tt = float(tc @ tc)
        # a smooth bend of the flow within the window (the reservoir level falling, a slow relaxation) is
        # projected out with the line, so that only a jump, which no parabola follows, scores
        qc = tc * tc - float(tc @ tc) / n
        if tt > 0:
            qc = qc - tc * float(tc @ qc) / tt
        qq = float(qc @ qc)
        for base, norm in ((tc, tt), (qc, qq)):
            if norm > 0:
                rs = rs - base * float(base @ rs) / norm
        S = np.cumsum(rs)[:-1]
        m = n - 1 - np.arange(n - 1)  # points right of the split after k
        ht = -np.cumsum(tc)[:-1]
        hq = -np.cumsum(qc)[:-1]
        D = m - m * m / n - (ht * ht / tt if tt > 0 else 0.0) - (hq * hq / qq if qq > 0 else 0.0)
        k = np.arange(n - 1)
        ok = (k >= margin - 1) & (k <= n - 1 - margin - 1) & (D > 1e-12)
        if not ok.any():
            continue
        stat = np.where(ok, np.abs(S) / np.sqrt(np.where(D > 1e-12, D, 1.0)), -1.0)
        kk = int(np.argmax(stat))
        if best is None or stat[kk] > best[0]:
            best = (float(stat[kk]), idx, kk, float(D[kk]))
    if best is None:
        return []
    stat, idx, kk, D = best
    split = seg.copy()
    new = int(seg.max()) + 1
    split[idx[kk + 1:]] = new
    refit = fit_rate(t, y, split)
    lab = list(np.unique(split))
    size = float(refit.intercepts[lab.index(new)] - refit.intercepts[lab.index(int(seg[idx[kk]]))])
    sigma = refit.scale * np.sqrt((1.0 + refit.rho) / (1.0 - refit.rho))
    if not sigma > 0:
        return []
    score = stat / sigma  # the jump's estimate with the bend projected out, in its standard errors
    if score < z:
        return []
    i = int(idx[kk + 1])
    return [dict(index=i, t_s=float(0.5 * (t[i - 1] + t[i])), size_kg=size, z=float(score), labels=split)]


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
