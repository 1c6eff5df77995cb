import numpy as np
import pytest

from beadflow.model import chebyshev as cheb


@pytest.mark.parametrize("N", [8, 32, 64, 128, 256])
def test_cumint_is_exact_for_polynomials_and_spectral_for_smooth(N):
    z = cheb.nodes(N)
    np.testing.assert_allclose(cheb.cumint(3 * z**2 - 1.0), z**3 - z, atol=1e-14)
    f = np.exp(3 * z) * np.cos(5 * z)
    exact = (np.exp(3 * z) * (3 * np.cos(5 * z) + 5 * np.sin(5 * z)) - 3) / 34
    if N >= 32:
        np.testing.assert_allclose(cheb.cumint(f), exact, atol=1e-13)


def test_matrix_and_dct_paths_agree():
    N = 128  # above the matrix threshold: DCT path
    z = cheb.nodes(N)
    f = np.stack([np.sin(7 * z), 1 / (1 + z)])
    np.testing.assert_allclose(cheb.cumint(f), f @ cheb.cumint_matrix(N).T, atol=1e-15)


def test_nodes_nest_and_resample_is_exact():
    z64, z32 = cheb.nodes(64), cheb.nodes(32)
    np.testing.assert_allclose(z64[::2], z32, atol=1e-16)
    f = np.cos(4 * z64)
    np.testing.assert_allclose(cheb.resample(f, 32), np.cos(4 * z32), atol=1e-15)
    np.testing.assert_allclose(cheb.resample(np.cos(4 * z32), 64), f, atol=1e-13)


def test_interpolation_between_nodes():
    N = 48
    f = np.tanh(3 * (cheb.nodes(N) - 0.3))
    zq = np.linspace(0, 1, 101)
    np.testing.assert_allclose(cheb.interpolate(f, zq), np.tanh(3 * (zq - 0.3)), atol=1e-11)


def test_clenshaw_curtis_integral():
    N = 40
    z = cheb.nodes(N)
    assert cheb.integral(np.exp(z)) == pytest.approx(np.e - 1, rel=1e-15)
