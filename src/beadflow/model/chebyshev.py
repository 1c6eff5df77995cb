"""Chebyshev (Clenshaw-Curtis) nodes on [0, 1]: cumulative integration and interpolation.

Nodes ``z_j = (1 - cos(pi j / N)) / 2``, ``j = 0..N``, cluster at both ends like ``1/N^2``, where the
membrane's bending layers and the outlet compaction layer sit. The nodes of ``N`` are every other
node of ``2 N``, so a solution on a coarse grid seeds the next one exactly.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np


def _dct1(f: np.ndarray) -> np.ndarray:
    """Unnormalised DCT-I along the last axis (``scipy.fft.dct(type=1)``) as the FFT of the even extension.

    numpy's FFT keeps scipy.fft (about 1 s to import on a loaded machine) off the default solve path.
    """
    ext = np.concatenate([f, f[..., -2:0:-1]], axis=-1)
    return np.fft.rfft(ext, axis=-1).real


@lru_cache(maxsize=32)
def nodes(N: int) -> np.ndarray:
    """The ``N + 1`` nodes on [0, 1], from 0 to 1."""
    z = 0.5 * (1.0 - np.cos(np.pi * np.arange(N + 1) / N))
    z[0], z[-1] = 0.0, 1.0
    z.setflags(write=False)
    return z


def coefficients(f: np.ndarray) -> np.ndarray:
    """Chebyshev coefficients ``c_k`` with ``f(x) = sum_k c_k T_k(x)``, ``x = 1 - 2 z``, along the last axis."""
    N = f.shape[-1] - 1
    c = _dct1(f) / N
    c[..., 0] *= 0.5
    c[..., -1] *= 0.5
    return c


def values(c: np.ndarray) -> np.ndarray:
    """Inverse of :func:`coefficients`: values at the nodes."""
    b = c.copy()
    b[..., 1:-1] *= 0.5
    return _dct1(b)


@lru_cache(maxsize=32)
def cumint_matrix(N: int) -> np.ndarray:
    """Matrix ``J`` with ``(J f)_j = int_0^{z_j} f dz`` for ``f`` given at the nodes (spectral)."""
    eye = np.eye(N + 1)
    J = _cumint_dct(eye, N).T.copy()
    J.setflags(write=False)
    return J


def _cumint_dct(f: np.ndarray, N: int) -> np.ndarray:
    c = coefficients(f)
    cp = np.concatenate([c, np.zeros(c.shape[:-1] + (2,))], axis=-1)
    b = np.zeros_like(c)
    b[..., 1] = cp[..., 0] - 0.5 * cp[..., 2]
    k = np.arange(2, N + 1)
    b[..., 2:] = (cp[..., 1:N] - cp[..., 3 : N + 2]) / (2.0 * k)
    F = values(b)
    F1 = b.sum(axis=-1, keepdims=True)  # value at x = 1 (z = 0)
    return 0.5 * (F1 - F)


_MATRIX_MAX_N = 96


def cumint(f: np.ndarray) -> np.ndarray:
    """``int_0^{z_j} f dz`` at every node, along the last axis (matrix product for small N, DCT above)."""
    N = f.shape[-1] - 1
    if N <= _MATRIX_MAX_N:
        return f @ cumint_matrix(N).T
    return _cumint_dct(f, N)


def integral(f: np.ndarray) -> np.ndarray:
    """``int_0^1 f dz`` (Clenshaw-Curtis), along the last axis."""
    return clenshaw_curtis_weights(f.shape[-1] - 1) @ np.moveaxis(f, -1, 0) if f.ndim > 1 else clenshaw_curtis_weights(f.shape[-1] - 1) @ f


@lru_cache(maxsize=32)
def clenshaw_curtis_weights(N: int) -> np.ndarray:
    w = cumint_matrix(N)[-1].copy()
    w.setflags(write=False)
    return w


@lru_cache(maxsize=64)
def _bary_weights(N: int) -> np.ndarray:
    w = np.ones(N + 1)
    w[1::2] = -1.0
    w[0] *= 0.5
    w[-1] *= 0.5
    return w


@lru_cache(maxsize=16)
def midpoint_matrix(N: int) -> np.ndarray:
    """Matrix taking node values to the midpoints ``(z_j + z_{j+1})/2`` (barycentric interpolation)."""
    z = nodes(N)
    M = np.ascontiguousarray(interpolation_matrix(N, 0.5 * (z[1:] + z[:-1])).T)
    M.setflags(write=False)
    return M


def interpolation_matrix(N: int, z_new) -> np.ndarray:
    """The barycentric interpolation matrix ``K`` (``len(z_new)`` x ``N + 1``): ``f(z_new) = K @ f(nodes)``."""
    z = nodes(N)
    z_new = np.atleast_1d(np.asarray(z_new, dtype=float))
    w = _bary_weights(N)
    diff = z_new[:, None] - z[None, :]
    exact = diff == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        kern = w / diff
    hit = exact.any(axis=1)
    kern[hit] = exact[hit].astype(float)
    kern /= kern.sum(axis=1, keepdims=True)
    return kern


def interpolate(f: np.ndarray, z_new) -> np.ndarray:
    """Barycentric interpolation of node values ``f`` (last axis) to the points ``z_new``."""
    return f @ interpolation_matrix(f.shape[-1] - 1, z_new).T


@lru_cache(maxsize=32)
def _resample_matrix(N: int, N_out: int) -> np.ndarray:
    """The matrix ``K`` with ``interpolate(f, nodes(N_out)) = f @ K`` (node values of ``N`` to those of ``N_out``)."""
    K = np.ascontiguousarray(interpolation_matrix(N, nodes(N_out)).T)
    K.setflags(write=False)
    return K


def resample(f: np.ndarray, N_out: int) -> np.ndarray:
    """Values on the ``N_out`` node set: a subsample when the grids nest, else interpolation."""
    N = f.shape[-1] - 1
    if N == N_out:
        return f
    if N > N_out and N % N_out == 0:
        return f[..., :: N // N_out]
    return f @ _resample_matrix(N, N_out)


class Piecewise:
    """A function as Chebyshev series of order ``N`` on the panels ``[breaks[i], breaks[i+1]]``.

    Parameters
    ----------
    breaks : ndarray
        Increasing panel ends, ``P + 1`` of them.
    values : ndarray
        Shape ``(P, N + 1)``: the function at each panel's :func:`nodes` (``breaks[i] + width_i * z``).

    Evaluation clamps to the first and last panel (callers handle what lies outside ``breaks``).
    """

    def __init__(self, breaks, values):
        self.breaks = np.asarray(breaks, dtype=float)
        self.lo, self.width = self.breaks[:-1], np.diff(self.breaks)
        self.coefT = np.ascontiguousarray(coefficients(np.asarray(values, dtype=float)).T)  # (N + 1, P)

    @staticmethod
    def points(breaks, N: int) -> np.ndarray:
        """The nodes of every panel, shape ``(P, N + 1)``."""
        breaks = np.asarray(breaks, dtype=float)
        return breaks[:-1, None] + np.diff(breaks)[:, None] * nodes(N)

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        i = np.searchsorted(self.breaks, x, side="right") - 1
        i = np.minimum(np.maximum(i, 0), self.lo.size - 1)
        t = 1.0 - 2.0 * (x - self.lo[i]) / self.width[i]
        c = self.coefT[:, i]
        b1 = np.zeros_like(t)
        b2 = np.zeros_like(t)
        tt = 2.0 * t
        for k in range(c.shape[0] - 1, 0, -1):
            b1, b2 = c[k] + tt * b1 - b2, b1
        return c[0] + t * b1 - b2
