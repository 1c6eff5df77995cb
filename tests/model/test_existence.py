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


def test_edge_without_bending_is_where_the_inlet_layer_reaches_one():
    from beadflow.model.steady.kirchhoff import layer_map
    from beadflow.model.laws import make_closure

    S, Phi = np.array([0.01, 1.0, 1e4]), 0.05
    e = existence_limit(S, Phi=Phi, L=0.5, bending="off")
    assert np.all(e.converged) and np.all(e.z_touch == 1.0)
    np.testing.assert_allclose(e.P, (S + 2.0) / 3.0, rtol=1e-15)
    # at a fraction of the edge the inlet layer's jump of chi is frac/3 whatever S: the Kirchhoff solver's
    # own layer map (RK4 on dW/dchi = c(phi)) against the closed form jump of 1/phi
    cl = make_closure()
    Phis = np.array([Phi])
    for frac in (0.5, 0.9):
        jump = np.array([frac * e.P[1] / 3.0])
        W = layer_map(cl.W(Phis, Phis), jump, Phis, cl, rtol=1e-6)
        expected = 1.0 / (1.0 / Phi - 3.0 * (1.0 - Phi) / Phi * jump[0])
        assert cl.W_inverse(W, Phis)[0] == pytest.approx(expected, rel=1e-7)
    assert 1.0 / (1.0 / Phi - 3.0 * (1.0 - Phi) / Phi / 3.0) == pytest.approx(1.0, rel=1e-14)  # at the edge


def test_beyond_the_edge_without_bending_there_is_no_steady_state():
    from beadflow.model.solve import solve

    e = existence_limit(1.0, Phi=0.05, bending="off")
    assert solve(1.01 * e.P, S=1.0, Phi=0.05, bending="off", errors="flag").status == "no-steady-state"


def test_coupled_wall_without_bending_is_refused_with_a_reason():
    from beadflow.errors import OptionError

    with pytest.raises(OptionError, match="ill-posed"):
        existence_limit(1.0, wall="coupled", bending="off")
    with pytest.raises(OptionError):
        existence_limit(1.0, bending="sometimes")


def test_edges_handed_to_another_cache_classify_without_recomputing(monkeypatch):
    import pickle

    from beadflow.model.edge import limit
    from beadflow.model.steady.solver import SteadySolver

    S = np.array([1.0, 100.0])
    first = SteadySolver()
    e = first.existence_limit(S, 1e-4, 0.05, rtol=limit.EDGE_RTOL)
    handed = pickle.loads(pickle.dumps(first.edges))  # as a map hands them to its workers
    assert len(handed) == 2 and all(v[2] is not None for v in handed.export().values())
    solver = SteadySolver(handed)

    def no_edge(*a, **k):
        raise AssertionError("the edge was located again")

    monkeypatch.setattr(limit, "_edge", no_edge)
    solve = solver.solve
    r = solve(1.2 * e.P, S=S, T=1e-4, Phi=0.05, errors="flag")
    assert list(r.status) == ["no-steady-state", "no-steady-state"]
    # below the edge the u form starts from the handed edge's solution
    r = solve(0.999 * e.P[0], S=1.0, T=1e-4, Phi=0.05, rtol=1e-8)
    assert r.status == "ok" and abs(r.Q - shooting_Q_porosity(0.999 * e.P[0], 0.0, 1.0, 1e-4, 0.05)) <= 1e-7 * r.Q


@pytest.mark.parametrize("L", [0.0, 0.5])
def test_near_edge_flags_every_point_beyond_the_edge(L):
    from beadflow.model.steady.route import near_edge

    S = np.array([0.01, 0.2, 1.0, 10.0, 100.0, 1e4, 1e7])
    e = existence_limit(S, 1e-4, 0.05, L=L, rtol=1e-6)
    assert np.all(e.converged)
    assert np.all(near_edge(e.P * (1 - 1e-9), L, S, 1e-4, 0.05))
    assert not np.any(near_edge(0.3 * e.P, L, S, 1e-4, 0.05))


def test_an_edge_found_at_one_level_only_is_not_reported():
    """S = 0.01, Phi = 0.01, L = 1: only the 256-node level finds a root, at P = 0.0837, yet the membrane has
    steady states at P = 0.1 and 0.2 (Kirchhoff, self-checked). Without two levels to compare it is not
    reported as the edge. Where a middle level fails (S = 1e7 at 128 nodes) the levels on either side
    still give the estimate."""
    from beadflow.model.solve import solve

    e = existence_limit(0.01, 1e-4, 0.01, L=1.0, rtol=1e-4)
    assert not e.converged and np.isnan(e.P)
    for P in (0.1, 0.2):
        assert solve(P, L=1.0, S=0.01, T=1e-4, Phi=0.01, errors="flag").status == "ok"
    big = existence_limit(1e7, 1e-4, 0.05, rtol=1e-6)
    assert big.converged and 0 < big.est <= 1e-6
