"""Finite volumes of one column: grid, closure, wall, fluxes and their Jacobian, the discrete steady state."""
from __future__ import annotations

import numpy as np

from beadflow.errors import SolverError
from beadflow.model import chebyshev as cheb
from beadflow.model.laws.closure import _ONE
from beadflow.model.wall import bending_response

#: Default number of finite-volume cells (faces at the Chebyshev nodes of this order).
N_DEFAULT = 256
RTOL_DEFAULT = 1e-6
#: Gauss-Legendre points per interval for the deformable wall's integrals. Against 6 points, on 96-256 cells at
#: rtol 1e-10: the example sleeve's six steps, a soft membrane's (S = 0.5) steps up and down and the coupled wall's
#: moved by at most 4e-9 of the flow; a stiff membrane's step from rest to P = 100 (its outlet porosity Phi/200)
#: by 1.6e-7. The arrays at the points are most of the flux function's arithmetic.
GAUSS_POINTS = 4


class _Column:
    """Finite-volume discretisation of one column: grid, closures, wall and the flux/Jacobian kernels.

    Faces at the Chebyshev nodes, unknowns at the cell centres ``zc``. The flux across the interval
    ``I_f`` between neighbouring centres (or a boundary and the first centre) is the one that is exact
    for a steady state with ``c`` linear on it: integrating ``W' = c chi' - Q (1+chi)^-4`` over ``I_f``,

        F_f = [ cbar_f (chi(right) - chi(left)) - (W(right) - W(left)) ] / int_{I_f} (1 + chi)^-4 dz,

    with ``phi`` linear on ``I_f`` and the integrals by Gauss-Legendre (:data:`GAUSS_POINTS`): the numerator as
    ``int (c chi' - a phi') dz`` at the same points where the closure's ``a`` is analytic on ``[0, 1)``
    (:attr:`~beadflow.model.laws.closure.Closure.a_analytic`, the paper's closure), ``int c chi' dz`` less the
    closure's ``W_difference`` otherwise. Rigid wall: ``F_f = -Delta W / |I_f|`` (exact at steady state).
    """

    def __init__(self, N, g, wall, closure, chi_rtol=1e-10):
        self.N = N
        self.zf = cheb.nodes(N)
        self.zc = 0.5 * (self.zf[1:] + self.zf[:-1])
        self.h = np.diff(self.zf)
        self.zx = np.concatenate([[0.0], self.zc, [1.0]])
        self.d = np.diff(self.zx)
        self.neg_d = -self.d
        self.L, self.S, self.T, self.Phi = float(g.L), float(g.S), float(g.T), float(g.Phi)
        self.closure, self.wall = closure, wall
        self._Phi, self._omPhi = np.array(self.Phi), np.array(1.0 - self.Phi)  # 0-d: cheaper ufunc operands
        self.G = float(closure.G(self.Phi))
        self.coupled = wall.coupled
        self.deformable = wall.deformable
        Phi = self.Phi
        self.W_in = float(closure.W(Phi, Phi))
        self.c_in = float(closure.c(Phi, Phi))
        self.warnings = []
        # the integrator's ordering [V_out, cells, V_in]: where the volumes sit (more than one pair for a stack)
        self.y_out, self.y_in, self.pin_in, self.pin_out = np.array([0]), np.array([N + 1]), None, None
        if not self.deformable:
            return
        gx, gw = np.polynomial.legendre.leggauss(GAUSS_POINTS)
        # quadrature points in rows, intervals in columns: sums over the points are sums of rows
        self.qw = 0.5 * gw[:, None] * self.d[None, :]  # (points, N+1)
        self.qwc, self.qwa = closure.ca_weights(Phi, self.qw, self.qw / self.d)  # the weights of c chi' and a phi'
        self.zq = self.zx[None, :-1] + 0.5 * (gx[:, None] + 1.0) * self.d[None, :]
        # chi is linear in (P, L): chi = P chi_P + L chi_L (+ the porosity response for the coupled wall)
        z_all = np.concatenate([self.zx, self.zq.ravel()])
        one = np.ones(1)
        nx = N + 2
        sP = wall.shape(z_all, one, 0 * one, self.S * one, self.T * one, self.G, bending=True, rtol=chi_rtol)
        sL = wall.shape(z_all, 0 * one, one, self.S * one, self.T * one, self.G, bending=True, rtol=chi_rtol)
        self.tau = 0.5 * (gx + 1.0)[:, None]  # position of the quadrature points in their interval (points, 1)
        self.tau_q = np.repeat(self.tau, N + 1, axis=1)  # the same for every interval (a broadcast costs a copy)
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
            nq = self.zq.size
            # chi at zx, chi and chi' at the quadrature points from h in one matrix product (h @ BT), and
            # the quadrature blocks as views of it: (points, N+1, N+1) indexed [point, interval, face]
            BT = np.empty((N + 1, nx + 2 * nq))
            BT[:, :nx] = (cheb.interpolation_matrix(N, self.zx) @ B).T
            BT[:, nx:nx + nq] = (Eq @ B).T
            BT[:, nx + nq:] = (Eq @ dB).T
            self.BT = BT
            self.Bq = BT[:, nx:nx + nq].reshape(N + 1, *self.zq.shape).transpose(1, 2, 0)
            self.dBq = BT[:, nx + nq:].reshape(N + 1, *self.zq.shape).transpose(1, 2, 0)
            Ih = np.zeros((N + 1, N))
            w = (self.zc[1:] - self.zf[1:-1]) / np.diff(self.zc)
            Ih[np.arange(1, N), np.arange(0, N - 1)] = w
            Ih[np.arange(1, N), np.arange(1, N)] = 1.0 - w
            self.Ih = Ih  # the interpolation to the interior faces as a matrix (the Jacobian's dh/dphi)
            self.w_face = (w, 1.0 - w)
            self.hscale = 2.0 * self.G / (1.0 - Phi)

    @classmethod
    def stack(cls, cols):
        """Independent columns of one closure, wall and groups side by side as one system, so that one
        integration carries a run and its error estimate's rerun (one flux evaluation, one step sequence).

        The state is the columns' states one after the other, ``[V_out, cells, V_in]`` each; in between, a
        column's inlet and the next one's outlet are pinned cells (their porosities the boundary values, their
        entries the two volumes), the interval joining them a dummy whose flux nothing uses. The Jacobian
        stays tridiagonal. Not for the coupled wall (whose dense Jacobian would grow as the square).
        """
        first = cols[0]
        if first.coupled:
            raise ValueError("the coupled wall's columns are not stacked")
        st = cls.__new__(cls)
        st.__dict__.update({k: v for k, v in first.__dict__.items() if not isinstance(v, np.ndarray) or v.ndim == 0})

        def join(name, gap):
            parts = []
            for k, c in enumerate(cols):
                if k:
                    parts.append(np.broadcast_to(gap, getattr(c, name).shape[:-1] + (np.shape(gap)[-1],)))
                parts.append(getattr(c, name))
            return np.concatenate(parts, axis=-1)

        st.N = sum(c.N for c in cols) + 2 * (len(cols) - 1)
        st.h = join("h", np.ones(2))  # the pinned cells' widths: placeholders, their rates are the volumes'
        st.d = join("d", np.ones(1))
        st.neg_d = -st.d
        sizes = np.array([c.N + 2 for c in cols])
        st.y_out = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        st.y_in = np.cumsum(sizes) - 1
        st.ends = tuple((int(o), int(i)) for o, i in zip(st.y_out, st.y_in))
        # positions in the porosities (outlet, cells, inlet) of the pinned cells, as ints (a loop over a
        # few ints is cheaper than fancy indexing, per flux evaluation)
        st.pin_in, st.pin_out = tuple(int(i) for i in st.y_in[:-1]), tuple(int(i) for i in st.y_out[1:])
        if first.deformable:
            st.tau = first.tau
            st.tau_q = np.repeat(first.tau, st.N + 1, axis=1)
            st.qw = join("qw", first.qw[:, :1] / first.d[0])  # a unit interval: the dummy's int (1+chi)^-4 is 1
            st.qwc, st.qwa = first.closure.ca_weights(first.Phi, st.qw, st.qw / st.d)
            zero = np.zeros((first.qw.shape[0], 1))
            for name in ("chiP_q", "chiL_q", "dchiP_q", "dchiL_q"):
                setattr(st, name, join(name, zero))
            st.chiP_x = np.concatenate([c.chiP_x for c in cols])
            st.chiL_x = np.concatenate([c.chiL_x for c in cols])
        return st

    # -- state conversions (the state is e = J - 1: J(Phi) = 1, so small compactions keep full precision)
    def delta_of_e(self, e, out=None, tmp=None):
        """``phi - Phi = (1 - Phi) e/(1 + e)`` (into ``out`` if given, ``1 + e`` into ``tmp``): the one conversion
        the fluxes, the end flows and the histories share (the same operations, so their porosities agree to the
        bit)."""
        out = np.divide(e, np.add(e, _ONE, tmp), out)
        out *= self._omPhi
        return out

    def e_of_phi(self, phi):
        return (phi - self.Phi) / (1.0 - phi)

    def outlet(self, P):
        """``(varphi, varphi - Phi, c(varphi))`` at the outlet for the pressure ``P`` (scalar or array)."""
        load = np.asarray(P, dtype=float) + self.L
        gap = self.closure.outlet_gap(load, self.Phi)
        varphi = self.Phi - gap
        if np.ndim(varphi) == 0:
            varphi, gap = float(varphi), float(gap)
        return varphi, -gap, self.closure.c(varphi, self.Phi)

    def load(self, P) -> "_Load":
        """What the pressure alone fixes: the outlet porosity and, for a deformable wall, ``chi`` and ``chi'``
        of its ``(P, L)`` part, with ``int (1 + chi)^-4`` over each interval (the whole ``chi`` but for the
        coupled wall's porosity response). ``P`` scalar, or an array: one load per row of a batch."""
        P = np.asarray(P, dtype=float)
        varphi, d_out, _ = self.outlet(P)
        if not self.deformable:
            return _Load(P, varphi, d_out, None, None, None, None, self.d, None, None)
        Pb = P[..., None, None]
        chix = P[..., None] * self.chiP_x + self.L * self.chiL_x
        chiq = Pb * self.chiP_q + self.L * self.chiL_q
        dchiq = Pb * self.dchiP_q + self.L * self.dchiL_q
        if self.coupled:
            return _Load(P, varphi, d_out, chix, chiq, dchiq, None, None, None, None)
        gq = _inverse_fourth(1.0 + chiq)
        Ig = np.add.reduce(self.qw * gq, axis=-2)
        return _Load(P, varphi, d_out, chix, chiq, dchiq, gq, Ig, *self._weights(dchiq, Ig))

    def _weights(self, dchiq, Ig, j=slice(None)):
        """The weights of ``c`` and ``a`` at the Gauss points of intervals ``j`` (all, or a slice of one), divided by
        ``int (1 + chi)^-4`` (:meth:`_numerator`)."""
        Ig = Ig[..., None, :]
        wc = self.qwc[:, j] * dchiq
        wc /= Ig
        return wc, self.qwa[:, j] / Ig

    def _numerator(self, pq, ddx, wc, wa, pa, pb, Ig, out=None, ddx_q=None):
        """The deformable wall's interval fluxes from the porosities ``pq`` at the Gauss points (points in the
        second last axis), the jumps ``ddx`` and the weights of :meth:`_weights`: ``int (c chi' - a phi') dz`` at
        the points (``a`` analytic), or ``int c chi' dz`` there less ``W(pb) - W(pa)``, over ``int (1 + chi)^-4``
        (``ddx_q``: ``ddx[..., None, :]``, if at hand)."""
        cl = self.closure
        if cl.a_analytic:
            wa = wa * (ddx[..., None, :] if ddx_q is None else ddx_q)
            return np.add.reduce(cl.c_minus_a(pq, self.Phi, wc, wa), axis=-2, out=out)
        V = cl.c(pq, self.Phi)
        V *= wc
        F = np.add.reduce(V, axis=-2, out=out)
        F -= self.delta_W(pa, pb, ddx) / Ig
        return F

    def forcing(self, phi, varphi):
        """The coupled wall's forcing ``h = 2G (phi - Phi)/(1 - Phi)`` at the faces (rows of a batch alike):
        ``phi`` linear between the centres at the interior faces (:attr:`Ih`), ``varphi`` and ``Phi`` at the ends."""
        wl, wr = self.w_face
        hf = np.empty(np.shape(phi)[:-1] + (self.N + 1,))
        inner = hf[..., 1:-1]
        np.multiply(phi[..., :-1], wl, out=inner)
        inner += wr * phi[..., 1:]
        inner -= self.Phi
        inner *= self.hscale
        hf[..., 0] = self.hscale * (varphi - self.Phi)
        hf[..., -1] = 0.0
        return hf

    def wall_state(self, P, phi, varphi, load=None):
        """``chi`` at ``zx`` (outlet, centres, inlet), ``chi``, ``chi'`` and ``(1 + chi)^-4`` at the quadrature
        points, and ``int (1 + chi)^-4`` over each interval (rows of a batch alike)."""
        ld = self.load(P) if load is None else load
        if not self.deformable:
            return np.zeros(np.shape(phi)[:-1] + (self.N + 2,)), None, None, None, self.d
        if not self.coupled:
            return ld.chix, ld.chiq, ld.dchiq, ld.gq, ld.Ig
        hf = self.forcing(phi, varphi)
        nx, nq = self.N + 2, self.zq.size
        X = hf @ self.BT
        chix = ld.chix + X[..., :nx]
        chiq = ld.chiq + X[..., nx:nx + nq].reshape(hf.shape[:-1] + self.zq.shape)
        dchiq = ld.dchiq + X[..., nx + nq:].reshape(hf.shape[:-1] + self.zq.shape)
        gq = _inverse_fourth(1.0 + chiq)
        return chix, chiq, dchiq, gq, np.add.reduce(self.qw * gq, axis=-2)

    def delta_W(self, phi_a, phi_b, dphi):
        """``W(phi_b) - W(phi_a)`` from the endpoints and their difference ``dphi`` (no cancellation)."""
        return self.closure.W_difference(phi_a, phi_b, dphi, self.Phi)

    def fluxes(self, e, P, *, load=None, jac=False, work=None):
        """Signed interval fluxes ``F`` (N+1; negative: towards the outlet) and, if asked, ``dF/de``.

        ``e`` is one state (N) or a batch (K, N) with ``P`` scalar or one per row; ``load`` (from
        :meth:`load`) saves recomputing what ``P`` alone fixes; ``work`` (a :class:`_Work` of ``e``'s shape)
        holds the intermediate arrays, reused from call to call (then ``F`` and ``phi`` are its buffers,
        overwritten by the next call). The Jacobian is for one state only:
        ``(F, phi, lower, upper, dense)`` with ``lower[k] = dF_{k+1}/de_k``, ``upper[k] = dF_k/de_k``
        and ``dense`` the coupled wall's full ``dF/de`` through ``chi`` (None otherwise).
        """
        cl, Phi = self.closure, self.Phi
        ld = self.load(P) if load is None else load
        e = np.asarray(e, dtype=float)
        w = _Work(self, e.shape[:-1]) if work is None else work
        dx, ddx, at = w.dx, w.ddx, w.at  # dx: phi - Phi at the outlet, the centres and the inlet
        dx[at[0]] = ld.d_out
        self.delta_of_e(e, out=w.dx_c, tmp=w.tmp)
        if self.pin_in is not None:
            for i, o in zip(self.pin_in, self.pin_out):
                dx[at[i]] = 0.0
                dx[at[o]] = ld.d_out
        px = np.add(dx, self._Phi, w.px)
        phi = w.phi
        np.subtract(w.dx_r, w.dx_l, ddx)
        if self.pin_in is not None:  # the dummy intervals joining the stacked columns: no jump
            for i in self.pin_in:
                ddx[at[i]] = 0.0
        if not self.deformable:
            F = np.divide(self.delta_W(w.px_l, w.px_r, ddx), self.neg_d, out=w.F)
            Ig = self.d
        else:
            if ld.wc is not None:  # the wall fixed by the pressure alone
                chiq, dchiq, gq, Ig, wc, wa = ld.chiq, ld.dchiq, ld.gq, ld.Ig, ld.wc, ld.wa
            else:
                _, chiq, dchiq, gq, Ig = self.wall_state(P, phi, ld.varphi, ld)
                wc, wa = self._weights(dchiq, Ig)
            # phi linear on the interval
            pq = np.multiply(w.ddx_q, self.tau_q, w.pq)
            pq += w.px_lq
            F = self._numerator(pq, ddx, wc, wa, w.px_l, w.px_r, Ig, out=w.F, ddx_q=w.ddx_q)
        if not jac:
            return F, phi
        dphi = (1.0 - phi) ** 2 / (1.0 - Phi)
        aJ = cl.a(phi, Phi) * dphi  # dW/de at the centres
        lower = aJ / Ig[1:]  # dF_f/de_{f-1}, f = 1..N
        upper = -aJ / Ig[:-1]  # dF_f/de_f, f = 0..N-1
        dense = None
        if self.deformable:
            wdc = self.qw * cl.dc(pq, Phi) * dchiq  # dV/dphi at the quadrature points
            dV_right = np.add.reduce(wdc * self.tau, axis=0)
            dV_left = np.add.reduce(wdc, axis=0) - dV_right
            lower += dV_left[1:] * dphi / Ig[1:]
            upper += dV_right[:-1] * dphi / Ig[:-1]
            if self.coupled:
                dh = self.hscale * self.Ih * dphi[None, :]  # dh/de (faces x cells)
                wc = self.qw * cl.c(pq, Phi)  # c itself at the points
                # sums over the points of products with the (points, N+1, N+1) blocks (einsum's loop is ten times slower)
                dVc = np.add.reduce(wc[:, :, None] * self.dBq, axis=0)  # dV/dh through chi'
                dIg = np.add.reduce((-4.0 * self.qw * gq / (1.0 + chiq))[:, :, None] * self.Bq, axis=0)  # dIg/dh
                dense = ((dVc / Ig[:, None]) - (F / Ig)[:, None] * dIg) @ dh
        if self.pin_in is not None:  # the pinned cells are no unknowns: no flux depends on them
            for pins in (self.pin_in, self.pin_out):
                lower[np.array(pins) - 1] = 0.0
                upper[np.array(pins) - 1] = 0.0
        return F, phi, lower, upper, dense

    def end_flows(self, e, P):
        """``(Q_out, Q_in) = (-F_0, -F_N)`` for many states at once (the rows of ``e``) at pressures ``P`` (one
        per state).

        The end intervals' fluxes need only the end cells and the boundary values, and for the coupled wall its
        porosity response to the whole profile at those intervals' quadrature points alone; the terms are
        :meth:`fluxes`' own.
        """
        e = np.asarray(e, dtype=float)
        P = np.asarray(P, dtype=float)
        varphi, d_out, _ = self.outlet(P)
        if self.coupled:
            delta = self.delta_of_e(e)
            first, last, hf = delta[..., 0], delta[..., -1], self.forcing(self.Phi + delta, varphi)
        else:
            first, last, hf = self.delta_of_e(e[..., 0]), self.delta_of_e(e[..., -1]), None
        return -self._end_flux(0, d_out, first, P, hf), -self._end_flux(-1, last, np.zeros_like(last), P, hf)

    def _end_flux(self, j, dl, dr, P, hf=None):
        """The flux across interval ``j`` from ``phi - Phi`` at its ends, for many states (rows); ``hf``: the
        coupled wall's forcing at the faces (rows alike)."""
        Phi = self.Phi
        ddx = dr - dl
        pl, pr = Phi + dl, Phi + dr
        if not self.deformable:
            return self.delta_W(pl, pr, ddx) / self.neg_d[j]
        # points in rows and the states in columns, as the fluxes' (points, intervals): the same sums
        jj = slice(j, j + 1) if j >= 0 else slice(j, None)
        pq = ddx * self.tau
        pq += pl
        dchiq = P * self.dchiP_q[:, jj] + self.L * self.dchiL_q[:, jj]
        chiq = P * self.chiP_q[:, jj] + self.L * self.chiL_q[:, jj]
        if hf is not None:
            chiq += (hf @ self.Bq[:, j, :].T).T
            dchiq += (hf @ self.dBq[:, j, :].T).T
        Ig = np.add.reduce(self.qw[:, jj] * _inverse_fourth(1.0 + chiq), axis=-2)
        return self._numerator(pq, ddx, *self._weights(dchiq, Ig, jj), pl, pr, Ig)


