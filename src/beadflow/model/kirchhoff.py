"""The default method: the Kirchhoff-transformed steady problem on Chebyshev nodes.

With ``W(phi) = int_0^phi a`` (for the paper's closure ``kappa (-phi - ln(1 - phi))``), eq. flowrate becomes

    W'(z) = c(phi) chi'(z) - Q (1 + chi)^(-4),     W(0) = W(varphi),  W(1) = W(Phi),

which is smooth where ``phi`` has its outlet boundary layer. Writing ``V(z) = int_0^z c(phi) chi'`` and
``G(z) = int_0^z (1 + chi)^(-4)``, ``W = W(varphi) + V - Q G`` and ``Q = (V(1) - [W(Phi) - W(varphi)]) / G(1)``.
``V`` solves a Volterra equation ``V = J[c(phi(W(V))) chi']`` (``J`` the spectral cumulative integral),
solved by Newton: its linearisation ``(I - J k) dV + dQ J[k G] = -R`` with ``k = chi' dc/dW`` has the
explicit inverse ``(I - J k)^(-1) f = f + e^E J[e^(-E) k f]``, ``E = J[k]``.

Resolution doubles (N = 16, 32, ...; the nodes nest) until two successive flow rates agree to ``rtol``;
the estimated error is that difference (the finer value is far more accurate: the method is spectral).
Points that Newton cannot converge are retried by a bracketed search on ``Q``, using that the end value
``W(1; Q)`` of the initial-value problem is monotone in ``Q``; if no ``Q`` can meet ``W(Phi)`` without the
porosity reaching 1 there is no steady state, and the point is reported as such.
"""
from __future__ import annotations

import numpy as np

from beadflow.model import chebyshev as cheb
from beadflow.model.wall import CoupledWall, bending_response

PHI_MAX = 0.99  # porosities above this mean the reduced model has no steady state here
N_START = 16
N_MAX = 2048


class _Problem:
    """Arrays of one resolution level for the active points."""

    def __init__(self, N, g, wall, closure, rtol, bending):
        self.N = N
        self.z = cheb.nodes(N)
        self.closure = closure
        P, L, S, T, Phi = g.P, g.L, g.S, g.T, g.Phi
        self.P, self.L, self.S, self.T, self.Phi = P, L, S, T, Phi
        self.G = closure.G(Phi)
        self.Phic = Phi[:, None]
        self.wall = wall
        self.coupled = isinstance(wall, CoupledWall)
        shape = wall.shape(self.z, P, L, S, T, self.G, bending=bending, rtol=rtol)
        self.shape = shape
        self.chi_m, self.dchi_m = shape.chi, shape.dchi
        self.set_chi(self.chi_m, self.dchi_m)
        load = P + L
        self.W0 = closure.W(closure.outlet_porosity(load, Phi), Phi)
        self.W1 = closure.W(Phi, Phi)
        self.dW = closure.delta_W(load, Phi)
        if shape.chi_outlet is not None:  # zero-width bending layers: jumps of W at the collars
            self.W0_layer = layer_map(self.W0, shape.chi_outlet, Phi, closure)
            self.W1_layer = layer_map(self.W1, shape.chi_inlet, Phi, closure)
            self.dW = self.dW + (self.W1_layer - self.W1) - (self.W0_layer - self.W0)
            self.W0 = self.W0_layer
        self.Wcap = closure.W(np.full_like(Phi, PHI_MAX), Phi)

    def set_chi(self, chi, dchi):
        self.chi, self.dchi = chi, dchi
        self.gfun = (1.0 + chi) ** -4
        self.Gc = cheb.cumint(self.gfun)
        self.G1 = self.Gc[:, -1]

    def phi_of(self, W, guess=None):
        return self.closure.W_inverse(np.clip(W, 0.0, None), self.Phic, guess)

    def kernel(self, phi):
        """``k = chi' dc/dW = chi' c'(phi) / a(phi)`` (finite as phi -> 0)."""
        cl = self.closure
        if cl.analytic:
            # c'/a = 3 phi (3 - 2 phi)(1 - Phi) / ((1 - phi) Phi)
            ratio = 3.0 * phi * (3.0 - 2.0 * phi) * (1.0 - self.Phic) / ((1.0 - phi) * self.Phic)
        else:
            a = cl.a(phi, self.Phic)
            ratio = np.where(a > 0, cl.dc(phi, self.Phic) / np.where(a > 0, a, 1.0), 0.0)
        return ratio * self.dchi

    def update_coupled_chi(self, phi):
        h = 2.0 * self.G * (phi - self.Phic) / (1.0 - self.Phic)
        chi_c, dchi_c = bending_response(h, self.S, self.T, self.G)
        self.set_chi(self.chi_m + chi_c, self.dchi_m + dchi_c)


