import mpmath as mp
import numpy as np
import pytest

from beadflow.model.laws import (Closure, KozenyCarman, Mackenzie, PowerLawPermeability, PowerLawStiffness,
                                 _w_inverse_analytic, _w_small, make_closure, parse_elastic, parse_permeability)
from beadflow.errors import OptionError
from beadflow.model.options import Options
from beadflow.model.solve import solve

mp.mp.dps = 40


def w_exact(p):
    p = mp.mpf(p)
    return -p - mp.log(1 - p)


PHIS = np.concatenate([np.logspace(-14, -1e-4, 300), [0.05, 0.15, 0.2, 0.35, 0.4, 0.9, 0.999]])


def test_w_matches_mpmath_to_a_few_ulp():
    exact = np.array([float(w_exact(p)) for p in PHIS])
    assert np.max(np.abs(_w_small(PHIS) / exact - 1)) < 2e-15


def test_w_inverse_round_trip_from_cold_and_warm_starts():
    y = np.array([float(w_exact(p)) for p in PHIS])
    for guess in (None, PHIS * 1.3, PHIS * (1 + 1e-7), np.full_like(PHIS, 0.5)):
        g = None if guess is None else np.clip(guess, 0, 0.9999)
        assert np.max(np.abs(_w_inverse_analytic(y, g) / PHIS - 1)) < 2e-15


def test_w_inverse_of_zero_and_negative_is_zero():
    assert np.all(_w_inverse_analytic(np.array([0.0, -1e-9])) == 0.0)


@pytest.mark.parametrize("load", [1e-12, 1e-9, 1e-5, 0.1, 10.0, 1e4])
@pytest.mark.parametrize("Phi", [0.001, 0.05, 0.4])
def test_rigid_flow_delta_W_is_stable_as_the_load_vanishes(load, Phi):
    cl = Closure()
    Pm, lm = mp.mpf(Phi), mp.mpf(load)
    varphi = Pm / (1 + 9 * lm * (1 - Pm) / 4)
    kappa = 4 * mp.pi * Pm / (9 * (1 - Pm) ** 2)
    exact = kappa * (w_exact(Pm) - w_exact(varphi))
    assert float(cl.delta_W(load, Phi)) == pytest.approx(float(exact), rel=1e-13)


@pytest.mark.parametrize("spread", [1e-12, 1e-6, 1e-3, 3e-2, 0.3, 3.0])
@pytest.mark.parametrize("Phi", [0.001, 0.15, 0.4])
def test_W_difference_of_close_and_far_porosities_matches_mpmath(spread, Phi):
    # the transient's fluxes take W(b) - W(a) from both ends and their difference: neighbouring cells differ
    # by a few 1e-3 (a short series), the first interval after a step by much more (the direct branch)
    rng = np.random.default_rng(11)
    a = np.concatenate([rng.uniform(1e-6, 0.9, 40), 10 ** rng.uniform(-9, -1, 40)])
    d = a * rng.uniform(0.1, 1.0, a.size) * spread * rng.choice([-1.0, 1.0], a.size)
    b = np.clip(a + d, 1e-3 * a, 0.99)
    d = b - a
    with mp.workdps(90):  # the difference of two logs of numbers within 1e-12 of each other
        kappa = 4 * mp.pi * mp.mpf(Phi) / (9 * (1 - mp.mpf(Phi)) ** 2)
        exact = np.array([float(kappa * (mp.log((1 - mp.mpf(x)) / (1 - mp.mpf(x) - mp.mpf(y))) - mp.mpf(y)))
                          for x, y in zip(a, d)])
    got = Closure().W_difference(a, b, d, Phi)
    assert np.max(np.abs(got / exact - 1)) < 4e-15
    assert Closure().W_difference(0.2, 0.2, 0.0, Phi) == 0.0


def test_darcy_limit_of_delta_W():
    cl = Closure()
    P, Phi = 1e-10, 0.05
    assert cl.delta_W(P, Phi) / (np.pi * P * Phi**3 / (1 - Phi) ** 2) == pytest.approx(1.0, abs=1e-8)