class _Load:
    """What one pressure (or one per row of a batch) fixes in a column; see :meth:`_Column.load`."""

    __slots__ = ("P", "varphi", "d_out", "chix", "chiq", "dchiq", "gq", "Ig", "wc", "wa")

    def __init__(self, P, varphi, d_out, chix, chiq, dchiq, gq, Ig, wc, wa):
        self.P, self.varphi, self.d_out = P, varphi, d_out
        self.chix, self.chiq, self.dchiq, self.gq, self.Ig, self.wc, self.wa = chix, chiq, dchiq, gq, Ig, wc, wa


class _Work:
    """The intermediate arrays of :meth:`_Column.fluxes` for states of one shape, and views of them, made once
    and reused by every evaluation of a segment (a flux evaluation is some 35 numpy calls on a few hundred
    numbers: allocating and slicing are a good part of its cost)."""

    def __init__(self, col: _Column, lead=()):
        N = col.N
        self.e = np.empty(lead + (N,))
        self.tmp = np.empty(lead + (N,))
        # the index of an entry of the last axis (an int for one state: numpy's fastest)
        self.at = range(N + 2) if lead == () else [(Ellipsis, i) for i in range(N + 2)]
        self.dx = np.empty(lead + (N + 2,))
        self.dx[..., -1] = 0.0  # the inlet: phi = Phi
        self.dx_c, self.dx_l, self.dx_r = self.dx[..., 1:-1], self.dx[..., :-1], self.dx[..., 1:]
        self.px = np.empty(lead + (N + 2,))
        self.phi, self.px_l, self.px_r = self.px[..., 1:-1], self.px[..., :-1], self.px[..., 1:]
        self.ddx = np.empty(lead + (N + 1,))
        # the fluxes with a zero either side: the rates of every entry of the state are then one difference
        self.Fx = np.zeros(lead + (N + 3,))
        self.F, self.Fx_l, self.Fx_r = self.Fx[..., 1:-1], self.Fx[..., :-1], self.Fx[..., 1:]
        if col.deformable:
            self.pq = np.empty(lead + col.qw.shape)
            self.ddx_q, self.px_lq = self.ddx[..., None, :], self.px_l[..., None, :]



