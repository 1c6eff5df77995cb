"""The default method: the Kirchhoff-transformed steady problem on Chebyshev nodes.

With ``W(phi) = int a`` (from 0, or from ``Phi`` where that diverges; for the paper's closure ``kappa (-phi - ln(1 - phi))``), eq. flowrate becomes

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

from dataclasses import dataclass, field, fields, replace

import numpy as np

from beadflow.model import chebyshev as cheb
from beadflow.model.laws import PHI_MAX
from beadflow.model.steady.methods import MethodResult
from beadflow.model.wall import BendingOperator, CoupledWall, WallShape

N_START = 16
N_MAX = 2048
#: Below this the difference of two resolutions is rounding noise, not an error estimate.
EST_FLOOR = 5e-14
#: Relative size of a Newton step (or residual) that is rounding noise of V.
ROUNDING = 1e-14


def _rows(chi_state: bool = False):
    """A per-point field of :class:`_Problem` (one row per active point), sliced by ``take``;
    ``chi_state`` fields are also what a coupled sub-problem hands back to its parent."""
    return field(default=None, metadata={"rows": True, "chi_state": chi_state})


@dataclass(eq=False, slots=True)
class _Problem:
    """Arrays of one resolution level for the active points.

    Every attribute is a field: the per-point ones are declared with :func:`_rows`, so :meth:`take` and
    :meth:`put_chi_state` are derived from the fields and a new per-point array is declared once, here;
    an undeclared attribute cannot be set (``slots``).
    """

    N: int
    z: np.ndarray = None
    closure: object = None
    wall: object = None
    coupled: bool = False
    shape: object = None
    G: object = None
    P: np.ndarray = _rows()
    L: np.ndarray = _rows()
    S: np.ndarray = _rows()
    T: np.ndarray = _rows()
    Phi: np.ndarray = _rows()
    Phic: np.ndarray = _rows()
    chi_m: np.ndarray = _rows()
    dchi_m: np.ndarray = _rows()
    chi: np.ndarray = _rows(chi_state=True)
    dchi: np.ndarray = _rows(chi_state=True)
    gfun: np.ndarray = _rows(chi_state=True)
    Gc: np.ndarray = _rows(chi_state=True)
    G1: np.ndarray = _rows(chi_state=True)
    W0: np.ndarray = _rows()
    W1: np.ndarray = _rows()
    dW: np.ndarray = _rows()
    Wcap: np.ndarray = _rows()
    W0_layer: np.ndarray = _rows()  # zero-width bending layers only
    W1_layer: np.ndarray = _rows()
    coupling_scale: np.ndarray = _rows()  # coupled wall: continuation in the coupling strength
    chi_c: np.ndarray = _rows(chi_state=True)  # coupled wall: the porosity-driven part of chi
    dchi_c: np.ndarray = _rows(chi_state=True)
    bending_op: object = None  # coupled wall: sliced by its own take()

    @classmethod
    def level(cls, N, g, wall, closure, rtol, bending, layers=None, shape=None, ends=None) -> "_Problem":
        """The problem at ``N`` nodes for the points of groups ``g``.

        ``shape`` (the wall on these nodes) and ``ends`` (:func:`_end_values` of ``g``) may be given when
        already known: they do not change with the resolution but for the nodes.
        """
        z = cheb.nodes(N)
        P, L, S, T, Phi = g.P, g.L, g.S, g.T, g.Phi
        G = closure.G(Phi)
        if shape is None:
            shape = wall.shape(z, P, L, S, T, G, bending=bending, rtol=rtol)
        Phic = Phi[:, None]
        pb = cls(N=N, z=z, closure=closure, wall=wall, coupled=isinstance(wall, CoupledWall), shape=shape, G=G,
                 P=P, L=L, S=S, T=T, Phi=Phi, Phic=Phic, chi_m=shape.chi, dchi_m=shape.dchi)
        pb.set_chi(pb.chi_m, pb.dchi_m)
        pb.W0, pb.W1, pb.dW, pb.Wcap = _end_values(g, closure) if ends is None else ends
        if shape.chi_outlet is not None:  # zero-width bending layers: jumps of W at the collars
            if layers is None:
                layers = (layer_map(pb.W0, shape.chi_outlet, Phi, closure, rtol),
                          layer_map(pb.W1, shape.chi_inlet, Phi, closure, rtol))
            pb.W0_layer, pb.W1_layer = layers
            pb.dW = pb.dW + (pb.W1_layer - pb.W1) - (pb.W0_layer - pb.W0)
            pb.W0 = pb.W0_layer
        return pb

    def take(self, rows) -> "_Problem":
        """The same level for a subset of its points (arrays sliced, nothing recomputed)."""
        sliced = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None and f.metadata.get("rows"):
                sliced[f.name] = v[rows]
        if self.bending_op is not None:
            sliced["bending_op"] = self.bending_op.take(rows)
        return replace(self, **sliced)

    def put_chi_state(self, rows, sub: "_Problem") -> None:
        """Copy the wall state (chi and what derives from it) of ``sub``, solved for ``rows``, back."""
        n = self.P.shape[0]
        for f in fields(self):
            if not f.metadata.get("chi_state"):
                continue
            v = getattr(sub, f.name)
            if v is None:
                continue
            if getattr(self, f.name) is None:
                setattr(self, f.name, np.zeros((n,) + v.shape[1:]))
            getattr(self, f.name)[rows] = v

    def set_chi(self, chi, dchi):
        self.chi, self.dchi = chi, dchi
        self.gfun = (1.0 + chi) ** -4
        self.Gc = cheb.cumint(self.gfun)
        self.G1 = self.Gc[:, -1]

    def phi_of(self, W, guess=None, nonnegative=False):
        """Porosity of ``W`` (clipped at the closure's ``W_min`` unless the caller says it is above already)."""
        if not nonnegative:
            W = np.maximum(W, self.closure.W_min)
        return self.closure.W_inverse(W, self.Phic, guess)

    def kernel(self, phi):
        """``k = chi' dc/dW = chi' c'(phi) / a(phi)`` (finite as phi -> 0)."""
        return self.closure.dc_over_a(phi, self.Phic) * self.dchi

    def update_coupled_chi(self, phi):
        """chi = chi_membrane + B[2G (phi - Phi)/(1 - Phi)] (one step of the fixed point on chi)."""
        if self.bending_op is None:
            self.bending_op = BendingOperator(self.N, self.S, self.T, self.G)
        h = 2.0 * self.G * (phi - self.Phic) / (1.0 - self.Phic)
        scale = self.coupling_scale
        self.chi_c, self.dchi_c = self.bending_op(h if scale is None else scale[:, None] * h)
        self.set_chi(self.chi_m + self.chi_c, self.dchi_m + self.dchi_c)


def _end_values(g, closure):
    """``W0 = W(varphi)``, ``W1 = W(Phi)``, ``dW = W1 - W0`` and ``Wcap = W(phi_cap)`` of the points ``g``
    (``phi_cap``: :data:`PHI_MAX`, or the law's stress peak below it)."""
    load = g.P + g.L
    Phi = g.Phi
    cap = np.broadcast_to(closure.phi_cap(Phi), Phi.shape)
    W0, W1, Wcap = closure.W(np.stack([closure.outlet_porosity(load, Phi), Phi, cap]), Phi)
    return W0, W1, closure.delta_W(load, Phi), Wcap


def _take_shape(shape: WallShape, rows, step: int = 1) -> WallShape:
    """The wall ``shape`` for the points ``rows`` (``None``: all), on every ``step``-th node (nested grids)."""
    cols = slice(None, None, step)
    if rows is None:
        sel = lambda a: a if a is None else a[:, cols]
        pick = lambda a: a
    else:
        sel = lambda a: a if a is None else a[rows, cols]
        pick = lambda a: a if a is None else a[rows]
    return WallShape(sel(shape.chi), sel(shape.dchi), sel(shape.d2chi), pick(shape.treatment),
                     pick(shape.chi_outlet), pick(shape.chi_inlet), shape.warnings)


def layer_map(W_start, chi_jump, Phi, closure, rtol: float = 1e-10, steps: int = 32):
    """Carry ``W`` across a zero-width bending layer: ``dW/dchi = c(phi(W))`` from chi = 0 to ``chi_jump``.

    Inside a layer of vanishing width the ``Q`` term integrates to nothing, so ``W - int c dchi`` is
    conserved (the ``T -> 0`` limit of the clamped membrane). Classical RK4 in ``chi``, with the number
    of steps doubled until two results agree to ``1e-3 rtol`` (then Richardson-extrapolated).
    """
    W_start = np.asarray(W_start, dtype=float)
    h_total = np.asarray(chi_jump, dtype=float)
    f = lambda w: closure.c(closure.W_inverse(np.maximum(w, closure.W_min), Phi), Phi)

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

    cap = closure.W(np.broadcast_to(closure.phi_cap(Phi), np.shape(h_total)), Phi)
    coarse = rk4(steps)
    while True:
        fine = rk4(2 * steps)
        blown = ~np.isfinite(fine) | (fine > cap)  # porosity reaches PHI_MAX inside the layer
        close = np.abs(fine - coarse) <= 1e-3 * rtol * np.abs(fine)
        if np.all(close | blown) or steps >= 4096:
            return np.where(blown, np.inf, fine + (fine - coarse) / 15.0)
        coarse, steps = fine, 2 * steps


def _evaluate(pb: _Problem, V, phi_guess=None):
    """Residual of the Volterra system at ``V``: returns ``Q, phi, R, bad`` (bad: W left [0, Wcap])."""
    Q = (V[:, -1] - pb.dW) / pb.G1
    W = pb.W0[:, None] + V - Q[:, None] * pb.Gc
    finite = np.isfinite(W)
    bad = W.max(axis=1) > pb.Wcap
    floor = pb.closure.W_min
    if finite.all():
        W = np.minimum(np.maximum(W, floor), pb.Wcap[:, None])
    else:
        bad |= ~finite.all(axis=1)
        W = np.where(finite, np.clip(W, floor, pb.Wcap[:, None]), 0.0)
    phi = pb.phi_of(W, phi_guess, nonnegative=True)
    R = V - cheb.cumint(pb.closure.c(phi, pb.Phic) * pb.dchi)
    return Q, phi, R, bad


def _newton_step(pb: _Problem, phi, R):
    """Newton direction ``dV`` for the residual ``R`` at porosity ``phi`` (non-finite entries set to 0)."""
    J = cheb.cumint
    k = pb.kernel(phi)
    E = np.minimum(np.maximum(J(k), -600.0), 600.0)
    eE, ek = np.exp(E), np.exp(-E) * k  # (I - J k)^(-1) f = f + e^E J[e^(-E) k f]
    y1 = -R + eE * J(ek * -R)
    f2 = J(k * pb.Gc)
    y2 = f2 + eE * J(ek * f2)
    dQ = y1[:, -1] / (pb.G1 + y2[:, -1])
    dV = y1 - dQ[:, None] * y2
    finite = np.isfinite(dV)
    return dV if finite.all() else np.where(finite, dV, 0.0)


def _line_search(sp: _Problem, state, dV, step_max, tol, max_halvings):
    """Halve each point's Newton step ``dV`` until it keeps the porosity below ``PHI_MAX`` and lowers
    the residual by a quarter of the step length (or the step is below ``tol``).

    ``state = (V, phi, R, Q, rn)`` of the points is updated in place where a step is accepted. Returns
    ``lam`` (the step length taken) and ``pending`` (points where no step was accepted).
    """
    Va, phia, Ra, Qa, rna = state
    n = Va.shape[0]
    lam = np.ones(n)
    # the full step for every point first (lam = 1: nothing to scale or index; a single point's usual case)
    Vt = Va + dV
    Qt, phit, Rt, badt = _evaluate(sp, Vt, phia)
    rnt = np.abs(Rt).max(axis=1)
    accept = ~badt & ((rnt <= 0.75 * rna) | (step_max <= tol))
    if accept.all():
        Va[:], phia[:], Ra[:], Qa[:], rna[:] = Vt, phit, Rt, Qt, rnt
        return lam, ~accept
    Va[accept], phia[accept], Ra[accept] = Vt[accept], phit[accept], Rt[accept]
    Qa[accept], rna[accept] = Qt[accept], rnt[accept]
    pending = ~accept
    lam[pending] *= 0.5
    for _bt in range(max_halvings):
        rows = np.flatnonzero(pending)
        spr = sp if rows.size == n else sp.take(rows)
        Vt = Va[rows] + lam[rows, None] * dV[rows]
        Qt, phit, Rt, badt = _evaluate(spr, Vt, phia[rows])
        rnt = np.abs(Rt).max(axis=1)
        small = lam[rows] * step_max[rows] <= tol[rows]
        accept = ~badt & ((rnt <= (1.0 - 0.25 * lam[rows]) * rna[rows]) | small)
        acc = rows[accept]
        Va[acc], phia[acc], Ra[acc], Qa[acc], rna[acc] = Vt[accept], phit[accept], Rt[accept], Qt[accept], rnt[accept]
        pending[acc] = False
        if not pending.any():
            break
        lam[pending] *= 0.5
    return lam, pending


def _coupled_update(pb: _Problem, sp: _Problem, act, V, phi, whole: bool):
    """The coupled wall's fixed-point step: chi from the new porosity, then ``Q, phi, R, rn`` again;
    the sub-problem ``sp`` of points ``act`` hands its wall state back to ``pb``."""
    sp.update_coupled_chi(phi)
    Q, phi, R, _ = _evaluate(sp, V, phi)
    if not whole:
        pb.put_chi_state(act, sp)
    return Q, phi, R, np.max(np.abs(R), axis=1)


def _newton(pb: _Problem, V, tol, max_iter=40, max_halvings=6):
    """Damped Newton on the Volterra system with ``Q`` eliminated.

    A step is halved (up to ``max_halvings`` times) until the porosity stays below ``PHI_MAX`` and the
    residual decreases; an accepted full step costs one evaluation, as plain Newton. For the coupled
    wall ``chi`` is updated from the new porosity after every step (a fixed point on ``chi`` around
    Newton on ``V``). Converged points leave the working set, and a point whose residual has not
    fallen by 10% over five iterations is given up (it goes to the robust path).
    Returns ``V, Q, phi, iterations, converged``.
    """
    n = V.shape[0]
    tol = np.asarray(tol, dtype=float)
    if tol.shape != (n,):
        tol = np.broadcast_to(tol, (n,))
    if pb.coupled:
        max_iter = 3 * max_iter  # the fixed point on chi converges linearly
    V = np.array(V, dtype=float)
    it = np.zeros(n, dtype=int)
    done = np.zeros(n, dtype=bool)
    failed = np.zeros(n, dtype=bool)
    Q, phi, R, bad = _evaluate(pb, V)
    if pb.coupled:
        pb.update_coupled_chi(phi)
        Q, phi, R, bad = _evaluate(pb, V, phi)
    rn = np.abs(R).max(axis=1)
    history = [rn.copy()]
    for k in range(max_iter):
        live = ~(done | failed)
        whole = n > 0 and bool(live.all())
        if whole:  # every point still iterates (a single point always does): work on the arrays themselves
            act, sp = None, pb
            Va, phia, Ra, Qa, rna, tola = V, phi, R, Q, rn, tol
        else:
            act = np.flatnonzero(live)
            if act.size == 0:
                break
            sp = pb.take(act)
            Va, phia, Ra, Qa, rna, tola = V[act], phi[act], R[act], Q[act], rn[act], tol[act]
        dV = _newton_step(sp, phia, Ra)
        step_max = np.abs(dV).max(axis=1)
        lam, pending = _line_search(sp, (Va, phia, Ra, Qa, rna), dV, step_max, tola, max_halvings)
        floor = ROUNDING * np.abs(Va).max(axis=1)  # below it a step is rounding noise
        newly_done = ~pending & (lam == 1.0) & (step_max <= np.maximum(tola, floor))
        if pb.coupled:
            Qa, phia, Ra, rna = _coupled_update(pb, sp, act, Va, phia, whole)
            newly_done &= rna <= np.maximum(tola, floor)
        if whole:
            phi, R, Q, rn = phia, Ra, Qa, rna
            done |= newly_done
            failed |= pending
            it += 1
        else:
            V[act], phi[act], R[act], Q[act], rn[act] = Va, phia, Ra, Qa, rna
            done[act] |= newly_done
            failed[act] |= pending
            it[act] += 1
        history.append(rn.copy())
        if k >= 5:
            failed |= ~done & (rn > 0.9 * history[-6])
    ok = done & ~failed & np.isfinite(Q)
    return V, Q, phi, it, ok


#: Largest number of nodes the march of :func:`_shoot` steps over.
MARCH_MAX = 256


def _march(pb: _Problem, Q):
    """Integrate ``W' = c(phi) chi' - Q (1+chi)^-4`` from the outlet with RK4 along the nodes.

    Returns ``W(1)`` (``inf`` where the porosity passes ``PHI_MAX`` on the way) and ``W`` at the nodes.
    Fourth order on the clustered nodes (midpoint values by spectral interpolation): accurate enough
    to bracket ``Q`` and to start Newton from, robust however nonlinear the problem is. ``c(W)`` is the
    closure's :meth:`~beadflow.model.laws.Closure.c_of_W` (for the paper's closure a spline).

    Above :data:`MARCH_MAX` nodes the march runs on the nested nodes of that order (its cost is the loop
    over the nodes; the bracket only starts Newton, which works on all of them) and ``W`` is resampled.
    """
    step = max(pb.N // MARCH_MAX, 1)
    N = pb.N // step
    dchi, gfun = pb.dchi[:, ::step], pb.gfun[:, ::step]
    Mid = cheb.midpoint_matrix(N)
    dchi_m, g_m = dchi @ Mid, gfun @ Mid
    h = np.diff(pb.z[::step])
    Phi = pb.Phi
    cap = pb.Wcap
    W = pb.W0.copy()
    out = np.empty((Q.size, N + 1))
    out[:, 0] = W
    blow = np.zeros(Q.size, dtype=bool)
    c_of = pb.closure.c_of_W(Phi, cap)
    for j in range(N):
        hj = h[j]
        k1 = c_of(W) * dchi[:, j] - Q * gfun[:, j]
        k2 = c_of(W + 0.5 * hj * k1) * dchi_m[:, j] - Q * g_m[:, j]
        k3 = c_of(W + 0.5 * hj * k2) * dchi_m[:, j] - Q * g_m[:, j]
        k4 = c_of(W + hj * k3) * dchi[:, j + 1] - Q * gfun[:, j + 1]
        W = W + hj / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        blow |= ~np.isfinite(W) | (W > cap)
        W = np.where(np.isfinite(W), np.minimum(np.maximum(W, pb.closure.W_min), cap), cap)
        out[:, j + 1] = W
    if step > 1:
        out = cheb.resample(out, pb.N)
    return np.where(blow, np.inf, W), out


def _shoot(pb: _Problem, Q_guess, qtol=1e-6, edge_tol=1e-4, K=16, max_rounds=40):
    """Bracket ``Q`` where Newton failed, using that ``W(1; Q)`` decreases monotonically with ``Q``.

    ``f(Q) = W(1; Q) - W(Phi)`` (the inlet value, after a zero-width layer if bending is off). ``f(0) <= 0``
    is needed (else the flow would have to run backwards); making ``Q`` more negative raises ``f`` until
    the porosity reaches ``PHI_MAX`` on the way (``f = inf``). A steady state exists when a finite
    ``f >= 0`` is found before that edge (located to ``edge_tol`` relative: a root closer to it than
    that has the porosity within a hair of ``PHI_MAX`` and is treated as none); the root is bracketed to
    ``qtol``, enough for Newton to finish from.

    Each round marches ``K`` values of ``Q`` per point at once (one march of ``K`` rows costs about what
    one of a single row does: its cost is the loop over the nodes): from ``0`` outwards by doublings
    while the bracket is open, then ``K`` points inside it, so that it shrinks ``K + 1``-fold a round.
    Returns ``Q, W at the nodes, exists``.
    """
    target = pb.W1 if pb.shape.chi_inlet is None else pb.W1_layer
    n = Q_guess.size
    rep = pb.take(np.repeat(np.arange(n), K))
    lo0 = -np.maximum(np.abs(Q_guess), pb.dW / pb.G1)
    hi = np.zeros(n)  # finite f(hi) <= 0
    lo = np.full(n, -np.inf)  # f(lo) >= 0 (bracketed) or not finite (the porosity blew up)
    bracketed = np.zeros(n, dtype=bool)
    exists = np.ones(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    inside = np.linspace(0.0, 1.0, K + 2)[1:-1]
    doubling = 2.0 ** np.arange(K)
    for rnd in range(max_rounds):
        open_ = ~np.isfinite(lo)
        base = np.where(rnd == 0, lo0, 2.0 * hi)
        C = np.where(open_[:, None], base[:, None] * doubling, hi[:, None] + (lo - hi)[:, None] * inside)
        if rnd == 0:
            C[:, 0] = 0.0
        C[done] = hi[done, None]
        f = (_march(rep, C.ravel())[0].reshape(n, K) - target[:, None])
        stop = ~np.isfinite(f) | (f >= 0)
        if rnd == 0:  # f(0) must be finite and <= 0
            bad0 = ~done & stop[:, 0] & ~((f[:, 0] == 0))
            exists[bad0], done[bad0] = False, True
            stop[:, 0] = False
        hit = stop.any(axis=1)
        k = np.argmax(stop, axis=1)
        rows = np.arange(n)
        upd = ~done & hit
        prev = np.where(k > 0, C[rows, np.maximum(k - 1, 0)], hi)
        hi = np.where(upd, prev, np.where(~done & ~hit, C[:, -1], hi))
        lo = np.where(upd, C[rows, k], lo)
        bracketed = np.where(upd, np.isfinite(f[rows, k]), bracketed)
        width = np.abs(hi - lo)
        fine = upd & bracketed & (width <= qtol * np.abs(lo))
        # (with no finite f < 0 found away from Q = 0, hi stays 0 and the width is |lo|: there the edge is
        # located once within edge_tol of the start's scale |lo0| of Q = 0)
        edge = ~done & ~bracketed & np.isfinite(lo) & ((width <= edge_tol * np.abs(lo))
                                                       | ((hi == 0) & (width <= edge_tol * np.abs(lo0))))
        exists[edge] = False
        gave_up = ~done & ~np.isfinite(lo) & (rnd >= 3)  # 2^(4K) beyond the start and still f < 0
        exists[gave_up] = False
        done |= fine | edge | gave_up
        if done.all():
            break
    exists &= bracketed
    Q = np.where(exists, 0.5 * (lo + hi), Q_guess)
    Wz = np.zeros((n, pb.N + 1))  # only a point with a steady state has a profile to start Newton from
    e = np.flatnonzero(exists)
    if e.size:
        Wz[e] = _march(pb if e.size == n else pb.take(e), Q[e])[1]
    return Q, Wz, exists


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


def _resolutions(rtol, n_max, fixed_N):
    """The ladder of Chebyshev orders: ``N_START`` (twice that below rtol 1e-6) doubling up to ``n_max``, or
    ``fixed_N // 2, fixed_N`` for a fixed resolution."""
    if fixed_N is not None:
        return [max(fixed_N // 2, 4), fixed_N]
    out, N = [], (N_START if rtol >= 1e-6 else 2 * N_START)
    while N <= n_max:
        out.append(N)
        N *= 2
    return out


@dataclass(eq=False)
class _Ladder:
    """The state of the resolution ladder over the points of ``g`` (what carries from one level to the next)."""

    g: object
    ctx: object
    levels: list
    out: MethodResult
    layers: tuple = None  # zero-width bending layers: the same at every level
    ends: tuple = None
    active: np.ndarray = None
    hard_tries: np.ndarray = None
    prev_Q: np.ndarray = None
    prof_level: np.ndarray = None  # N of each point's last converged profile (0: none)
    store: dict = field(default_factory=dict)
    next_shape: tuple = None  # (points, wall shape on the next level's nodes): the grids nest
    prev_V: np.ndarray = None  # rows aligned with `active`, on the previous level's nodes
    prev_chi: tuple = None  # coupled wall: the porosity-driven part of chi, likewise
    has_prev: np.ndarray = None
    handed: list = field(default_factory=list)  # (points, the fallback's answer for them)


def ladder(g, ctx) -> MethodResult:
    """The Kirchhoff method for the flattened groups ``g``: resolution doubling until two flow rates agree
    to ``ctx.rtol`` (or ``ctx.resolution`` and half of it).

    Points Newton cannot converge once resolved go to the declared fallback ``ctx.hand_off`` (the u form)
    where it applies and is not driven by the bed's weight alone (``P > 1e-3 L``); what it does not decide,
    and every hard point without it, is bracketed by marching (:func:`_hard_points`).
    """
    n = g.size
    if not ctx.wall.deformable:
        raise ValueError("the rigid wall has a closed form (beadflow.model.steady.rigid)")
    st = _Ladder(g=g, ctx=ctx, levels=_resolutions(ctx.rtol, ctx.max_nodes or N_MAX, ctx.resolution),
                 out=MethodResult.empty(n), ends=_end_values(g, ctx.closure), active=np.arange(n),
                 hard_tries=np.zeros(n, dtype=int), prev_Q=np.full(n, np.nan), prof_level=np.zeros(n, dtype=int),
                 has_prev=np.zeros(n, dtype=bool))
    st.out.Q[:] = 0.0
    if not ctx.bending:
        pb0 = _Problem.level(2, g, ctx.wall, ctx.closure, ctx.rtol, ctx.bending)
        st.layers = (pb0.W0_layer, pb0.W1_layer)
    for level, N in enumerate(st.levels):
        if st.active.size == 0 or not _level(st, level, N):
            break
    out = st.out
    out.profiles = [(cheb.nodes(N), idx[sel], phi[sel], chi[sel]) for N, (idx, phi, chi) in sorted(st.store.items())
                    if (sel := st.prof_level[idx] == N).any()]
    for ids, r in st.handed:
        out = out.merge(ids, r)
    return out


def _level_problem(st, level, N, sub):
    """The problem at ``N`` nodes for the active points, the wall shape computed for two levels at once."""
    ctx, active, whole = st.ctx, st.active, st.active.size == st.g.size
    shape = None
    if st.next_shape is not None:  # computed on these nodes at the previous level
        pts, sh = st.next_shape
        st.next_shape = None
        shape = sh if np.array_equal(pts, active) else _take_shape(sh, np.searchsorted(pts, active))
    elif level + 1 < len(st.levels) and st.levels[level + 1] == 2 * N:
        # the wall on the next level's nodes now (one call for two levels): every other node is this level's
        sh = ctx.wall.shape(cheb.nodes(2 * N), sub.P, sub.L, sub.S, sub.T, ctx.closure.G(sub.Phi),
                            bending=ctx.bending, rtol=ctx.rtol)
        st.next_shape = (active, sh)
        shape = _take_shape(sh, None, 2)
    layers = None if st.layers is None else (st.layers[0][active], st.layers[1][active])
    pb = _Problem.level(N, sub, ctx.wall, ctx.closure, ctx.rtol, ctx.bending, layers, shape=shape,
                        ends=tuple(e if whole else e[active] for e in st.ends))
    for w in pb.shape.warnings or []:
        if w not in st.out.warnings:
            st.out.warnings.append(w)
    return pb, layers


def _start_V(st, pb, N):
    """Newton's start: the coarser level's solution where there is one, else ``W`` linear in ``G``."""
    if pb.coupled and st.prev_chi is not None and st.has_prev.all():
        # carry the coupled part of chi over from the coarser level (the fixed point then starts close)
        pb.chi_c, pb.dchi_c = cheb.resample(st.prev_chi[0], N), cheb.resample(st.prev_chi[1], N)
        pb.set_chi(pb.chi_m + pb.chi_c, pb.dchi_m + pb.dchi_c)
    if st.prev_V is not None and st.has_prev.all():
        return cheb.resample(st.prev_V, N)
    phi_r = pb.phi_of(pb.W0[:, None] + pb.dW[:, None] * pb.Gc / pb.G1[:, None])
    V0 = cheb.cumint(st.ctx.closure.c(phi_r, pb.Phic) * pb.dchi)
    if st.prev_V is not None and st.has_prev.any():
        V0[st.has_prev] = cheb.resample(st.prev_V[st.has_prev], N)
    return V0


def _level(st, level, N) -> bool:
    """One level of the ladder for the active points; ``False`` once the ladder ends."""
    g, ctx, active, out = st.g, st.ctx, st.active, st.out
    sub = g if active.size == g.size else g.take(active)
    pb, layers = _level_problem(st, level, N, sub)
    scale = np.maximum(np.abs(pb.dW), 1e-300)
    tol = np.maximum(min(1e-3 * ctx.rtol, 1e-6) * scale, 1e-15 * scale)
    V0 = _start_V(st, pb, N)
    blown = ~np.isfinite(pb.dW)
    if blown.any():  # a zero-width layer already needs phi > PHI_MAX: no steady state
        pb.dW = np.where(blown, 1.0, pb.dW)
        pb.W0 = np.where(np.isfinite(pb.W0), pb.W0, 0.0)
    V, Q, phi, it, ok = _newton(pb, V0, tol)
    ok &= ~blown
    nosol = blown.copy()
    last = N == st.levels[-1]
    decided = np.zeros(active.size, dtype=bool)  # by the fallback
    hard = np.zeros(active.size, dtype=bool)
    if not ok.all():
        resolved = (N >= 64) & (N >= 8.0 * np.sqrt(np.minimum(sub.Omega(ctx.closure.G(sub.Phi)), 1e6)))
        hard = ~ok & ~blown & (resolved | last)
        # well-posed up to the edge of existence: the fallback (the u form) decides; points driven by the
        # bed's weight alone (P much below L) have no edge in P to lean on: there the march decides
        to_u = hard & (sub.P > 1e-3 * sub.L)
        if ctx.hand_off is not None and to_u.any():
            ids = active[to_u]
            r = ctx.hand_off(g.take(ids))
            got = r.status != "not-converged"
            st.handed.append((ids[got], r.take(np.flatnonzero(got))))
            decided[np.flatnonzero(to_u)[got]] = True
            hard &= ~decided
    st.hard_tries[active[hard]] += 1
    if hard.any():
        bad = np.flatnonzero(hard)
        V[bad], Q[bad], phi[bad], itb, ok[bad], exists = _hard_points(
            pb_factory=lambda idx: _Problem.level(N, sub.take(idx), ctx.wall, ctx.closure, ctx.rtol, ctx.bending,
                                                  None if layers is None else (layers[0][idx], layers[1][idx])),
            bad=bad, Q=Q[bad], tol=tol[bad])
        it[bad] += itb
        nosol[bad] = ~exists
    # a point the robust path could not converge at two resolutions will not converge at finer ones
    stuck = hard & ~ok & ~nosol & (st.hard_tries[active] >= 2)
    out.iterations[active] += it
    Qmag = -Q
    est = np.abs(Qmag - st.prev_Q[active]) / np.maximum(np.abs(Qmag), 1e-300)
    est = np.where(Qmag == 0, 0.0, np.maximum(est, EST_FLOOR))
    if ctx.resolution is not None and level == 0:
        final = np.zeros(active.size, dtype=bool)
    else:
        final = ok & ((est <= ctx.rtol) | (ctx.resolution is not None))
    idx_ok = active[ok]
    out.Q[idx_ok], out.nodes[idx_ok], out.est[idx_ok] = Qmag[ok], N, est[ok]
    out.treatment[idx_ok] = pb.shape.treatment[ok]
    st.prev_Q[idx_ok] = Qmag[ok]
    st.prof_level[idx_ok] = N
    st.store[N] = (idx_ok, phi[ok], pb.chi[ok])
    out.status[active[final]] = "ok"
    out.status[active[nosol]] = "no-steady-state"
    none_yet = active[nosol & (st.prof_level[active] == 0)]
    out.nodes[none_yet] = N
    keep = ~final & ~nosol & ~stuck & ~decided
    if last:
        return False
    st.active = active[keep]
    st.prev_V = V[keep]
    st.has_prev = ok[keep]
    st.prev_chi = (pb.chi_c[keep], pb.dchi_c[keep]) if pb.coupled and pb.chi_c is not None else None
    return True


def _hard_points(pb_factory, bad, Q, tol):
    """Points Newton could not converge: bracket Q by marching, polish by Newton, continuation last.

    For the coupled wall the march cannot follow chi (it depends on the whole porosity profile): the
    simplified membrane problem is solved this way first, and its solution is carried to the coupled
    one by Newton, then if need be by continuation in the strength of the porosity forcing.
    Returns ``V, Q, phi, iterations, converged, exists`` for the points ``bad``.
    """
    pb = pb_factory(bad)
    if pb.coupled:
        pb.coupled = False  # the simplified membrane first
        pb.set_chi(pb.chi_m, pb.dchi_m)
    Qs, Wz, exists = _shoot(pb, Q)
    n = bad.size
    V, Qb, phi = np.zeros_like(Wz), Qs.copy(), np.zeros_like(Wz)
    it, ok = np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
    e = np.flatnonzero(exists)  # Newton polishes the bracketed roots only
    if e.size:
        pe = pb if e.size == n else pb.take(e)
        V[e], Qb[e], phi[e], it[e], ok[e] = _newton(pe, Wz[e] - pe.W0[:, None] + Qs[e, None] * pe.Gc, tol[e])
    retry = exists & ~ok
    if np.any(retry):
        r = np.flatnonzero(retry)
        pb_r = pb_factory(bad[r])
        if pb_r.coupled:
            pb_r.coupled = False
            pb_r.set_chi(pb_r.chi_m, pb_r.dchi_m)
        Vr, Qr, phir, itr, okr = _continuation(pb_r, tol[r])
        V[r], Qb[r], phi[r], it[r], ok[r] = Vr, Qr, phir, it[r] + itr, okr
    if pb_factory(bad[:1]).coupled and np.any(ok):
        c = np.flatnonzero(ok)
        Vc, Qc, phic, itc, okc = _coupling_continuation(pb_factory(bad[c]), V[c], tol[c])
        V[c], Qb[c], phi[c], it[c] = Vc, Qc, phic, it[c] + itc
        ok[c] = okc
    return V, Qb, phi, it + 1, exists & ok, exists


def _coupling_continuation(pb: _Problem, V, tol, min_step=1.0 / 64):
    """From the simplified-membrane solution ``V`` to the coupled one: the forcing ``2G (phi - Phi)/(1-Phi)``
    is scaled by ``s`` from 0 to 1 (a full step first), halving the step where Newton fails."""
    n = V.shape[0]
    s_ok = np.zeros(n)
    ds = np.ones(n)
    V_ok = V.copy()
    Q_ok = np.zeros(n)
    phi_ok = np.zeros_like(V)
    it = np.zeros(n, dtype=int)
    reached = np.zeros(n, dtype=bool)
    for _ in range(40):
        act = np.flatnonzero(~reached & (ds >= min_step))
        if act.size == 0:
            break
        sp = pb.take(act)
        s_try = np.minimum(s_ok[act] + ds[act], 1.0)
        sp.coupling_scale = s_try
        sp.bending_op = None
        Va, Qa, phia, ita, oka = _newton(sp, V_ok[act], tol[act], max_iter=30)
        it[act] += ita
        good = act[oka]
        V_ok[good], Q_ok[good], phi_ok[good] = Va[oka], Qa[oka], phia[oka]
        s_ok[good] = s_try[oka]
        reached[good] = s_try[oka] >= 1.0
        ds[act[~oka]] *= 0.5
    return V_ok, Q_ok, phi_ok, it, reached
