"""Profile-likelihood intervals of a least-squares fit whose residuals are costly.

The profile of a parameter ``x`` is ``chi2_p(x) = min over the others of chi2``; its signed root
``z(x) = sign(x - x_hat) sqrt(chi2_p(x) - chi2_min)`` is a straight line of slope ``1/stderr`` for a linear
model and close to one for a smooth nonlinear model, so each side's limit at ``Delta chi^2 = c`` (``c`` from
the chi-square distribution with one degree of freedom) is found by the secant method on ``z(x) = sqrt(c)``
from the linear estimate: a few profile points per side, each a least-squares fit of the other parameters
started from the nearest point found so far. The limits of lower levels are interpolated linearly in ``z``
between the points that bracket them. lmfit's ``conf_interval`` does the same job with a fixed, larger
number of profile points; it is the independent check of :func:`profile_limits` in the tests. Each
profile fit starts on the chi-square's valley as the covariance predicts it from the nearest point
(``d theta_n / d x = C[n, x] / C[x, x]``), which matters where the parameters are strongly correlated.

Each profile fit by lmfit (:func:`profile_chi2`) estimates its own Jacobian by finite differences, a few
residual evaluations per iteration. Where one evaluation is a costly model run, :class:`SharedJacobian`
fits every profile point with one Jacobian instead: estimated once at the best fit, carried from point to
point and corrected after every evaluation by Broyden's rank-one update, renewed by finite differences
only when a step fails. Its Levenberg-Marquardt steps cost one evaluation each, so a profile point takes
two or three evaluations where an lmfit fit takes fifteen or more. The chi-square it returns is always an
evaluated one (the Jacobian only chooses the steps), and it stops when a Gauss-Newton step on a
renewed-or-updated Jacobian promises, or an accepted step gains, less than ``tol`` in chi-square.
:meth:`SharedJacobian.least_squares` makes the best fit itself with the same steps (one evaluation each
where MINPACK's ``leastsq`` spends one per parameter more on its Jacobian), then renews the Jacobian at the
best fit: its covariance, and the Jacobian the profiles start from.
"""
from __future__ import annotations

import math

import numpy as np


def delta_chi2(level: float) -> float:
    """``Delta chi^2`` of a one-parameter interval of coverage ``level`` (0.95 -> 3.84)."""
    from scipy.stats import chi2

    return float(chi2.ppf(level, 1))


def profile_chi2(residual, params, name: str, x: float, start=None, **minimize_kw):
    """``(chi2, params)`` of the fit with ``name`` fixed at ``x`` and the other varied parameters fitted.

    ``start`` (lmfit Parameters, or a dict of values) gives their start values (default: ``params``).
    """
    import lmfit

    p = params.copy()
    if start is not None:
        for n, par in p.items():
            if par.vary and n != name:
                v = start[n] if isinstance(start, dict) else start[n].value
                par.set(value=min(max(float(v), par.min), par.max))
    p[name].set(value=x, vary=False)
    r = lmfit.minimize(residual, p, method="leastsq", **minimize_kw)
    return float(r.chisqr), r.params