def _inverse_fourth(x):
    """``x**-4`` by two squarings (numpy's ``**`` with that exponent calls ``pow``, about 20 times slower)."""
    r = 1.0 / x
    r *= r
    return r * r


class _Segment:
    """The method of lines on one segment of a pressure history, in the integrator's ordering.

    The state is ``y = [V_out, e - e_base, V_in]``: the cumulative outflow first and the cumulative
    inflow last, beside the cells they depend on, so that the Jacobian stays tridiagonal (banded,
    ``ml = mu = 1``) for the rigid and membrane walls; the coupled wall's is dense.
    """

    def __init__(self, col: _Column, seg, e_base):
        ta, tb, Pa, Pb = seg
        self.col, self.e_base = col, e_base
        self.ta, self.Pa = ta, Pa
        self.slope = (Pb - Pa) / (tb - ta) if tb > ta else 0.0
        self.fixed = col.load(Pa) if self.slope == 0.0 else None  # a hold: the wall is fixed for the segment
        self.inv = 1.0 / (np.pi * col.h)
        # V_out' = -F_0 and V_in' = -F_N: the net inflows at a column's ends (the interval joining two stacked
        # columns carries no flux) times 1 and -1
        self.rate = np.concatenate([[1.0], self.inv, [-1.0]])
        self.rate[col.y_out], self.rate[col.y_in] = 1.0, -1.0
        self.banded = not col.coupled
        self.work = _Work(col)

    def P_of(self, t):
        if self.fixed is not None and np.ndim(t) == 0:
            return self.Pa
        return self.Pa + self.slope * (np.asarray(t, dtype=float) - self.ta)

    def e_of(self, y):
        """The cells' ``e = J - 1`` from states (one, or a batch in rows)."""
        return self.e_base + y[..., 1:-1]

    def rhs(self, y, t):
        P = self.Pa if self.fixed is not None else self.P_of(t)
        w = self.work
        e = np.add(y[1:-1], self.e_base, w.e)
        self.col.fluxes(e, P, load=self.fixed, work=w)
        out = np.subtract(w.Fx_l, w.Fx_r)  # a cell's net inflow; at a column's ends -F_0 and F_N
        out *= self.rate
        return out

    def jac(self, y, t):
        """``d rhs/dy``: banded storage ``ab[1 + i - j, j]`` (3 rows), or the full matrix for the coupled wall."""
        N, inv = self.col.N, self.inv
        F, phi, lower, upper, dense = self.col.fluxes(self.e_of(y), self.P_of(t), load=self.fixed, jac=True,
                                                      work=self.work)
        if dense is not None:
            dF = dense.copy()
            dF[np.arange(N), np.arange(N)] += upper
            dF[np.arange(1, N + 1), np.arange(N)] += lower
            M = np.zeros((N + 2, N + 2))
            M[1:-1, 1:-1] = (dF[:-1] - dF[1:]) * inv[:, None]
            M[0, 1:-1] = -dF[0]
            M[-1, 1:-1] = -dF[-1]
            return M
        # row i of the cells uses F_i (e_{i-1}, e_i) and F_{i+1} (e_i, e_{i+1})
        ab = np.zeros((3, N + 2))
        ab[1, 1:-1] = (upper - lower) * inv
        ab[2, 1:N] = lower[:-1] * inv[1:]  # d rhs_i/d e_{i-1}, i = 1..N-1
        ab[0, 2:N + 1] = -upper[1:] * inv[:-1]  # d rhs_i/d e_{i+1}, i = 0..N-2
        y_out, y_in = self.col.y_out, self.col.y_in
        ab[0, y_out + 1] = -upper[y_out]  # V_out' = -F_0(e_0)
        ab[2, y_in - 1] = -lower[y_in - 2]  # V_in' = -F_N(e_{N-1})
        return ab

    def solve(self, M, b):
        """``M^-1 b`` for the cells' block of :meth:`jac`'s matrix."""
        from scipy.linalg import solve_banded

        if self.banded:
            return solve_banded((1, 1), M[:, 1:-1], b, check_finite=False)
        return np.linalg.solve(M[1:-1, 1:-1], b)


