"""Finite volumes of one column: grid, closure, wall, fluxes and their Jacobian, the discrete steady state."""
from __future__ import annotations

import numpy as np

from beadflow.errors import SolverError
from beadflow.model import chebyshev as cheb
from beadflow.model.wall import bending_response

#: Default number of finite-volume cells (faces at the Chebyshev nodes of this order).
N_DEFAULT = 256
RTOL_DEFAULT = 1e-6


class _Column:
    """Finite-volume discretisation of one column: grid, closures, wall and the flux/Jacobian kernels.

    Faces at the Chebyshev nodes, unknowns at the cell centres ``zc``. The flux across the interval
    ``I_f`` between neighbouring centres (or a boundary and the first centre) is the one that is exact
    for a steady state with ``c`` linear on it: integrating ``W' = c chi' - Q (1+chi)^-4`` over ``I_f``,

        F_f = [ cbar_f (chi(right) - chi(left)) - (W(right) - W(left)) ] / int_{I_f} (1 + chi)^-4 dz,

    with the last integral by 6-point Gauss-Legendre. Rigid wall: ``F_f = -Delta W / |I_f|`` (exact at steady state).
    """

    def __init__(self, N, g, wall, closure, chi_rtol=1e-10):
        self.N = N
        self.zf = cheb.nodes(N)
        self.zc = 0.5 * (self.zf[1:] + self.zf[:-1])
        self.h = np.diff(self.zf)
        self.zx = np.concatenate([[0.0], self.zc, [1.0]])
        self.d = np.diff(self.zx)
        self.L, self.S, self.T, self.Phi = float(g.L), float(g.S), float(g.T), float(g.Phi)
        self.closure, self.wall = closure, wall
        self.G = float(closure.G(self.Phi))
        self.coupled = wall.coupled
        self.deformable = wall.deformable
        Phi = self.Phi
        self.W_in = float(closure.W(Phi, Phi))
        self.c_in = float(closure.c(Phi, Phi))
        self.warnings = []
        if not self.deformable:
            return
        gx, gw = np.polynomial.legendre.leggauss(6)
        self.qw = 0.5 * gw[None, :] * self.d[:, None]  # (N+1, 6)
        self.zq = self.zx[:-1, None] + 0.5 * (gx[None, :] + 1.0) * self.d[:, None]
        # chi is linear in (P, L): chi = P chi_P + L chi_L (+ the porosity response for the coupled wall)
        z_all = np.concatenate([self.zx, self.zq.ravel()])
        one = np.ones(1)
        nx = N + 2
        sP = wall.shape(z_all, one, 0 * one, self.S * one, self.T * one, self.G, bending=True, rtol=chi_rtol)
        sL = wall.shape(z_all, 0 * one, one, self.S * one, self.T * one, self.G, bending=True, rtol=chi_rtol)
        self.tau = 0.5 * (gx + 1.0)  # position of the quadrature points in their interval
        self.chiP_x, self.chiP_q = sP.chi[0, :nx], sP.chi[0, nx:].reshape(self.zq.shape)
        self.chiL_x, self.chiL_q = sL.chi[0, :nx], sL.chi[0, nx:].reshape(self.zq.shape)
        self.dchiP_q, self.dchiL_q = sP.dchi[0, nx:].reshape(self.zq.shape), sL.dchi[0, nx:].reshape(self.zq.shape)
        self.warnings = list(sP.warnings or [])
        if self.coupled:
            # chi_c = B h, h = 2G (phi - Phi)/(1 - Phi) at the faces (Chebyshev nodes); phi at the
            # interior faces linear between the centres, varphi and Phi at the ends
            I = np.eye(N + 1)
            chi_b, dchi_b = bending_response(I, np.full(N + 1, self.S), np.full(N + 1, self.T), self.G)
            B, dB = chi_b.T, dchi_b.T  # chi, chi' at the faces = B @ h, dB @ h
            Eq = cheb.interpolation_matrix(N, self.zq.ravel())
            self.Bx = cheb.interpolation_matrix(N, self.zx) @ B  # (N+2, N+1)
            self.Bq = (Eq @ B).reshape(self.zq.shape + (N + 1,))
            self.dBq = (Eq @ dB).reshape(self.zq.shape + (N + 1,))
            Ih = np.zeros((N + 1, N))
            w = (self.zc[1:] - self.zf[1:-1]) / np.diff(self.zc)
            Ih[np.arange(1, N), np.arange(0, N - 1)] = w
            Ih[np.arange(1, N), np.arange(1, N)] = 1.0 - w
            self.Ih = Ih
            self.hscale = 2.0 * self.G / (1.0 - Phi)

    # -- state conversions (the state is e = J - 1: J(Phi) = 1, so small compactions keep full precision)
    def phi_of_e(self, e):
        return self.Phi + (1.0 - self.Phi) * e / (1.0 + e)

    def e_of_phi(self, phi):
        return (phi - self.Phi) / (1.0 - phi)

    def outlet(self, P):
        load = P + self.L
        gap = float(self.closure.outlet_gap(load, self.Phi))
        varphi = self.Phi - gap
        return varphi, -gap, float(self.closure.c(varphi, self.Phi))

    def forcing(self, phi, varphi):
        hf = self.hscale * (self.Ih @ phi - self.Phi)
        hf[0] = self.hscale * (varphi - self.Phi)
        hf[-1] = 0.0
        return hf

    def wall_state(self, P, phi, varphi):
        """``chi`` at ``zx`` (outlet, centres, inlet), ``chi`` and ``chi'`` at the quadrature points."""
        if not self.deformable:
            return np.zeros(self.N + 2), None, None
        chix = P * self.chiP_x + self.L * self.chiL_x
        chiq = P * self.chiP_q + self.L * self.chiL_q
        dchiq = P * self.dchiP_q + self.L * self.dchiL_q
        if self.coupled:
            hf = self.forcing(phi, varphi)
            chix = chix + self.Bx @ hf
            chiq = chiq + self.Bq @ hf
            dchiq = dchiq + self.dBq @ hf
        return chix, chiq, dchiq

    def delta_W(self, phi_a, phi_b, dphi):
        """``W(phi_b) - W(phi_a)`` from the endpoints and their difference ``dphi`` (no cancellation)."""
        cl = self.closure
        if cl.analytic:
            x = dphi / (1.0 - phi_b)
            return cl.kappa(self.Phi) * (dphi * phi_b / (1.0 - phi_b) + _log1p_minus_x(x))
        s = phi_a[..., None] + dphi[..., None] * _GL8_T
        return dphi * np.sum(_GL8_W * cl.a(s, self.Phi), axis=-1)

    def fluxes(self, e, P, *, jac=False):
        """Signed interval fluxes ``F`` (N+1; negative: towards the outlet) and, if asked, ``dF/de``."""
        cl, Phi = self.closure, self.Phi
        delta = (1.0 - Phi) * e / (1.0 + e)  # phi - Phi
        phi = Phi + delta
        varphi, d_out, c_out = self.outlet(P)
        dx = np.concatenate([[d_out], delta, [0.0]])
        px = np.concatenate([[varphi], phi, [Phi]])
        dW = self.delta_W(px[:-1], px[1:], np.diff(dx))
        if not self.deformable:
            F = -dW / self.d
            Ig = self.d
        else:
            chix, chiq, dchiq = self.wall_state(P, phi, varphi)
            gq = (1.0 + chiq) ** -4
            Ig = np.sum(self.qw * gq, axis=1)
            # int c chi' over the interval, phi linear between its ends
            pq = px[:-1, None] + np.diff(px)[:, None] * self.tau[None, :]
            V = np.sum(self.qw * cl.c(pq, Phi) * dchiq, axis=1)
            F = (V - dW) / Ig
        if not jac:
            return F, phi
        dphi = (1.0 - phi) ** 2 / (1.0 - Phi)
        aJ = cl.a(phi, Phi) * dphi  # dW/de at the centres
        lower = aJ / Ig[1:]  # dF_f/de_{f-1}, f = 1..N
        upper = -aJ / Ig[:-1]  # dF_f/de_f, f = 0..N-1
        dense = None
        if self.deformable:
            wdc = self.qw * cl.dc(pq, Phi) * dchiq  # dV/dphi at the quadrature points
            dV_right = np.sum(wdc * self.tau[None, :], axis=1)
            dV_left = np.sum(wdc, axis=1) - dV_right
            lower += dV_left[1:] * dphi / Ig[1:]
            upper += dV_right[:-1] * dphi / Ig[:-1]
            if self.coupled:
                dh = self.hscale * self.Ih * dphi[None, :]  # dh/de (faces x cells)
                wc = self.qw * cl.c(pq, Phi)
                dVc = np.einsum("fq,fqk->fk", wc, self.dBq)  # dV/dh through chi'
                dIg = np.einsum("fq,fqk->fk", -4.0 * self.qw * gq / (1.0 + chiq), self.Bq)  # dIg/dh
                dense = ((dVc / Ig[:, None]) - (F / Ig)[:, None] * dIg) @ dh
        return F, phi, lower, upper, dense


