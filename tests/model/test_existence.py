"""The edge of existence: against shooting over Q (an independent method), and solutions right up to it."""
import numpy as np
import pytest

from beadflow.model.existence import existence_limit, phi_of_u, u_of_phi
from tests.model.reference import shooting_edge, shooting_max_porosity, shooting_Q_porosity

EDGE_S = (0.2, 1.0, 10.0, 100.0, 1e4)


@pytest.mark.parametrize("S", EDGE_S)
def test_edge_agrees_with_shooting_over_Q(S):
    e = existence_limit(S, 1e-4, 0.05)
    assert e.converged and e.est < 1e-8
    ref = shooting_edge(S, 1e-4, 0.05, 0.0, P_lo=e.P * (1 - 2e-6), P_hi=e.P * (1 + 2e-6), rtol=1e-9)
    assert abs(e.P - ref) <= 1e-6 * ref


def test_edge_is_where_the_porosity_reaches_one():
    e = existence_limit(1.0, 1e-4, 0.05)
    below = shooting_max_porosity(0.999 * e.P, 0.0, 1.0, 1e-4, 0.05)
    above = shooting_max_porosity(1.001 * e.P, 0.0, 1.0, 1e-4, 0.05)
    assert below < 1.0 < above
    assert "exceeds 1" in e.certificate()


def test_vectorised_shapes_and_gravity():
    S = np.array([[1.0, 10.0, 100.0]])
    L = np.array([[0.0], [0.5]])
    e = existence_limit(S, 1e-4, 0.05, L=L, rtol=1e-8)
    assert e.P.shape == (2, 3) and np.all(e.converged)
    one = existence_limit(10.0, 1e-4, 0.05, L=0.5, rtol=1e-8)
    assert abs(one.P - e.P[1, 1]) <= 1e-7 * one.P
    # the bed's weight compresses the outlet but bulges the wall too: the edge moves to lower P
    assert np.all(e.P[1] < e.P[0])


def test_rigid_wall_has_no_edge():
    e = existence_limit([1.0, 2.0], wall="rigid")
    assert np.all(np.isinf(e.P))


def test_u_potential_inverse():
    phi = np.array([0.0, 1e-9, 1e-3, 0.3, 0.99, 1.0, 1.7])
    assert np.allclose(phi_of_u(u_of_phi(phi)), phi, rtol=1e-14, atol=1e-300)


@pytest.mark.parametrize("S", [0.2, 1.0, 100.0, 1e4])
@pytest.mark.parametrize("frac", [0.999, 0.9999])
def test_points_just_below_the_edge_solve_to_their_estimate(S, frac):
    from beadflow.model.solve import solve

    P = frac * existence_limit(S, 1e-4, 0.05).P
    ref = shooting_Q_porosity(P, 0.0, S, 1e-4, 0.05)
    for rtol in (1e-8, 1e-10):
        r = solve(P, S=S, T=1e-4, Phi=0.05, rtol=rtol)
        assert r.status == "ok" and r.estimated_rel_error <= rtol
        assert abs(r.Q - ref) <= 10 * r.estimated_rel_error * ref + 1e-13 * ref  # the reference: rtol 1e-13
