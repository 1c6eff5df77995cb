import mpmath as mp
import numpy as np
import pytest

import beadflow
from beadflow.model import asymptotics as asy

mp.mp.dps = 40


def mp_Q_asym(P, S, Phi):
    P, S, Phi = (mp.mpf(x) for x in (P, S, Phi))
    B = 1 / (1 + 9 * P * (1 - Phi) / 4)
    g = 2 * P / (S + 2)
    r = B**2 / (1 + B)
    return float(Phi**3 * mp.pi * B * (1 + B) * P / (2 * (1 - Phi)) * (
        1 + 3 * g * (2 + r) - Phi / (1 - Phi) * (mp.mpf(2) / 3 * (1 + r) - 1 + (1 - Phi) * B * mp.log(B**2) / (2 * (1 - B)))))


@pytest.mark.parametrize("P", [1e-3, 0.1, 10.0, 1e3])
def test_asymptotic_flow_rate_matches_the_printed_formula(P):
    assert asy.Q_asymptotic(P, 1e4, 0.05) == pytest.approx(mp_Q_asym(P, 1e4, 0.05), rel=1e-13)


def test_asymptotic_flow_rate_is_finite_as_B_tends_to_1():
    P = np.array([0.0, 1e-300, 1e-14, 1e-9])
    q = asy.Q_asymptotic(P, 1e4, 0.05)
    assert np.all(np.isfinite(q))
    # B -> 1: the bracket tends to 1 + Phi and the prefactor to pi P Phi^3/(1 - Phi)
    np.testing.assert_allclose(q[2:] / (np.pi * P[2:] * 0.05**3), 1.05 / 0.95, rtol=1e-7)
    # and so to the Darcy flow up to O(Phi^2)
    assert q[3] / asy.Q_darcy(1e-9, 0, 0.05) == pytest.approx(1.0, abs=2 * 0.05**2)


def test_asymptotic_solution_tracks_the_numerical_one_where_valid():
    # 1 >> gamma >> Phi, Omega >> 1, L = 0
    P, S, T, Phi = 100.0, 1e4, 1e-8, 0.001
    assert asy.asymptotic_valid(P, 0.0, S, T, Phi)
    r = beadflow.solve(P, S=S, T=T, Phi=Phi)
    assert r.asymptotic_valid
    assert r.Q_asymptotic == pytest.approx(r.Q, rel=0.03)
    phi_a = asy.phi_asymptotic(r.z, P, S, T, Phi)
    inner = (r.z > 0.05) & (r.z < 0.95)
    np.testing.assert_allclose(phi_a[inner], r.profiles["phi"][inner], rtol=0.03)


def test_plateau_has_pi_and_the_right_sign():
    Phi = 0.15
    printed = 4 / (9 * Phi) * Phi**2 / (1 - Phi) ** 2 * (np.log(1 - Phi) + Phi)  # the appendix, as printed
    assert asy.Q_plateau(Phi) == pytest.approx(-np.pi * printed, rel=1e-14)


def test_the_validity_window_exists_at_the_papers_porosity():
    S, T, Phi = 1e4, 1e-7, 0.05  # Omega = 40
    P = np.array([100.0, 1000.0, 1400.0, 3000.0])  # gamma = 0.02, 0.2, 0.28, 0.6
    assert not asy.asymptotic_valid(1000.0, 0.0, S, 1e-4, Phi)  # Omega = 7: the layers are not thin
    assert list(asy.asymptotic_valid(P, 0.0, S, T, Phi)) == [False, True, True, False]
    assert not asy.asymptotic_valid(1000.0, 1.0, S, T, Phi)  # gravity is outside its derivation


def test_classify_thresholds():
    Q_D, Q_p = 1.0, 0.5
    labels = asy.classify(np.array([1.0005, 1.01, 0.51, 0.7]), Q_D, Q_p)
    assert list(labels) == ["darcy", "super-darcy", "plateau", "sub-darcy"]
