import numpy as np
import pytest
from scipy.integrate import solve_bvp

from beadflow.model import chebyshev as cheb
from beadflow.model.newton_fd import fd_bending
from beadflow.model.wall import MembraneWall, RigidWall, bending_response, make_wall
from beadflow.errors import OptionError

G = 1.0 / 3.0
a = lambda x: np.array([float(x)])


def bvp_chi(P, L, S, T, forcing=None):
    """scipy's collocation BVP solver on T S chi'''' + (S + 2) chi = P + L (1 - z) [+ forcing(z)]."""
    TS = T * S
    f = (lambda z: P + L * (1 - z)) if forcing is None else forcing

    def rhs(z, y):
        return np.vstack([y[1], y[2], y[3], (f(z) - (S + 2) * y[0]) / TS])

    def bc(ya, yb):
        return np.array([ya[0], ya[1], yb[0], yb[1]])

    Om = ((S + 2) / (4 * S * T)) ** 0.25
    z = np.unique(np.concatenate([np.linspace(0, 1, 200), np.linspace(0, 8 / Om, 200), 1 - np.linspace(0, 8 / Om, 200)]))
    z = z[(z >= 0) & (z <= 1)]
    sol = solve_bvp(rhs, bc, z, np.zeros((4, z.size)), tol=1e-9, max_nodes=100000)
    assert sol.success
    return sol


@pytest.mark.parametrize("P,L,S,T", [(890, 0, 1e4, 1e-4), (0, 1350, 1e4, 1e-4), (3, 2, 10, 1e-3), (0.1, 0, 0.2, 1e-4)])
def test_membrane_matches_an_independent_bvp_solver(P, L, S, T):
    z = cheb.nodes(128)
    sh = MembraneWall("exact").shape(z, a(P), a(L), a(S), a(T), G)
    sol = bvp_chi(P, L, S, T)
    scale = (P + L) / (S + 2)
    np.testing.assert_allclose(sh.chi[0], sol.sol(z)[0], atol=1e-7 * scale)
    np.testing.assert_allclose(sh.dchi[0], sol.sol(z)[1], atol=1e-6 * scale * ((S + 2) / (4 * S * T)) ** 0.25)


@pytest.mark.parametrize("form", ["exact", "boundary-layer"])
def test_membrane_satisfies_clamped_ends(form):
    P, L, S, T = 5.0, 3.0, 1e3, 1e-9  # Omega ~ 177: both forms are exact to rounding
    sh = MembraneWall(form).shape(np.array([0.0, 1.0]), a(P), a(L), a(S), a(T), G)
    scale = (P + L) / (S + 2)
    assert np.max(np.abs(sh.chi)) < 1e-14 * scale
    assert np.max(np.abs(sh.dchi)) < 1e-12 * scale


def test_printed_inlet_sign_would_violate_clamping_with_gravity():
    # eq. FbandOmega as printed: the inlet sine amplitude is P (1 - L/(Omega P)); it gives chi'(1) = -2L/(S+2)
    P, L, S, T = 0.0, 1350.0, 1e4, 1e-8
    Om = ((S + 2) / (4 * S * T)) ** 0.25
    u = 1e-9
    printed = lambda z: (P + L * (1 - z) - np.exp(-Om * (1 - z)) * (P * np.cos(Om * (1 - z)) + (P - L / Om) * np.sin(Om * (1 - z)))) / (S + 2)
    slope_printed = (printed(1.0) - printed(1.0 - u)) / u
    assert slope_printed == pytest.approx(-2 * L / (S + 2), rel=1e-4)
    sh = MembraneWall("boundary-layer").shape(np.array([1.0]), a(P), a(L), a(S), a(T), G)
    assert abs(sh.dchi[0, 0]) < 1e-12 * L / (S + 2)


def test_boundary_layer_form_error_is_exp_minus_omega_and_auto_switches():
    P, L, S, T = 890.0, 0.0, 1e4, 1e-4  # Omega = 7.07: exp(-Omega) ~ 8.5e-4
    z = cheb.nodes(64)
    ex = MembraneWall("exact").shape(z, a(P), a(L), a(S), a(T), G)
    bl = MembraneWall("boundary-layer").shape(z, a(P), a(L), a(S), a(T), G, rtol=1e-8)
    err = np.max(np.abs(bl.chi - ex.chi)) / (P / (S + 2))
    Om = ((S + 2) / (4 * S * T)) ** 0.25
    assert 0.1 * np.exp(-Om) < err < 10 * np.exp(-Om)
    assert bl.warnings and "Omega" in bl.warnings[0]
    auto = MembraneWall("auto").shape(z, a(P), a(L), a(S), a(T), G, rtol=1e-8)
    assert auto.treatment[0] == "exact"
    big = MembraneWall("auto").shape(z, a(P), a(L), a(S), a(1e-12), G, rtol=1e-8)
    assert big.treatment[0] == "boundary-layer"


def test_zero_width_layers_when_bending_is_off():
    sh = MembraneWall().shape(cheb.nodes(16), a(2.0), a(1.0), a(10.0), a(1e-4), G, bending=False)
    np.testing.assert_allclose(sh.chi[0], (2.0 + 1.0 * (1 - cheb.nodes(16))) / 12.0)
    assert sh.chi_outlet[0] == pytest.approx(3.0 / 12.0) and sh.chi_inlet[0] == pytest.approx(2.0 / 12.0)


def test_rigid_wall_is_a_wall():
    sh = make_wall("rigid").shape(cheb.nodes(8), a(1.0), a(0.0), a(np.inf), a(1e-4), G)
    assert isinstance(make_wall("rigid"), RigidWall) and not np.any(sh.chi)
    with pytest.raises(OptionError, match="allowed: rigid, membrane, coupled"):
        make_wall("elastic")


@pytest.mark.parametrize("S,T", [(1e4, 1e-4), (0.2, 1e-4), (10, 1e-8)])
def test_bending_response_reproduces_the_membrane_for_linear_forcing(S, T):
    N = 128
    z = cheb.nodes(N)
    h = 2.0 + 0.5 * (1 - z)
    chi, dchi = bending_response(h[None, :], a(S), a(T), G)
    ref = MembraneWall("exact").shape(z, a(2.0), a(0.5), a(S), a(T), G)
    np.testing.assert_allclose(chi[0], ref.chi[0], atol=1e-12 * 2.5 / (S + 2))
    np.testing.assert_allclose(dchi[0], ref.dchi[0], atol=1e-10 * 2.5 / (S + 2) * ((S + 2) / (4 * S * T)) ** 0.25)


def test_bending_response_for_a_layered_forcing_matches_the_bvp_solver():
    S, T = 0.2, 1e-4
    forcing = lambda z: 0.05 * (np.sqrt(z + 1e-3) - 1.0)  # the outlet compaction shape
    z = cheb.nodes(256)
    chi, dchi = bending_response(forcing(z)[None, :], a(S), a(T), G)
    sol = bvp_chi(0.0, 0.0, S, T, forcing=forcing)
    np.testing.assert_allclose(chi[0], sol.sol(z)[0], atol=1e-8 * 0.05 / (S + 2))
    # and the finite-difference version used by the reference method converges to it (2nd order)
    errs = []
    for M in (400, 800, 1600):
        zz = np.linspace(0, 1, M)
        c_fd = fd_bending(zz, forcing(zz), S, T, G)[0]
        errs.append(np.max(np.abs(c_fd - sol.sol(zz)[0])))
    assert errs[1] < errs[0] / 3 and errs[2] < errs[1] / 3