def layer_map(W_start, chi_jump, Phi, closure, steps: int = 64):
    """Carry ``W`` across a zero-width bending layer: ``dW/dchi = c(phi(W))`` from chi = 0 to ``chi_jump``.

    Inside a layer of vanishing width the ``Q`` term integrates to nothing, so ``W - int c dchi`` is
    conserved (the ``T -> 0`` limit of the membrane). Classical RK4 in ``chi``.
    """
    W = np.array(W_start, dtype=float)
    h = np.asarray(chi_jump, dtype=float) / steps
    f = lambda w: closure.c(closure.W_inverse(np.maximum(w, 0.0), Phi), Phi)
    for _ in range(steps):
        k1 = f(W)
        k2 = f(W + 0.5 * h * k1)
        k3 = f(W + 0.5 * h * k2)
        k4 = f(W + h * k3)
        W = W + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return W


def _inverse_volterra(k, E, f):
    """``(I - J k)^(-1) f = f + e^E J[e^(-E) k f]`` row-wise."""
    return f + np.exp(E) * cheb.cumint(np.exp(-E) * k * f)


def _newton(pb: _Problem, V, tol, max_iter=40):
    """Newton on the Volterra system with ``Q`` eliminated; returns V, Q, phi, iterations, ok."""
    n = V.shape[0]
    it = np.zeros(n, dtype=int)
    done = np.zeros(n, dtype=bool)
    failed = np.zeros(n, dtype=bool)
    phi = None
    J = cheb.cumint
    for i in range(max_iter):
        Q = (V[:, -1] - pb.dW) / pb.G1
        W = pb.W0[:, None] + V - Q[:, None] * pb.Gc
        bad = ~np.all(np.isfinite(W), axis=1) | (W.max(axis=1) > pb.Wcap)
        failed |= bad & ~done
        W = np.where(np.isfinite(W), np.clip(W, 0.0, pb.Wcap[:, None]), 0.0)
        phi = pb.phi_of(W, phi if phi is not None and np.all(np.isfinite(phi)) else None)
        if pb.coupled:
            pb.update_coupled_chi(phi)
        c = pb.closure.c(phi, pb.Phic)
        R = V - J(c * pb.dchi)
        k = pb.kernel(phi)
        E = J(k)
        if np.any(np.abs(E) > 600):
            failed |= np.abs(E).max(axis=1) > 600
            E = np.clip(E, -600, 600)
        y1 = _inverse_volterra(k, E, -R)
        y2 = _inverse_volterra(k, E, J(k * pb.Gc))
        dQ = y1[:, -1] / (pb.G1 + y2[:, -1])
        dV = y1 - dQ[:, None] * y2
        active = ~done & ~failed
        step = np.where(active[:, None], dV, 0.0)
        V = V + step
        it += active
        newly = active & (np.max(np.abs(dV), axis=1) <= tol)
        done |= newly
        if np.all(done | failed):
            break
    Q = (V[:, -1] - pb.dW) / pb.G1
    W = np.clip(pb.W0[:, None] + V - Q[:, None] * pb.Gc, 0.0, pb.Wcap[:, None])
    phi = pb.phi_of(W, phi)
    ok = done & ~failed & np.isfinite(Q)
    return V, Q, phi, it, ok


