"""The reference method: the paper's finite-difference Newton scheme (appendix "Implementation of the scheme").

Second-order central differences of the expanded eq. eqnforSSsol1 on a uniform grid of M points,

    A (1+chi) phi'' + A' (1+chi) phi'^2 + (4A - B'(1+chi)) chi' phi' - B (1+chi) chi'' - 4 B chi'^2 = 0,

with ``A = a(phi) s``, ``B = c(phi) s``, ``s = 9 (1 - Phi)/(4 pi)`` (for the paper's closure
``A = Phi phi/((1-phi)(1-Phi))``, ``B = 3 phi^3/(1-phi)``), ``phi(0) = varphi``, ``phi(1) = Phi``; Newton
with the tridiagonal Jacobian from ``sqrt((Phi^2 - varphi^2) z + varphi^2)`` until ``||q||_inf`` and the
relative step are below ``tol_it = 1e-6``; grid doubling from ``M = 625`` until the relative L1 change of
``phi`` (previous grid interpolated cubically) is below ``tol_grid`` (1e-4); ``Q`` is the mean of the
central half of the flux vector. The coupled wall alternates this with a solve of eq. nonDFvk2 written as the
second-order pair ``chi'' = m``, ``T S m'' + (S + 6G) chi = rhs`` (:func:`fd_bending`, a sparse solve, LU-factored
once per grid for all its Picard iterations).
A converged porosity on one of Newton's clips (:data:`PHI_CLIP`) or a flux vector that is not constant
on its central half (:data:`FLUX_TOL`) is rejected: such a grid is reported not converged, never ``ok``.

The flow rate converges only like ``1/M`` once the outlet layer forms (the paper's convergence figure),
which is why it is the reference, not the default.
"""
from __future__ import annotations

import numpy as np

from beadflow.model.steady.methods import MethodResult
from beadflow.model.wall import CoupledWall

M_START = 625
M_MAX = 625 * 2**8
TOL_IT = 1e-6
TOL_CHI = 1e-9
MAX_NEWTON = 60
#: Newton's iterates are clipped to this range; a converged porosity on a clip is rejected.
PHI_CLIP = (1e-12, 0.999)
#: The flux vector's central half must be constant to this (the scheme is first order at the outlet layer).
FLUX_TOL = 1e-2


def _coefficients(closure, v, Phi):
    s = 9.0 * (1.0 - Phi) / (4.0 * np.pi)
    return (closure.a(v, Phi) * s, closure.da(v, Phi) * s, closure.d2a(v, Phi) * s,
            closure.c(v, Phi) * s, closure.dc(v, Phi) * s, closure.d2c(v, Phi) * s)


def newton_phi(z, chi, dchi, d2chi, varphi, Phi, closure, v0, tol_it=TOL_IT, max_iter=MAX_NEWTON):
    """Newton iterations for ``phi`` on the grid ``z``; returns ``phi, iterations, converged``."""
    from scipy.linalg import solve_banded

    M = z.size
    h = z[1] - z[0]
    v = v0.copy()
    v[0], v[-1] = varphi, Phi
    one = 1.0 + chi
    for it in range(1, max_iter + 1):
        A, dA, d2A, B, dB, d2B = _coefficients(closure, v[1:-1], Phi)
        vm, vi, vp = v[:-2], v[1:-1], v[2:]
        o, c1, c2 = one[1:-1], dchi[1:-1], d2chi[1:-1]
        d1 = (vp - vm) / (2 * h)
        d2 = (vp - 2 * vi + vm) / h**2
        q = A * o * d2 + dA * o * d1**2 + (4 * A - dB * o) * c1 * d1 - B * o * c2 - 4 * B * c1**2
        lower = A * o / h**2 - 2 * dA * o * (vp - vm) / (4 * h**2) - (4 * A - dB * o) * c1 / (2 * h)
        diag = (dA * o * d2 - 2 * A * o / h**2 + d2A * o * d1**2 + (4 * dA - d2B * o) * c1 * d1
                - dB * o * c2 - 4 * dB * c1**2)
        upper = A * o / h**2 + 2 * dA * o * (vp - vm) / (4 * h**2) + (4 * A - dB * o) * c1 / (2 * h)
        ab = np.zeros((3, M))
        ab[1, 0] = ab[1, -1] = 1.0
        ab[1, 1:-1] = diag
        ab[0, 2:] = upper
        ab[2, :-2] = lower
        rhs = np.zeros(M)
        rhs[1:-1] = q
        try:
            step = solve_banded((1, 1), ab, rhs)
        except (np.linalg.LinAlgError, ValueError):
            return v, it, False
        if not np.all(np.isfinite(step)):
            return v, it, False
        new = v - step
        new = np.clip(new, *PHI_CLIP)
        rel = np.max(np.abs(new - v)) / np.max(np.abs(new))
        v = new
        if np.max(np.abs(q)) < tol_it and rel < tol_it:
            return v, it, True
    return v, max_iter, False