class GenericMackenzie(Mackenzie):
    """Same law, but not the class the closed forms recognise: exercises the quadrature path."""


class GenericKC(KozenyCarman):
    pass


def test_generic_closure_path_reproduces_the_closed_forms():
    fast = Closure()
    slow = Closure(GenericMackenzie(), GenericKC())
    assert not slow.analytic
    phi = np.array([1e-4, 0.01, 0.04, 0.05, 0.2])
    Phi = 0.05
    for name in ("W", "a", "c", "dc", "da", "sigma"):
        np.testing.assert_allclose(getattr(slow, name)(phi, Phi), getattr(fast, name)(phi, Phi), rtol=1e-10)
    loads = np.array([1e-6, 0.3, 50.0])
    np.testing.assert_allclose(slow.outlet_porosity(loads, Phi), fast.outlet_porosity(loads, Phi), rtol=1e-12)
    np.testing.assert_allclose(slow.delta_W(loads, Phi), fast.delta_W(loads, Phi), rtol=1e-9)
    y = fast.W(phi, Phi)
    np.testing.assert_allclose(slow.W_inverse(y, Phi), phi, rtol=1e-11)


@pytest.mark.parametrize("closure", [Closure(), Closure(GenericMackenzie(), GenericKC()),
                                     Closure(PowerLawStiffness(1.5), PowerLawPermeability(3.0))])
def test_the_flux_integrand_is_wc_c_minus_wa_a(closure):
    # the transient's interval integrand at its Gauss points: the paper closure's six-operation form (its
    # constants folded into the weights once) against the closure's own c and a
    rng = np.random.default_rng(3)
    phi = rng.uniform(1e-4, 0.95, (4, 50))
    wc, wa = rng.standard_normal((2, 4, 50))
    Phi = 0.15
    got = closure.c_minus_a(phi, Phi, *closure.ca_weights(Phi, wc, wa))
    want = wc * closure.c(phi, Phi) - wa * closure.a(phi, Phi)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14 * np.max(np.abs(want)))


def test_a_few_gauss_points_integrate_the_paper_closures_a():
    # a_analytic: W(b) - W(a) as the transient's Gauss sum of a over the interval, against W_difference (the
    # closed form, to 4e-15 of mpmath above): neighbouring cells, and the outlet interval right after a step
    from beadflow.model.transient.column import GAUSS_POINTS

    cl = Closure()
    assert cl.a_analytic and not Closure(GenericMackenzie(), GenericKC()).a_analytic
    x, w = np.polynomial.legendre.leggauss(GAUSS_POINTS)
    tau, g = 0.5 * (x + 1.0), 0.5 * w
    rng = np.random.default_rng(7)
    Phi = 0.15
    for spread, tol in ((1e-2, 1e-14), (0.1, 2e-9)):  # measured 5.6e-16 and 2.5e-10
        a = rng.uniform(0.01, 0.6, 200)
        d = spread * rng.uniform(-1.0, 1.0, a.size)
        b = a + d
        quad = d * np.sum(g[:, None] * cl.a(a + d * tau[:, None], Phi), axis=0)
        exact = cl.W_difference(a, b, d, Phi)
        assert np.max(np.abs(quad / exact - 1)) < tol


def test_power_law_n1_equals_mackenzie():
    a = Closure(PowerLawStiffness(1.0))
    b = Closure()
    phi = np.linspace(0.01, 0.3, 7)
    np.testing.assert_allclose(a.W(phi, 0.1), b.W(phi, 0.1), rtol=1e-10)