def _fixed_Q(pb: _Problem, Q, tol, max_iter=60):
    """Solve the Volterra initial-value problem for given ``Q``; returns W(1) (inf on blow-up) and phi."""
    n = Q.size
    V = np.zeros((n, pb.N + 1))
    phi = None
    blow = np.zeros(n, dtype=bool)
    for _ in range(max_iter):
        W = pb.W0[:, None] + V - Q[:, None] * pb.Gc
        blow |= ~np.all(np.isfinite(W), axis=1) | (W.max(axis=1) > pb.Wcap)
        W = np.where(np.isfinite(W), np.clip(W, 0.0, pb.Wcap[:, None]), 0.0)
        phi = pb.phi_of(W, phi)
        if pb.coupled:
            pb.update_coupled_chi(phi)
        R = V - cheb.cumint(pb.closure.c(phi, pb.Phic) * pb.dchi)
        k = pb.kernel(phi)
        E = np.clip(cheb.cumint(k), -600, 600)
        dV = _inverse_volterra(k, E, -R)
        V = V + np.where(blow[:, None], 0.0, dV)
        if np.all(blow | (np.max(np.abs(dV), axis=1) <= tol)):
            break
    W = pb.W0[:, None] + V - Q[:, None] * pb.Gc
    W1 = np.where(blow, np.inf, W[:, -1])
    return W1, V, phi


def _bracketed(pb: _Problem, tol, Q_guess, iters=80):
    """Regula falsi (Illinois) on Q for points Newton could not converge; W(1; Q) is monotone in Q."""
    target = pb.W1 if pb.shape.chi_inlet is None else pb.W1_layer
    n = Q_guess.size
    # Q < 0 drives flow to the outlet; f(Q) = W(1;Q) - W(Phi) decreases with Q
    hi = np.zeros(n)  # Q = 0
    f_hi, _, _ = _fixed_Q(pb, hi, tol)
    f_hi = f_hi - target
    lo = np.minimum(Q_guess, -pb.dW / pb.G1) * 2.0
    f_lo = _fixed_Q(pb, lo, tol)[0] - target
    for _ in range(60):
        need = np.isfinite(f_lo) & (f_lo < 0)
        if not need.any():
            break
        lo = np.where(need, lo * 2.0, lo)
        f_lo = np.where(need, _fixed_Q(pb, lo, tol)[0] - target, f_lo)
    # a positive f_hi means even Q = 0 overshoots: flow would have to run backwards
    exists = (f_hi <= 0)
    # shrink the blown-up side towards hi until finite or bracketing is impossible
    for _ in range(80):
        inf = ~np.isfinite(f_lo) & exists
        if not inf.any():
            break
        trial = 0.5 * (lo + hi)
        f_t = _fixed_Q(pb, trial, tol)[0] - target
        # if trial is finite and still below target the root would lie in the blown-up part: no solution
        below = np.isfinite(f_t) & (f_t < 0)
        lo = np.where(inf & ~below & np.isfinite(f_t), trial, np.where(inf & ~np.isfinite(f_t), trial, lo))
        f_lo = np.where(inf & np.isfinite(f_t) & ~below, f_t, np.where(inf & ~np.isfinite(f_t), np.inf, f_lo))
        hi = np.where(inf & below, trial, hi)
        f_hi = np.where(inf & below, f_t, f_hi)
        if np.all(np.abs(hi - lo) < 1e-3 * np.abs(lo) + 1e-300):
            break
    exists &= np.isfinite(f_lo) & (f_lo >= 0)
    side = np.zeros(n)
    for _ in range(iters):
        denom = f_lo - f_hi
        q = np.where(exists & (denom != 0), (lo * (-f_hi) + hi * f_lo) / np.where(denom != 0, denom, 1.0), 0.5 * (lo + hi))
        q = np.where((q <= lo) | (q >= hi), 0.5 * (lo + hi), q)
        f_q = _fixed_Q(pb, q, tol)[0] - target
        f_q = np.where(np.isfinite(f_q), f_q, np.inf)
        right = f_q < 0  # root between lo and q
        lo_new = np.where(right, lo, q)
        hi_new = np.where(right, q, hi)
        f_lo = np.where(right, np.where(side == 1, 0.5 * f_lo, f_lo), f_q)
        f_hi = np.where(right, f_q, np.where(side == -1, 0.5 * f_hi, f_hi))
        side = np.where(right, 1, -1)
        lo, hi = lo_new, hi_new
        if np.all(~exists | (np.abs(hi - lo) <= 1e-14 * np.abs(lo))):
            break
    Q = 0.5 * (lo + hi)
    _, V, phi = _fixed_Q(pb, Q, tol)
    return V, Q, phi, exists


