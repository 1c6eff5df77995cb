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

from collections import OrderedDict
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from beadflow.model import chebyshev as cheb
from beadflow.model.wall import BendingOperator, MembraneWall

G_SHEAR = 1.0 / 3.0
U_TOUCH = 0.5 + 1.0 / 3.0  # u(1)
N_EDGE = (64, 128, 256)
FINE = 256  # intervals of the grid on which the largest porosity is bracketed
LOCAL = 33  # points on which the bracket is resampled
ROUNDING = 64 * np.finfo(float).eps  # a residual this small (relative to max u) is rounding noise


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


_MEMBRANES: OrderedDict = OrderedDict()


def _membrane(N, S, T):
    """:class:`_Membrane` of the exact membrane wall, kept for the last few small ``(N, S, T)`` (a single
    point near the edge needs the same shapes for the screen, the edge and its own solve)."""
    S, T = np.ascontiguousarray(S, dtype=float), np.ascontiguousarray(T, dtype=float)
    if S.size > 64:
        return _Membrane(N, S, T, MembraneWall("exact"))
    key = (N, S.tobytes(), T.tobytes())
    mem = _MEMBRANES.get(key)
    if mem is None:
        mem = _MEMBRANES[key] = _Membrane(N, S, T, MembraneWall("exact"))
        while len(_MEMBRANES) > 8:
            _MEMBRANES.popitem(last=False)
    return mem


_BENDING: OrderedDict = OrderedDict()


