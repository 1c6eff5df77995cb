"""Wall models: the radial displacement profile ``chi(z)`` of the skeleton at the sleeve.

All walls share one interface, and a rigid tube is a wall like the others:

* :class:`RigidWall` -- ``chi = 0``; with it the model has a closed form (Hewitt et al.).
* :class:`MembraneWall` -- the paper's simplified model (eq. nonDFvk3),
  ``T S chi'''' + (S + 6G) chi = P + L (1 - z)`` with ``chi = chi' = 0`` at both collars, whose solution
  is ``chi = (P + L(1-z) + chi_b(z)) / (S + 6G)`` (eq. F(z)). The boundary-layer form ``chi_b`` printed in the
  paper neglects ``exp(-Omega)``; here the four layer amplitudes come from the exact 4x4 system, and the
  boundary-layer form is used only where the two agree to far below the tolerance (``chi_form="auto"``).
  With bending off (``T -> 0``) the layers have zero width: ``chi = (P + L(1-z))/(S + 6G)`` inside.
* :class:`CoupledWall` -- the full membrane equation (eq. nonDFvk2), whose forcing has the extra
  ``2G (phi - Phi)/(1 - Phi)``: ``chi`` is solved together with ``phi``.

Note on the printed eq. FbandOmega: the inlet-layer sine amplitude is printed as
``P (1 - L/(Omega P))``; clamping ``chi'(1) = 0`` needs ``P (1 + L/(Omega P))`` (appendix: ``D = C - L/(Omega (S+6G))``).
The two differ only when gravity acts (``L > 0``). This module uses the form that satisfies the boundary conditions.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from beadflow.errors import OptionError
from beadflow.model import chebyshev as cheb

CHI_FORMS = ("auto", "exact", "boundary-layer")


@dataclass
class WallShape:
    """``chi`` and its first two derivatives at the nodes, shape ``(n, nodes)``."""

    chi: np.ndarray
    dchi: np.ndarray
    d2chi: np.ndarray
    treatment: np.ndarray  # per point: "none", "exact", "boundary-layer", "zero-width-layers"
    chi_outlet: np.ndarray | None = None  # jump of chi across a zero-width layer at z = 0
    chi_inlet: np.ndarray | None = None  # jump at z = 1
    warnings: list | None = None


class Wall:
    """Common interface of the wall models."""

    name = "wall"
    deformable = True
    coupled = False
    needs_S = True

    def describe(self) -> dict:
        return {"wall": self.name}

    def shape(self, z, P, L, S, T, G, *, bending: bool = True, rtol: float = 1e-8) -> WallShape:
        raise NotImplementedError


class RigidWall(Wall):
    """An undeformable tube: ``chi = 0``."""

    name = "rigid"
    deformable = False
    needs_S = False

    def shape(self, z, P, L, S, T, G, *, bending=True, rtol=1e-8):
        n = np.shape(P)[0]
        zero = np.zeros((n, np.size(z)))
        return WallShape(zero, zero, zero, np.full(n, "none", dtype=object))


def _layer_basis(z, Om):
    """The four bending-layer functions and their derivatives (shape ``(4, n, nz)``, ``(n,1)`` Omega)."""
    u = 1.0 - z
    with np.errstate(under="ignore", invalid="ignore"):
        e0 = np.exp(-Om * z)
        e1 = np.exp(-Om * u)
        c0, s0 = np.cos(Om * z), np.sin(Om * z)
        c1, s1 = np.cos(Om * u), np.sin(Om * u)
        b = np.stack([e0 * c0, e0 * s0, e1 * c1, e1 * s1])
        db = np.stack([-Om * e0 * (c0 + s0), Om * e0 * (c0 - s0), Om * e1 * (c1 + s1), -Om * e1 * (c1 - s1)])
        d2b = np.stack([2 * Om**2 * e0 * s0, -2 * Om**2 * e0 * c0, 2 * Om**2 * e1 * s1, -2 * Om**2 * e1 * c1])
    return b, db, d2b


def _bc_matrix(Om):
    """Rows: chi(0), chi'(0), chi(1), chi'(1) of the four layer functions; shape ``(n, 4, 4)``."""
    Om = np.asarray(Om, dtype=float).reshape(-1)
    with np.errstate(under="ignore"):
        e = np.exp(-Om)
    c, s = np.cos(Om), np.sin(Om)
    one, zero = np.ones_like(Om), np.zeros_like(Om)
    rows = [
        [one, zero, e * c, e * s],
        [-Om, Om, Om * e * (c + s), -Om * e * (c - s)],
        [e * c, e * s, one, zero],
        [-Om * e * (c + s), Om * e * (c - s), Om, -Om],
    ]
    return np.moveaxis(np.array(rows), -1, 0)


def layer_amplitudes(values0, slope0, values1, slope1, Om):
    """Amplitudes of the four layer functions that cancel the given end values and slopes (exact)."""
    M = _bc_matrix(Om)
    rhs = -np.stack([values0, slope0, values1, slope1], axis=-1)
    return np.linalg.solve(M, rhs[..., None])[..., 0]


class MembraneWall(Wall):
    """The paper's simplified membrane (eq. nonDFvk3, solution eq. F(z)).

    Parameters
    ----------
    chi_form : {"auto", "exact", "boundary-layer"}
        ``"exact"`` solves the 4x4 system for the layer amplitudes; ``"boundary-layer"`` uses the
        paper's matched form (neglects ``exp(-Omega)``, flagged when that exceeds the tolerance);
        ``"auto"`` takes the boundary-layer form only where it is exact to far below ``rtol``.
    """

    name = "membrane"

    def __init__(self, chi_form: str = "auto"):
        if chi_form not in CHI_FORMS:
            raise OptionError("chi_form", chi_form, CHI_FORMS)
        self.chi_form = chi_form

    def describe(self):
        return {"wall": self.name, "chi_form": self.chi_form}

    def amplitudes(self, P, L, S, T, G, rtol=1e-8):
        """Layer amplitudes ``(n, 4)``, Omega, the denominator ``S + 6G`` and the treatment used."""
        A = S + 6.0 * G
        Om = ((S + 6.0 * G) / (4.0 * S * T)) ** 0.25
        a1 = -(P + L) / A
        a3 = -P / A
        bl = np.stack([a1, a1 + L / (Om * A), a3, a3 - L / (Om * A)], axis=-1)
        with np.errstate(under="ignore"):
            neglected = 2.0 * np.exp(-Om)
        if self.chi_form == "boundary-layer":
            use_bl = np.ones(np.shape(P), dtype=bool)
        elif self.chi_form == "exact":
            use_bl = np.zeros(np.shape(P), dtype=bool)
        else:
            use_bl = neglected < 1e-3 * rtol
        amps = bl.copy()
        if not np.all(use_bl):
            idx = ~use_bl
            amps[idx] = layer_amplitudes((P + L)[idx] / A[idx], -L[idx] / A[idx], P[idx] / A[idx], -L[idx] / A[idx], Om[idx])
        treatment = np.where(use_bl, "boundary-layer", "exact").astype(object)
        warnings = []
        if self.chi_form == "boundary-layer":
            bad = neglected > rtol
            if np.any(bad):
                warnings.append(
                    f"boundary-layer chi used where Omega is not large (min Omega={np.min(Om[bad]):.3g}, "
                    f"neglected exp(-Omega) up to {np.max(neglected[bad]):.2g} > rtol); chi_form='exact' avoids it"
                )
        return amps, Om, A, treatment, warnings

    def shape(self, z, P, L, S, T, G, *, bending=True, rtol=1e-8):
        P, L, S, T = (np.asarray(x, dtype=float).reshape(-1) for x in (P, L, S, T))
        A = S + 6.0 * G
        col = lambda x: x[:, None]
        F0 = (col(P) + col(L) * (1.0 - z)) / col(A)
        dF0 = np.broadcast_to(-col(L) / col(A), F0.shape)
        if not bending:
            # T -> 0: the clamping layers shrink to jumps at the collars
            return WallShape(F0, np.array(dF0), np.zeros_like(F0), np.full(P.size, "zero-width-layers", dtype=object),
                             chi_outlet=(P + L) / A, chi_inlet=P / A, warnings=[])
        amps, Om, A, treatment, warnings = self.amplitudes(P, L, S, T, G, rtol)
        b, db, d2b = _layer_basis(z, col(Om))
        chi = F0 + np.einsum("kn,knz->nz", amps.T, b)
        dchi = dF0 + np.einsum("kn,knz->nz", amps.T, db)
        d2chi = np.einsum("kn,knz->nz", amps.T, d2b)
        return WallShape(chi, dchi, d2chi, treatment, warnings=warnings)


class CoupledWall(MembraneWall):
    """The full membrane equation (eq. nonDFvk2), solved together with the porosity.

    ``T S chi'''' + (S + 6G) chi = P + L(1-z) + 2G (phi - Phi)/(1 - Phi)``: ``chi`` is the membrane
    solution plus the response to the porosity forcing, computed on the same Chebyshev nodes by
    :func:`bending_response`.
    """

    name = "coupled"
    coupled = True

    def __init__(self, chi_form: str = "exact"):
        super().__init__(chi_form)


@lru_cache(maxsize=16)
def _antiderivative_matrix(N: int) -> np.ndarray:
    """``b = B c``: Chebyshev coefficients of an antiderivative (``b_0 = 0``), truncated at degree N."""
    B = np.zeros((N + 1, N + 1))
    B[1, 0] = 1.0
    if N >= 2:
        B[1, 2] = -0.5
    for k in range(2, N + 1):
        B[k, k - 1] = 1.0 / (2 * k)
        if k + 1 <= N:
            B[k, k + 1] = -1.0 / (2 * k)
    B.setflags(write=False)
    return B


class BendingOperator:
    """Solve ``T S chi'''' + (S + 6G) chi = h`` (clamped) on the Chebyshev nodes of order N, many times.

    The operator factors as ``prod_k (d/dz - m_k)`` with ``m_k = Omega (+-1 +- i)``; a particular solution
    is ``sum_k u_k / (4 m_k^3)`` with ``u_k' = m_k u_k + h/(T S)`` integrated from the end where it decays,
    i.e. ``(I - m J) u = J h/(T S)`` with ``J`` the spectral integral from z = 0 (the backward modes are
    the forward ones on the reversed forcing, conjugated); four layer functions then fix the clamped ends.
    In Chebyshev coefficients ``J`` is tridiagonal plus one dense row, so the solve is a tridiagonal
    elimination (vectorised over the points, factors computed once) and a rank-one correction:
    O(N) per point and forcing, and as accurate as a dense solve (tested to 1e-12 for |m| up to 1000).
    """

    def __init__(self, N, S, T, G):
        self.N = N
        self.S, self.T = np.asarray(S, float).reshape(-1), np.asarray(T, float).reshape(-1)
        self.Om = ((self.S + 6.0 * G) / (4.0 * self.S * self.T)) ** 0.25
        self.TS = self.T * self.S
        self.m1 = self.Om * (-1.0 + 1.0j)  # decays forward
        self.m3 = self.Om * (1.0 + 1.0j)  # decays backward
        self.r1 = 1.0 / (4.0 * self.m1**3)
        self.r3 = 1.0 / (4.0 * self.m3**3)
        B = _antiderivative_matrix(N)
        self.B = B
        self.beta = B[1:].sum(axis=0)
        k = np.arange(1, N + 1)
        m = self.m1[:, None]
        # rows k = 1..N in the unknowns a_1..a_N: a_k + m/(4k) (a_{k-1} - a_{k+1}) (row 1: a_0 term moved out)
        self.sub = m / (4.0 * k[1:])  # coefficient of a_{k-1}, rows 2..N
        self.sup = -m / (4.0 * k[:-1])  # coefficient of a_{k+1}, rows 1..N-1
        n = self.m1.size
        den = np.ones((n, N), dtype=complex)
        cp = np.zeros((n, max(N - 1, 1)), dtype=complex)
        cp[:, 0] = self.sup[:, 0]
        for i in range(1, N):
            den[:, i] = 1.0 - self.sub[:, i - 1] * cp[:, i - 1]
            if i < N - 1:
                cp[:, i] = self.sup[:, i] / den[:, i]
        self.den, self.cp = den, cp
        e1 = np.zeros((n, N), dtype=complex)
        e1[:, 0] = 0.5 * self.m1
        self.w = self._tridiagonal(e1)
        self.D0 = 1.0 - 0.5 * self.m1 * self.beta[0] + 0.5 * self.m1 * (self.w @ self.beta[1:])
        z = cheb.nodes(N)
        self.b, self.db, _ = _layer_basis(z, self.Om[:, None])
        self.bc = _bc_matrix(self.Om)

    def _tridiagonal(self, rhs):
        """Solve the rows 1..N for right-hand sides ``rhs`` of shape ``(n, ..., N)`` (factors precomputed)."""
        extra = (slice(None),) + (None,) * (rhs.ndim - 2)
        dp = np.empty_like(rhs, dtype=complex)
        dp[..., 0] = rhs[..., 0] / self.den[:, 0][extra]
        for i in range(1, self.N):
            dp[..., i] = (rhs[..., i] - self.sub[:, i - 1][extra] * dp[..., i - 1]) / self.den[:, i][extra]
        x = dp
        for i in range(self.N - 2, -1, -1):
            x[..., i] = dp[..., i] - self.cp[:, i][extra] * x[..., i + 1]
        return x

    def take(self, rows):
        """The operator for a subset of its points (factors reused)."""
        rows = np.atleast_1d(np.asarray(rows))
        sub = object.__new__(BendingOperator)
        sub.__dict__.update(self.__dict__)
        for name in ("S", "T", "Om", "TS", "m1", "m3", "r1", "r3", "sub", "sup", "den", "cp", "w", "D0"):
            setattr(sub, name, getattr(self, name)[rows])
        sub.b, sub.db, sub.bc = self.b[:, rows], self.db[:, rows], self.bc[rows]
        return sub

    def _forward_mode(self, f):
        """``u`` at the nodes with ``(I - m1 J) u = J f``, for ``f`` of shape ``(n, 2, N + 1)``."""
        b = cheb.coefficients(f) @ self.B.T
        s0 = 0.5 * b[..., 1:].sum(axis=-1)
        y = self._tridiagonal(-0.5 * b[..., 1:])
        m = self.m1[:, None]
        a0 = (s0 + 0.5 * m * (y @ self.beta[1:])) / self.D0[:, None]
        a = np.concatenate([a0[..., None], y - a0[..., None] * self.w[:, None, :]], axis=-1)
        return cheb.values(a.real) + 1j * cheb.values(a.imag)

    def __call__(self, h):
        """``chi, chi'`` for the forcing ``h`` of shape ``(n, N + 1)``."""
        h = np.asarray(h, dtype=float)
        f = h / self.TS[:, None]
        sol = self._forward_mode(np.stack([f, f[:, ::-1]], axis=1))
        u1 = sol[:, 0]
        u3 = -np.conj(sol[:, 1, ::-1])  # backward mode: u3(z) = -conj(U(1 - z))
        r1, r3 = self.r1[:, None], self.r3[:, None]
        chi_p = 2.0 * np.real(r1 * u1) + 2.0 * np.real(r3 * u3)
        dchi_p = 2.0 * np.real(r1 * self.m1[:, None] * u1) + 2.0 * np.real(r3 * self.m3[:, None] * u3)
        end = -np.stack([chi_p[:, 0], dchi_p[:, 0], chi_p[:, -1], dchi_p[:, -1]], axis=-1)
        amps = np.linalg.solve(self.bc, end[..., None])[..., 0]
        chi = chi_p + np.einsum("kn,knz->nz", amps.T, self.b)
        dchi = dchi_p + np.einsum("kn,knz->nz", amps.T, self.db)
        return chi, dchi


def bending_response(h, S, T, G):
    """Solve ``T S chi'''' + (S + 6G) chi = h`` with ``chi = chi' = 0`` at z = 0, 1 on Chebyshev nodes.

    ``h`` has shape ``(n, N + 1)`` (values at :func:`beadflow.model.chebyshev.nodes`); see
    :class:`BendingOperator`. Returns ``chi, chi'`` of the same shape.
    """
    h = np.asarray(h, dtype=float)
    return BendingOperator(h.shape[1] - 1, S, T, G)(h)


WALLS = {"rigid": RigidWall, "membrane": MembraneWall, "coupled": CoupledWall}


def make_wall(wall, chi_form: str | None = None) -> Wall:
    """A wall model from its name (``"rigid"``, ``"membrane"``, ``"coupled"``) or an instance."""
    if isinstance(wall, Wall):
        return wall
    if wall not in WALLS:
        raise OptionError("wall", wall, list(WALLS))
    cls = WALLS[wall]
    if cls is RigidWall:
        return cls()
    return cls(chi_form) if chi_form is not None else cls()
