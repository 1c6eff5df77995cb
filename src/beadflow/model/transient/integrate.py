"""The time integration of a pressure history and the entry point :func:`simulate`."""
from __future__ import annotations

import time as _time

import numpy as np

from beadflow.errors import InputError, OptionError, SolverError
from beadflow.model.groups import make_groups
from beadflow.model.laws import make_closure
from beadflow.model.options import Options
from beadflow.model.transient.column import (
    N_DEFAULT, RTOL_DEFAULT, _Column, _initial_profile, _rhs_factory, _steady_state,
)
from beadflow.model.transient.protocol import Protocol
from beadflow.model.transient.result import TransientResult
from beadflow.model.transient.settling import SETTLING_LEVELS, _settling
from beadflow.model.wall import make_wall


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
