"""The paper's scheme, kept as the reference: its own convergence behaviour and no silent NaN."""
import numpy as np
import pytest

import beadflow


def fd_errors(P, S, Ms, **kw):
    ref = beadflow.solve(P, S=S, rtol=1e-11, **kw).Q
    return np.array([abs(beadflow.solve(P, S=S, method="newton-fd", resolution=M, **kw).Q / ref - 1) for M in Ms])


def test_second_order_without_a_boundary_layer():
    # the paper's convergence figure (a): S = 10, T = 1e-4, P = 0.1 (no outlet layer yet)
    e = fd_errors(0.1, 10.0, (625, 1250, 2500, 5000))
    order = np.log2(e[:-1] / e[1:])
    assert np.all((order > 1.8) & (order < 2.2))


def test_about_first_order_in_Q_once_the_outlet_layer_forms():
    # figure (b): S = 1e4, P = 100: phi ~ sqrt(varphi^2 + z Phi^2) at the outlet, and Q converges about
    # linearly until the grid resolves z ~ (varphi/Phi)^2 ~ 2e-5; then the order climbs back towards 2
    e = fd_errors(100.0, 1e4, (625, 1250, 2500, 20000, 40000))
    order = np.log2(e[:-1] / e[1:])
    assert np.all((order[:2] > 0.9) & (order[:2] < 1.4))
    assert order[-1] > order[0] + 0.3


def test_paper_tolerance_gives_about_1e_minus_4():
    for P, S in ((890.0, 1e4), (0.1, 0.2), (10.0, 1e7)):
        fd = beadflow.solve(P, S=S, method="newton-fd")
        ref = beadflow.solve(P, S=S, rtol=1e-10)
        assert fd.status == "ok" and fd.nodes >= 1250
        assert abs(fd.Q / ref.Q - 1) < 3e-4


def test_converges_where_a_public_implementation_returned_nan():
    fd = beadflow.solve(1.0, S=1.0, method="newton-fd")
    k = beadflow.solve(1.0, S=1.0)
    assert fd.status == "ok" and np.isfinite(fd.Q)
    assert abs(fd.Q / k.Q - 1) < 1e-3


def test_failure_is_reported_not_nan():
    r = beadflow.solve(np.array([0.1, 30.0]), S=0.01, method="newton-fd", errors="flag")
    assert r.status[0] == "ok" and r.status[1] != "ok"
    assert np.isnan(r.Q[1]) and r.regime[1] == "none"
    with pytest.raises(beadflow.SolverError, match="did not converge"):
        beadflow.solve(30.0, S=0.01, method="newton-fd")


def test_uses_the_strain_of_the_paper():
    # eps_zz = (phi - Phi)/(1 - Phi) - 2 chi for both methods
    r = beadflow.solve(890.0, S=1e4, method="newton-fd")
    eps = (r.profiles["phi"] - r.Phi) / (1 - r.Phi) - 2 * r.profiles["chi"]
    np.testing.assert_allclose(r.profiles["eps_zz"], eps)
    k = beadflow.solve(890.0, S=1e4)
    assert r.max_strain == pytest.approx(k.max_strain, rel=1e-3)