def solve(g, wall, closure, *, rtol=1e-8, bending=True, n_start=N_START, n_max=N_MAX, fixed_N=None):
    """Solve the flattened groups ``g`` (a :class:`~beadflow.model.groups.Groups` of 1-D arrays).

    Parameters
    ----------
    fixed_N : int, optional
        Use only this resolution (for convergence studies and benchmarks); the error estimate is then
        the difference with ``fixed_N // 2``.

    Returns
    -------
    dict
        ``Q`` (magnitude), ``N``, ``iterations``, ``est`` (estimated relative error), ``status``
        ("ok", "not-converged", "no-steady-state"), ``phi`` and ``chi`` (lists of per-point node arrays),
        ``treatment``, ``warnings``.
    """
    n = g.size
    out_Q = np.zeros(n)
    out_N = np.zeros(n, dtype=int)
    out_it = np.zeros(n, dtype=int)
    out_est = np.full(n, np.inf)
    status = np.full(n, "not-converged", dtype=object)
    treatment = np.full(n, "", dtype=object)
    phis = [None] * n
    chis = [None] * n
    warnings = []
    if not wall.deformable:
        raise ValueError("the rigid wall has a closed form; solve.py does not call the iteration for it")
    active = np.arange(n)
    prev_Q = np.full(n, np.nan)
    prev_V = {}
    if fixed_N is not None:
        ladder = [max(fixed_N // 2, 4), fixed_N]
    else:
        ladder = []
        N = n_start
        while N <= n_max:
            ladder.append(N)
            N *= 2
    tol_rel = min(1e-3 * rtol, 1e-6)
    for level, N in enumerate(ladder):
        if active.size == 0:
            break
        sub = g.take(active)
        pb = _Problem(N, sub, wall, closure, rtol, bending)
        if pb.shape.warnings:
            for w in pb.shape.warnings:
                if w not in warnings:
                    warnings.append(w)
        scale = np.maximum(np.abs(pb.dW), 1e-300)
        tol = np.maximum(tol_rel * scale, 1e-15 * scale)
        phi_r = pb.phi_of(pb.W0[:, None] + pb.dW[:, None] * pb.Gc / pb.G1[:, None])
        V0 = cheb.cumint(closure.c(phi_r, pb.Phic) * pb.dchi)
        for j, i in enumerate(active):
            if i in prev_V:
                V0[j] = cheb.resample(prev_V[i], N)
        V, Q, phi, it, ok = _newton(pb, V0, tol)
        nosol = np.zeros(active.size, dtype=bool)
        if np.any(~ok):
            bad = np.flatnonzero(~ok)
            pb_b = _Problem(N, sub.take(bad), wall, closure, rtol, bending)
            Vb, Qb, phib, exists = _bracketed(pb_b, tol[bad], Q[bad])
            V[bad], Q[bad], phi[bad] = Vb, Qb, phib
            it[bad] += 1
            ok[bad] = exists
            nosol[bad] = ~exists
        out_it[active] += it
        Qmag = -Q
        est = np.abs(Qmag - prev_Q[active]) / np.maximum(np.abs(Qmag), 1e-300)
        est = np.where(Qmag == 0, 0.0, est)
        last = N == ladder[-1]
        if fixed_N is not None and level == 0:
            final = np.zeros(active.size, dtype=bool)
        else:
            final = ok & ((est <= rtol) | (fixed_N is not None))
        # "no steady state" is only believed once the grid resolves the layers (N >= 128) or at the end
        give_up = nosol & ((N >= 128) | last)
        for j, i in enumerate(active):
            if give_up[j]:
                status[i] = "no-steady-state"
                out_N[i] = N
                continue
            if ok[j]:
                out_Q[i], out_N[i], out_est[i] = Qmag[j], N, est[j]
                phis[i], chis[i] = phi[j], (pb.chi[j], pb.dchi[j])
                treatment[i] = pb.shape.treatment[j]
                prev_Q[i] = Qmag[j]
                prev_V[i] = V[j]
                if final[j]:
                    status[i] = "ok"
            else:
                prev_V.pop(i, None)
                out_N[i] = N
        active = active[~final & ~give_up] if not last else active[:0]
    return dict(Q=out_Q, N=out_N, iterations=out_it, est=out_est, status=status, phi=phis, chi=chis,
                treatment=treatment, warnings=warnings)
