"""The Kirchhoff potential ``W = int a``: the paper's closed forms and the table of any other closure.

The paper's ``W = kappa w(phi)``, ``w = -phi - ln(1 - phi)`` (:func:`_w_small`), its inverse
(:func:`_w_inverse_analytic`), ``log1p(x) - x`` without cancellation (:func:`_h_log1p`) and the table of
``c`` against ``sqrt(w)`` the march uses (:func:`c_of_W_table`) are written here once; every other closure
gets a :class:`PotentialTable` per ``Phi``, built on first use and kept on the closure.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from beadflow.model import chebyshev as cheb

_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)
_GL_T = 0.5 * (_GL_X + 1.0)
_GL_WT = 0.5 * _GL_W


#: Coefficients ``1/(2k + 3)``, ``k = 0..9``, of the odd series ``atanh t - t = t^3 sum_k t^(2k) / (2k + 3)``.
_ATANH_C = 1.0 / (2.0 * np.arange(10) + 3.0)
_ATANH_K = tuple(_ATANH_C[::-1][1:])
#: Up to this many values a series is one product with a table of powers (few numpy calls); above, Horner's
#: rule (fewer passes over memory: the strided cumulative product is slow on long arrays).
_SERIES_TABLE_MAX = 1024


def _powers(x, n):
    """``x^0 .. x^(n-1)`` along a new last axis (one cumulative product)."""
    out = np.empty(np.shape(x) + (n,))
    out[..., 0] = 1.0
    out[..., 1:] = np.asarray(x)[..., None]
    return np.multiply.accumulate(out, axis=-1, out=out)


def _w_small(phi):
    """``w(phi) = -phi - ln(1 - phi)`` to a few ulp for all phi in [0, 1).

    Below 0.2 it uses ``t = phi/(2 - phi)`` (so ``-ln(1 - phi) = 2 atanh t``):
    ``w = 2 t^2/(1 + t) + 2 (atanh t - t)`` with the odd series of ``atanh t - t``: all terms positive,
    no cancellation. Above, the direct form loses at most a factor ``2/phi <= 10``. For short arrays the
    series is one product of the powers of ``t^2`` with its coefficients (a handful of numpy calls: this
    runs inside every Newton step of a single solve), for long ones Horner's rule.
    """
    phi = np.asarray(phi, dtype=float)
    all_small = phi.size > 0 and phi.max() < 0.2
    p = phi if all_small else np.minimum(phi, 0.2)
    t = p / (2.0 - p)
    t2 = t * t
    if t2.size <= _SERIES_TABLE_MAX:
        acc = _powers(t2, 10) @ _ATANH_C
    else:
        acc = t2 * _ATANH_C[-1]
        acc += _ATANH_K[0]
        for k in _ATANH_K[1:]:
            acc *= t2
            acc += k
    series = 2.0 * t2 / (1.0 + t) + 2.0 * t * t2 * acc
    if all_small:
        return series
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(phi < 0.2, series, -phi - np.log1p(-phi))


#: ``1/(j + 2)``, ``j = 0..16``: ``log1p(x) - x = -x^2 sum_j (-x)^j / (j + 2)``.
_LOG1P_C = 1.0 / (np.arange(17) + 2.0)


def _h_log1p(x):
    """``log1p(x) - x`` accurate for small ``x`` (series) and large (direct)."""
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < 0.05
    p = np.where(small, x, 0.0)
    series = -(_powers(-p, 17) @ _LOG1P_C) * p * p
    direct = np.log1p(np.where(small, 0.0, x)) - x
    return np.where(small, series, direct)


def _w_inverse_analytic(y, guess=None):
    """Solve ``-phi - ln(1 - phi) = y`` for ``phi`` in [0, 1) by safeguarded Halley iterations.

    The Lambert-W form ``phi = 1 + W0(-exp(-1-y))`` loses all precision for small ``y``, so it is not used.
    Start: ``guess`` where it is within 1% (a previous iterate), else the series ``s - s^2/3 + s^3/36``,
    ``s = sqrt(2 y)``, or ``1 - exp(-1 - y)`` for large ``y``; cubic convergence to a few ulp.
    """
    y = np.asarray(y, dtype=float)
    yp = np.maximum(y, 0.0)

    def fresh():
        s = np.sqrt(2.0 * yp)
        start = np.where(yp < 0.5, s - s * s / 3.0 + s**3 / 36.0, 1.0 - np.exp(-1.0 - yp))
        return np.minimum(np.maximum(start, 1e-300), 1.0 - 1e-16)

    if guess is None:
        phi = fresh()
        f = _w_small(phi) - yp
    else:
        phi = np.minimum(np.maximum(np.asarray(guess, dtype=float), 1e-300), 1.0 - 1e-16)
        f = _w_small(phi) - yp
        far = np.abs(f) > 1e-2 * yp
        if far.any():
            phi = np.where(far, fresh(), phi)
            f = _w_small(phi) - yp
    zero = yp == 0  # phi is 0 there, whatever the iterations give
    for _ in range(30):
        om = 1.0 - phi
        d = phi / om  # w'
        d2 = 1.0 / om**2  # w''
        step = f / d / (1.0 - 0.5 * f * d2 / (d * d))
        new = phi - step
        # cubic convergence: a relative step below 1e-8 leaves an error far below 1 ulp. A step that small
        # also stays inside (0, 1) unless it reaches 1: one test for both is the common exit
        small = np.abs(new - phi) <= 1e-8 * new
        if ((small & (new < 1.0)) | zero).all():
            phi = new
            break
        new = np.where(new <= 0.0, 0.5 * phi, new)
        new = np.where(new >= 1.0, 0.5 * (1.0 + phi), new)
        done = (np.abs(new - phi) <= 1e-8 * new) | zero
        phi = new
        if done.all():
            break
        f = _w_small(phi) - yp
    return np.where(y > 0, phi, 0.0)




class _HermiteTable:
    """Cubic Hermite interpolation on a uniform grid; slopes by fourth-order differences of the values."""

    def __init__(self, x0, x1, f, n=4096):
        self.x0, self.h, self.n = x0, (x1 - x0) / n, n
        y = f(x0 + self.h * np.arange(n + 1))
        m = np.gradient(y, edge_order=2)  # slope times h
        m[2:-2] = (y[:-4] - 8.0 * y[1:-3] + 8.0 * y[3:-1] - y[4:]) / 12.0
        self.y, self.m = y, m

    def __call__(self, x):
        t = (x - self.x0) / self.h
        i = np.minimum(np.maximum(t.astype(np.int64), 0), self.n - 1)  # np.clip, without its overhead
        u = t - i
        y0, y1, m0, m1 = self.y[i], self.y[i + 1], self.m[i], self.m[i + 1]
        return y0 + u * (m0 + u * (3.0 * (y1 - y0) - 2.0 * m0 - m1 + u * (2.0 * (y0 - y1) + m0 + m1)))


@lru_cache(maxsize=1)
def c_of_W_table(phi_max: float):
    """``r(s) = phi^3/((1 - phi) s^3)`` against ``s = sqrt(w(phi))`` for the paper's closure (any Phi).

    ``r`` is smooth, ``r(0) = 2^(3/2)`` with zero slope, so the relative error of ``c = pref s^3 r(s)``
    is uniform: about 1e-12 on 4096 knots up to ``phi_max``.
    """

    def ratio(s):
        phi = _w_inverse_analytic(s * s)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = phi**3 / ((1.0 - phi) * s**3)
        return np.where(s > 0, r, 2.0**1.5)

    smax = float(np.sqrt(_w_small(np.array(phi_max)))) * 1.001
    return _HermiteTable(0.0, smax, ratio)


#: Chebyshev order of each panel of a :class:`PotentialTable`, and the ratio of its panels' ends: the
#: power-law ends ``phi -> 0`` (and ``1 - phi -> 0``) are a fixed relative distance away from every panel,
#: so each is resolved to rounding (the series converge like ``11.6^-k``).
PANEL_ORDER = 16
PANEL_RATIO = np.sqrt(2.0)
#: The smallest porosity the table covers; below it ``a`` is its leading power ``phi^(m - n - 1)``.
TABLE_FLOOR = 1e-13
#: The largest: porosity 1 to within this (a law without a stress peak).
TABLE_TOP = 1.0 - 2.0**-20


class PotentialTable:
    """``W(phi)`` and its inverse for one closure and one ``Phi``, tabulated once (piecewise Chebyshev).

    ``W = int a`` is measured from ``phi = 0`` when it is finite there (``k`` vanishing faster than
    ``M`` grows: ``m > n`` for the power laws) and from ``Phi`` otherwise (the type-1 media, whose ``W``
    runs to ``-inf`` as the porosity vanishes). The panels are geometric towards ``phi = 0`` (ratio
    :data:`PANEL_RATIO`, down to :data:`TABLE_FLOOR`) and towards ``phi = 1``, up to the law's stress peak
    (or :data:`TABLE_TOP`); each panel's ``W`` is the spectral integral of ``a`` on its nodes. Below the
    floor ``a`` is its leading power, integrated exactly. The inverse starts from a cubic Hermite
    interpolation of ``phi(W)`` (slopes ``1/a``) and takes safeguarded Newton steps with the exact ``a``.

    Parameters
    ----------
    closure : Closure
        Gives ``a(phi, Phi)`` and the exponents of its laws.
    Phi : float
        The reference porosity.
    """

    def __init__(self, closure, Phi: float):
        self.Phi = Phi = float(Phi)
        self.closure = closure
        peak = float(closure.elastic.peak_porosity(Phi))
        self.top = top = min(peak, TABLE_TOP)
        self.e = float(closure.permeability.exponent - closure.elastic.exponent)  # W ~ phi^e at 0
        self.finite = self.e > 0
        self.W_min = 0.0 if self.finite else -np.inf
        mid = min(0.5, top)
        k = int(np.ceil(np.log(mid / TABLE_FLOOR) / np.log(PANEL_RATIO)))
        lower = mid * PANEL_RATIO ** -np.arange(k, -1, -1.0)
        upper = []
        if top > 0.5:
            gap = 0.5 / PANEL_RATIO
            while 1.0 - gap < top:
                upper.append(1.0 - gap)
                gap /= PANEL_RATIO
            upper.append(top)
        breaks = np.concatenate([lower, upper])
        self.b0 = b0 = float(breaks[0])
        pts = cheb.Piecewise.points(breaks, PANEL_ORDER)
        a = closure.a(pts, Phi)
        local = np.diff(breaks)[:, None] * cheb.cumint(a)
        a0 = float(closure.a(b0, Phi))
        self.A0 = a0 * b0  # the tail: W(phi) = W(b0) - A0 (1 - (phi/b0)^e)/e below b0
        inc = local[:, -1]
        if self.finite:  # from phi = 0 up: the increments grow
            W0 = self.A0 / self.e
            W = W0 + np.concatenate([[0.0], np.cumsum(inc)[:-1]])[:, None] + local
        else:  # from the top down (the increments grow towards phi = 0), then measured from Phi
            W = (local - inc[:, None]) - np.concatenate([np.cumsum(inc[::-1])[::-1][1:], [0.0]])[:, None]
            W = W - float(cheb.Piecewise(breaks, W)(Phi))
            W0 = float(W[0, 0])
        self.table = cheb.Piecewise(breaks, W)
        self.W_b0 = W0
        self.W_top = float(W[-1, -1])
        # the inverse's start: every node (panels share their ends), with slopes 1/a
        self.nodes_phi = np.concatenate([pts[:, :-1].ravel(), [top]])
        self.nodes_W = np.concatenate([W[:, :-1].ravel(), [self.W_top]])
        an = np.concatenate([a[:, :-1].ravel(), [a[-1, -1]]])
        self.nodes_slope = np.where(an > 0, 1.0 / np.where(an > 0, an, 1.0), np.nan)

    def _tail(self, phi):
        L = np.log(np.maximum(phi, 1e-300) / self.b0)
        g = -L if self.e == 0 else -np.expm1(self.e * L) / self.e
        return self.W_b0 - self.A0 * g

    def W(self, phi):
        """``W(phi)`` (``phi`` an array; ``W_min`` at ``phi = 0``)."""
        phi = np.asarray(phi, dtype=float)
        out = self.table(phi)
        low = phi < self.b0
        if low.any():
            out = np.where(low, self._tail(phi), out)
            out = np.where(phi <= 0.0, self.W_min, out)
        high = phi > self.top
        if high.any():  # beyond the table (past a stress peak W decreases again): quadrature from the top
            s = self.top + (phi[..., None] - self.top) * _GL_T
            extra = (phi - self.top) * np.sum(_GL_WT * self.closure.a(np.minimum(s, 1.0 - 1e-16), self.Phi), axis=-1)
            out = np.where(high, self.W_top + extra, out)
        return out

    def W_inverse(self, y, guess=None, max_iter: int = 60):
        """The porosity with ``W(phi) = y`` in ``[0, top]``: 0 at or below ``W_min``, the top above ``W(top)``."""
        y = np.asarray(y, dtype=float)
        Wn, pn = self.nodes_W, self.nodes_phi
        j = np.minimum(np.maximum(np.searchsorted(Wn, y), 1), Wn.size - 1)
        W0, W1, p0, p1 = Wn[j - 1], Wn[j], pn[j - 1], pn[j]
        h = W1 - W0
        t = (y - W0) / h
        s0, s1 = self.nodes_slope[j - 1] * h, self.nodes_slope[j] * h
        dp = p1 - p0
        herm = p0 + t * (s0 + t * (3.0 * dp - 2.0 * s0 - s1 + t * (s0 + s1 - 2.0 * dp)))
        lin = p0 + t * dp
        phi = np.where(np.isfinite(herm) & (herm > p0) & (herm < p1), herm, lin)
        lo, hi = p0.copy(), p1.copy()
        if guess is not None:
            g = np.broadcast_to(np.asarray(guess, dtype=float), phi.shape)
            phi = np.where((g > lo) & (g < hi), g, phi)
        inside = (y > Wn[0]) & (y < Wn[-1])
        for _ in range(max_iter):
            f = self.table(phi) - y
            lo = np.where(f < 0, phi, lo)
            hi = np.where(f < 0, hi, phi)
            a = self.closure.a(phi, self.Phi)
            new = phi - f / np.where(a > 0, a, np.inf)
            bad = (new < lo) | (new > hi) | ~np.isfinite(new)
            new = np.where(bad, 0.5 * (lo + hi), new)
            done = (~bad & (np.abs(new - phi) <= 1e-10 * new)) | (hi - lo <= 4e-16 * hi) | ~inside
            phi = new
            if done.all():
                break
        if not inside.all():
            below = y <= Wn[0]
            if self.e == 0:
                L = -(self.W_b0 - y) / self.A0
            else:
                with np.errstate(invalid="ignore", divide="ignore"):
                    L = np.log1p(-self.e * (self.W_b0 - y) / self.A0) / self.e
            tail = np.where(np.isfinite(L), self.b0 * np.exp(np.minimum(L, 0.0)), 0.0)
            phi = np.where(below, tail, np.where(y >= Wn[-1], self.top, phi))
            phi = np.where(y <= self.W_min, 0.0, phi)
        return phi
