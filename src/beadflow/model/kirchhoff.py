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

    def __init__(self, N, g, wall, closure, rtol, bending, layers=None):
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
            if layers is None:
                layers = (layer_map(self.W0, shape.chi_outlet, Phi, closure, rtol),
                          layer_map(self.W1, shape.chi_inlet, Phi, closure, rtol))
            self.W0_layer, self.W1_layer = layers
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


def layer_map(W_start, chi_jump, Phi, closure, rtol: float = 1e-10, steps: int = 32):
    """Carry ``W`` across a zero-width bending layer: ``dW/dchi = c(phi(W))`` from chi = 0 to ``chi_jump``.

    Inside a layer of vanishing width the ``Q`` term integrates to nothing, so ``W - int c dchi`` is
    conserved (the ``T -> 0`` limit of the clamped membrane). Classical RK4 in ``chi``, with the number
    of steps doubled until two results agree to ``1e-3 rtol`` (then Richardson-extrapolated).
    """
    W_start = np.asarray(W_start, dtype=float)
    h_total = np.asarray(chi_jump, dtype=float)
    f = lambda w: closure.c(closure.W_inverse(np.maximum(w, 0.0), Phi), Phi)

    def rk4(m):
        W = W_start.copy()
        h = h_total / m
        for _ in range(m):
            k1 = f(W)
            k2 = f(W + 0.5 * h * k1)
            k3 = f(W + 0.5 * h * k2)
            k4 = f(W + h * k3)
            W = W + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return W

    cap = closure.W(np.full_like(h_total, PHI_MAX), Phi)
    coarse = rk4(steps)
    while True:
        fine = rk4(2 * steps)
        blown = ~np.isfinite(fine) | (fine > cap)  # porosity reaches PHI_MAX inside the layer
        close = np.abs(fine - coarse) <= 1e-3 * rtol * np.abs(fine)
        if np.all(close | blown) or steps >= 4096:
            return np.where(blown, np.inf, fine + (fine - coarse) / 15.0)
        coarse, steps = fine, 2 * steps


def _inverse_volterra(k, E, f):
    """``(I - J k)^(-1) f = f + e^E J[e^(-E) k f]`` row-wise."""
    return f + np.exp(E) * cheb.cumint(np.exp(-E) * k * f)


def _evaluate(pb: _Problem, V, phi_guess=None):
    """Residual of the Volterra system at ``V``: returns ``Q, phi, R, bad`` (bad: W left [0, Wcap])."""
    Q = (V[:, -1] - pb.dW) / pb.G1
    W = pb.W0[:, None] + V - Q[:, None] * pb.Gc
    bad = ~np.all(np.isfinite(W), axis=1) | (W.max(axis=1) > pb.Wcap)
    W = np.where(np.isfinite(W), np.clip(W, 0.0, pb.Wcap[:, None]), 0.0)
    phi = pb.phi_of(W, phi_guess)
    R = V - cheb.cumint(pb.closure.c(phi, pb.Phic) * pb.dchi)
    return Q, phi, R, bad


def _newton_step(pb: _Problem, phi, R):
    """Newton direction ``dV`` for the residual ``R`` at porosity ``phi``."""
    J = cheb.cumint
    k = pb.kernel(phi)
    E = J(k)
    wild = np.abs(E).max(axis=1) > 600
    E = np.clip(E, -600, 600)
    y1 = _inverse_volterra(k, E, -R)
    y2 = _inverse_volterra(k, E, J(k * pb.Gc))
    dQ = y1[:, -1] / (pb.G1 + y2[:, -1])
    dV = y1 - dQ[:, None] * y2
    return np.where(np.isfinite(dV), dV, 0.0), wild | ~np.all(np.isfinite(dV), axis=1)


def _newton(pb: _Problem, V, tol, max_iter=40, max_halvings=6):
    """Damped Newton on the Volterra system with ``Q`` eliminated.

    A step is halved (up to ``max_halvings`` times) until the porosity stays below ``PHI_MAX`` and the residual
    decreases; a full step that is accepted costs one evaluation, as plain Newton.
    Returns ``V, Q, phi, iterations, converged``.
    """
    n = V.shape[0]
    it = np.zeros(n, dtype=int)
    done = np.zeros(n, dtype=bool)
    failed = np.zeros(n, dtype=bool)
    Q, phi, R, bad = _evaluate(pb, V)
    if pb.coupled:
        pb.update_coupled_chi(phi)
        Q, phi, R, bad = _evaluate(pb, V, phi)
    rn = np.max(np.abs(R), axis=1)
    for _ in range(max_iter):
        act = ~done & ~failed
        if not act.any():
            break
        dV, wild = _newton_step(pb, phi, R)
        lam = np.ones(n)
        pending = act.copy()
        for _bt in range(max_halvings + 1):
            Vt = V + lam[:, None] * dV
            Qt, phit, Rt, badt = _evaluate(pb, Vt, phi)
            rnt = np.max(np.abs(Rt), axis=1)
            small_step = np.max(np.abs(lam[:, None] * dV), axis=1) <= tol
            accept = pending & ~badt & ((rnt <= (1.0 - 0.25 * lam) * rn) | small_step)
            V = np.where(accept[:, None], Vt, V)
            phi = np.where(accept[:, None], phit, phi)
            R = np.where(accept[:, None], Rt, R)
            Q = np.where(accept, Qt, Q)
            rn = np.where(accept, rnt, rn)
            done |= accept & (lam == 1.0) & (np.max(np.abs(dV), axis=1) <= tol)
            pending &= ~accept
            if not pending.any():
                break
            lam = np.where(pending, 0.5 * lam, lam)
        failed |= pending  # no acceptable step
        it += act
        if pb.coupled:
            pb.update_coupled_chi(phi)
            Q, phi, R, bad = _evaluate(pb, V, phi)
            rn = np.max(np.abs(R), axis=1)
            done &= rn <= tol
    ok = done & ~failed & np.isfinite(Q)
    return V, Q, phi, it, ok