@pytest.mark.parametrize("law", [Closure(), Closure(PowerLawStiffness(1.5), PowerLawPermeability(3.0))])
def test_derivatives_are_consistent(law):
    phi = np.array([0.01, 0.05, 0.12])
    Phi, h = 0.05, 1e-6
    for f, df in (("a", "da"), ("c", "dc"), ("da", "d2a"), ("dc", "d2c")):
        num = (getattr(law, f)(phi + h, Phi) - getattr(law, f)(phi - h, Phi)) / (2 * h)
        np.testing.assert_allclose(getattr(law, df)(phi, Phi), num, rtol=1e-5)
    num_W = (law.W(phi + h, Phi) - law.W(phi - h, Phi)) / (2 * h)
    np.testing.assert_allclose(law.a(phi, Phi), num_W, rtol=1e-6)


def test_outlet_porosity_balances_the_load():
    law = Closure(PowerLawStiffness(2.0))
    Phi = 0.1
    for load in (0.01, 1.0, 100.0):
        vp = law.outlet_porosity(load, Phi)
        assert load + law.sigma(vp, Phi) == pytest.approx(0.0, abs=1e-9 * load)


def test_make_closure_refuses_unknown_names_listing_what_is_allowed():
    with pytest.raises(OptionError, match="allowed: mackenzie, power:n=<n>"):
        make_closure("hooke")


@pytest.mark.parametrize("spec, law, value", [("power:n=1.5", PowerLawStiffness, 1.5), ("power:n=2", PowerLawStiffness, 2.0),
                                              (" Power: n = 0.25 ", PowerLawStiffness, 0.25),
                                              ("mackenzie", Mackenzie, None)])
def test_parse_elastic_reads_the_spelling(spec, law, value):
    got = parse_elastic(spec)
    assert type(got) is law
    if value is not None:
        assert got.n == value
        assert parse_elastic(got.name).n == value  # the canonical spelling reads back


@pytest.mark.parametrize("spec, law, value", [("power:m=3", PowerLawPermeability, 3.0), ("power:m=4.5", PowerLawPermeability, 4.5),
                                              ("kozeny-carman", KozenyCarman, None)])
def test_parse_permeability_reads_the_spelling(spec, law, value):
    got = parse_permeability(spec)
    assert type(got) is law
    if value is not None:
        assert got.m == value and got.name == f"power:m={spec.split('=')[1]}"


@pytest.mark.parametrize("spec", ["hooke", "power:n=0", "power:n=-1", "power:n=nan", "power:n=inf", "power:m=3", "power:n=",
                                  "power"])
def test_bad_elastic_spellings_are_refused_in_one_line_naming_what_is_allowed(spec):
    with pytest.raises(OptionError) as err:
        parse_elastic(spec)
    assert "\n" not in str(err.value) and "mackenzie, power:n=<n>" in str(err.value)


@pytest.mark.parametrize("spec", ["darcy", "power:m=0", "power:n=3", "power:m=x"])
def test_bad_permeability_spellings_are_refused(spec):
    with pytest.raises(OptionError, match="allowed: kozeny-carman, power:m=<m>"):
        parse_permeability(spec)


def test_the_options_table_keeps_the_canonical_spelling():
    opts = Options(elastic_law="power:n=1.50", permeability_law="power:m=3.0")
    assert opts["elastic_law"] == "power:n=1.5" and opts["permeability_law"] == "power:m=3"
    assert opts.effects()["elastic_law"] == "power:n=1.5"
    with pytest.raises(OptionError, match="elastic_law='power:n=-2' is not allowed; allowed: mackenzie"):
        Options(elastic_law="power:n=-2")


def test_solve_records_the_spelling_and_n1_is_exactly_mackenzie():
    P = np.array([0.1, 3.0, 500.0])
    r = solve(P, wall="rigid", elastic_law="power:n=1", permeability_law="kozeny-carman")
    assert r.effects["elastic_law"] == "power:n=1" and r.options["permeability_law"] == "kozeny-carman"
    np.testing.assert_array_equal(r.Q, solve(P, wall="rigid").Q)
    r = solve(P, wall="rigid", elastic_law="power:n=1.5", permeability_law="power:m=3")
    assert r.effects["elastic_law"] == "power:n=1.5" and r.effects["permeability_law"] == "power:m=3"
