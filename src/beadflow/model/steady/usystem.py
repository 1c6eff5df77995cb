"""The edge of existence of steady states, and a formulation that stays well-posed up to it.

For the paper's closure (Mackenzie moduli, Kozeny-Carman permeability) the flux equation
``a(phi) phi' = c(phi) chi' + q (1 + chi)^-4`` (``q = |Q|``) is written for the potential

    u(phi) = phi^2/2 + phi^3/3,     u' = alpha phi^3 (1 + phi) chi' + (q/kappa) (1 - phi^2) (1 + chi)^-4,

with ``alpha = 3 (1 - Phi)/Phi`` and ``kappa = 4 pi Phi / (9 (1 - Phi)^2)`` (``du/dphi = (1 - phi^2) a/kappa``).
Unlike the Kirchhoff potential ``W``, which is infinite at ``phi = 1``, ``u`` and the right-hand side are
smooth through ``phi = 1`` and, like ``W``, smooth where ``phi`` has its outlet square-root layer
(``du/dphi -> 0`` as ``phi -> 0`` with ``u ~ phi^2/2``). The problem ``u = u(varphi) + J[u']``,
``u(1) = u(Phi)`` is solved by Newton on Chebyshev nodes (``J`` the spectral integral): it has a
solution on both sides of the edge, and the physical one is that with ``phi < 1`` everywhere.

At ``phi = 1``, ``u' = 2 alpha chi'``: the porosity can first reach 1 only where ``chi`` has a local
maximum. The *edge* ``P*(S, T, Phi, L)`` is the load at which the largest porosity of the solution
equals 1; beyond it the porosity would exceed 1 (the wall bulges more than the skeleton can follow),
and there is no steady state. It is found by Newton on the augmented system (profile, ``q`` and ``P``
with the extra condition ``max phi = 1``), resolution doubling until ``P*`` agrees to ``rtol``.

The coupled wall (eq. nonDFvk2) adds ``chi_c = B[2G (phi - Phi)/(1 - Phi)]`` (``B`` the clamped bending
operator, a dense matrix on the nodes) to the membrane's ``chi``: the same ``u`` form with a dense block in
the Jacobian. Its branch of steady states can fold (``P`` turns back) before the porosity reaches 1.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from beadflow.model import chebyshev as cheb
from beadflow.model.laws import PaperClosure
from beadflow.model.wall import BendingOperator, MembraneWall

#: The closure the u form is written for (``u = phi^2/2 + phi^3/3`` is its potential's change of variable).
PAPER = PaperClosure()
G_SHEAR = PAPER.G(None)
U_TOUCH = 0.5 + 1.0 / 3.0  # u(1)
N_EDGE = (64, 128, 256)
FINE = 256  # intervals of the grid on which the largest porosity is bracketed
LOCAL = 33  # points on which the bracket is resampled
ROUNDING = 64 * np.finfo(float).eps  # a residual this small (relative to max u) is rounding noise
STALL = 8  # iterations over which Newton's residual must fall by 5 %


def u_of_phi(phi):
    """``phi^2/2 + phi^3/3``."""
    return phi * phi * (0.5 + phi / 3.0)


def phi_of_u(u):
    """Inverse of :func:`u_of_phi` for ``u >= 0`` (a few ulp).

    Three Halley steps from ``r/(1 + r/3)``, ``r = sqrt(2u)`` (``(3u)^(1/3) - 1/2`` for ``u >= 2``), a start
    within 20 % everywhere: the error falls like its cube, to rounding after three steps.
    """
    u = np.maximum(u, 0.0)
    r = np.sqrt(2.0 * u)
    p = np.where(u < 2.0, r / (1.0 + r / 3.0), np.cbrt(3.0 * u) - 0.5)
    for _ in range(3):
        d = p * (1.0 + p)
        f = p * p * (0.5 + p / 3.0) - u
        p = p - f * d / (d * d - 0.5 * f * (1.0 + 2.0 * p) + 1e-300)
    return p


@lru_cache(maxsize=16)
def _fine_matrix(N: int) -> np.ndarray:
    z = np.linspace(0.0, 1.0, FINE + 1)
    M = cheb.interpolation_matrix(N, z)  # (FINE + 1, N + 1)
    M.setflags(write=False)
    return M


class _Membrane:
    """``chi = P chi_P(z) + L chi_L(z)`` of the membrane (linear in the loads) on the nodes of order N."""

    def __init__(self, N, S, T, wall):
        self.N = N
        z = cheb.nodes(N)
        one, zero = np.ones_like(S), np.zeros_like(S)
        sP = wall.shape(z, one, zero, S, T, G_SHEAR, rtol=1e-14)
        sL = wall.shape(z, zero, one, S, T, G_SHEAR, rtol=1e-14)
        self.cP, self.dcP, self.cL, self.dcL = sP.chi, sP.dchi, sL.chi, sL.dchi

    def take(self, rows):
        sub = object.__new__(_Membrane)
        sub.N = self.N
        sub.cP, sub.dcP, sub.cL, sub.dcL = self.cP[rows], self.dcP[rows], self.cL[rows], self.dcL[rows]
        return sub

    @staticmethod
    def ends(P, L, Phi):
        """``u`` at the outlet and the inlet and their derivatives in ``P``: ``u0, du0, u1, du1``.

        Outlet ``u(varphi)`` (Mackenzie: ``varphi = Phi/(1 + 9 load (1-Phi)/4)``), inlet ``u(Phi)``.
        """
        b = 9.0 * (1.0 - Phi) / 4.0
        vphi = Phi / (1.0 + b * (P + L))
        dvphi = -Phi * b / (1.0 + b * (P + L)) ** 2
        return u_of_phi(vphi), vphi * (1.0 + vphi) * dvphi, np.broadcast_to(u_of_phi(Phi), P.shape), np.zeros_like(P)


def _membrane(N, S, T):
    """:class:`_Membrane` of the exact membrane wall; for a few points from a table kept per
    ``(N, S, T)`` (a single point near the edge needs the same shapes for the screen, the edge and its
    own solve; a pure function of its key)."""
    S, T = np.ascontiguousarray(S, dtype=float), np.ascontiguousarray(T, dtype=float)
    if S.size > 64:
        return _Membrane(N, S, T, MembraneWall("exact"))
    return _membrane_table(N, S.tobytes(), T.tobytes())


@lru_cache(maxsize=16)
def _membrane_table(N, S_bytes, T_bytes):
    return _Membrane(N, np.frombuffer(S_bytes), np.frombuffer(T_bytes), MembraneWall("exact"))


def _bending_matrices(N, S, T):
    """``Bc, Bd`` (shape ``(n, N + 1, N + 1)``): ``chi = Bc h``, ``chi' = Bd h`` solve
    ``T S chi'''' + (S + 6G) chi = h`` (clamped) on the nodes of order N, from
    :class:`~beadflow.model.wall.BendingOperator` applied to the unit forcings (it is linear); for a few
    points from a table kept per ``(N, S, T)``."""
    S, T = np.ascontiguousarray(S, dtype=float), np.ascontiguousarray(T, dtype=float)
    if S.size > 64:
        return _bending(N, S, T)
    return _bending_table(N, S.tobytes(), T.tobytes())


@lru_cache(maxsize=8)
def _bending_table(N, S_bytes, T_bytes):
    Bc, Bd = _bending(N, np.frombuffer(S_bytes), np.frombuffer(T_bytes))
    Bc.setflags(write=False)
    Bd.setflags(write=False)
    return Bc, Bd


def _bending(N, S, T):
    n, m = S.size, N + 1
    Bc, Bd = np.empty((n, m, m)), np.empty((n, m, m))
    step = max(1, 8192 // m)  # points per call of the operator (its work arrays: 2 m forcings each)
    eye = np.eye(m)
    for i in range(0, n, step):
        k = min(step, n - i)
        op = BendingOperator(N, np.repeat(S[i:i + k], m), np.repeat(T[i:i + k], m), G_SHEAR)
        c, d = op(np.tile(eye, (k, 1)))
        Bc[i:i + k] = c.reshape(k, m, m).transpose(0, 2, 1)
        Bd[i:i + k] = d.reshape(k, m, m).transpose(0, 2, 1)
    return Bc, Bd


class _Coupled:
    """The coupled wall on the nodes of order N: ``chi = P chi_P + L chi_L + s Bc h(phi)`` with the porosity
    forcing ``h = 2G (phi - Phi)/(1 - Phi)`` (eq. nonDFvk2), ``s`` the coupling strength (1: the full wall,
    0: the membrane). ``top`` is the value of ``max u`` the edge's system asks for (``u(1)``; a fold
    search asks for others)."""

    coupled = True

    def __init__(self, N, S, T, Phi, scale=None):
        mem = _membrane(N, S, T)
        self.N = N
        self.cP, self.dcP, self.cL, self.dcL = mem.cP, mem.dcP, mem.cL, mem.dcL
        self.Bc, self.Bd = _bending_matrices(N, S, T)
        self.kh = 2.0 * G_SHEAR / (1.0 - np.asarray(Phi, dtype=float))
        n = self.kh.size
        self.scale = np.ones(n) if scale is None else np.broadcast_to(np.asarray(scale, dtype=float), (n,)).copy()
        self.top = np.full(n, U_TOUCH)
        self.arc = None  # (row, y): the constraint of a point on the branch (pseudo-arclength)

    ends = staticmethod(_Membrane.ends)

    def take(self, rows):
        sub = object.__new__(_Coupled)
        sub.N = self.N
        for name in ("cP", "dcP", "cL", "dcL", "Bc", "Bd", "kh", "scale", "top"):
            setattr(sub, name, getattr(self, name)[rows])
        sub.arc = None if self.arc is None else (self.arc[0][rows], self.arc[1][rows])
        return sub

    def chi(self, phi, P, L, Phi):
        """``chi, chi'`` and the forcing's weight ``s 2G/(1 - Phi)`` at the nodes."""
        w = self.scale * self.kh
        h = w[:, None] * (phi - Phi[:, None])
        chi = P[:, None] * self.cP + L[:, None] * self.cL + np.einsum("nij,nj->ni", self.Bc, h)
        dchi = P[:, None] * self.dcP + L[:, None] * self.dcL + np.einsum("nij,nj->ni", self.Bd, h)
        return chi, dchi, w


def _rhs_coupled(u, phi, q, P, L, Phi, mem):
    """:func:`_rhs` for the coupled wall, and the dense part ``K`` of ``du'/du`` (through ``chi``, ``chi'``)."""
    al = (3.0 * (1.0 - Phi) / Phi)[:, None]
    kap = PAPER.kappa(Phi)[:, None]
    qc = q[:, None]
    chi, dchi, w = mem.chi(phi, P, L, Phi)
    g = (1.0 + chi) ** -4
    p3 = phi**3 * (1.0 + phi)
    h = (1.0 - phi * phi) * g / kap
    f = al * p3 * dchi + qc * h
    f_u = (al * phi * (3.0 + 4.0 * phi) * dchi - 2.0 * qc / kap * g) / (1.0 + phi)
    f_chi = -4.0 * qc * h / (1.0 + chi)
    f_P = al * p3 * mem.dcP + f_chi * mem.cP
    dh_du = w[:, None] / np.maximum(phi * (1.0 + phi), PHI_FLOOR)  # dh/dphi dphi/du
    K = ((al * p3)[:, :, None] * mem.Bd + f_chi[:, :, None] * mem.Bc) * dh_du[:, None, :]
    return f, f_u, h, f_P, K


def _rhs(u, phi, q, P, L, Phi, mem):
    """``u'`` at the nodes and its derivatives in ``u`` (diagonal), ``q`` and ``P``."""
    al = (3.0 * (1.0 - Phi) / Phi)[:, None]
    kap = PAPER.kappa(Phi)[:, None]
    Pc, Lc, qc = P[:, None], L[:, None], q[:, None]
    chi = Pc * mem.cP + Lc * mem.cL
    dchi = Pc * mem.dcP + Lc * mem.dcL
    g = (1.0 + chi) ** -4
    p3 = phi**3 * (1.0 + phi)
    h = (1.0 - phi * phi) * g / kap
    f = al * p3 * dchi + qc * h
    # d/du = d/dphi / (phi (1 + phi)), in a form finite at phi = 0
    f_u = (al * phi * (3.0 + 4.0 * phi) * dchi - 2.0 * qc / kap * g) / (1.0 + phi)
    f_P = al * p3 * mem.dcP - 4.0 * qc * h / (1.0 + chi) * mem.cP
    return f, f_u, h, f_P


def _largest(u, N):
    """Largest ``u`` of the interpolant: value and row.

    The maximum is bracketed on a grid of ``FINE`` intervals, the bracket resampled on ``LOCAL`` points and a
    parabola put through the best three (spacing ``2 / (FINE (LOCAL - 1))``)."""
    M = _fine_matrix(N)
    uf = u @ M.T
    j = np.argmax(uf, axis=1)
    lo, hi = np.maximum(j - 1, 0) / FINE, np.minimum(j + 1, FINE) / FINE
    zl = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, LOCAL)[None, :]
    ul = np.einsum("nmk,nk->nm", cheb.interpolation_matrix(N, zl.ravel()).reshape(zl.shape + (N + 1,)), u)
    k = np.clip(np.argmax(ul, axis=1), 1, LOCAL - 2)
    r = np.arange(u.shape[0])
    y0, y1, y2 = ul[r, k - 1], ul[r, k], ul[r, k + 1]
    den = y0 - 2.0 * y1 + y2
    t = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
    t = np.clip(t, -1.0, 1.0)
    z = np.clip(zl[r, k] + t * (hi - lo) / (LOCAL - 1), 0.0, 1.0)
    row = cheb.interpolation_matrix(N, z)  # (n, N + 1): rows e(z*)
    return np.einsum("nk,nk->n", row, u), z, row


def _system(u, q, P, L, Phi, mem, J, edge):
    """Residual of ``u - u0 - J u' = 0``, ``u(1) = u1`` [and ``max u = u(1)``], and its Jacobian's parts."""
    phi = phi_of_u(u)
    u0, du0, u1, du1 = mem.ends(P, L, Phi)
    coupled = getattr(mem, "coupled", False)
    if coupled:
        f, f_u, f_q, f_P, K = _rhs_coupled(u, phi, q, P, L, Phi, mem)
    else:
        f, f_u, f_q, f_P = _rhs(u, phi, q, P, L, Phi, mem)
    cols = [u - u0[:, None] - f @ J.T, (u[:, -1] - u1)[:, None]]
    row = None
    if edge and getattr(mem, "arc", None) is not None:  # a point on the branch: t . ((u, q, P) - y) = 0
        row, y = mem.arc
        cols.append(np.einsum("nk,nk->n", row, np.concatenate([u, q[:, None], P[:, None]], axis=1) - y)[:, None])
    elif edge:
        top, _, row = _largest(u, mem.N)
        cols.append(((top - mem.top) if coupled else (top - U_TOUCH))[:, None])
    parts = [f_u, f_q, du0, du1, f_P, row]
    if coupled:
        parts.append(K)
    return np.concatenate(cols, axis=1), parts


def _jacobian(parts, J, N, edge, arc=False):
    """Jacobian of :func:`_system` in ``(u, q[, P])`` from its parts (a coupled wall adds the dense
    ``du'/du`` of the porosity-driven ``chi``)."""
    f_u, f_q, du0, du1, f_P, row = parts[:6]
    m = N + 2 + int(edge)
    diag = np.arange(N + 1)
    A = np.zeros((f_u.shape[0], m, m))
    np.multiply(J[None], -f_u[:, None, :], out=A[:, : N + 1, : N + 1])
    A[:, diag, diag] += 1.0
    if len(parts) > 6:
        A[:, : N + 1, : N + 1] -= np.matmul(J[None], parts[6])
    A[:, : N + 1, N + 1] = -(f_q @ J.T)
    A[:, N + 1, N] = 1.0
    if edge:
        A[:, : N + 1, N + 2] = -du0[:, None] - f_P @ J.T
        A[:, N + 1, N + 2] = -du1
        if arc:  # the whole row
            A[:, N + 2, :] = row
        else:
            A[:, N + 2, : N + 1] = row
    return A


def _newton(x, P, L, Phi, mem, *, edge, tol=1e-11, max_iter=30, max_halvings=6):
    """Newton (damped) on ``u - u0 - J u' = 0``, ``u(1) = u1`` [and ``max u = u(1)`` for the edge].

    ``x = (u_0..u_N, q)`` for a solve at given ``P``; with ``edge`` also ``P`` is unknown (last column)
    and ``P`` is the starting value. A trial step's residual and derivatives are kept when it is
    accepted (each accepted step costs one evaluation). A point whose residual has not fallen by 5 %
    over :data:`STALL` iterations is given up (Newton is stuck; the callers have other starts or decide
    otherwise). Returns ``u, q, P, converged``.
    """
    N = mem.N
    J = cheb.cumint_matrix(N)
    n = x.shape[0]
    u, q, P = x[:, : N + 1].copy(), x[:, N + 1].copy(), np.array(P, dtype=float, copy=True)
    res, parts = _system(u, q, P, L, Phi, mem, J, edge)
    ok = np.zeros(n, dtype=bool)
    alive = np.all(np.isfinite(res), axis=1)
    arc = edge and getattr(mem, "arc", None) is not None
    history = [np.max(np.abs(res), axis=1)]
    for it in range(max_iter):
        if it >= STALL:
            alive &= ok | ~(history[-1] > 0.95 * history[-1 - STALL])
        act = np.flatnonzero(~ok & alive)
        if act.size == 0:
            break
        A = _jacobian([None if p is None else p[act] for p in parts], J, N, edge, arc)
        try:
            dx = np.linalg.solve(A, -res[act][..., None])[..., 0]
        except np.linalg.LinAlgError:
            dx = np.stack([np.linalg.lstsq(a_, -r_, rcond=None)[0] for a_, r_ in zip(A, res[act])])
        r0 = np.max(np.abs(res[act]), axis=1)
        scale = np.max(u[act], axis=1)
        lam = np.ones(act.size)
        pending = np.ones(act.size, dtype=bool)
        for _bt in range(max_halvings + 1):
            rows = np.flatnonzero(pending)
            ia = act[rows]
            ut = u[ia] + lam[rows, None] * dx[rows, : N + 1]
            qt = q[ia] + lam[rows] * dx[rows, N + 1]
            Pt = P[ia] + lam[rows] * dx[rows, N + 2] if edge else P[ia]
            good = np.all(ut >= 0, axis=1) & (qt >= 0) & ((Pt > 0) | (not edge))  # a given P may be 0
            ut = np.maximum(ut, 0.0)
            rt, pt = _system(ut, qt, Pt, L[ia], Phi[ia], mem.take(ia), J, edge)
            rn = np.max(np.abs(rt), axis=1)
            noise = ROUNDING * np.max(ut, axis=1)
            accept = good & np.isfinite(rn) & ((rn <= (1.0 - 1e-4 * lam[rows]) * r0[rows]) | (rn <= noise))
            ib = ia[accept]
            u[ib], q[ib], P[ib], res[ib] = ut[accept], qt[accept], Pt[accept], rt[accept]
            for k, p in enumerate(pt):
                if p is not None:
                    parts[k][ib] = p[accept]
            pending[rows[accept]] = False
            if not pending.any():
                break
            lam[pending] *= 0.5
        size = np.max(np.abs(dx[:, : N + 1]), axis=1) / np.maximum(scale, 1e-300)
        quiet = r0 <= ROUNDING * scale
        small = (size <= tol) | quiet
        if edge:
            small &= (np.abs(dx[:, N + 2]) <= tol * P[act]) | quiet
        ok[act] = small & ~pending
        alive[act[pending]] = False  # a step that cannot decrease the residual: give up on the point
        history.append(np.max(np.abs(res), axis=1))
    return u, q, P, ok


def _start(P, L, Phi, mem):
    """A starting iterate: the rigid-wall flow and ``u`` linear between its end values."""
    z = cheb.nodes(mem.N)
    u0, _, u1, _ = mem.ends(P, L, Phi)
    u0, u1 = np.minimum(u0, U_TOUCH), np.minimum(u1, U_TOUCH)
    kap = PAPER.kappa(Phi)
    q = kap * np.abs(u1 - u0)
    return np.concatenate([u0[:, None] + (u1 - u0)[:, None] * z, q[:, None]], axis=1)


def _initial_edge(mem, L, Phi):
    """Load at which ``max chi = 1/3`` (the edge without the flow term, a lower estimate)."""
    cmax = np.max(mem.cP, axis=1)
    lmax = np.max(mem.cL, axis=1)
    return np.maximum((1.0 / 3.0 - L * lmax) / np.maximum(cmax, 1e-300), 1e-6)


#: Largest step along the coupled wall's branch (scaled arclength: RMS of u/u(1), q and P relative to
#: their values at the start).
ARC_MAX = 0.1
#: Below this porosity (the outlet at large loads) the Jacobian of the porosity forcing is capped: there
#: dphi/du = 1/(phi (1 + phi)) is huge while h(phi) hardly moves, and Newton stalls on it.
PHI_FLOOR = 1e-6