class SharedJacobian:
    """Profile fits of one least-squares problem sharing a Jacobian (see the module's notes).

    Parameters
    ----------
    residual : callable
        ``residual(params)`` of the fit (weighted residuals), lmfit Parameters in.
    result : lmfit.minimizer.MinimizerResult
        The best fit (its ``params``, ``residual`` and ``var_names``).
    steps : dict, optional
        Finite-difference step of each varied parameter (default: a third of its standard error, else
        ``1e-3`` of its value or ``1e-3``).
    tol : float
        Stop a profile fit when a Gauss-Newton step promises a chi-square decrease below this.
    max_nfev : int
        Most residual evaluations of one profile fit.

    Attributes
    ----------
    evaluations : int
        Residual evaluations so far (the initial Jacobian's included).
    fits : int
        Profile fits made.
    """

    def __init__(self, residual, result, *, steps=None, tol: float = 2e-3, max_nfev: int = 40):
        theta = self._begin(residual, result.params, list(result.var_names), steps, tol, max_nfev)
        r = np.asarray(result.residual, dtype=float)
        self.J = self._jacobian(theta, r, range(len(self.names)))
        self.last = (theta, r)

    def _begin(self, residual, params, names, steps, tol, max_nfev):
        """Set what both starts (a fit's result, :meth:`least_squares`) set; returns the varied values, within
        their bounds."""
        self.residual, self.tol, self.max_nfev = residual, float(tol), int(max_nfev)
        self.params, self.names = params, names
        self.lo = np.array([params[n].min for n in names], dtype=float)
        self.hi = np.array([params[n].max for n in names], dtype=float)
        theta = np.clip(np.array([params[n].value for n in names], dtype=float), self.lo, self.hi)
        steps = steps or {}
        h = []
        for n, v in zip(names, theta):
            e = params[n].stderr
            default = e / 3.0 if e is not None and np.isfinite(e) and e > 0 else 1e-3 * max(abs(v), 1.0)
            h.append(float(steps.get(n, default)))
        self.h = np.array(h)
        self.evaluations = self.fits = 0
        return theta

    @classmethod
    def least_squares(cls, residual, params, *, steps=None, tol: float = 1e-3, max_nfev: int = 200,
                      profile_tol: float | None = None, profile_nfev: int = 40):
        """The best fit of ``params``' varied parameters by the same steps, and a fitter for its profiles.

        Forward differences at the start (``steps``, default ``1e-3`` of each value or ``1e-3``), then
        Levenberg-Marquardt steps of one evaluation each on the Broyden-updated Jacobian until a step gains
        less than ``tol`` in chi-square or a Gauss-Newton step promises less. There the Jacobian is renewed
        by forward differences (a third of each standard error of the carried one): the covariance is the
        inverse of ``J^T J`` on it (the residuals' errors trusted, not rescaled), and where a Gauss-Newton
        step on it still promises more than ``tol`` the fit goes on from there (renewed again at its end).
        The fitter returned carries that Jacobian to the profile fits (``profile_tol``, ``profile_nfev``:
        their ``tol`` and ``max_nfev``; default ``tol`` and 40).

        Returns
        -------
        (SharedJacobian, lmfit.minimizer.MinimizerResult)
            The fitter and the fit: ``params`` (values, ``stderr``, ``correl``; expressions evaluated),
            ``chisqr``, ``redchi``, ``nfree``, ``ndata``, ``nvarys``, ``nfev`` (evaluations of the fit, the
            last Jacobian's included), ``covar``, ``var_names``, ``residual``, ``success``, ``message``.
        """
        from lmfit.minimizer import MinimizerResult

        self = cls.__new__(cls)
        theta = self._begin(residual, params.copy(), [n for n, par in params.items() if par.vary], steps, tol,
                            max_nfev)
        free = np.ones(len(self.names), dtype=bool)
        r, p = self._eval(theta)
        self.J = self._jacobian(theta, r, range(len(self.names)))
        converged = False
        for _ in range(3):
            theta, r, p, chi, n = self._lm(theta, r, p, free, max_nfev - self.evaluations, rescue=True)
            covar = self._covariance()
            if covar is not None:  # a third of each standard error, within a quarter of the bounds' span
                self.h = np.minimum(np.sqrt(np.diag(covar)) / 3.0, (self.hi - self.lo) / 4.0)
            if self.evaluations + len(self.names) > max_nfev:
                break
            self.J = self._jacobian(theta, r, range(len(self.names)), self.J)
            converged = self._promise(r, free) <= self.tol
            if converged:
                break
        covar = self._covariance()
        self.last = (theta, r)
        self.params = p
        self.tol = float(profile_tol if profile_tol is not None else tol)
        self.max_nfev = int(profile_nfev)
        out = p.copy()
        for n in out:
            out[n].stderr, out[n].correl = None, None
        if covar is not None:
            e = np.sqrt(np.diag(covar))
            for i, n in enumerate(self.names):
                out[n].stderr = float(e[i])
                out[n].correl = {m: float(covar[i, j] / (e[i] * e[j])) for j, m in enumerate(self.names) if j != i}
            out.create_uvars(covar=covar)  # lmfit's propagation onto the expressions (10**log10_E_s...)
        chi = float(r @ r)
        nfree = r.size - len(self.names)
        message = ("converged: a Gauss-Newton step on a fresh Jacobian promises less than "
                   f"{tol:g} in chi-square" if converged else f"stopped after {self.evaluations} evaluations "
                   f"(max_nfev {max_nfev}) before a fresh Jacobian confirmed the minimum")
        result = MinimizerResult(params=out, chisqr=chi, redchi=chi / nfree if nfree > 0 else float("nan"),
                                 nfree=nfree, ndata=int(r.size), nvarys=len(self.names), nfev=self.evaluations,
                                 covar=covar, var_names=list(self.names), residual=r, success=bool(converged),
                                 message=message, method="shared-jacobian Levenberg-Marquardt")
        return self, result

    def _covariance(self):
        A = self.J.T @ self.J
        try:
            c = np.linalg.inv(A)
        except np.linalg.LinAlgError:
            return None
        return c if np.all(np.isfinite(c)) and np.all(np.diag(c) > 0) else None

    def _promise(self, r, free):
        """The chi-square decrease a Gauss-Newton step on the current Jacobian promises."""
        return self._trial(np.zeros(len(self.names)), r, free, 0.0)[1]

    def _trial(self, theta, r, free, lam):
        """The Levenberg-Marquardt step from ``theta`` (residuals ``r``) in the ``free`` parameters, damped by
        ``lam``: ``(trial point within the bounds, chi-square decrease the Jacobian promises)``, or ``(None,
        0)`` on a singular system."""
        Jn = self.J[:, free]
        A = Jn.T @ Jn
        try:
            d = np.linalg.solve(A + lam * np.diag(np.diag(A)), -(Jn.T @ r))
        except np.linalg.LinAlgError:
            return None, 0.0
        t = theta.copy()
        t[free] = np.clip(theta[free] + d, self.lo[free], self.hi[free])
        return t, float(r @ r) - float(np.sum((r + Jn @ d) ** 2))

    def _eval(self, theta):
        p = self.params.copy()
        for n, v in zip(self.names, theta):
            p[n].set(value=float(v))
        self.evaluations += 1
        return np.asarray(self.residual(p), dtype=float), p

    def _jacobian(self, theta, r, cols, J=None):
        """Forward differences in the columns ``cols`` (away from a bound), the rest of ``J`` kept."""
        J = np.zeros((r.size, len(self.names))) if J is None else J.copy()
        for j in cols:
            step = self.h[j] if theta[j] + self.h[j] <= self.hi[j] else -self.h[j]
            t = theta.copy()
            t[j] += step
            J[:, j] = (self._eval(t)[0] - r) / step
        return J

    def _update(self, t0, r0, t1, r1):
        """Broyden's rank-one update for the move ``t0 -> t1`` (in units of the steps ``h``)."""
        s = (t1 - t0) / self.h
        ss = float(s @ s)
        if ss > 0.0:
            self.J += np.outer(r1 - r0 - self.J @ (t1 - t0), s / self.h) / ss

    def fit(self, name: str, x: float, start=None):
        """``(chi2, params)`` of the fit with ``name`` fixed at ``x``, the others from ``start`` (a dict of
        values or Parameters; default the best fit's); as :func:`profile_chi2`."""
        k = self.names.index(name)
        free = np.array([i != k for i in range(len(self.names))])
        theta = np.array([self.params[n].value for n in self.names], dtype=float)
        if start is not None:
            theta = np.array([float(start[n] if isinstance(start, dict) else start[n].value) if n in start
                              else theta[i] for i, n in enumerate(self.names)])
        theta = np.clip(theta, self.lo, self.hi)
        theta[k] = x
        r, p = self._eval(theta)
        self._update(*self.last, theta, r)
        self.fits += 1
        theta, r, p, chi, _ = self._lm(theta, r, p, free, self.max_nfev)
        self.last = (theta, r)
        return chi, p

    def _lm(self, theta, r, p, free, max_nfev, rescue=False):
        """Levenberg-Marquardt steps in the ``free`` parameters from ``theta`` (its residuals ``r`` evaluated):
        one evaluation a step, the Jacobian Broyden-updated after each and renewed by forward differences
        after two failed steps in a row. Stops when a Gauss-Newton step promises, or an accepted step gains,
        less than ``tol``. Returns ``(theta, r, params, chi2, evaluations)``, the best point evaluated."""
        chi, lam, fails, n = float(r @ r), 0.0, 0, 1
        nfree = int(free.sum())
        while n < max_nfev:
            t, promise = self._trial(theta, r, free, lam)
            if t is None or (lam == 0.0 and promise <= self.tol) or np.array_equal(t, theta):
                break
            r1, p1 = self._eval(t)
            n += 1
            self._update(theta, r, t, r1)
            c1 = float(r1 @ r1)
            if lam == 0.0 and rescue and c1 > chi + 1.0 and n + nfree + 1 < max_nfev:
                # a full Gauss-Newton step that overshot the floor of a narrow valley lands near the minimum
                # all the same: a Gauss-Newton step from there on a Jacobian renewed there goes down to it
                self.J = self._jacobian(t, r1, np.flatnonzero(free), self.J)
                n += nfree
                t2, _ = self._trial(t, r1, free, 0.0)
                if t2 is not None:
                    r2, p2 = self._eval(t2)
                    n += 1
                    self._update(t, r1, t2, r2)
                    t, r1, p1, c1 = t2, r2, p2, float(r2 @ r2)
            if np.isfinite(c1) and c1 < chi:
                small = chi - c1 <= self.tol
                theta, r, p, chi, fails = t, r1, p1, c1, 0
                lam = 0.0 if lam <= 1e-3 else lam / 10.0
                if small:
                    break
                continue
            fails += 1
            lam = 1e-3 if lam == 0.0 else 10.0 * lam
            if fails == 2 and rescue:  # the fit's caller renews the Jacobian here and goes on if it must
                break
            if fails == 2 and n + nfree < max_nfev:  # the carried Jacobian misleads: renew it here
                self.J = self._jacobian(theta, r, np.flatnonzero(free), self.J)
                n += nfree
                lam = 0.0
            elif fails > 4:
                break
        return theta, r, p, chi, n