def _bending_matrices(N, S, T):
    """``Bc, Bd`` (shape ``(n, N + 1, N + 1)``): ``chi = Bc h``, ``chi' = Bd h`` solve
    ``T S chi'''' + (S + 6G) chi = h`` (clamped) on the nodes of order N, from
    :class:`~beadflow.model.wall.BendingOperator` applied to the unit forcings (it is linear).
    Kept for the last few small ``(N, S, T)``."""
    S, T = np.ascontiguousarray(S, dtype=float), np.ascontiguousarray(T, dtype=float)
    key = (N, S.tobytes(), T.tobytes())
    got = _BENDING.get(key)
    if got is not None:
        _BENDING.move_to_end(key)
        return got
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
    if n <= 64:
        _BENDING[key] = (Bc, Bd)
        while len(_BENDING) > 6:
            _BENDING.popitem(last=False)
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
    kap = (4.0 * np.pi * Phi / (9.0 * (1.0 - Phi) ** 2))[:, None]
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
    kap = (4.0 * np.pi * Phi / (9.0 * (1.0 - Phi) ** 2))[:, None]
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
    accepted (each accepted step costs one evaluation). Returns ``u, q, P, converged``.
    """
    N = mem.N
    J = cheb.cumint_matrix(N)
    n = x.shape[0]
    u, q, P = x[:, : N + 1].copy(), x[:, N + 1].copy(), np.array(P, dtype=float, copy=True)
    res, parts = _system(u, q, P, L, Phi, mem, J, edge)
    ok = np.zeros(n, dtype=bool)
    alive = np.all(np.isfinite(res), axis=1)
    arc = edge and getattr(mem, "arc", None) is not None
    for _ in range(max_iter):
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
            good = np.all(ut >= 0, axis=1) & (qt >= 0) & (Pt > 0)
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
    return u, q, P, ok


def _start(P, L, Phi, mem):
    """A starting iterate: the rigid-wall flow and ``u`` linear between its end values."""
    z = cheb.nodes(mem.N)
    u0, _, u1, _ = mem.ends(P, L, Phi)
    u0, u1 = np.minimum(u0, U_TOUCH), np.minimum(u1, U_TOUCH)
    kap = 4.0 * np.pi * Phi / (9.0 * (1.0 - Phi) ** 2)
    q = kap * np.abs(u1 - u0)
    return np.concatenate([u0[:, None] + (u1 - u0)[:, None] * z, q[:, None]], axis=1)


def solve_u(P, L, S, T, Phi, *, N=64, x0=None, wall=None, tol=1e-11):
    """Steady solution in the ``u`` form at fixed ``P`` (membrane wall, paper's closure), on nodes of order N.

    Returns ``phi`` at the nodes, ``q`` (flow-rate magnitude), and ``converged``. The solution may have
    ``phi >= 1`` somewhere (the problem is well-posed there): the caller decides existence.
    """
    P, L, S, T, Phi = (np.asarray(a, dtype=float).reshape(-1) for a in np.broadcast_arrays(P, L, S, T, Phi))
    mem = _Membrane(N, S, T, wall or MembraneWall("exact"))
    x = _start(P, L, Phi, mem) if x0 is None else x0
    u, q, _, ok = _newton(x, P, L, Phi, mem, edge=False, tol=tol)
    return phi_of_u(u), q, ok


@dataclass
class ExistenceLimit:
    """The edge of existence of steady states (arrays of the broadcast shape of the inputs).

    Attributes
    ----------
    P : ndarray
        Largest pressure group with a steady state at the given ``L`` (``inf``: every P has one).
    z_touch : ndarray
        Where the porosity reaches 1 at the edge (a local maximum of the wall displacement ``chi``).
    Q : ndarray
        Flow-rate magnitude of the limiting solution.
    bracket : (ndarray, ndarray)
        ``P (1 -+ est)``: below the lower end a solution with ``max phi < 1`` exists; above the upper one
        the only solution of the flux equation has ``max phi > 1`` at ``z_touch``.
    est : ndarray
        Estimated relative error of ``P`` (difference of the last two resolutions).
    nodes : ndarray
        Chebyshev order of the final resolution.
    converged : ndarray
        ``False`` where the edge could not be located (``P`` is NaN there).
    """

    P: np.ndarray
    z_touch: np.ndarray
    Q: np.ndarray
    est: np.ndarray
    nodes: np.ndarray
    converged: np.ndarray
    S: np.ndarray = None
    T: np.ndarray = None
    Phi: np.ndarray = None
    L: np.ndarray = None
    reason: str = "the porosity reaches 1 at z_touch (the wall bulges more than the skeleton can follow)"
    extra: dict = field(default_factory=dict)

    @property
    def bracket(self):
        return self.P * (1.0 - self.est), self.P * (1.0 + self.est)

    def certificate(self, i=None) -> str:
        """One line: the bracket and what fails beyond it, for point ``i`` (flat index) or a scalar result."""
        P = np.ravel(self.P)[0 if i is None else i]
        if not np.isfinite(P):
            return "no edge: a steady state exists for every P (rigid wall)" if np.isinf(P) else "edge not located"
        zt = np.ravel(self.z_touch)[0 if i is None else i]
        e = np.ravel(self.est)[0 if i is None else i]
        if "fold" in self.extra and np.ravel(self.extra["fold"])[0 if i is None else i]:
            pm = np.ravel(self.extra["phi_max"])[0 if i is None else i]
            return (f"steady states exist for P < {P * (1 - e):.10g}; beyond P = {P * (1 + e):.10g} there is none: "
                    f"the branch of steady states turns back (a fold, largest porosity {pm:.4f} near z = {zt:.4f})")
        return (f"steady states exist for P < {P * (1 - e):.10g}; beyond P = {P * (1 + e):.10g} the porosity "
                f"exceeds 1 near z = {zt:.4f}")



def _initial_edge(mem, L, Phi):
    """Load at which ``max chi = 1/3`` (the edge without the flow term, a lower estimate)."""
    cmax = np.max(mem.cP, axis=1)
    lmax = np.max(mem.cL, axis=1)
    return np.maximum((1.0 / 3.0 - L * lmax) / np.maximum(cmax, 1e-300), 1e-6)


def existence_limit(S, T=1e-4, Phi=0.05, L=0.0, wall: str = "membrane", *, bending: str = "on",
                    rtol: float = 1e-10) -> ExistenceLimit:
    """Largest pressure group ``P*`` with a steady state, for the paper's closure.

    Parameters
    ----------
    S, T, Phi, L : float or array_like
        Stiffness ratio, bending parameter, reference porosity and gravity group (broadcast).
    wall : {"membrane", "rigid", "coupled"}
        ``rigid``: every ``P`` has a steady state (``P* = inf``). ``coupled``: the full membrane equation
        (eq. nonDFvk2, ``chi`` forced by ``2G (phi - Phi)/(1 - Phi)`` too); its edge is the first of the
        porosity reaching 1 and a fold of the branch of steady states (``P`` turns back with ``max phi < 1``;
        ``extra["fold"]``, ``extra["phi_max"]``), see :func:`_coupled_edge`.
    bending : {"on", "off"}
        ``off``: the membrane's clamping layers have zero width (``T`` is not used), and the edge has a
        closed form, ``P* = (S + 6G)/3 = (S + 2)/3`` for every ``L`` (see :func:`edge_without_bending`).
        The coupled wall needs ``on`` (without bending its problem is ill-posed: see Raises).
    rtol : float
        Requested relative accuracy of ``P*`` (resolution doubles from N = 64 to 256 until met).

    Returns
    -------
    ExistenceLimit
        ``.P`` has the broadcast shape (a float for scalar input) and ``inf`` where every P has one.

    Raises
    ------
    OptionError
        An unknown wall or ``bending`` value, or ``wall="coupled"`` with ``bending="off"``: with zero-width
        layers the coupled ``chi`` is local in the porosity, and the flux equation's diffusivity
        ``a - 2G c/((1 - Phi)(S + 6G))`` changes sign where ``phi^2 > (S + 6G) Phi/(6G)``.
    """
    from beadflow.errors import OptionError
    from beadflow.model.groups import make_groups

    if bending not in ("on", "off"):
        raise OptionError("bending", bending, ("on", "off"))
    if wall == "coupled" and bending == "off":
        raise OptionError("bending", bending, ("on",), message=(
            "the coupled wall has no edge with bending off: without bending its chi = (P + L(1 - z) + 2G (phi - Phi)"
            "/(1 - Phi))/(S + 6G) is local in the porosity, and the flux equation's diffusivity a - c 2G/((1 - Phi)"
            "(S + 6G)) changes sign where phi^2 > (S + 6G) Phi/(6G) (phi > 0.27 at S = 1, Phi = 0.05): the problem is "
            "ill-posed before any edge (solve refuses the coupled wall with bending off too); bending='on' "
            "regularises it, and wall='membrane' with bending='off' has the closed form (S + 2)/3"))
    if wall not in ("membrane", "rigid", "coupled"):
        raise OptionError("wall", wall, ("membrane", "rigid", "coupled"),
                          message=f"existence_limit covers the membrane, coupled and rigid walls, not wall={wall!r}")
    S, T, Phi, L = (np.asarray(a, dtype=float) for a in (S, T, Phi, L))
    shape = np.broadcast_shapes(S.shape, T.shape, Phi.shape, L.shape)
    S, T, Phi, L = (np.broadcast_to(a, shape).reshape(-1).copy() for a in (S, T, Phi, L))
    deformable = wall != "rigid"
    on = bending == "on"
    if not on:
        T = np.ones_like(S)
    make_groups(np.zeros(S.shape), L, S if deformable else np.inf, T, Phi, need_S=deformable,
                need_T=deformable and on)
    n = S.size
    shaped = lambda a: a.reshape(shape) if shape else a.item() if isinstance(a, np.ndarray) else a
    if wall == "rigid":
        inf = np.full(n, np.inf)
        return ExistenceLimit(shaped(inf), shaped(np.full(n, np.nan)), shaped(inf), shaped(np.zeros(n)),
                              shaped(np.zeros(n, int)), shaped(np.ones(n, bool)), S=S, T=T, Phi=Phi, L=L)
    if not on:
        Pe = edge_without_bending(S)
        return ExistenceLimit(shaped(Pe), shaped(np.ones(n)), shaped(np.full(n, np.inf)), shaped(np.zeros(n)),
                              shaped(np.zeros(n, int)), shaped(np.ones(n, bool)), S=S, T=T, Phi=Phi, L=L,
                              reason="the porosity just inside the inlet's zero-width layer reaches 1 (the flow "
                                     "rate grows without bound as it does)")
    if wall == "coupled":
        states = {} if rtol <= EDGE_RTOL else None
        with np.errstate(all="ignore"):
            Pe, zt, Qe, pm, est, Ns, ok, fold = _coupled_edge(S, T, Phi, L, rtol, states=states)
        if states is not None:
            _remember(S, T, Phi, L, Pe, est, ok, states, wall="coupled")
        return ExistenceLimit(shaped(Pe), shaped(zt), shaped(Qe), shaped(est), shaped(Ns), shaped(ok),
                              S=S, T=T, Phi=Phi, L=L,
                              reason="the porosity reaches 1 at z_touch, or (fold) the branch of steady states "
                                     "turns back with max phi < 1 there",
                              extra={"phi_max": shaped(pm), "fold": shaped(fold & ok)})
    states = {} if rtol <= EDGE_RTOL else None
    with np.errstate(all="ignore"):
        Pe, zt, Qe, est, Ns, ok = _edge(S, T, Phi, L, rtol, states=states)
    if states is not None:  # accurate enough to classify points: the solver reuses them
        _remember(S, T, Phi, L, Pe, est, ok, states)
    return ExistenceLimit(shaped(Pe), shaped(zt), shaped(Qe), shaped(est), shaped(Ns), shaped(ok),
                          S=S, T=T, Phi=Phi, L=L)


#: Ratio of the edge to the no-flow estimate :func:`_initial_edge` (1.33..1.40 at Phi = 0.05 for S in
#: 1e-2..1e7): the flow compacts the bed, so it takes more load to bulge the porosity up to 1.
FLOW_RATIO = 1.36


def _touching(mem, L, Phi):
    """A start on the edge: ``1/phi = 1 + alpha (max chi - chi)`` (no flow, touching 1 at the top of chi)
    at ``FLOW_RATIO`` times the no-flow edge, with the rigid-wall flow rate: ``iterate, P``."""
    P = FLOW_RATIO * _initial_edge(mem, L, Phi)
    chi = P[:, None] * mem.cP + L[:, None] * mem.cL
    al = 3.0 * (1.0 - Phi) / Phi
    phi = 1.0 / (1.0 + al[:, None] * (np.max(chi, axis=1, keepdims=True) - chi))
    x = _start(P, L, Phi, mem)
    x[:, :-1] = u_of_phi(phi)
    return x, P


def edge_without_bending(S):
    """The edge with zero-width clamping layers (bending off): ``P* = (S + 6G)/3``, whatever ``L``.

    Across a layer of vanishing width the flow term integrates to nothing, and ``u' = alpha phi^3 (1 + phi)
    chi'`` is ``(1/phi)' = -alpha chi'``: ``1/phi`` falls by ``alpha = 3 (1 - Phi)/Phi`` times the jump
    of ``chi``. At the inlet ``chi`` falls from ``P/(S + 6G)`` to 0 and ``phi(1) = Phi``, so just inside
    ``1/phi = 1/Phi - alpha P/(S + 6G)``, which is 1 at ``P = (S + 6G)/3``. Inside, ``chi`` is linear and
    not increasing (``chi' = -L/(S + 6G)``), so the porosity cannot reach 1 there first (at ``phi = 1``,
    ``u' = 2 alpha chi'`` needs a local maximum of ``chi``), nor inside the outlet layer (``phi(0+) < Phi``).
    Below ``P*`` a solution exists; as ``P -> P*`` the inlet porosity tends to 1 and the flow rate grows
    without bound (the permeability of Kozeny-Carman diverges).
    """
    return (np.asarray(S, dtype=float) + 6.0 * G_SHEAR) / 3.0


def _below_edge(mem, L, Phi):
    """A solution below the edge to start the edge's Newton from: ``iterate, P``.

    The flow term lowers the porosity, so the load at ``max chi = 1/3`` is below the edge; where the
    solution there still has ``max phi >= 1`` (or Newton fails) the load is lowered.
    """
    P = _initial_edge(mem, L, Phi)
    x = _start(P, L, Phi, mem)
    low = np.zeros(P.size, dtype=bool)
    ok = np.zeros(P.size, dtype=bool)
    for k in range(11):
        r = np.flatnonzero(~low)  # points already below the edge keep their solution (row-independent)
        u, q, _, okr = _newton(x[r], P[r], L[r], Phi[r], mem.take(r), edge=False)
        x[r] = np.concatenate([u, q[:, None]], axis=1)
        ok[r] = okr
        low[r] = okr & (np.max(u, axis=1) < U_TOUCH)
        if np.all(low) or k == 10:
            break
        r = np.flatnonzero(~low)
        P[r] = 0.0 if k == 9 else 0.5 * P[r]
        x[r] = _start(P[r], L[r], Phi[r], mem.take(r))
    # the bed's weight alone bulges the wall too far: no P >= 0 has a steady state
    none = ok & (P == 0.0) & (np.max(x[:, :-1], axis=1) >= U_TOUCH)
    return x, P, none


def _edge(S, T, Phi, L, rtol, ladder=N_EDGE, states=None):
    """Edge loads by resolution doubling; ``states`` (a dict) receives ``i -> (u, q)`` at the final level.

    A point without a coarser state starts from the static profile that touches 1 (:func:`_touching`),
    and where Newton fails from there, from a solution below the edge (:func:`_below_edge`); each further
    level starts from the one before.
    """
    n = S.size
    P_out, z_out, Q_out = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    est, N_out, done = np.full(n, np.inf), np.zeros(n, int), np.zeros(n, bool)
    prev = np.full(n, np.nan)
    active = np.arange(n)
    carried = None  # (rows of `active` with a state from the coarser level, iterate, P)
    tol = min(max(1e-3 * rtol, 1e-11), 1e-7)  # Newton's own accuracy: far below the levels' difference
    for level, N in enumerate(ladder):
        mem = _membrane(N, S[active], T[active])
        La, Phia = L[active], Phi[active]
        x = np.zeros((active.size, N + 2))
        P = np.zeros(active.size)
        fresh = np.ones(active.size, dtype=bool)
        if carried is not None:
            rows, xc, Pc = carried
            x[rows], P[rows], fresh[rows] = xc, Pc, False
        none = np.zeros(active.size, dtype=bool)
        if fresh.any():  # the static profile touching 1, and where Newton fails from it, from below the edge
            f = np.flatnonzero(fresh)
            x[f], P[f] = _touching(mem.take(f), La[f], Phia[f])
        u, q, Pn, okN = _newton(x, P, La, Phia, mem, edge=True, tol=tol)
        f = np.flatnonzero(~okN & fresh)
        if f.size:
            x[f], P[f], none[f] = _below_edge(mem.take(f), La[f], Phia[f])
            u[f], q[f], Pn[f], okN[f] = _newton(x[f], P[f], La[f], Phia[f], mem.take(f), edge=True, tol=tol)
        u[none], q[none], Pn[none], okN[none] = x[none, : N + 1], x[none, N + 1], 0.0, True
        prev[active[none]] = 0.0
        _, zt, _ = _largest(u, N)
        e = np.where(Pn > 0, np.abs(Pn - prev[active]) / np.where(Pn > 0, Pn, 1.0), 0.0)
        fin = okN & ((e <= rtol) | (N == ladder[-1]))
        good = active[okN]
        P_out[good], z_out[good], Q_out[good], N_out[good] = Pn[okN], zt[okN], q[okN], N
        if states is not None:
            for j in np.flatnonzero(okN):
                states[int(active[j])] = (u[j].copy(), float(q[j]))
        est[good] = np.maximum(np.where(np.isfinite(e[okN]), e[okN], np.inf), 1e-15)
        done[active[fin]] = True
        prev[active] = np.where(okN, Pn, prev[active])  # a level that fails leaves the one before to compare with
        keep = ~fin
        if level == len(ladder) - 1 or not keep.any():
            break
        # the next level starts from this one where it converged (the nodes nest)
        Nn = ladder[level + 1]
        kept_ok = okN[keep]
        xs = np.concatenate([cheb.resample(u[keep][kept_ok], Nn), q[keep][kept_ok, None]], axis=1)
        carried = (np.flatnonzero(kept_ok), xs, Pn[keep][kept_ok])
        active = active[keep]
    # an edge is located when its last two levels agree: one found only at the last level has no error
    # estimate (est = inf) and may be a spurious root (S = 0.01, Phi = 0.01, L = 1: P* = 0.0837, yet the
    # membrane solves at P = 0.1..0.2)
    conv = done & np.isfinite(P_out) & np.isfinite(est)
    P_out[~conv] = np.nan
    return P_out, z_out, Q_out, est, N_out, conv


#: Edges already located, by (S, T, Phi, L): loops of single calls along a curve pay for an edge once.
_EDGE_CACHE: OrderedDict = OrderedDict()
EDGE_CACHE_SIZE = 4096
#: Accuracy of the edge used to classify points (and to continue from). Points within its estimated
#: error of the edge are solved, and decided by their own largest porosity.
EDGE_RTOL = 1e-4


def _key(S, T, Phi, L, wall="membrane"):
    """Cache key: ``(S, T, Phi, L)`` for the membrane, ``("coupled", S, T, Phi, L)`` for the coupled wall."""
    k = (float(S), float(T), float(Phi), float(L))
    return k if wall == "membrane" else (wall,) + k


def _remember(S, T, Phi, L, Pe, est, ok, states, wall="membrane"):
    import_edges({k: (float(Pe[j]), float(est[j]), states.get(j)) if ok[j] else (np.nan, np.inf, None)
                  for j, k in enumerate(_key(*v, wall=wall) for v in zip(S, T, Phi, L))})


def _cached_edges(S, T, Phi, L, wall="membrane"):
    """``P*``, its estimated error and ``{row: state}`` for each row, from the cache or computed (batched).
    The membrane's state is ``(u, q)``, the coupled wall's ``(u, q, P)``."""
    keys = [_key(*v, wall=wall) for v in zip(S, T, Phi, L)]
    missing = sorted({k for k in keys if k not in _EDGE_CACHE})
    if missing:
        Sm, Tm, Phim, Lm = (np.array(v) for v in zip(*(k[-4:] for k in missing)))
        states = {}
        with np.errstate(all="ignore"):
            if wall == "coupled":
                Pe, _, _, _, est, _, ok, _ = _coupled_edge(Sm, Tm, Phim, Lm, EDGE_RTOL, states=states)
            else:
                Pe, _, _, est, _, ok = _edge(Sm, Tm, Phim, Lm, EDGE_RTOL, states=states)
        _remember(Sm, Tm, Phim, Lm, Pe, est, ok, states, wall=wall)
    got = [_EDGE_CACHE[k] for k in keys]
    return (np.array([v[0] for v in got]), np.array([v[1] for v in got]),
            {j: v[2] for j, v in enumerate(got) if v[2] is not None})


def known_edge(S, T, Phi, L, wall="membrane"):
    """``P*`` and its estimated error where the edge of ``wall`` ("membrane" or "coupled") is already in the
    cache (NaN elsewhere)."""
    got = [_EDGE_CACHE.get(_key(*v, wall=wall), (np.nan, np.inf, None)) for v in zip(S, T, Phi, L)]
    return np.array([v[0] for v in got]), np.array([v[1] for v in got])


def near_edge(P, L, S, T, Phi, wall="membrane") -> np.ndarray:
    """Points at or above 0.95 of the no-flow estimate of their edge (membrane wall with bending).

    The estimate, the load at which ``max chi = 1/3`` (:func:`_initial_edge`), is below the edge (the
    flow compacts the bed: 0.71..0.75 of ``P*`` at Phi = 0.05), so every point beyond the edge is
    flagged, and so are those just below it where the Kirchhoff iteration fails (from about 0.96 ``P*``
    at S = 1). :func:`solve_hard` decides flagged points directly. Costs the membrane shape on 65 nodes.

    ``wall="coupled"``: at or above :data:`NEAR_COUPLED` of the same estimate (the coupled edge is 0.91..1.40
    times it for S in 1e-2..1e7 at T = 1e-4, Phi = 0.05).
    """
    P, L, S, T, Phi = (np.asarray(a, dtype=float).reshape(-1) for a in np.broadcast_arrays(P, L, S, T, Phi))
    mem = _membrane(64, S, T)
    if wall == "coupled":
        return P >= NEAR_COUPLED * _initial_edge(mem, L, Phi)
    return P >= 0.95 * _initial_edge(mem, L, Phi)


#: Fraction of the membrane's no-flow edge estimate above which :func:`near_edge` flags a coupled point.
NEAR_COUPLED = 0.85


def export_edges(S, T, Phi, L, wall="membrane") -> dict:
    """The cached edges of these points, ``{(S, T, Phi, L): (P*, est, state)}`` (coupled wall: keys
    ``("coupled", S, T, Phi, L)``), for :func:`import_edges`.

    A map computes its edges once (one per column) and hands them to the processes solving its chunks.
    """
    keys = {_key(*v, wall=wall) for v in zip(*np.broadcast_arrays(np.ravel(S), np.ravel(T), np.ravel(Phi),
                                                                    np.ravel(L)))}
    return {k: _EDGE_CACHE[k] for k in keys if k in _EDGE_CACHE}


def import_edges(edges: dict) -> None:
    """Put edges (from :func:`export_edges`, another process's, or just located) into this process's cache,
    the least recently stored dropped beyond :data:`EDGE_CACHE_SIZE`."""
    for k, v in edges.items():
        _EDGE_CACHE[k] = v
        _EDGE_CACHE.move_to_end(k)
    while len(_EDGE_CACHE) > EDGE_CACHE_SIZE:
        _EDGE_CACHE.popitem(last=False)


def _from_edge(states, ids, N):
    return np.stack([np.concatenate([cheb.resample(states[int(i)][0], N), [states[int(i)][1]]]) for i in ids])


def _continue(xs, Ps, P, L, Phi, mem, fracs=(0.5, 0.75, 0.9, 1.0)):
    """Newton continued in the load from the edge's solutions ``xs`` (at ``Ps``) down to ``P``."""
    N = mem.N
    ok = np.zeros(P.size, dtype=bool)
    u, q = xs[:, : N + 1].copy(), xs[:, N + 1].copy()
    for frac in fracs:
        Pt = Ps + frac * (P - Ps)
        ut, qt, _, okt = _newton(xs, Pt, L, Phi, mem, edge=False)
        xs = np.where(okt[:, None], np.concatenate([ut, qt[:, None]], axis=1), xs)
        ok = okt
    u[ok], q[ok] = ut[ok], qt[ok]
    return u, q, ok


def solve_hard(P, L, S, T, Phi, *, rtol=1e-8, n_start=64, n_max=512, wall="membrane"):
    """Points the Kirchhoff iteration could not converge, in the ``u`` form (membrane wall, paper's closure).

    The points handed here sit next to the edge of existence, so the edge comes first (once per
    ``(S, T, Phi, L)``, cached): beyond it there is no steady state; below it Newton starts from the
    edge's own solution (and is continued in the load from it where that fails). Points below the
    no-flow estimate of the edge (:func:`_initial_edge`) try the rigid start first and need the edge
    only if that fails. Resolution doubles from ``n_start`` until two flow rates agree to ``rtol``.
    A converged solution with ``max phi >= 1`` is no steady state either (once two levels agree).

    Returns a dict of arrays: ``Q, N, est, status`` ("ok", "no-steady-state", "not-converged"),
    ``edge`` (``P*`` where it was computed, else NaN), ``phi_max`` and ``profiles`` ``{N: (idx, phi, chi)}``.

    ``wall="coupled"``: the coupled wall (eq. nonDFvk2), see :func:`_solve_hard_coupled`; same dict.
    """
    P, L, S, T, Phi = (np.asarray(a, dtype=float).reshape(-1) for a in np.broadcast_arrays(P, L, S, T, Phi))
    if wall == "coupled":
        return _solve_hard_coupled(P, L, S, T, Phi, rtol, n_start, n_max)
    if wall != "membrane":
        from beadflow.errors import OptionError

        raise OptionError("wall", wall, ("membrane", "coupled"))
    n = P.size
    out_Q, out_N, out_est = np.full(n, np.nan), np.zeros(n, int), np.full(n, np.inf)
    status = np.full(n, "not-converged", dtype=object)
    edge, phi_max = np.full(n, np.nan), np.full(n, np.nan)
    profiles = {}
    edge_state = {}
    asked = np.zeros(n, dtype=bool)  # the edge was looked up (cache or computed)
    edge_level = np.zeros(n, dtype=int)  # nodes of the edge's solution

    def lookup(ids):
        """Edges of the points ``ids``: classify those beyond, keep the state of the others."""
        Pe, est_e, states = _cached_edges(S[ids], T[ids], Phi[ids], L[ids])
        asked[ids] = True
        oke = np.isfinite(Pe)
        edge[ids] = np.where(oke, Pe, np.inf)
        beyond = oke & (P[ids] > Pe * (1.0 + est_e))
        status[ids[beyond]] = "no-steady-state"
        for j in np.flatnonzero(oke & ~beyond):
            edge_state[int(ids[j])] = states[j]
            edge_level[ids[j]] = states[j][0].size - 1

    N = n_start
    mem = _membrane(N, S, T)
    near = P >= _initial_edge(mem, L, Phi)
    known = np.isfinite(known_edge(S, T, Phi, L)[0])
    if np.any(near | known):
        lookup(np.flatnonzero(near | known))
    prev_q = np.full(n, np.nan)
    active = np.flatnonzero(status != "no-steady-state")
    carried, x_carried = np.zeros(active.size, dtype=bool), None  # rows of `active` with a coarser solution
    while active.size and N <= n_max:
        mem = _membrane(N, S[active], T[active])
        Pa, La, Phia = P[active], L[active], Phi[active]
        x = _start(Pa, La, Phia, mem)
        if carried.any():
            x[carried] = x_carried
        has = np.array([int(i) in edge_state for i in active], dtype=bool)
        from_edge = has & ~carried
        if from_edge.any():
            x[from_edge] = _from_edge(edge_state, active[from_edge], N)
        # where the edge needed four times these nodes (two levels disagreed), so would its neighbours:
        # they start at the next level
        coarse = from_edge & (edge_level[active] >= 4 * N)
        u, q = x[:, : N + 1].copy(), x[:, N + 1].copy()
        ok = np.zeros(active.size, dtype=bool)
        d = np.flatnonzero(~coarse)
        if d.size:
            u[d], q[d], _, ok[d] = _newton(x[d], Pa[d], La[d], Phia[d], mem.take(d), edge=False)
        fresh = np.flatnonzero(~ok & ~from_edge & ~asked[active])
        if fresh.size:  # the rigid start failed: now the edge, to classify and to continue from
            lookup(active[fresh])
        retry = np.flatnonzero(~ok & ~coarse & (status[active] != "no-steady-state")
                               & np.array([int(i) in edge_state for i in active], dtype=bool))
        if retry.size:
            ids = active[retry]
            ur, qr, okr = _continue(_from_edge(edge_state, ids, N), edge[ids], Pa[retry], La[retry], Phia[retry],
                                    mem.take(retry))
            u[retry[okr]], q[retry[okr]], ok[retry[okr]] = ur[okr], qr[okr], True
        ok &= status[active] != "no-steady-state"
        good, over, e = _level_outcome(ok, u, q, N, active, prev_q, status, (out_Q, out_N, out_est, phi_max))
        idx = active[good]
        if idx.size:
            chi = P[idx, None] * mem.cP[good] + L[idx, None] * mem.cL[good]
            profiles[N] = (idx, phi_of_u(u[good]), chi)
        fin = good & (e <= rtol)
        status[active[fin]] = "ok"
        prev_q[active] = np.where(good | over, q, np.nan)
        keep = ~fin & (status[active] != "no-steady-state")
        if 2 * N > n_max:
            break
        # converged points start the next level from their solution (the nodes nest), the others afresh
        gk = (good | over)[keep]
        x_carried = np.concatenate([cheb.resample(u[keep][gk], 2 * N), q[keep][gk, None]], axis=1)
        carried = gk
        active = active[keep]
        N *= 2
    edge[~np.isfinite(edge)] = np.nan
    return dict(Q=out_Q, N=out_N, est=out_est, status=status, edge=edge, phi_max=phi_max,
                profiles=_final_profiles(profiles, out_N))


def _final_profiles(profiles, out_N) -> dict:
    """``{N: (points, phi, chi)}`` keeping each point's profile at its final level ``out_N`` only."""
    final = {}
    for Nk, (idx, phi, chi) in profiles.items():
        sel = out_N[idx] == Nk
        if np.any(sel):
            final[Nk] = (idx[sel], phi[sel], chi[sel])
    return final


def _level_outcome(ok, u, q, N, active, prev_q, status, outputs):
    """One level of a u-form ladder for the points ``active`` (Newton converged where ``ok``): the estimate
    ``e`` against the previous level's flow ``prev_q``, ``no-steady-state`` where the largest porosity is
    at least 1 once resolved (two levels agree to 1e-6; else the next level decides), and the points
    below 1 (``good``) written to ``outputs = (Q, N, est, phi_max)``. Returns ``good, over, e``."""
    pmax = phi_of_u(_largest(u, N)[0])
    e = np.abs(q - prev_q[active]) / np.maximum(q, 1e-300)
    e = np.where(np.isfinite(e), np.maximum(e, 1e-14), np.inf)
    over = ok & (pmax >= 1.0)
    status[active[over & (e <= 1e-6)]] = "no-steady-state"
    good = ok & ~over
    idx = active[good]
    out_Q, out_N, out_est, phi_max = outputs
    out_Q[idx], out_N[idx], out_est[idx], phi_max[idx] = q[good], N, e[good], pmax[good]
    return good, over, e


def u_form_cap(n_max: int) -> int:
    """Resolution cap of the u form for a solve capped at ``n_max`` Chebyshev nodes: twice it, within [64, 512].

    Its points are the hard ones next to the edge, where the porosity's peak is steep; a map's cap of
    256 (which bounds the cost of the old march) left some of them unresolved at small S.
    """
    return int(min(max(2 * int(n_max), 64), 512))


# --- the coupled wall ------------------------------------------------------------------------------
#: Largest step along the coupled wall's branch (scaled arclength: RMS of u/u(1), q and P relative to
#: their values at the start).
ARC_MAX = 0.1
#: Below this porosity (the outlet at large loads) the Jacobian of the porosity forcing is capped: there
#: dphi/du = 1/(phi (1 + phi)) is huge while h(phi) hardly moves, and Newton stalls on it.
PHI_FLOOR = 1e-6


def _scales(y, N, P_scale=None):
    """Scales of ``(u, q, P)`` for the arclength: ``u(1) sqrt(N + 1)`` for u, the start's ``q``, and its ``P``
    or ``P_scale`` if larger (with gravity the start can be at a tiny load)."""
    D = np.empty_like(y)
    D[:, : N + 1] = U_TOUCH * np.sqrt(N + 1.0)
    D[:, N + 1], D[:, N + 2] = y[:, N + 1], y[:, N + 2]
    if P_scale is not None:
        D[:, N + 2] = np.maximum(D[:, N + 2], P_scale)
    return D


def _tangent(y, L, Phi, mem, row):
    """Tangent ``dy/ds`` of the branch ``F(u, q, P) = 0`` at ``y`` (the rows of :func:`_system` without its
    last), normalised by ``row . t = 1`` (``row``: the previous tangent over the scales squared)."""
    N = mem.N
    J = cheb.cumint_matrix(N)
    m = mem.take(np.arange(y.shape[0]))
    m.arc = (row, y)
    _, parts = _system(y[:, : N + 1], y[:, N + 1], y[:, N + 2], L, Phi, m, J, True)
    A = _jacobian(parts, J, N, True, arc=True)
    e = np.zeros(y.shape)
    e[:, -1] = 1.0
    return np.linalg.solve(A, e[..., None])[..., 0]


def _unit(t, D):
    """The tangent in scaled units, of unit length."""
    w = t / D
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def _correct(y, tw, D, sig, L, Phi, mem, tol):
    """The point of the branch on the plane through ``y + sig tw D`` normal to ``tw`` (in scaled units)."""
    N = mem.N
    yp = y + sig[:, None] * tw * D
    m = mem.take(np.arange(y.shape[0]))
    m.arc = (tw / D, yp)
    u, q, P, ok = _newton(yp[:, : N + 2], yp[:, N + 2], L, Phi, m, edge=True, tol=tol)
    return np.concatenate([u, q[:, None], P[:, None]], axis=1), ok


def _dP(y, tw, D, L, Phi, mem):
    """``dP/ds`` (scaled) of the branch at ``y`` and its unit tangent there, oriented along ``tw``."""
    t = _tangent(y, L, Phi, mem, tw / D)
    w = _unit(t, D)
    return w[:, -1], w


def _trace(y, L, Phi, mem, tol, max_steps=200, stop=None, P_scale=None):
    """Follow the coupled wall's branch from the solution ``y = (u, q, P)`` towards larger ``P`` (pseudo-
    arclength: predictor along the tangent, Newton on the plane normal to it) until the largest porosity
    reaches 1 (kind 1) or ``P`` turns back (kind 2, a fold), or (kind 3) passes ``stop``. Returns ``kind`` (0: neither found), the last
    point before the event, its unit tangent, the scales, the step across the event and the point after."""
    n, N = y.shape[0], mem.N
    y = y.copy()
    D = _scales(y, N, P_scale)
    e = np.zeros_like(y)
    e[:, -1] = 1.0
    tw = _unit(_tangent(y, L, Phi, mem, e / D), D)
    ds = np.full(n, 0.25 * ARC_MAX)
    kind = np.zeros(n, dtype=int)
    alive = np.ones(n, dtype=bool)
    after = y.copy()
    g_after = np.zeros(n)
    pm_last = phi_of_u(_largest(y[:, : N + 1], N)[0])
    for _ in range(max_steps):
        act = np.flatnonzero((kind == 0) & alive)
        if act.size == 0:
            break
        yn, ok = _correct(y[act], tw[act], D[act], ds[act], L[act], Phi[act], mem.take(act), tol)
        bad = act[~ok]
        ds[bad] *= 0.5
        alive[bad[ds[bad] < 1e-7]] = False
        g = act[ok]
        if g.size == 0:
            continue
        yg = yn[ok]
        pmax = phi_of_u(_largest(yg[:, : N + 1], N)[0])
        dPg, twg = _dP(yg, tw[g], D[g], L[g], Phi[g], mem.take(g))
        touch = pmax >= 1.0
        fold = ~touch & (dPg < 0)
        # a step across phi = 1 from far below it is taken again, shorter (the edge's Newton starts there)
        far = touch & (pm_last[g] < 0.95) & (ds[g] > 1e-4)
        ds[g[far]] *= 0.25
        touch &= ~far
        kind[g[touch]], kind[g[fold]] = 1, 2
        if stop is not None:  # past the load asked for (kind 3)
            past = ~touch & ~fold & (yg[:, -1] >= stop[g])
            kind[g[past]] = 3
            fold |= past
        after[g], g_after[g] = yg, dPg
        adv = ~touch & ~fold & ~far
        y[g[adv]], tw[g[adv]], pm_last[g[adv]] = yg[adv], twg[adv], pmax[adv]
        ds[g[adv]] = np.minimum(1.5 * ds[g[adv]], ARC_MAX)
    return kind, y, tw, D, ds, after, g_after


def _fold(y, tw, D, lo, hi, glo, ghi, L, Phi, mem, tol, xtol=1e-9, iters=40):
    """The fold between ``y + lo tw D`` and ``y + hi tw D`` on the branch (``dP/ds`` has the signs of ``glo > 0
    > ghi`` there): regula falsi (Illinois) on ``dP/ds``. Returns the fold's point and whether it converged."""
    n = y.shape[0]
    lo, hi, glo, ghi = (np.array(a, dtype=float, copy=True) for a in (lo, hi, glo, ghi))
    best = np.full(y.shape, np.nan)
    done = np.zeros(n, dtype=bool)
    side = np.zeros(n, dtype=int)
    for _ in range(iters):
        act = np.flatnonzero(~done)
        if act.size == 0:
            break
        den = ghi[act] - glo[act]
        sig = np.where(den != 0, hi[act] - ghi[act] * (hi[act] - lo[act]) / np.where(den != 0, den, 1.0),
                       0.5 * (lo[act] + hi[act]))
        sig = np.clip(sig, np.minimum(lo[act], hi[act]), np.maximum(lo[act], hi[act]))
        yc, ok = _correct(y[act], tw[act], D[act], sig, L[act], Phi[act], mem.take(act), tol)
        gc = np.full(act.size, -1.0)
        if ok.any():
            gc[ok] = _dP(yc[ok], tw[act[ok]], D[act[ok]], L[act[ok]], Phi[act[ok]], mem.take(act[ok]))[0]
        best[act[ok]] = yc[ok]
        pos = ok & (gc > 0)
        a = act[pos]
        lo[a], glo[a] = sig[pos], gc[pos]
        ghi[a[side[a] == 1]] *= 0.5  # Illinois: the end kept twice has its value halved
        side[a] = 1
        b = act[~pos]
        hi[b], ghi[b] = sig[~pos], np.where(ok[~pos], gc[~pos], ghi[b])
        glo[b[side[b] == -1]] *= 0.5
        side[b] = -1
        done[act] = (np.abs(hi[act] - lo[act]) <= xtol) | (ok & (np.abs(gc) <= 1e-12))
    return best, done & np.all(np.isfinite(best), axis=1)


def _coupled_start(S, T, Phi, L, N, tol):
    """A coupled solution well below the edge, ``y = (u, q, P)``: at half the membrane's no-flow estimate,
    from the membrane's solution there (the coupling strength raised in two steps where one fails)."""
    mem = _membrane(N, S, T)
    P = 0.5 * _initial_edge(mem, L, Phi)
    u, q, _, ok = _newton(_start(P, L, Phi, mem), P, L, Phi, mem, edge=False, tol=tol)
    x = np.concatenate([u, q[:, None]], axis=1)
    got = np.zeros(S.size, dtype=bool)
    r = np.flatnonzero(ok)
    for scales in ((1.0,), (0.5, 1.0)):
        xr = x[r]
        for s in scales:
            uc, qc, _, okc = _newton(xr, P[r], L[r], Phi[r], _Coupled(N, S[r], T[r], Phi[r], scale=s), edge=False,
                                     tol=tol)
            xr = np.where(okc[:, None], np.concatenate([uc, qc[:, None]], axis=1), xr)
        x[r[okc]], got[r[okc]] = xr[okc], True
        r = r[~okc]
        if r.size == 0:
            break
    return np.concatenate([x, P[:, None]], axis=1), got


def _touch(y, L, Phi, mem, tol):
    """Newton on the coupled edge's system ``max u = u(1)`` from ``y``: ``y`` at the touch, converged."""
    N = mem.N
    u, q, P, ok = _newton(y[:, : N + 2], y[:, N + 2], L, Phi, mem, edge=True, tol=tol)
    return np.concatenate([u, q[:, None], P[:, None]], axis=1), ok


def _resample_y(y, N, Nn):
    return np.concatenate([cheb.resample(y[:, : N + 1], Nn), y[:, N + 1:]], axis=1)


def _refine_fold(y, tw_old, D_old, N, Nn, L, Phi, mem, tol):
    """The fold at ``Nn`` nodes from the fold ``y`` (and its tangent) at ``N``: corrected onto the new branch,
    bracketed by steps of growing size in the direction where ``P`` rises, then :func:`_fold`."""
    n = y.shape[0]
    t = tw_old * D_old
    y0 = _resample_y(y, N, Nn)
    tn = _resample_y(t, N, Nn)
    D = _scales(y0, Nn)
    D[:, Nn + 1:] = D_old[:, N + 1:]
    tw = _unit(tn, D)
    y0, ok = _correct(y0, tw, D, np.zeros(n), L, Phi, mem, tol)
    g0 = np.zeros(n)
    if ok.any():
        g0[ok], tw[ok] = _dP(y0[ok], tw[ok], D[ok], L[ok], Phi[ok], mem.take(np.flatnonzero(ok)))
    sgn = np.where(g0 > 0, 1.0, -1.0)
    lo, glo = np.zeros(n), g0.copy()
    hi, ghi = np.zeros(n), g0.copy()
    found = np.zeros(n, dtype=bool)
    step = np.full(n, 1e-3)
    last = np.zeros(n)  # the largest step on the same side as the start
    for _ in range(24):
        act = np.flatnonzero(ok & ~found)
        if act.size == 0:
            break
        sig = sgn[act] * step[act]
        yc, okc = _correct(y0[act], tw[act], D[act], sig, L[act], Phi[act], mem.take(act), tol)
        gc = np.full(act.size, np.nan)
        if okc.any():
            gc[okc] = _dP(yc[okc], tw[act[okc]], D[act[okc]], L[act[okc]], Phi[act[okc]], mem.take(act[okc]))[0]
        cross = okc & (np.sign(gc) != np.sign(g0[act]))
        c = act[cross]
        # the bracket as (lo: dP/ds > 0, hi: dP/ds < 0)
        pos = sgn[c] > 0
        lo[c], glo[c] = np.where(pos, 0.0, sig[cross]), np.where(pos, g0[c], gc[cross])
        hi[c], ghi[c] = np.where(pos, sig[cross], 0.0), np.where(pos, gc[cross], g0[c])
        found[c] = True
        same = act[okc & ~cross]
        last[same] = step[same]
        step[same] *= 3.0
        fail = act[~okc]  # Newton did not reach the branch from that far: halfway back
        step[fail] = 0.5 * (last[fail] + step[fail])
    best, okf = _fold(y0, tw, D, lo, hi, glo, ghi, L, Phi, mem, tol)
    return best, tw, D, okf & found


def _locate(S, T, Phi, L, N, tol):
    """The coupled edge at one resolution from scratch: ``kind`` (1 touch, 2 fold, 0 none), the edge's
    ``y = (u, q, P)``, its unit tangent and scales (a fold), and whether it converged; rows of the inputs."""
    n = S.size
    kind_all, good_all = np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
    ys_all, tw_all, D_all = (np.full((n, N + 3), np.nan) for _ in range(3))
    y, ok = _coupled_start(S, T, Phi, L, N, tol)
    active = np.flatnonzero(ok)
    mem = _Coupled(N, S[active], T[active], Phi[active])
    kind, yb, tw, D, ds, _, g_after = _trace(y[active], L[active], Phi[active], mem, tol,
                                             P_scale=0.25 * (S[active] + 6.0 * G_SHEAR) / 3.0)
    ys = np.full((active.size, N + 3), np.nan)
    good = np.zeros(active.size, dtype=bool)
    t1 = np.flatnonzero(kind == 1)
    if t1.size:
        ys[t1], good[t1] = _touch(yb[t1], L[active[t1]], Phi[active[t1]], mem.take(t1), tol)
    t2 = np.flatnonzero(kind == 2)
    if t2.size:
        g0 = tw[t2, -1]
        ys[t2], good[t2] = _fold(yb[t2], tw[t2], D[t2], np.zeros(t2.size), ds[t2], g0, g_after[t2],
                                 L[active[t2]], Phi[active[t2]], mem.take(t2), tol)
        # a fold is one below phi = 1; where the regula falsi did not find one there, the edge is the touch
        # of 1 from the last point before (the branch's dP/ds can dip where a coarse grid resolves a steep
        # peak poorly: Phi = 0.01, S = 1e3 at 64 nodes)
        top = np.full(t2.size, np.inf)
        if good[t2].any():
            top[good[t2]] = phi_of_u(_largest(ys[t2[good[t2]], : N + 1], N)[0])
        bad = t2[top >= 1.0]
        kind[bad] = 1
        if bad.size:
            ys[bad], good[bad] = _touch(yb[bad], L[active[bad]], Phi[active[bad]], mem.take(bad), tol)
        tt = t2[top < 1.0]
        if tt.size:
            tw[tt] = _dP(ys[tt], tw[tt], D[tt], L[active[tt]], Phi[active[tt]], mem.take(tt))[1]
    kind_all[active], ys_all[active], tw_all[active], D_all[active], good_all[active] = kind, ys, tw, D, good
    return kind_all, ys_all, tw_all, D_all, good_all & (kind_all > 0)


def _coupled_edge(S, T, Phi, L, rtol, ladder=N_EDGE, states=None):
    """Edge loads of the coupled wall by resolution doubling (:func:`existence_limit`): ``P, z, Q, phi_max,
    est, N, converged, fold``.

    At the first level the branch of steady states is followed from half the membrane's no-flow estimate
    (:func:`_trace`); the edge is the first of: the largest porosity reaching 1 (then Newton on the system
    with ``max u = u(1)``, as for the membrane) or a fold, where ``P`` turns back with ``max phi < 1``
    (then :func:`_fold`). Each further level starts from the one before. ``states`` (a dict) receives
    ``i -> (u, q, P)`` at the final level.
    """
    n = S.size
    P_out, z_out, Q_out, pm_out = (np.full(n, np.nan) for _ in range(4))
    est, N_out = np.full(n, np.inf), np.zeros(n, int)
    done, fold = np.zeros(n, bool), np.zeros(n, bool)
    tol = min(max(1e-3 * rtol, 1e-12), 1e-9)
    N = ladder[0]
    kind, ys, tw, D, good = _locate(S, T, Phi, L, N, tol)
    active = np.arange(n)
    fold[kind == 2] = True
    prev = np.full(n, np.nan)
    for level, N in enumerate(ladder):
        if level > 0:
            Nn, Np = N, ladder[level - 1]
            mem = _Coupled(Nn, S[active], T[active], Phi[active])
            yn = np.full((active.size, Nn + 3), np.nan)
            good = np.zeros(active.size, dtype=bool)
            isf = fold[active]
            t1 = np.flatnonzero(~isf)
            if t1.size:
                yn[t1], good[t1] = _touch(_resample_y(ys[t1], Np, Nn), L[active[t1]], Phi[active[t1]], mem.take(t1), tol)
            t2 = np.flatnonzero(isf)
            Dn = np.zeros_like(yn)
            twn = np.zeros_like(yn)
            if t2.size:
                yn[t2], twn[t2], Dn[t2], good[t2] = _refine_fold(ys[t2], tw[t2], D[t2], Np, Nn, L[active[t2]],
                                                                 Phi[active[t2]], mem.take(t2), tol)
                okf = t2[good[t2]]
                over = okf[phi_of_u(_largest(yn[okf, : Nn + 1], Nn)[0]) >= 1.0]
                good[over] = False  # not a fold below phi = 1 at this level
            redo = np.flatnonzero(~good)  # the coarser edge did not carry over: this level from scratch
            if redo.size:
                ia = active[redo]
                kr, yn[redo], twn[redo], Dn[redo], good[redo] = _locate(S[ia], T[ia], Phi[ia], L[ia], Nn, tol)
                fold[ia] = kr == 2
            ys, tw, D = yn, twn, Dn
        u, q, P = ys[:, : N + 1], ys[:, N + 1], ys[:, N + 2]
        ok = good & np.isfinite(P)
        top, zt, _ = _largest(np.where(ok[:, None], u, 0.0), N)
        e = np.abs(P - prev[active]) / np.where(ok, np.abs(P), 1.0)
        idx = active[ok]
        P_out[idx], z_out[idx], Q_out[idx], pm_out[idx], N_out[idx] = P[ok], zt[ok], q[ok], phi_of_u(top[ok]), N
        est[idx] = np.maximum(np.where(np.isfinite(e[ok]), e[ok], np.inf), 1e-15)
        if states is not None:  # (u, q, P) at this level
            for j in np.flatnonzero(ok):
                states[int(active[j])] = (u[j].copy(), float(q[j]), float(P[j]))
        # at the last level the edge is returned with its estimate, if it has one (two levels located it)
        fin = ok & ((e <= rtol) | ((N == ladder[-1]) & np.isfinite(e)))
        done[active[fin]] = True
        prev[active] = np.where(ok, P, np.nan)
        keep = ok & ~fin
        if level == len(ladder) - 1 or not keep.any():
            break
        active, ys, tw, D = active[keep], ys[keep], tw[keep], D[keep]
    conv = done & np.isfinite(P_out)
    P_out[~conv] = np.nan
    return P_out, z_out, Q_out, pm_out, est, N_out, conv, fold


def _solve_hard_coupled(P, L, S, T, Phi, rtol, n_start, n_max):
    """:func:`solve_hard` for the coupled wall (flattened inputs).

    The edge comes first (cached, ``("coupled", S, T, Phi, L)``): beyond ``P* (1 + est)`` no steady state.
    Below it the solution is taken on the branch that starts at small loads: Newton from the membrane's
    solution at the same ``P`` where that lands below the edge's largest porosity (a fold's other branch
    lies above it), else the branch is followed from half the no-flow estimate up to ``P``
    (:func:`_trace`) and Newton at ``P`` starts from its last point below. Resolution doubles from
    ``n_start`` until two flow rates agree to ``rtol``; a resolved solution with ``max phi >= 1`` is no
    steady state.
    """
    n = P.size
    out_Q, out_N, out_est = np.full(n, np.nan), np.zeros(n, int), np.full(n, np.inf)
    status = np.full(n, "not-converged", dtype=object)
    phi_max = np.full(n, np.nan)
    profiles = {}
    Pe, est_e, states = _cached_edges(S, T, Phi, L, wall="coupled")
    oke = np.isfinite(Pe)
    edge = np.where(oke, Pe, np.nan)
    pm_edge = np.ones(n)
    for j, st in states.items():
        pm_edge[j] = min(float(phi_of_u(_largest(st[0][None], st[0].size - 1)[0][0])), 1.0)
    beyond = oke & (P > Pe * (1.0 + est_e))
    status[beyond] = "no-steady-state"
    out_N[beyond] = 1
    tol = min(max(1e-3 * rtol, 1e-12), 1e-9)
    N = n_start
    act = np.flatnonzero(~beyond)
    x = np.zeros((act.size, N + 2))
    ok = np.zeros(act.size, dtype=bool)
    if act.size:
        Pa, La, Sa, Ta, Phia = P[act], L[act], S[act], T[act], Phi[act]
        mem = _membrane(N, Sa, Ta)
        u, q, _, okm = _newton(_start(Pa, La, Phia, mem), Pa, La, Phia, mem, edge=False, tol=tol)
        r = np.flatnonzero(okm)
        if r.size:
            xm = np.concatenate([u[r], q[r, None]], axis=1)
            uc, qc, _, okc = _newton(xm, Pa[r], La[r], Phia[r], _Coupled(N, Sa[r], Ta[r], Phia[r]), edge=False, tol=tol)
            below = okc & (phi_of_u(_largest(uc, N)[0]) < pm_edge[act[r]] * (1.0 - 1e-9))
            x[r[below]] = np.concatenate([uc[below], qc[below, None]], axis=1)
            ok[r[below]] = True
        r = np.flatnonzero(~ok)
        if r.size:  # along the branch from small loads
            y0, got = _coupled_start(Sa[r], Ta[r], Phia[r], La[r], N, tol)
            r = r[got]
            y0 = y0[got]
            if r.size:
                memc = _Coupled(N, Sa[r], Ta[r], Phia[r])
                kind, yb, *_ = _trace(y0, La[r], Phia[r], memc, tol, stop=Pa[r],
                                      P_scale=0.25 * (Sa[r] + 6.0 * G_SHEAR) / 3.0)
                start = np.where((yb[:, -1] >= Pa[r])[:, None], y0, yb)  # the start itself is past P
                uc, qc, _, okc = _newton(start[:, : N + 2], Pa[r], La[r], Phia[r], memc, edge=False, tol=tol)
                okc &= kind > 0
                x[r[okc]] = np.concatenate([uc[okc], qc[okc, None]], axis=1)
                ok[r[okc]] = True
    prev_q = np.full(n, np.nan)
    keep = ok
    while act.size and N <= n_max:
        act, x = act[keep], x[keep]
        if act.size == 0:
            break
        Pa, La, Phia = P[act], L[act], Phi[act]
        mem = _Coupled(N, S[act], T[act], Phia)
        u, q, _, okN = _newton(x, Pa, La, Phia, mem, edge=False, tol=tol)
        good, _, e = _level_outcome(okN, u, q, N, act, prev_q, status, (out_Q, out_N, out_est, phi_max))
        idx = act[good]
        if idx.size:
            phi = phi_of_u(u[good])
            profiles[N] = (idx, phi, mem.take(np.flatnonzero(good)).chi(phi, Pa[good], La[good], Phia[good])[0])
        fin = good & (e <= rtol)
        status[act[fin]] = "ok"
        prev_q[act] = np.where(okN, q, np.nan)
        keep = okN & ~fin & (status[act] != "no-steady-state")
        if 2 * N > n_max:
            break
        x = np.concatenate([cheb.resample(u, 2 * N), q[:, None]], axis=1)
        N *= 2
    return {"Q": out_Q, "N": out_N, "est": out_est, "status": status, "edge": edge, "phi_max": phi_max,
            "profiles": _final_profiles(profiles, out_N)}
