"""Profile-likelihood limits: exact for a linear model, lmfit's conf_interval for a nonlinear one."""
import math

import lmfit
import numpy as np
import pytest

from beadflow.fit.profile import delta_chi2, profile_chi2, profile_limits


def _fit(model, t, y, sigma, **start):
    params = lmfit.Parameters()
    for k, v in start.items():
        params.add(k, value=v)

    def residual(p):
        return (y - model(p, t)) / sigma

    return residual, lmfit.minimize(residual, params, method="leastsq", scale_covar=False)


def _decay(seed: int):
    """A decay on a baseline, ``2 exp(-1.3 t) + 0.4`` with noise 0.03 at 25 times, and its model counting its calls."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 3.0, 25)
    sigma = 0.03
    y = 2.0 * np.exp(-1.3 * t) + 0.4 + rng.normal(0.0, sigma, t.size)
    count = [0]

    def model(p, t):
        count[0] += 1
        return p["A"] * np.exp(-p["k"] * t) + p["c"]

    return t, y, sigma, model, count


def test_a_linear_model_has_the_linear_limits():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 30)
    y = 1.0 + 2.0 * t + rng.normal(0.0, 0.1, t.size)
    residual, res = _fit(lambda p, t: p["a"] + p["b"] * t, t, y, 0.1, a=0.0, b=1.0)
    out = profile_limits(residual, res, "b", (0.6827, 0.95))
    e = res.params["b"].stderr
    for level, (lo, hi) in out["limits"].items():
        half = math.sqrt(delta_chi2(level)) * e  # chi-square quadratic in b: the limits are b +- sqrt(c) stderr
        assert lo == pytest.approx(res.params["b"].value - half, abs=0.02 * e)
        assert hi == pytest.approx(res.params["b"].value + half, abs=0.02 * e)
    assert out["fits"] <= 4  # the linear first guess is the answer on each side


def test_a_nonlinear_model_agrees_with_lmfit_conf_interval():
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 3.0, 12)
    sigma = 0.08
    y = 2.0 * np.exp(-1.3 * t) + rng.normal(0.0, sigma, t.size)
    model = lambda p, t: p["A"] * np.exp(-p["k"] * t)  # noqa: E731
    residual, res = _fit(model, t, y, sigma, A=1.0, k=1.0)
    ours = profile_limits(residual, res, "k", (0.95,), tol=1e-3)["limits"][0.95]

    def prob(best, new):  # Delta chi^2 against chi2(1), errors trusted (as beadflow.fit.intervals)
        from scipy.stats import chi2

        return chi2.cdf(max(new.chisqr - best.chisqr, 0.0), best.nvarys - new.nvarys)

    mini = lmfit.Minimizer(residual, res.params)
    ci = lmfit.conf_interval(mini, res, p_names=["k"], sigmas=[0.95], prob_func=prob)
    lo, hi = ci["k"][0][1], ci["k"][-1][1]
    assert ours[0] == pytest.approx(lo, rel=2e-3) and ours[1] == pytest.approx(hi, rel=2e-3)
    # the profile is skewed: the interval is not symmetric about the best value, unlike the linear one
    best = res.params["k"].value
    assert abs((hi - best) - (best - lo)) > 0.02 * (hi - lo)


def test_a_profile_point_fits_the_other_parameters():
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 1.0, 20)
    y = 1.0 + 2.0 * t + rng.normal(0.0, 0.1, t.size)
    residual, res = _fit(lambda p, t: p["a"] + p["b"] * t, t, y, 0.1, a=0.0, b=1.0)
    chi, p = profile_chi2(residual, res.params, "b", 2.5)
    # the closed form: with b fixed, a = mean(y - b t)
    assert p["a"].value == pytest.approx(np.mean(y - 2.5 * t), rel=1e-6)
    assert chi == pytest.approx(np.sum(((y - p["a"].value - 2.5 * t) / 0.1) ** 2), rel=1e-9)
    assert p["b"].value == 2.5 and res.params["b"].vary  # the best fit's parameters are left alone


def test_shared_jacobian_profile_points_match_lmfit_fits_with_fewer_evaluations():
    """Profile fits on one carried (Broyden-updated) Jacobian reach lmfit's own profile fits' chi-square at
    the same points, with a fraction of the residual evaluations."""
    t, y, sigma, model, count = _decay(7)
    residual, res = _fit(model, t, y, sigma, A=1.0, k=1.0, c=0.0)
    from beadflow.fit.profile import SharedJacobian

    fitter = SharedJacobian(residual, res)
    k_hat, e = res.params["k"].value, res.params["k"].stderr
    ours, theirs = 0, 0
    for x in (k_hat - 2 * e, k_hat + 2 * e, k_hat + 4 * e, k_hat - 0.5 * e):
        count[0] = 0
        chi_l, p_l = profile_chi2(residual, res.params, "k", x)
        theirs += count[0]
        count[0] = 0
        chi_s, p_s = fitter.fit("k", x)
        ours += count[0]
        assert chi_s == pytest.approx(chi_l, abs=5e-3)
        assert chi_s >= res.chisqr and p_s["k"].value == x
        assert p_s["A"].value == pytest.approx(p_l["A"].value, rel=1e-3)
    assert fitter.evaluations == ours + 3  # the first Jacobian: one evaluation per parameter
    assert ours < theirs / 2, (ours, theirs)


def test_profile_limits_on_a_shared_jacobian_equal_the_lmfit_limits():
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 3.0, 12)
    y = 2.0 * np.exp(-1.3 * t) + rng.normal(0.0, 0.08, t.size)
    residual, res = _fit(lambda p, t: p["A"] * np.exp(-p["k"] * t), t, y, 0.08, A=1.0, k=1.0)
    from beadflow.fit.profile import SharedJacobian

    ref = profile_limits(residual, res, "k", (0.6827, 0.95), tol=1e-3)["limits"]
    out = profile_limits(residual, res, "k", (0.6827, 0.95), tol=1e-3, fitter=SharedJacobian(residual, res))["limits"]
    for level in ref:
        assert out[level] == pytest.approx(ref[level], rel=1e-3)


def test_least_squares_on_the_shared_jacobian_matches_lmfits_fit_and_errors():
    """The fit itself on the carried Jacobian: lmfit's leastsq minimum, its (unscaled) covariance and the
    linear error of an expression, with the fitter left ready for the profiles."""
    from beadflow.fit.profile import SharedJacobian

    t, y, sigma, model, count = _decay(11)
    residual, _ = _fit(model, t, y, sigma, A=1.0, k=1.0, c=0.0)
    params = lmfit.Parameters()
    for k, v in dict(A=1.0, k=1.0, c=0.0).items():
        params.add(k, value=v)
    params.add("half_life", expr="log(2)/k")
    ref = lmfit.minimize(residual, params, method="leastsq", scale_covar=False)
    count[0] = 0
    fitter, res = SharedJacobian.least_squares(residual, params, tol=1e-4)
    assert res.success and res.nfev == count[0] == fitter.evaluations
    assert res.chisqr == pytest.approx(ref.chisqr, abs=1e-3) and res.chisqr >= ref.chisqr - 1e-6
    assert res.nfree == t.size - 3 and res.var_names == ["A", "k", "c"]
    for n in ("A", "k", "c", "half_life"):
        assert res.params[n].value == pytest.approx(ref.params[n].value, rel=1e-3)
        assert res.params[n].stderr == pytest.approx(ref.params[n].stderr, rel=0.02)
    assert res.params["A"].correl["k"] == pytest.approx(ref.params["A"].correl["k"], abs=0.01)
    scale = np.sqrt(np.outer(np.diag(ref.covar), np.diag(ref.covar)))
    assert np.all(np.abs(res.covar - ref.covar) <= 0.02 * scale)  # as correlations, to 0.02
    assert params["A"].value == 1.0 and params["A"].stderr is None  # the start is left alone
    chi, p = fitter.fit("k", res.params["k"].value + 2 * res.params["k"].stderr)  # the profiles go on from it
    assert chi - res.chisqr == pytest.approx(4.0, abs=0.5)


def test_least_squares_goes_down_a_narrow_curved_valley():
    """Rosenbrock's valley as least squares, ``(10 (y - x^2), 1 - x)`` from ``(-1.2, 1)``: the minimum (1, 1)
    with chi-square 0, where full Gauss-Newton steps overshoot the valley's floor."""
    from beadflow.fit.profile import SharedJacobian

    params = lmfit.Parameters()
    params.add("x", value=-1.2, min=-5.0, max=5.0)
    params.add("y", value=1.0, min=-5.0, max=5.0)

    def residual(p):
        return np.array([10.0 * (p["y"].value - p["x"].value ** 2), 1.0 - p["x"].value])

    fitter, res = SharedJacobian.least_squares(residual, params, tol=1e-10, max_nfev=300)
    assert res.success, res.message
    assert res.params["x"].value == pytest.approx(1.0, abs=1e-4) and res.params["y"].value == pytest.approx(1.0, abs=2e-4)
    assert res.chisqr < 1e-8 and res.nfev <= 300