def profile_limits(residual, result, name: str, levels, *, scale: float | None = None, tol: float = 0.02,
                   max_points: int = 6, fitter=None, **minimize_kw) -> dict:
    """Profile-likelihood limits of the lmfit parameter ``name`` at the coverages ``levels``.

    Parameters
    ----------
    residual : callable
        ``residual(params)`` of the fit (weighted residuals).
    result : lmfit.minimizer.MinimizerResult
        The best fit.
    name : str
        A varied parameter of ``result.params``.
    levels : sequence of float
        Coverages, e.g. ``(0.6827, 0.95)``; the largest is solved for, the others interpolated.
    scale : float, optional
        The first step's size per unit of ``z`` (default: the parameter's standard error, else 5% of its
        value or 0.05).
    tol : float
        Accept a point whose ``|z|`` is within ``tol`` of ``sqrt(c)``.
    max_points : int
        Most profile points per side.
    fitter : SharedJacobian, optional
        Fits the profile points (default: an lmfit fit each, :func:`profile_chi2`).
    **minimize_kw
        Passed to every profile fit (``lmfit.minimize``, ``leastsq``).

    Returns
    -------
    dict
        ``limits``: ``{level: [lo, hi]}`` in the parameter's own scale (None where the profile stays below
        the level up to the parameter's bound, or the search did not bracket it); ``points``: the profile
        points ``[x, Delta chi^2]`` sorted by ``x``; ``fits``: the profile fits made; ``nuisance``: for every
        point, the fitted parameters (lmfit Parameters), to start further profile fits from.
    """
    par = result.params[name]
    x_hat, chi_min = float(par.value), float(result.chisqr)
    levels = sorted(float(v) for v in levels)
    z_top = math.sqrt(delta_chi2(levels[-1]))
    s = scale if scale is not None else par.stderr
    if s is None or not np.isfinite(s) or s <= 0:
        s = 0.05 * abs(x_hat) if x_hat != 0 else 0.05
    lo_b = par.min if np.isfinite(par.min) else -np.inf
    hi_b = par.max if np.isfinite(par.max) else np.inf
    points = [(x_hat, 0.0, result.params)]
    fits = 0
    ridge = _ridge(result, name)
    for side in (-1.0, 1.0):
        bound = lo_b if side < 0 else hi_b
        mine = [(x_hat, 0.0, result.params)]
        x = x_hat + side * z_top * s
        for _ in range(max_points):
            x = min(max(x, lo_b), hi_b)
            near_x, _, near = min(mine, key=lambda p: abs(p[0] - x))
            start = {n: near[n].value + slope * (x - near_x) for n, slope in ridge.items()}  # along the ridge
            if fitter is not None:
                chi, prm = fitter.fit(name, x, start)
            else:
                chi, prm = profile_chi2(residual, result.params, name, x, start, **minimize_kw)
            fits += 1
            z = side * math.sqrt(max(chi - chi_min, 0.0))
            mine.append((x, z, prm))
            if abs(abs(z) - z_top) <= tol or (x == bound and abs(z) < z_top):
                break
            (x0, z0, _), (x1, z1, _) = sorted(mine, key=lambda p: abs(p[1] - side * z_top))[:2]
            if z1 == z0:
                x = x_hat + 2.0 * (x - x_hat)
                continue
            step = (side * z_top - z1) * (x1 - x0) / (z1 - z0)
            far = 3.0 * abs(x - x_hat)  # no wild jumps: at most three times as far out as the last point
            x = x1 + max(-far, min(far, step))
        points += mine[1:]
    points.sort(key=lambda p: p[0])
    xs = np.array([p[0] for p in points])
    zs = np.array([p[1] for p in points])
    limits = {}
    for level in levels:
        zl = math.sqrt(delta_chi2(level))
        limits[level] = [_crossing(xs[::-1], zs[::-1], -zl, tol), _crossing(xs, zs, zl, tol)]
    return {"limits": limits, "points": [[float(x), float(z * z)] for x, z in zip(xs, zs)], "fits": fits,
            "nuisance": [(float(p[0]), p[2]) for p in points]}