_GL8_X, _GL8_WW = np.polynomial.legendre.leggauss(8)
_GL8_T = 0.5 * (_GL8_X + 1.0)
_GL8_W = 0.5 * _GL8_WW


def _log1p_minus_x(x):
    """``log1p(x) - x`` without cancellation for small ``|x|`` (series below 0.01: 9 terms, to ~1e-19)."""
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < 0.01
    p = np.where(small, x, 0.0)
    acc = np.full_like(p, 1.0 / 10)
    for n in range(9, 1, -1):
        acc = acc * (-p) + 1.0 / n
    return np.where(small, -acc * p * p, np.log1p(np.where(small, 0.0, x)) - x)


def _rhs_factory(col: _Column, seg, J_base, s):
    ta, tb, Pa, Pb = seg
    slope = (Pb - Pa) / (tb - ta) if tb > ta else 0.0
    N = col.N
    inv = 1.0 / (np.pi * col.h * s)

    def P_of(t):
        return Pa + slope * (t - ta)

    def rhs(t, y):
        F, _ = col.fluxes(J_base + s * y[:N], P_of(t))
        out = np.empty(N + 2)
        out[:N] = (F[:-1] - F[1:]) * inv
        out[N] = -F[0]
        out[N + 1] = -F[-1]
        return out

    def jac(t, y):
        import scipy.sparse as sp

        F, phi, lower, upper, dense = col.fluxes(J_base + s * y[:N], P_of(t), jac=True)
        # dF/dJ as an (N+1) x N matrix, then d(rhs)/dy = s * [(dF[:-1] - dF[1:]) / (pi h s); -dF[0]; -dF[-1]]
        if dense is not None:
            dF = dense.copy()
            dF[np.arange(N), np.arange(N)] += upper
            dF[np.arange(1, N + 1), np.arange(N)] += lower
            M = np.zeros((N + 2, N + 2))
            M[:N, :N] = (dF[:-1] - dF[1:]) * (inv * s)[:, None]
            M[N, :N] = -dF[0] * s
            M[N + 1, :N] = -dF[-1] * s
            return M
        # tridiagonal: row i of rhs uses F_i (J_{i-1}, J_i) and F_{i+1} (J_i, J_{i+1})
        diag = (upper - lower) * inv * s  # dF_i/dJ_i - dF_{i+1}/dJ_i
        sub = lower[:-1] * inv[1:] * s  # d rhs_i / d J_{i-1} = dF_i/dJ_{i-1}, i = 1..N-1
        sup = -upper[1:] * inv[:-1] * s  # d rhs_i / d J_{i+1} = -dF_{i+1}/dJ_{i+1}, i = 0..N-2
        rows = np.concatenate([np.arange(N), np.arange(1, N), np.arange(N - 1), [N, N + 1]])
        cols = np.concatenate([np.arange(N), np.arange(N - 1), np.arange(1, N), [0, N - 1]])
        vals = np.concatenate([diag, sub, sup, [-upper[0] * s, -lower[-1] * s]])
        return sp.csc_matrix((vals, (rows, cols)), shape=(N + 2, N + 2))

    return rhs, jac, P_of