def _continuation(pb: _Problem, tol, max_rounds=40, min_step=1.0 / 64):
    """Reach the wall's full deflection from the rigid state: ``chi -> s chi``, ``s`` from 0 to 1.

    For points where Newton from the usual start fails. Each round tries ``s + ds`` from the last
    converged state; success grows ``ds``, failure halves it. If ``ds`` falls below ``min_step`` the
    solution branch has ended before ``s = 1`` (the porosity runs to ``PHI_MAX``): no steady state.
    Returns ``V, Q, phi, iterations, reached`` (``reached``: ``s = 1`` converged).
    """
    n = pb.P.size
    chi_full, dchi_full = pb.chi_m.copy(), pb.dchi_m.copy()
    s_ok = np.zeros(n)
    ds = np.full(n, 0.5)
    # the rigid state (s = 0) is exact: W linear in G
    pb_chi = lambda s: pb.set_chi(s[:, None] * chi_full, s[:, None] * dchi_full)
    pb_chi(s_ok)
    V_ok = np.zeros((n, pb.N + 1))
    pb.chi_m, pb.dchi_m = chi_full * 0.0, dchi_full * 0.0
    iters = np.zeros(n, dtype=int)
    reached = np.zeros(n, dtype=bool)
    Q_ok = (V_ok[:, -1] - pb.dW) / pb.G1
    phi_ok = pb.phi_of(pb.W0[:, None] + V_ok - Q_ok[:, None] * pb.Gc)
    for _ in range(max_rounds):
        act = ~reached & (ds >= min_step)
        if not act.any():
            break
        s_try = np.where(act, np.minimum(s_ok + ds, 1.0), s_ok)
        pb_chi(s_try)
        pb.chi_m, pb.dchi_m = s_try[:, None] * chi_full, s_try[:, None] * dchi_full
        V, Q, phi, it, ok = _newton(pb, V_ok.copy(), tol, max_iter=10, max_halvings=3)
        iters += it
        good = act & ok
        V_ok = np.where(good[:, None], V, V_ok)
        Q_ok = np.where(good, Q, Q_ok)
        phi_ok = np.where(good[:, None], phi, phi_ok)
        s_ok = np.where(good, s_try, s_ok)
        reached |= good & (s_try >= 1.0)
        ds = np.where(good, 2.0 * ds, np.where(act, 0.5 * ds, ds))
    pb.chi_m, pb.dchi_m = chi_full, dchi_full
    pb.set_chi(chi_full, dchi_full)
    return V_ok, Q_ok, phi_ok, iters, reached


def solve(g, wall, closure, *, rtol=1e-8, bending=True, n_start=None, n_max=N_MAX, fixed_N=None):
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
        N = n_start or (N_START if rtol >= 1e-6 else 2 * N_START)
        while N <= n_max:
            ladder.append(N)
            N *= 2
    tol_rel = min(1e-3 * rtol, 1e-6)
    layers = None
    if not bending and wall.deformable:  # zero-width layers: the same for every resolution
        pb0 = _Problem(2, g, wall, closure, rtol, bending)
        layers = (pb0.W0_layer, pb0.W1_layer)
    for level, N in enumerate(ladder):
        if active.size == 0:
            break
        sub = g.take(active)
        sub_layers = None if layers is None else (layers[0][active], layers[1][active])
        pb = _Problem(N, sub, wall, closure, rtol, bending, sub_layers)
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
        blown = ~np.isfinite(pb.dW)
        if np.any(blown):  # zero-width layer already needs phi > PHI_MAX: no steady state
            pb.dW = np.where(blown, 1.0, pb.dW)
            pb.W0 = np.where(np.isfinite(pb.W0), pb.W0, 0.0)
        V, Q, phi, it, ok = _newton(pb, V0, tol)
        ok &= ~blown
        nosol = blown.copy()
        last_level = N == ladder[-1]
        resolved = (N >= 64) & (N >= 8.0 * np.sqrt(np.minimum(sub.Omega(closure.G(sub.Phi)), 1e6)))
        if np.any(~ok & ~blown & (resolved | last_level)):
            bad = np.flatnonzero(~ok & ~blown & (resolved | last_level))
            pb_b = _Problem(N, sub.take(bad), wall, closure, rtol, bending,
                            None if sub_layers is None else (sub_layers[0][bad], sub_layers[1][bad]))
            Vb, Qb, phib, itb, reached = _continuation(pb_b, tol[bad])
            V[bad], Q[bad], phi[bad] = Vb, Qb, phib
            it[bad] += itb
            ok[bad] = reached
            nosol[bad] = ~reached
        out_it[active] += it
        Qmag = -Q
        est = np.abs(Qmag - prev_Q[active]) / np.maximum(np.abs(Qmag), 1e-300)
        est = np.where(Qmag == 0, 0.0, np.maximum(est, 2.2e-16))
        last = N == ladder[-1]
        if fixed_N is not None and level == 0:
            final = np.zeros(active.size, dtype=bool)
        else:
            final = ok & ((est <= rtol) | (fixed_N is not None))
        give_up = nosol
        for j, i in enumerate(active):
            if give_up[j]:
                status[i] = "no-steady-state"
                if phis[i] is None:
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
        active = active[~final & ~give_up] if not last else active[:0]
    return dict(Q=out_Q, N=out_N, iterations=out_it, est=out_est, status=status, phi=phis, chi=chis,
                treatment=treatment, warnings=warnings)