def _ridge(result, name: str) -> dict:
    """How the other varied parameters follow ``name`` along the chi-square's valley, to first order:
    ``d theta_n / d x = C[n, x] / C[x, x]`` from the covariance (zero without one). Profile fits started
    there need one or two iterations instead of climbing down to the valley again."""
    names = [n for n in result.var_names]
    covar = getattr(result, "covar", None)
    others = [n for n in names if n != name]
    if covar is None or name not in names:
        return {n: 0.0 for n in others}
    c = np.asarray(covar, dtype=float)
    k = names.index(name)
    if not c[k, k] > 0:
        return {n: 0.0 for n in others}
    return {n: float(c[names.index(n), k] / c[k, k]) for n in others}


def _crossing(xs, zs, target, tol):
    """The first ``x`` (walking ``xs`` outwards from the best point, ``z = 0``) where ``z`` reaches ``target``;
    beyond the last point (within ``tol`` of it), on the line through the last two."""
    start = int(np.flatnonzero(zs == 0.0)[0]) if np.any(zs == 0.0) else 0
    for i in range(start, len(xs) - 1):
        a, b = zs[i], zs[i + 1]
        if (a - target) * (b - target) <= 0 and a != b:
            return float(xs[i] + (target - a) * (xs[i + 1] - xs[i]) / (b - a))
    if len(xs) - start >= 2 and abs(zs[-1] - target) <= tol and zs[-1] != zs[-2]:
        return float(xs[-1] + (target - zs[-1]) * (xs[-1] - xs[-2]) / (zs[-1] - zs[-2]))
    return None


__all__ = ["delta_chi2", "profile_chi2", "profile_limits", "SharedJacobian"]