def _steady_state(col: _Column, P, e_guess, max_iter=60):
    """Discrete steady state at pressure ``P``: damped Newton on the flux differences from ``e_guess``."""
    N = col.N
    e = e_guess.copy()
    emin, emax = col.e_of_phi(1e-12), col.e_of_phi(0.999)
    sys = _Segment(col, (0.0, 1.0, P, P), np.zeros(N))
    pad = lambda x: np.concatenate([[0.0], x, [0.0]])
    resid = lambda x: np.max(np.abs(sys.rhs(pad(x), 0.0)[1:-1] * col.h))
    for it in range(max_iter):
        f = sys.rhs(pad(e), 0.0)[1:-1]
        F_scale = np.max(np.abs(sys.work.F)) + 1e-300  # the fluxes that rhs just evaluated at e
        r0 = np.max(np.abs(f * col.h))
        if r0 <= 1e-14 * F_scale:
            return e
        de = sys.solve(sys.jac(pad(e), 0.0), -f)
        lam = 1.0
        # at the rounding level of the fluxes' differences one full step is tried, not 30 halvings of it
        for _ in range(1 if r0 <= 1e-10 * F_scale else 30):
            et = np.clip(e + lam * de, emin, emax)
            if resid(et) < r0:
                break
            lam *= 0.5
        else:
            if r0 <= 1e-10 * F_scale:
                return e  # no step lowers the residual: it is at the rounding level of the fluxes' differences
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