def _steady_state(col: _Column, P, e_guess, max_iter=60):
    """Discrete steady state at pressure ``P``: damped Newton on the flux differences from ``e_guess``."""
    import scipy.sparse.linalg as spl

    N = col.N
    e = e_guess.copy()
    emin, emax = col.e_of_phi(1e-12), col.e_of_phi(0.999)
    rhs, jac, _ = _rhs_factory(col, (0.0, 1.0, P, P), np.zeros(N), 1.0)
    pad = lambda x: np.concatenate([x, [0.0, 0.0]])
    resid = lambda x: np.max(np.abs(rhs(0.0, pad(x))[:N] * col.h))
    for it in range(max_iter):
        f = rhs(0.0, pad(e))[:N]
        F_scale = np.max(np.abs(col.fluxes(e, P)[0])) + 1e-300
        r0 = np.max(np.abs(f * col.h))
        if r0 <= 1e-14 * F_scale:
            return e
        M = jac(0.0, pad(e))[:N, :N]
        de = spl.spsolve(M.tocsc(), -f) if hasattr(M, "tocsc") else np.linalg.solve(M, -f)
        lam = 1.0
        for _ in range(30):
            et = np.clip(e + lam * de, emin, emax)
            if resid(et) < r0:
                break
            lam *= 0.5
        else:
            if np.max(np.abs(de)) <= 1e-12 * (np.max(np.abs(e)) + 1e-300):
                return e  # the residual is at rounding level
            break
        e = et
    raise SolverError(f"the initial steady state at P={P:g} did not converge on {N} cells",
                      regime="transient initial state", hint="a lower P0, a stiffer wall, or more cells")