def flux(z, v, chi, dchi, Phi, closure):
    """Flux vector (eq. flowrate) at the interior nodes, central differences."""
    h = z[1] - z[0]
    d1 = (v[2:] - v[:-2]) / (2 * h)
    vi = v[1:-1]
    return (1.0 + chi[1:-1]) ** 4 * (-closure.a(vi, Phi) * d1 + closure.c(vi, Phi) * dchi[1:-1])


def on_clip(v) -> bool:
    """Whether Newton's porosity sits on one of its clips (``1e-12``, ``0.999``): then it is no solution."""
    return bool(np.min(v[1:-1]) <= PHI_CLIP[0] or np.max(v) >= PHI_CLIP[1])


def flux_constant(qv, tol=FLUX_TOL) -> bool:
    """Whether the flux vector's central half is constant to ``tol`` (relative) -- eq. flowrate holds."""
    n = qv.size
    mid = qv[n // 4: n - n // 4]
    Q = np.mean(mid)
    return bool(np.isfinite(Q) and Q != 0 and np.max(np.abs(mid - Q)) <= tol * abs(Q))


def central_mean(qv):
    n = qv.size
    return float(np.mean(qv[n // 4: n - n // 4]))


def fd_bending(z, rhs, S, T, G):
    """Finite differences of ``T S chi'''' + (S + 6G) chi = rhs``, clamped at both ends (second order).

    Written as the pair ``chi'' = m``, ``T S m'' + (S + 6G) chi = rhs`` (conditioning ~ 1/h^2 rather than
    the 1/h^4 of the five-point stencil, which loses all digits at M ~ 10^4); ``chi' = 0`` enters through
    the ghost node ``chi_{-1} = chi_1``, so ``m_0 = 2 chi_1 / h^2``. Returns ``chi, chi', chi''``.
    """
    return fd_bending_operator(z, S, T, G)(rhs)


def fd_bending_operator(z, S, T, G):
    """:func:`fd_bending` on the grid ``z`` for any right-hand side: ``rhs -> (chi, chi', chi'')``, the sparse
    matrix assembled and LU-factored (SuperLU, as ``spsolve`` does) once for every forcing (the coupled
    wall's Picard iterations solve it again and again)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import splu

    M = z.size
    h = z[1] - z[0]
    TS = T * S
    A = S + 6.0 * G
    n_eq = 2 * M - 2  # unknowns: m_0..m_{M-1} at 0..M-1, chi_1..chi_{M-2} at M..2M-3
    i = np.arange(1, M - 1)
    rows, cols, vals = [np.array([0, 0, 1, 1])], [np.array([0, M, M - 1, 2 * M - 3])], \
        [np.array([1.0, -2.0 / h**2, 1.0, -2.0 / h**2])]
    r1 = 2 + np.arange(i.size)  # chi'' = m
    r2 = 2 + i.size + np.arange(i.size)  # T S m'' + A chi = rhs
    for off, v in ((-1, 1.0), (0, -2.0), (1, 1.0)):
        j = i + off
        inside = (j >= 1) & (j <= M - 2)  # chi_0 = chi_{M-1} = 0 drop out
        rows += [r1[inside], r2]
        cols += [M + j[inside] - 1, j]
        vals += [np.full(inside.sum(), v / h**2), np.full(i.size, TS * v / h**2)]
    rows += [r1, r2]
    cols += [i, M + i - 1]
    vals += [np.full(i.size, -1.0), np.full(i.size, A)]
    mat = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_eq, n_eq)).tocsc()
    lu = splu(mat)

    def apply(rhs):
        b = np.zeros(n_eq)
        b[r2] = rhs[1:-1]
        x = lu.solve(b)
        chi = np.concatenate([[0.0], x[M:], [0.0]])
        d2chi = x[:M].copy()
        dchi = np.gradient(chi, h, edge_order=2)
        dchi[0] = dchi[-1] = 0.0
        return chi, dchi, d2chi

    return apply


def _solve_grid(M, p, wall, closure, v_guess=None, bending=True):
    """One grid: returns phi, chi, Q, newton iterations, converged."""
    P, L, S, T, Phi = p
    z = np.linspace(0.0, 1.0, M)
    G = closure.G(Phi)
    varphi = float(closure.outlet_porosity(P + L, Phi))
    if v_guess is None:
        v_guess = np.sqrt((Phi**2 - varphi**2) * z + varphi**2)
    shp = wall.shape(z, np.array([P]), np.array([L]), np.array([S]), np.array([T]), G, bending=bending)
    chi, dchi, d2chi = shp.chi[0], shp.dchi[0], shp.d2chi[0]
    total = 0
    if isinstance(wall, CoupledWall):
        # Picard between phi (Newton) and chi (the split second-order bending solve); its differences carry
        # rounding noise of order 1e-6 at large M, so stop below TOL_CHI or once the change stops falling
        base = P + L * (1.0 - z)
        bend = fd_bending_operator(z, S, T, G)
        v = v_guess
        ok = False
        last_change = np.inf
        for _ in range(40):
            v, it, okn = newton_phi(z, chi, dchi, d2chi, varphi, Phi, closure, v)
            total += it
            if not okn:
                break
            new = bend(base + 2.0 * G * (v - Phi) / (1.0 - Phi))
            change = np.max(np.abs(new[0] - chi)) / max(np.max(np.abs(new[0])), 1e-300)
            chi, dchi, d2chi = new
            if change < TOL_CHI or (change < 1e-5 and change > 0.5 * last_change):
                v, it, okn = newton_phi(z, chi, dchi, d2chi, varphi, Phi, closure, v)
                total += it
                ok = okn
                break
            last_change = change
    else:
        v, total, ok = newton_phi(z, chi, dchi, d2chi, varphi, Phi, closure, v_guess)
    qv = flux(z, v, chi, dchi, Phi, closure)
    Q = -central_mean(qv)
    ok = ok and not on_clip(v) and flux_constant(qv)
    return z, v, chi, Q, total, ok, shp.treatment[0]


def solve(g, wall, closure, *, tol_grid=1e-4, fixed_M=None, m_start=M_START, m_max=M_MAX):
    """Solve each point of the flattened groups ``g`` with the paper's scheme (a loop over points)."""
    from scipy.interpolate import CubicSpline

    n = g.size
    out = dict(Q=np.zeros(n), M=np.zeros(n, dtype=int), iterations=np.zeros(n, dtype=int), est=np.full(n, np.inf),
               status=np.full(n, "not-converged", dtype=object), treatment=np.full(n, "", dtype=object),
               z=[None] * n, phi=[None] * n, chi=[None] * n, warnings=[])
    for i in range(n):
        p = (float(g.P[i]), float(g.L[i]), float(g.S[i]), float(g.T[i]), float(g.Phi[i]))
        ladder = [max(fixed_M // 2, 5), fixed_M] if fixed_M else None
        M = m_start
        prev = None
        it_total = 0
        while True:
            Mi = ladder.pop(0) if ladder is not None else M
            guess = None
            if prev is not None:
                guess = CubicSpline(prev[0], prev[1])(np.linspace(0.0, 1.0, Mi))
            z, v, chi, Q, it, ok, treat = _solve_grid(Mi, p, wall, closure, guess)
            it_total += it
            if not ok:
                out["status"][i] = "not-converged"
                out["Q"][i], out["M"][i] = Q, Mi
                out["z"][i], out["phi"][i], out["chi"][i] = z, v, chi
                break
            done = False
            if prev is not None:
                interp = CubicSpline(prev[0], prev[1])(z)
                l1 = np.sum(np.abs(v - interp)) / np.sum(np.abs(v))
                out["est"][i] = abs(Q - prev[2]) / max(abs(Q), 1e-300)
                done = (l1 < tol_grid) if fixed_M is None else not ladder
            out["Q"][i], out["M"][i] = Q, Mi
            out["z"][i], out["phi"][i], out["chi"][i] = z, v, chi
            out["treatment"][i] = treat
            if done:
                out["status"][i] = "ok"
                break
            prev = (z, v, Q)
            M = 2 * Mi
            if fixed_M is None and M > m_max:
                out["status"][i] = "not-converged"
                break
        out["iterations"][i] = it_total
    return out


def method(g, ctx) -> MethodResult:
    """The paper's scheme as a steady method (:func:`solve`; ``ctx.rtol`` is its grid tolerance)."""
    r = solve(g, ctx.wall, ctx.closure, tol_grid=ctx.rtol, fixed_M=ctx.resolution, m_max=ctx.max_nodes or M_MAX)
    profiles = [(r["z"][i], np.array([i]), r["phi"][i][None, :], r["chi"][i][None, :])
                for i in range(g.size) if r["z"][i] is not None]
    return MethodResult(Q=r["Q"], nodes=r["M"], iterations=r["iterations"], est=r["est"], status=r["status"].copy(),
                        treatment=r["treatment"], edge=np.full(g.size, np.nan), profiles=profiles, spectral=False,
                        warnings=list(r["warnings"]))
