"""The time-dependent reduced model: consolidation of the bed after every change of the pressure.

Physics (the paper's eqs. mainJacobianeq, VelTimeDep, varphieqGen; derivation in ``docs/transient.md``).
Solid conservation gives the Jacobian ``J = (1 - Phi)/(1 - phi)``; the fluid volume per reference volume is
``J phi = J - (1 - Phi)``, so fluid conservation in the Lagrangian coordinate, integrated over the
reference cross-section (area ``pi``), reads

    pi dJ(phi)/dt = -dQ/dz,      Q = (1 + chi)^4 [ c(phi) chi' - W(phi)' ]   (Q = pi U_z0, eq. VelTimeDep)

with the Kirchhoff potential ``W(phi) = int_0^phi a`` of the steady solver. Time is scaled by
``mu l0^2 / (k_bar E_s)``. The wall is quasi-static in the instantaneous load ``P(t)`` (its inertia and
the membrane's own relaxation are absent from the reduced model), the outlet porosity follows
``P(t) + L`` instantly (eq. varphieqGen: the total stress is uniform along the column), and
``phi(1, t) = Phi``. With a rigid wall this is the nonlinear diffusion ``dJ/dt = (1/pi) W''``.

Method. Finite volumes whose faces are the Chebyshev nodes of order ``N`` (clustered like ``1/N^2`` at both
ends, where the outlet compaction layer and the bending layers sit); the unknowns are the cell values of
``J`` and the fluxes are two-point differences of ``W`` (monotone: the porosity stays between its boundary
values) plus the wall term. The state also carries the cumulative outflow and inflow, so that the
integrator's own quadrature gives the fluid expelled and the balance ``pi d/dt sum h J = Q_in - Q_out``
closes to rounding (a linear invariant of BDF). Time integration: scipy's BDF (variable order, error
control in time) with the analytic tridiagonal Jacobian (dense for the coupled wall, whose ``chi`` depends on
the whole porosity profile), restarted at every knot of the pressure history. The error estimate is the
difference from a rerun at half the cells and ten times the time tolerance, as the steady solver reports
the difference of two resolutions.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np

from beadflow.errors import InputError, OptionError, SolverError
from beadflow.model import chebyshev as cheb
from beadflow.model.groups import make_groups
from beadflow.model.laws import make_closure
from beadflow.model.options import Options
from beadflow.model.wall import bending_response, make_wall

#: Default number of finite-volume cells (faces at the Chebyshev nodes of this order).
N_DEFAULT = 256
RTOL_DEFAULT = 1e-6
SETTLING_LEVELS = (1e-2, 1e-3)
SETTLING_KEYS = ("1%", "0.1%")


# ---------------------------------------------------------------------------------------------- protocols
@dataclass
class Protocol:
    """A pressure history ``P(t)``: piecewise linear between knots (a step is two knots at one time).

    Attributes
    ----------
    t : ndarray
        Knot times (dimensionless, non-decreasing; equal times make a jump).
    P : ndarray
        Pressure ``P*/E_s`` at the knots.
    P0 : float
        Pressure of the steady state the run starts from (before ``t[0]``).
    """

    t: np.ndarray
    P: np.ndarray
    P0: float

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float).ravel()
        self.P = np.asarray(self.P, dtype=float).ravel()
        self.P0 = float(self.P0)
        if self.t.size < 1 or self.t.size != self.P.size:
            raise InputError("a pressure history needs as many times as pressures, at least one")
        if not (np.all(np.isfinite(self.t)) and np.all(np.isfinite(self.P)) and np.isfinite(self.P0)):
            raise InputError("the pressure history holds a non-finite time or pressure")
        if np.any(np.diff(self.t) < 0):
            i = int(np.flatnonzero(np.diff(self.t) < 0)[0])
            raise InputError(f"pressure history times must not decrease (t[{i + 1}] = {self.t[i + 1]:g} < t[{i}] = {self.t[i]:g})")
        if np.any(self.P < 0) or self.P0 < 0:
            raise InputError("pressures must be >= 0 (P*/E_s, the imposed drop)")

    @classmethod
    def step(cls, P0: float, P1: float, t_end: float) -> "Protocol":
        """From the steady state at ``P0``, ``P1`` from ``t = 0`` to ``t_end``."""
        if not t_end > 0:
            raise InputError(f"the hold must be positive, got t_end={t_end:g}")
        return cls([0.0, t_end], [P1, P1], P0)

    @classmethod
    def from_steps(cls, steps, P0: float | None = None) -> "Protocol":
        """Holds ``[(P_1, hold_1), (P_2, hold_2), ...]`` one after the other from ``t = 0``.

        The run starts from the steady state at ``P0`` (default: rest for the first step, ``P0 = 0``).
        """
        steps = [(float(p), float(h)) for p, h in steps]
        if not steps:
            raise InputError("a step protocol needs at least one (P, hold) pair")
        t, P, now = [], [], 0.0
        for k, (p, h) in enumerate(steps):
            if not h > 0:
                raise InputError(f"step {k + 1}: the hold must be positive, got {h:g}")
            t += [now, now + h]
            P += [p, p]
            now += h
        return cls(t, P, 0.0 if P0 is None else P0)

    @classmethod
    def from_samples(cls, t, P, *, tol: float = 1e-3, P0: float | None = None) -> "Protocol":
        """A measured pressure log ``(t, P)`` as a piecewise-linear history.

        Knots are kept where linear interpolation between the kept ones would miss a sample by more than
        ``tol`` times the pressure range (Douglas-Peucker), so that a logged step of a few samples stays a
        steep ramp and the noise of a hold does not force the integrator to restart at every sample.
        Time is shifted to start at 0; the run starts from the steady state at ``P0`` (default ``P[0]``).
        """
        t = np.asarray(t, dtype=float).ravel()
        P = np.asarray(P, dtype=float).ravel()
        if t.size < 2 or t.size != P.size:
            raise InputError("a pressure log needs at least two (t, P) samples of equal count")
        order = np.argsort(t, kind="stable")
        t, P = t[order] - t[order][0], np.maximum(P[order], 0.0)
        scale = max(float(np.ptp(P)), 1e-300)
        keep = np.zeros(t.size, dtype=bool)
        keep[[0, -1]] = True
        stack = [(0, t.size - 1)]
        while stack:
            i, j = stack.pop()
            if j <= i + 1:
                continue
            seg = slice(i + 1, j)
            if t[j] > t[i]:
                line = P[i] + (P[j] - P[i]) * (t[seg] - t[i]) / (t[j] - t[i])
            else:
                line = np.full(j - i - 1, P[j])
            dev = np.abs(P[seg] - line)
            k = int(np.argmax(dev))
            if dev[k] > tol * scale:
                m = i + 1 + k
                keep[m] = True
                stack += [(i, m), (m, j)]
        return cls(t[keep], P[keep], P[0] if P0 is None else P0)

    def jump_times(self) -> np.ndarray:
        """Times where the pressure jumps (there the outflow is unbounded in the continuum model)."""
        prev = np.concatenate([[self.P0], self.P[:-1]])
        tprev = np.concatenate([[self.t[0]], self.t[:-1]])
        return np.unique(self.t[(self.P != prev) & (self.t == tprev)])

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def pressure(self, t):
        """``P(t)`` (right-continuous at jumps; ``P0`` before ``t[0]``)."""
        t = np.asarray(t, dtype=float)
        out = np.interp(t, self.t, self.P)
        # right-continuous at jumps: the last knot of equal time wins
        idx = np.searchsorted(self.t, t, side="right") - 1
        jump = (idx >= 0) & (idx < self.t.size) & np.isin(t, self.t)
        out = np.where(jump, self.P[np.clip(idx, 0, None)], out)
        return np.where(t < self.t[0], self.P0, out)

    def segments(self):
        """``(t_a, t_b, P_a, P_b)`` for every interval of positive length."""
        out = []
        if self.t[0] > 0:
            out.append((0.0, float(self.t[0]), self.P0, self.P0))
        for k in range(self.t.size - 1):
            if self.t[k + 1] > self.t[k]:
                out.append((float(self.t[k]), float(self.t[k + 1]), float(self.P[k]), float(self.P[k + 1])))
        return out

    def holds(self, tol: float = 2e-3):
        """Holds at (nearly) constant pressure: ``(t_start, t_end, P_end, P_before)``.

        A hold is a maximal run of consecutive segments whose pressure stays within ``tol`` times the
        pressure range of the history (exactly constant for a step list; a measured log's holds carry
        its noise); ``P_before`` is the pressure just before it.
        """
        span = max(float(np.ptp(np.concatenate([[self.P0], self.P]))), 1e-300)
        out, cur = [], None
        prev_P = self.P0
        for ta, tb, Pa, Pb in self.segments():
            flat = abs(Pb - Pa) <= tol * span
            if flat and cur is not None and cur[1] == ta and abs(Pb - cur[4]) <= tol * span:
                cur[1], cur[2] = tb, Pb
            else:
                if cur is not None:
                    out.append(tuple(cur[:4]))
                cur = [ta, tb, Pb, prev_P, Pa] if flat else None
            prev_P = Pb
        if cur is not None:
            out.append(tuple(cur[:4]))
        return out

    def to_dict(self) -> dict:
        return {"t": self.t.tolist(), "P": self.P.tolist(), "P0": self.P0}

    @classmethod
    def from_dict(cls, d) -> "Protocol":
        return cls(d["t"], d["P"], d["P0"])


# ---------------------------------------------------------------------------------------------- result
@dataclass
class TransientResult:
    """Histories and profiles of a time-dependent run (dimensionless; time in ``mu l0^2/(k_bar E_s)``).

    Attributes
    ----------
    t : ndarray
        Output times.
    P : ndarray
        Imposed pressure at ``t``.
    Q_out, Q_in : ndarray
        Magnitudes of the flow rate at the outlet (what the balance sees) and at the inlet, pi included
        (``Q* = Q eps^2 k_bar E_s l0 / mu``); positive for flow towards the outlet.
    volume_change : ndarray
        Change of the bed's volume since ``t = 0``, ``pi int (J - J(0)) dz`` (the fluid it took up).
    fluid_expelled : ndarray
        ``int_0^t Q_out dt`` (the integrator's own quadrature).
    fluid_in : ndarray
        ``int_0^t Q_in dt``.
    length_change : ndarray
        ``int_0^1 eps_zz dz``: bed height change over its initial height (as the steady ``length_change``).
    z : ndarray
        Points of the profiles: outlet 0, the cell centres, inlet 1.
    phi : ndarray
        ``phi(z, t)``, shape ``(len(t), len(z))``.
    holds : list of dict
        Per hold: ``t_start``, ``t_end``, ``P``, ``P_before``, ``Q_steady`` (steady solver at ``P``),
        ``Q_end`` (model at hold end), ``bias`` (``Q_end/Q_steady - 1``), ``settling_time``
        ``{"1%": ..., "0.1%": ...}`` (time after the step to come and stay within that fraction of
        ``Q_steady``; NaN if the hold ended first) and ``settled`` (the same keys, bool).
    estimated_rel_error : float
        Max over ``t`` of the relative difference of ``Q_out``/``Q_in`` from a rerun at half the cells and
        ten times the time tolerance (NaN if not estimated).
    status : str
        ``"ok"``.
    diagnostics : dict
        ``phi_min``, ``phi_max``, ``max_strain``, ``balance_residual`` (relative), steps, cells, ...
    """

    t: np.ndarray
    P: np.ndarray
    Q_out: np.ndarray
    Q_in: np.ndarray
    volume_change: np.ndarray
    fluid_expelled: np.ndarray
    fluid_in: np.ndarray
    length_change: np.ndarray
    z: np.ndarray
    phi: np.ndarray
    holds: list
    groups: dict
    wall: str
    protocol: Protocol
    estimated_rel_error: float = float("nan")
    status: str = "ok"
    elapsed_s: float = 0.0
    rtol: float = RTOL_DEFAULT
    cells: int = N_DEFAULT
    diagnostics: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    _ARRAYS = ("t", "P", "Q_out", "Q_in", "volume_change", "fluid_expelled", "fluid_in", "length_change", "z", "phi")

    @property
    def Q_steady(self) -> float:
        """Steady flow at the final pressure (steady solver)."""
        return self.holds[-1]["Q_steady"] if self.holds else float("nan")

    @property
    def settling_time(self) -> dict:
        """Settling times of the last hold, ``{"1%": t, "0.1%": t}`` (time after its step)."""
        return dict(self.holds[-1]["settling_time"]) if self.holds else {k: float("nan") for k in SETTLING_KEYS}

    def to_dict(self) -> dict:
        """Data only (lists and numbers; NaN as None), inverse of :meth:`from_dict`."""
        def clean(x):
            if isinstance(x, np.ndarray):
                return clean(x.tolist())
            if isinstance(x, (list, tuple)):
                return [clean(v) for v in x]
            if isinstance(x, dict):
                return {k: clean(v) for k, v in x.items()}
            if isinstance(x, (float, np.floating)):
                return None if not np.isfinite(x) else float(x)
            if isinstance(x, (np.integer,)):
                return int(x)
            if isinstance(x, np.bool_):
                return bool(x)
            return x

        d = {k: clean(getattr(self, k)) for k in self._ARRAYS}
        d.update(holds=clean(self.holds), groups=clean(self.groups), wall=self.wall, protocol=clean(self.protocol.to_dict()),
                 estimated_rel_error=clean(self.estimated_rel_error), status=self.status, elapsed_s=self.elapsed_s,
                 rtol=self.rtol, cells=self.cells, diagnostics=clean(self.diagnostics), warnings=list(self.warnings))
        return d

    @classmethod
    def from_dict(cls, d) -> "TransientResult":
        def arr(v):
            return np.array([np.nan if x is None else x for x in np.ravel(v)] if np.ndim(v) <= 1 else
                            [[np.nan if x is None else x for x in row] for row in v], dtype=float)

        def unnone(x):
            if isinstance(x, dict):
                return {k: unnone(v) for k, v in x.items()}
            if isinstance(x, list):
                return [unnone(v) for v in x]
            return float("nan") if x is None else x

        kw = {k: arr(d[k]) for k in cls._ARRAYS}
        kw["phi"] = kw["phi"].reshape(len(kw["t"]), len(kw["z"]))
        return cls(**kw, holds=unnone(d["holds"]), groups=d["groups"], wall=d["wall"],
                   protocol=Protocol.from_dict(d["protocol"]), estimated_rel_error=unnone(d["estimated_rel_error"]),
                   status=d["status"], elapsed_s=d["elapsed_s"], rtol=d["rtol"], cells=d["cells"],
                   diagnostics=unnone(d["diagnostics"]), warnings=list(d.get("warnings", [])))

    def summary(self) -> str:
        lines = [f"transient, wall {self.wall}: {len(self.holds)} hold(s), t_end = {self.t[-1]:.6g}, "
                 f"status {self.status}, est. rel. error {self.estimated_rel_error:.2g}, {self.elapsed_s:.3g} s"]
        for k, h in enumerate(self.holds):
            st = h["settling_time"]
            fmt = lambda v: "not settled" if not np.isfinite(v) else f"{v:.4g}"
            lines.append(f"  hold {k + 1}: P {h['P_before']:.4g} -> {h['P']:.4g}, Q_steady {h['Q_steady']:.6g}, "
                         f"Q_end {h['Q_end']:.6g} (bias {h['bias']:+.2e}), settling 1% {fmt(st['1%'])}, 0.1% {fmt(st['0.1%'])}")
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- discretisation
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


def _integrate(col: _Column, protocol: Protocol, times, rtol, progress=None, method="BDF"):
    """Integrate the protocol; returns a dict of histories at ``times`` and the solver steps."""
    from scipy.integrate import solve_ivp

    N = col.N
    J0 = _initial_profile(col, protocol.P0)
    J0 = _steady_state(col, protocol.P0, J0)
    # scale of the changes of J: the largest change of the outlet value over the protocol
    e_out = [col.e_of_phi(col.outlet(p)[0]) for p in np.concatenate([[protocol.P0], protocol.P])]
    s = max(float(np.ptp(e_out)), 1e-3 * float(np.max(np.abs(e_out))), 1e-12)
    atol = np.full(N + 2, rtol)
    atol[N:] = 1e300  # the cumulative volumes ride along without controlling the step
    y = np.zeros(N + 2)
    J_base = J0.copy()
    t_all, y_all, P_all = [], [], []
    out = np.full((len(times), N + 2), np.nan)
    n_steps = n_fev = n_jev = n_lu = 0
    segs = protocol.segments()
    first = None
    for k, seg in enumerate(segs):
        ta, tb = seg[0], seg[1]
        rhs, jac, P_of = _rhs_factory(col, seg, J_base, s)
        sel = np.flatnonzero((times >= ta) & (times <= tb))
        sol = solve_ivp(rhs, (ta, tb), y, method=method, jac=jac, rtol=rtol, atol=atol, dense_output=True,
                        first_step=first)
        if sol.status != 0:
            raise SolverError(f"the time integration failed in segment {k + 1} (t = {ta:g} .. {tb:g}, "
                              f"P = {seg[2]:g} -> {seg[3]:g}): {sol.message}",
                              regime="transient", hint="a looser rtol or more cells")
        n_steps += sol.t.size - 1
        n_fev, n_jev, n_lu = n_fev + sol.nfev, n_jev + sol.njev, n_lu + sol.nlu
        if sel.size:
            out[sel] = sol.sol(times[sel]).T
        t_all.append(sol.t)
        y_all.append(sol.y.T)
        P_all.append(P_of(sol.t))
        y = sol.y[:, -1].copy()
        if progress is not None:
            progress(k + 1, len(segs))
    return dict(out=out, J_base=J_base, s=s, t_steps=t_all, y_steps=y_all, P_steps=P_all,
                segments=segs, stats=dict(steps=n_steps, nfev=n_fev, njev=n_jev, nlu=n_lu))


def _histories(col: _Column, run, times, protocol):
    """Fluxes, volumes, profiles at the output times from the integrated states."""
    N = col.N
    Y = run["out"]
    J = run["J_base"][None, :] + run["s"] * Y[:, :N]
    Pt = protocol.pressure(times)
    Q_out = np.empty(len(times))
    Q_in = np.empty(len(times))
    Lc = np.empty(len(times))
    phi_prof = np.empty((len(times), N + 2))
    max_strain = 0.0
    for i in range(len(times)):
        F, phi = col.fluxes(J[i], Pt[i])
        Q_out[i], Q_in[i] = -F[0], -F[-1]
        varphi = col.outlet(Pt[i])[0]
        chix = col.wall_state(Pt[i], phi, varphi)[0]
        eps = (phi - col.Phi) / (1.0 - col.Phi) - 2.0 * chix[1:-1]
        Lc[i] = float(np.sum(col.h * eps))
        max_strain = max(max_strain, float(np.max(np.abs(eps))))
        phi_prof[i] = np.concatenate([[varphi], phi, [col.Phi]])
    vol = np.pi * run["s"] * (Y[:, :N] @ col.h)
    return dict(Q_out=Q_out, Q_in=Q_in, volume_change=vol, fluid_expelled=Y[:, N], fluid_in=Y[:, N + 1],
                length_change=Lc, phi=phi_prof, P=Pt, max_strain=max_strain)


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


def _level_key(level: float) -> str:
    return f"{100.0 * level:g}%"


def _settling(col: _Column, run, protocol, Q_steady_of, levels=SETTLING_LEVELS):
    """Per hold: steady flow, hold-end flow and the settling times to each level (on the solver's steps)."""
    N = col.N
    holds = []
    seg_of = np.concatenate([np.full(len(t), k) for k, t in enumerate(run["t_steps"])])
    seg_ta = np.array([sg[0] for sg in run["segments"]])
    seg_tb = np.array([sg[1] for sg in run["segments"]])
    t_steps = np.concatenate(run["t_steps"])
    y_steps = np.concatenate(run["y_steps"])
    P_steps = np.concatenate(run["P_steps"])
    for ta, tb, P, P_before in protocol.holds():
        Qss = Q_steady_of(P)
        Qss_before = Q_steady_of(P_before)
        # the solver's steps inside the hold (at its start: the state just after the step)
        inside = (seg_ta[seg_of] >= ta) & (seg_tb[seg_of] <= tb)
        sel = np.flatnonzero(inside)
        tt = t_steps[sel]
        Q = _outlet_flux(col, run["J_base"][0] + run["s"] * y_steps[sel, 0], P_steps[sel])
        if Q is None:
            Q = np.array([-col.fluxes(run["J_base"] + run["s"] * y_steps[i, :N], P_steps[i])[0][0] for i in sel])
        scale = abs(Qss) if Qss != 0 else max(abs(Qss_before), 1e-300)
        dev = np.abs(Q - Qss) / scale
        st, ok = {}, {}
        for lev in levels:
            key = _level_key(lev)
            above = np.flatnonzero(dev > lev)
            if dev[-1] > lev:
                st[key], ok[key] = float("nan"), False
            elif above.size == 0:
                st[key], ok[key] = 0.0, True
            else:
                j = above[-1]
                # crossing between tt[j] and tt[j+1]: interpolate log(dev) linearly in t
                d0, d1 = np.log(dev[j]), np.log(max(dev[j + 1], 1e-300))
                frac = (d0 - np.log(lev)) / (d0 - d1) if d0 != d1 else 1.0
                st[key], ok[key] = float(tt[j] + frac * (tt[j + 1] - tt[j]) - ta), True
        holds.append(dict(t_start=ta, t_end=tb, P=P, P_before=P_before, Q_steady=Qss, Q_end=float(Q[-1]),
                          bias=float(Q[-1] / Qss - 1.0) if Qss != 0 else float("nan"),
                          settling_time=st, settled=ok))
    return holds


def _default_times(protocol: Protocol, n_per_hold: int = 60):
    """Log-spaced times after every knot (where the fast part of a transient is) and uniform ones."""
    ts = [np.linspace(0.0, protocol.t_end, 4 * n_per_hold + 1)]
    for ta, tb, *_ in protocol.segments():
        span = tb - ta
        ts.append(ta + np.geomspace(1e-4 * span, span, n_per_hold))
    t = np.unique(np.concatenate(ts))
    t = t[(t >= 0) & (t <= protocol.t_end)]
    return t[~np.isin(t, protocol.jump_times())]


def simulate(
    protocol: Protocol,
    L=0.0,
    S=None,
    T=1e-4,
    Phi=0.05,
    *,
    wall: str = "membrane",
    times=None,
    rtol: float = RTOL_DEFAULT,
    cells: int = N_DEFAULT,
    gravity: str = "on",
    chi_form: str = "auto",
    elastic_law=None,
    permeability_law=None,
    error_estimate: bool = True,
    settling_levels=(),
    progress=None,
) -> TransientResult:
    """Integrate the time-dependent reduced model over a pressure history.

    Parameters
    ----------
    protocol : Protocol
        The pressure history ``P(t) = P*(t)/E_s``, starting from the steady state at ``protocol.P0``.
    L, S, T, Phi : float
        Gravity, membrane stiffness, bending and reference-porosity groups (as :func:`beadflow.model.solve.solve`).
    wall : {"membrane", "rigid", "coupled"}
        Quasi-static wall model (the same wall objects as the steady solver; bending on).
    times : array_like, optional
        Output times (dimensionless, in ``mu l0^2/(k_bar E_s)``); default log-spaced after every knot.
    rtol : float
        Relative tolerance of the time integration (on the changes of ``J``).
    cells : int
        Finite-volume cells (faces at the Chebyshev nodes of this order).
    error_estimate : bool
        Rerun at half the cells and ``10 rtol`` and report the largest relative difference of the flows.
    settling_levels : sequence of float
        Fractions of the steady flow, besides 1% and 0.1%, for the settling times (key ``f"{100 f:g}%"``).

    Returns
    -------
    TransientResult
    """
    t0 = _time.perf_counter()
    opts = Options(wall=wall, gravity=gravity, chi_form=chi_form, elastic_law=elastic_law,
                   permeability_law=permeability_law)
    if not isinstance(protocol, Protocol):
        raise OptionError("protocol", type(protocol).__name__, message="protocol must be a beadflow.model.transient.Protocol")
    wall_obj = make_wall(opts["wall"], chi_form=opts["chi_form"])
    closure = make_closure(opts["elastic_law"], opts["permeability_law"])
    if wall_obj.deformable and S is None:
        raise OptionError("S", None, message=f"S is required for wall='{opts['wall']}' (or use wall='rigid')")
    g = make_groups(max(protocol.P0, float(np.max(protocol.P))), L, S if wall_obj.deformable else np.inf, T, Phi,
                    need_S=wall_obj.deformable, need_T=wall_obj.deformable)
    if np.ndim(g.P) != 0:
        raise OptionError("groups", "array", message="simulate takes scalar groups (one column)")
    if opts["gravity"] == "off":
        L = 0.0
        g = make_groups(float(g.P), 0.0, g.S, g.T, g.Phi, need_S=wall_obj.deformable, need_T=wall_obj.deformable)
    cells = int(cells)
    if cells < 16:
        raise OptionError("cells", cells, message=f"cells={cells} is too few; need >= 16")
    if not (1e-12 <= rtol < 0.1):
        raise OptionError("rtol", rtol, message=f"rtol={rtol:g} is out of range; need 1e-12 <= rtol < 0.1")
    times = _default_times(protocol) if times is None else np.asarray(times, dtype=float).ravel()
    if times.size == 0 or np.any(np.diff(times) < 0) or times[0] < 0 or times[-1] > protocol.t_end * (1 + 1e-12):
        raise InputError(f"output times must be increasing and within [0, {protocol.t_end:g}]")
    times = np.minimum(times, protocol.t_end)

    steady_cache = {}

    def Q_steady_of(P):
        if P not in steady_cache:
            from beadflow.model.solve import solve

            if P + float(g.L) == 0:
                steady_cache[P] = 0.0
            else:
                r = solve(P, L=float(g.L), S=float(g.S) if wall_obj.deformable else None, T=float(g.T), Phi=float(g.Phi),
                          wall=opts["wall"], chi_form=opts["chi_form"], elastic_law=elastic_law,
                          permeability_law=permeability_law, rtol=1e-10, profiles=False)
                steady_cache[P] = float(r.Q)
        return steady_cache[P]

    def run_at(N, tol, prog=None):
        col = _Column(N, g, wall_obj, closure)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            run = _integrate(col, protocol, times, tol, progress=prog)
            hist = _histories(col, run, times, protocol)
        return col, run, hist

    col, run, hist = run_at(cells, rtol, progress)
    phi = hist["phi"]
    if not np.all(np.isfinite(phi)) or phi.min() <= 0.0 or phi.max() >= 1.0:
        raise SolverError(f"the porosity left (0, 1) (min {np.nanmin(phi):.3g}, max {np.nanmax(phi):.3g})",
                          regime="transient", hint="a stiffer wall or lower pressures (the reduced model needs small strains)")
    with np.errstate(divide="ignore", invalid="ignore"):
        levels = tuple(SETTLING_LEVELS) + tuple(float(x) for x in settling_levels if float(x) not in SETTLING_LEVELS)
        if any(not (0 < x < 1) for x in levels):
            raise OptionError("settling_levels", settling_levels, message="settling levels must be fractions in (0, 1)")
        holds = _settling(col, run, protocol, Q_steady_of, levels)
    est = float("nan")
    if error_estimate:
        _, _, coarse = run_at(max(cells // 2, 16), min(10.0 * rtol, 0.05))
        # relative to the larger of the flow and the steady flows around its hold (Q_in passes through 0)
        qs = np.zeros(times.size)
        for h in holds:
            inside = (times >= h["t_start"]) & (times <= h["t_end"])
            qs[inside] = np.maximum(qs[inside], max(abs(h["Q_steady"]), abs(Q_steady_of(h["P_before"]))))
        scale = np.maximum(np.maximum(np.abs(hist["Q_out"]), np.abs(hist["Q_in"])), qs)
        floor = 1e-300
        d = np.maximum(np.abs(hist["Q_out"] - coarse["Q_out"]), np.abs(hist["Q_in"] - coarse["Q_in"]))
        d[np.isin(times, protocol.jump_times())] = 0.0  # the instant of a jump: Q_out is unbounded there
        est = float(np.max(d / np.maximum(scale, floor)))
    bal = hist["volume_change"] - (hist["fluid_in"] - hist["fluid_expelled"])
    bal_scale = max(float(np.max(np.abs(hist["volume_change"]))), float(np.max(np.abs(hist["fluid_expelled"]))), 1e-300)
    diagnostics = dict(phi_min=float(phi.min()), phi_max=float(phi.max()), max_strain=hist["max_strain"],
                       valid_small_strain=bool(hist["max_strain"] <= 0.2),
                       compacted=bool(phi.max() <= float(g.Phi) * (1 + 1e-9)),
                       balance_residual=float(np.max(np.abs(bal)) / bal_scale), **run["stats"])
    warnings = list(col.warnings)
    if hist["max_strain"] > 0.2:
        warnings.append(f"max |eps_zz| = {hist['max_strain']:.3g} exceeds the small-strain bound 0.2")
    groups = dict(L=float(g.L), S=float(g.S), T=float(g.T), Phi=float(g.Phi))
    return TransientResult(
        t=times, P=hist["P"], Q_out=hist["Q_out"], Q_in=hist["Q_in"], volume_change=hist["volume_change"],
        fluid_expelled=hist["fluid_expelled"], fluid_in=hist["fluid_in"], length_change=hist["length_change"],
        z=np.concatenate([[0.0], col.zc, [1.0]]), phi=phi, holds=holds, groups=groups, wall=opts["wall"],
        protocol=protocol, estimated_rel_error=est, status="ok", elapsed_s=_time.perf_counter() - t0, rtol=rtol,
        cells=cells, diagnostics=diagnostics, warnings=warnings)


def step(P0, P1, t_end, **kw) -> TransientResult:
    """A step from the steady state at ``P0`` to ``P1`` at ``t = 0``, held to ``t_end``; see :func:`simulate`."""
    return simulate(Protocol.step(P0, P1, t_end), **kw)


def consolidation_series(t, D, *, inlet: bool = False, terms: int | None = None):
    """Linear consolidation after a small step from rest: ``Q(t)/Q_ss`` at the outlet or inlet.

    ``1 + 2 sum_n exp(-n^2 pi^2 D t)`` (outlet) and ``1 + 2 sum_n (-1)^n exp(-n^2 pi^2 D t)`` (inlet), the
    solution of ``phi_t = D phi_zz`` with ``phi(0) = Phi - d``, ``phi(1) = Phi``, ``phi(z, 0) = Phi``.
    """
    t = np.asarray(t, dtype=float)
    tD = np.maximum(t * D, 1e-300)
    if terms is None:
        terms = int(np.ceil(np.sqrt(40.0 / (np.pi**2 * max(float(np.min(tD)), 1e-8))))) + 1
    n = np.arange(1, terms + 1)[:, None]
    sign = (-1.0) ** n if inlet else 1.0
    return 1.0 + 2.0 * np.sum(sign * np.exp(-(n**2) * np.pi**2 * tD[None, ...].reshape(1, -1)), axis=0).reshape(t.shape)


def linear_diffusivity(Phi, closure=None) -> float:
    """``D = k(Phi) M(Phi)`` times ``(1 - Phi)`` over ``J'``: the diffusivity of the linearised rigid problem.

    From ``dJ/dt = (1/pi) W''``: ``D = a(Phi) (1 - Phi)/pi``, which for the paper's closure is
    ``4 Phi^2 / (9 (1 - Phi)^2) = k(Phi) M(Phi)``.
    """
    closure = closure or make_closure()
    return float(closure.a(Phi, Phi) * (1.0 - Phi) / np.pi)


def relaxation_time(Phi, closure=None) -> float:
    """``1/(pi^2 D)``: the slowest decay time of the linearised rigid column (dimensionless).

    A small step settles to a fraction ``f`` of its flow in ``ln(2/f)`` of these; compaction lowers the
    diffusivity near the outlet, so large steps take somewhat longer (measured: ~1.4x at P = 100).
    """
    return 1.0 / (np.pi**2 * linear_diffusivity(Phi, closure))