def _initial_profile(col: _Column, P):
    """A starting guess: the rigid closed form ``W`` linear in z (the discrete rigid steady state)."""
    varphi, _, _ = col.outlet(P)
    if varphi == col.Phi:
        return np.zeros(col.N)
    W_out = float(col.closure.W(varphi, col.Phi))
    Wz = W_out + (col.W_in - W_out) * col.zc
    phi = col.closure.W_inverse(Wz, col.Phi)
    return col.e_of_phi(phi)


def _outlet_flux(col: _Column, e0, P):
    """``-F_0``, the outflow, for many states at once: ``e0`` the first cell's values, ``P`` the pressures.

    The first interval's flux needs only the first cell and the outlet (not for the coupled wall, whose
    ``chi`` depends on the whole profile: None then).
    """
    if col.coupled:
        return None
    cl, Phi = col.closure, col.Phi
    e0, P = np.asarray(e0, dtype=float), np.asarray(P, dtype=float)
    d0 = (1.0 - Phi) * e0 / (1.0 + e0)
    gap = np.asarray(cl.outlet_gap(P + col.L, Phi), dtype=float)
    varphi, phi0 = Phi - gap, Phi + d0
    dW = col.delta_W(varphi, phi0, d0 + gap)
    if not col.deformable:
        return dW / col.d[0]
    pq = varphi[:, None] + (phi0 - varphi)[:, None] * col.tau[None, :]
    dchiq = P[:, None] * col.dchiP_q[0] + col.L * col.dchiL_q[0]
    chiq = P[:, None] * col.chiP_q[0] + col.L * col.chiL_q[0]
    V = np.sum(col.qw[0] * cl.c(pq, Phi) * dchiq, axis=1)
    Ig = np.sum(col.qw[0] * (1.0 + chiq) ** -4, axis=1)
    return -(V - dW) / Ig
