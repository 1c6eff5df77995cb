"""The time integration of a pressure history and the entry point :func:`simulate`."""
from __future__ import annotations

import time as _time

import numpy as np

from beadflow.errors import InputError, OptionError, SolverError
from beadflow.model.groups import make_groups
from beadflow.model.laws import make_closure
from beadflow.model.options import Options
from beadflow.model.transient.column import (
    N_DEFAULT, RTOL_DEFAULT, _Column, _initial_profile, _Segment, _steady_state,
)
from beadflow.model.transient.protocol import P_MAX, Protocol
from beadflow.model.transient.result import TransientResult
from beadflow.model.transient.settling import SETTLING_LEVELS, _settling
from beadflow.model.wall import make_wall


#: Per segment, the times at which the settling analysis samples the flow: geometric after the segment's
#: start (where the fast part of a transient is), then uniform.
SETTLE_GEOMETRIC, SETTLE_UNIFORM = 160, 80
#: VODE's local error tolerance as a share of ``rtol``: its local control lets the global error of a long
#: hold's late flow grow to a few ``rtol``; this share keeps it below ``rtol`` (tests/fit/test_holdcheck.py).
RTOL_SHARE = 0.5
#: Integrator steps allowed between two consecutive output times (bounded work, a clear error beyond).
MAX_STEPS = 20000
#: Most cells (the coupled wall's dense matrices are cells^2) and most output times (each keeps a profile).
MAX_CELLS, MAX_CELLS_COUPLED, MAX_TIMES = 4096, 1024, 200_000
#: The steady solver's tolerance for the holds' steady flows: 1000 times below the transient's default rtol and
#: 10 times below the hold check's (1e-10 gave the example sleeve's flows within 6e-15, membrane and coupled, at
#: about 1.3 times the cost).
STEADY_RTOL = 1e-9
#: The error estimate's rerun: this share of the cells, at this multiple of ``rtol``.
ESTIMATE_CELLS, ESTIMATE_RTOL = 0.5, 10.0


_BLAS = []


def _one_blas_thread():
    """A context of one BLAS thread (threadpoolctl's, restored on exit). The controller that finds the
    loaded BLAS libraries (reading the process's memory map, about 6 ms) is made once and kept: a fit runs
    the model a hundred times."""
    if not _BLAS:
        import scipy.linalg  # noqa: F401  (its BLAS loaded before the libraries are listed)
        from threadpoolctl import ThreadpoolController

        _BLAS.append(ThreadpoolController())
    return _BLAS[0].limit(limits=1, user_api="blas")


def _settle_grid(ta, tb):
    span = tb - ta
    return np.unique(np.concatenate([ta + span * np.geomspace(1e-7, 1.0, SETTLE_GEOMETRIC),
                                     np.linspace(ta, tb, SETTLE_UNIFORM + 1)]))


def _output_times(ta, t):
    """The integrator's output times from ``ta`` (increasing, none within rounding of another: LSODA refuses
    those) and, for each of ``t``, the index of its output time."""
    tt = np.unique(np.concatenate([[ta], t]))
    keep = np.concatenate([[True], np.diff(tt) > 1e-13 * np.maximum(np.abs(tt[1:]), 1.0)])
    tt = tt[keep]
    return tt, np.clip(np.searchsorted(tt, t, side="right") - 1, 0, None)


def _integrate(cols, protocol: Protocol, times, rtols, progress=None, settle=True):
    """Integrate the protocol on one column, or on several at once (a run and its error estimate's rerun at
    fewer cells: :meth:`_Column.stack`, one flux evaluation and one step sequence for both; the coupled
    wall's one after the other). Returns per column the states at ``times``, and for the first column the
    outflow on every segment's settling grid (none with ``settle=False``: the estimate's rerun needs only
    the flows at ``times``).

    Time stepping is VODE's variable-order BDF (``scipy.integrate.ode``: error control, step and order
    selection and interpolation in compiled code) on the analytic Jacobian, banded for the rigid and
    membrane walls, restarted at every knot of the history; Python runs only the flux function.
    """
    import warnings

    from scipy.integrate import ode

    if len(cols) > 1 and cols[0].coupled:
        return [_integrate([c], protocol, times, [tol], progress if k == 0 else None, settle and k == 0)[0]
                for k, (c, tol) in enumerate(zip(cols, rtols))]
    col = cols[0] if len(cols) == 1 else _Column.stack(cols)
    N = col.N
    e0s = [_steady_state(c, protocol.P0, _initial_profile(c, protocol.P0)) for c in cols]
    e0 = np.concatenate([x for k, e in enumerate(e0s) for x in ((np.zeros(2), e) if k else (e,))])
    # scale of the changes of e: the largest change of the outlet value over the protocol
    e_out = col.e_of_phi(col.outlet(np.concatenate([[protocol.P0], protocol.P]))[0])
    s = max(float(np.ptp(e_out)), 1e-3 * float(np.max(np.abs(e_out))), 1e-12)
    # every component under error control, the cumulative volumes too: left out of it (an atol of 1e300),
    # VODE's Newton never corrects them on the coupled wall's full Jacobian and they come out as garbage.
    # VODE's error norm is the RMS over all components: a stacked column's share is scaled by sqrt(its
    # size / the whole), so that the stack's norm is the root-sum-square of the columns' norms on their own.
    # The cells' absolute tolerance is in units of s (the state is e - e_base itself)
    sizes = [c.N + 2 for c in cols]
    tol = np.concatenate([np.full(m, RTOL_SHARE * r * np.sqrt(m / (N + 2))) for m, r in zip(sizes, rtols)])
    scale = np.full(N + 2, s)
    scale[col.y_out], scale[col.y_in] = 1.0, 1.0
    y = np.zeros(N + 2)
    out = np.full((len(times), N + 2), np.nan)
    t_grid, Q_grid = [], []
    first = cols[0]  # the settling grid's outflow: the first column's (the stack's first states)
    stats = dict(steps=0, nfev=0, njev=0)
    segs = protocol.segments()
    for k, seg in enumerate(segs):
        ta, tb = seg[0], seg[1]
        sys = _Segment(col, seg, e0)
        sel = np.flatnonzero((times >= ta) & (times <= tb))
        grid = _settle_grid(ta, tb) if settle else np.empty(0)
        tt, where = _output_times(ta, np.concatenate([grid, times[sel]]))
        band = dict(lband=1, uband=1) if sys.banded else {}
        # scipy's VODE (1.17) reads a full Jacobian with its indices swapped (given the documented
        # jac[i, j] = df_i/dy_j it stalls; the banded layout it reads as documented): the coupled wall hands
        # it the transpose. tests/model/test_transient.py bounds the coupled wall's steps, which sees a change.
        r = ode(lambda t, y: sys.rhs(y, t), (lambda t, y: sys.jac(y, t)) if sys.banded else (lambda t, y: sys.jac(y, t).T))
        r.set_integrator("vode", method="bdf", rtol=tol, atol=tol * scale, nsteps=MAX_STEPS, with_jacobian=True, **band)
        r.set_initial_value(y, ta)
        Y = np.empty((tt.size, N + 2))
        Y[0] = y
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # VODE's own words on a failure; the SolverError says it
            for i in range(1, tt.size):
                Y[i] = r.integrate(tt[i])
                if not r.successful():
                    break
        if not r.successful():
            raise SolverError(f"the time integration failed in segment {k + 1} (t = {ta:g} .. {tb:g}, "
                              f"P = {seg[2]:g} -> {seg[3]:g}) at t = {r.t:g} (VODE status {r.get_return_code()})",
                              regime="transient", hint="a looser rtol or more cells")
        if not np.all(np.isfinite(Y)):
            raise SolverError(f"the time integration left the finite numbers in segment {k + 1} (t = {ta:g} .. {tb:g}, "
                              f"P = {seg[2]:g} -> {seg[3]:g})", regime="transient", hint="a looser rtol or more cells")
        iwork = r._integrator.iwork
        stats["steps"] += int(iwork[10])
        stats["nfev"] += int(iwork[11])
        stats["njev"] += int(iwork[12])
        out[sel] = Y[where[grid.size:]]
        t_grid.append(grid)
        Q_grid.append(first.end_flows(_end_cells(first, e0s[0], Y, where[:grid.size]),
                                      np.broadcast_to(sys.P_of(grid), grid.shape))[0])
        y = Y[-1].copy()
        if progress is not None:
            progress(k + 1, len(segs))
    parts = [slice(a, b + 1) for a, b in zip(col.y_out, col.y_in)]
    return [dict(out=out[:, p], e_base=e, t_steps=t_grid, Q_steps=Q_grid if k == 0 else None, segments=segs,
                 stats=stats) for k, (p, e) in enumerate(zip(parts, e0s))]


def _end_cells(col: _Column, e_base, Y, rows):
    """``e`` of the cells :meth:`_Column.end_flows` reads, for the states ``Y[rows]`` (``rows`` a slice or an index
    array; the column's ``[V_out, cells, V_in]`` first in each row): the two end cells, or every cell for the
    coupled wall (its ``chi`` comes from the whole profile)."""
    cells = np.arange(col.N) if col.coupled else np.array([0, col.N - 1])
    return e_base[cells] + Y[rows[:, None] if isinstance(rows, np.ndarray) else rows, cells + 1]


def _histories(col: _Column, run, times, protocol, chunk=256, flows_only=False):
    """Fluxes, volumes, profiles at the output times from the integrated states (the end flows batched over
    all the times, the profiles over the times of one pressure, ``chunk`` at a time where whole profiles are
    needed); with ``flows_only`` the end flows alone (what the error estimate compares)."""
    N = col.N
    Y = run["out"]
    Pt = protocol.pressure(times)
    Q_out, Q_in, Lc = np.empty(len(times)), np.empty(len(times)), np.empty(len(times))
    step = chunk if col.coupled else max(len(times), 1)  # the coupled wall's end flows take whole profiles
    for a in range(0, len(times), step):
        rows = slice(a, a + step)
        Q_out[rows], Q_in[rows] = col.end_flows(_end_cells(col, run["e_base"], Y, rows), Pt[rows])
    if flows_only:
        return dict(Q_out=Q_out, Q_in=Q_in)
    phi_prof = np.empty((len(times), N + 2))
    max_strain = 0.0
    levels, which = np.unique(Pt, return_inverse=True)
    for k, P in enumerate(levels):  # the wall's part fixed by the pressure: one load per level
        ld = col.load(P)
        at = np.flatnonzero(which == k)
        for a in range(0, at.size, chunk):
            rows = at[a:a + chunk]
            e = run["e_base"] + Y[rows, 1:-1]
            phi = col.delta_of_e(e)
            phi += col.Phi
            chix = col.wall_state(P, phi, ld.varphi, ld)[0]
            eps = (phi - col.Phi) / (1.0 - col.Phi) - 2.0 * chix[..., 1:-1]
            Lc[rows] = eps @ col.h
            max_strain = max(max_strain, float(np.max(np.abs(eps))))
            phi_prof[rows, 0], phi_prof[rows, 1:-1], phi_prof[rows, -1] = ld.varphi, phi, col.Phi
    vol = np.pi * (Y[:, 1:-1] @ col.h)
    return dict(Q_out=Q_out, Q_in=Q_in, volume_change=vol, fluid_expelled=Y[:, 0], fluid_in=Y[:, -1],
                length_change=Lc, phi=phi_prof, P=Pt, max_strain=max_strain)


def _steady_flows(protocol: Protocol, g, wall_obj, opts, elastic_law, permeability_law):
    """The steady flow at every hold's pressure and the one before it, in one batched steady solve;
    returns the lookup ``P -> Q``."""
    from beadflow.model.solve import solve

    P = np.unique([x for hold in protocol.holds() for x in (hold[2], hold[3])])
    Q = np.zeros(P.size)
    live = P + float(g.L) != 0  # no load at all: no flow
    if np.any(live):
        r = solve(P[live], L=float(g.L), S=float(g.S) if wall_obj.deformable else None, T=float(g.T), Phi=float(g.Phi),
                  wall=opts["wall"], chi_form=opts["chi_form"], elastic_law=elastic_law,
                  permeability_law=permeability_law, rtol=STEADY_RTOL, profiles=False)
        Q[live] = np.asarray(r.Q, dtype=float)
    table = dict(zip(P.tolist(), Q.tolist()))
    return table.__getitem__


def _at_jumps(times, protocol: Protocol):
    """Which of ``times`` are a jump's instant, within rounding (a uniform grid's ``t_end k/n`` lands an ulp or
    two beside a knot summed from the holds): there the outflow is unbounded in the continuum model."""
    jumps = protocol.jump_times()
    if jumps.size == 0:
        return np.zeros(np.shape(times), dtype=bool)
    k = np.clip(np.searchsorted(jumps, times), 1, jumps.size) - 1
    near = np.minimum(np.abs(times - jumps[k]), np.abs(times - jumps[np.minimum(k + 1, jumps.size - 1)]))
    return near <= 1e-12 * np.maximum(np.abs(times), 1.0)


def _default_times(protocol: Protocol, n_per_hold: int = 60):
    """Log-spaced times after every knot (where the fast part of a transient is) and uniform ones."""
    ts = [np.linspace(0.0, protocol.t_end, 4 * n_per_hold + 1)]
    for ta, tb, *_ in protocol.segments():
        span = tb - ta
        ts.append(ta + np.geomspace(1e-4 * span, span, n_per_hold))
    t = np.unique(np.concatenate(ts))
    t = t[(t >= 0) & (t <= protocol.t_end)]
    return t[~_at_jumps(t, protocol)]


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
        Rerun at half the cells and ``10 rtol`` and report the largest relative difference of the flows
        (the rerun integrated together with the run, one system, for the rigid and membrane walls).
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
    if not 0 <= float(g.L) <= P_MAX:
        raise OptionError("L", float(g.L), message=f"L={float(g.L):g} is out of range; need 0 <= L <= {P_MAX:g} (the bed's weight over E_s)")
    cells = int(cells)
    most = MAX_CELLS_COUPLED if wall_obj.coupled else MAX_CELLS
    if not 16 <= cells <= most:
        raise OptionError("cells", cells, message=f"cells={cells} is out of range; need 16 <= cells <= {most} for the "
                                                  f"{opts['wall']} wall (the work grows with cells x steps)")
    if not (1e-12 <= rtol < 0.1):
        raise OptionError("rtol", rtol, message=f"rtol={rtol:g} is out of range; need 1e-12 <= rtol < 0.1")
    times = _default_times(protocol) if times is None else np.asarray(times, dtype=float).ravel()
    if times.size > MAX_TIMES:
        raise InputError(f"{times.size} output times are more than {MAX_TIMES}; ask for fewer (each keeps a profile)")
    if (times.size == 0 or not np.all(np.isfinite(times)) or np.any(np.diff(times) < 0) or times[0] < 0
            or times[-1] > protocol.t_end * (1 + 1e-12)):
        raise InputError(f"output times must be increasing and within [0, {protocol.t_end:g}]")
    times = np.minimum(times, protocol.t_end)

    Q_steady_of = _steady_flows(protocol, g, wall_obj, opts, elastic_law, permeability_law)

    col = _Column(cells, g, wall_obj, closure)
    cols, tols = [col], [rtol]
    if error_estimate:  # rerun at fewer cells and a looser tolerance, stacked with the run (one integration)
        cols.append(_Column(max(int(cells * ESTIMATE_CELLS), 16), g, wall_obj, closure))
        tols.append(min(ESTIMATE_RTOL * rtol, 0.05))
    # one BLAS thread for the column's small dense solves (the coupled wall's): the same bits whatever the
    # caller's thread settings (a threaded LU rounds differently); restored on return
    with _one_blas_thread(), np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        runs = _integrate(cols, protocol, times, tols, progress=progress)
        run = runs[0]
        hist = _histories(col, run, times, protocol)
        coarse = _histories(cols[1], runs[1], times, protocol, flows_only=True) if error_estimate else None
    phi = hist["phi"]
    if not np.all(np.isfinite(phi)) or phi.min() <= 0.0 or phi.max() >= 1.0:
        raise SolverError(f"the porosity left (0, 1) (min {np.nanmin(phi):.3g}, max {np.nanmax(phi):.3g})",
                          regime="transient", hint="a stiffer wall or lower pressures (the reduced model needs small strains)")
    with np.errstate(divide="ignore", invalid="ignore"):
        levels = tuple(SETTLING_LEVELS) + tuple(float(x) for x in settling_levels if float(x) not in SETTLING_LEVELS)
        if any(not (0 < x < 1) for x in levels):
            raise OptionError("settling_levels", settling_levels, message="settling levels must be fractions in (0, 1)")
        holds = _settling(run, protocol, Q_steady_of, levels)
    est = float("nan")
    if error_estimate:
        # relative to the larger of the flow and the steady flows around its hold (Q_in passes through 0)
        qs = np.zeros(times.size)
        for h in holds:
            inside = (times >= h["t_start"]) & (times <= h["t_end"])
            qs[inside] = np.maximum(qs[inside], max(abs(h["Q_steady"]), abs(Q_steady_of(h["P_before"]))))
        scale = np.maximum(np.maximum(np.abs(hist["Q_out"]), np.abs(hist["Q_in"])), qs)
        floor = 1e-300
        d = np.maximum(np.abs(hist["Q_out"] - coarse["Q_out"]), np.abs(hist["Q_in"] - coarse["Q_in"]))
        d[_at_jumps(times, protocol)] = 0.0  # the instant of a jump: Q_out is unbounded there
        est = float(np.max(d / np.maximum(scale, floor)))
    unloading = [k + 1 for k, h in enumerate(holds) if h["unloading"]]
    bal = hist["volume_change"] - (hist["fluid_in"] - hist["fluid_expelled"])
    bal_scale = max(float(np.max(np.abs(hist["volume_change"]))), float(np.max(np.abs(hist["fluid_expelled"]))), 1e-300)
    diagnostics = dict(phi_min=float(phi.min()), phi_max=float(phi.max()), max_strain=hist["max_strain"],
                       valid_small_strain=bool(hist["max_strain"] <= 0.2),
                       compacted=bool(phi.max() <= float(g.Phi) * (1 + 1e-9)),
                       balance_residual=float(np.max(np.abs(bal)) / bal_scale), unloading_holds=unloading, **run["stats"])
    warnings = list(col.warnings)
    if hist["max_strain"] > 0.2:
        warnings.append(f"max |eps_zz| = {hist['max_strain']:.3g} exceeds the small-strain bound 0.2")
    if unloading:
        warnings.append(f"unloading: in hold(s) {', '.join(map(str, unloading))} the outflow turns negative (the model "
                        "draws water back in through the outlet, which a free-draining outlet cannot supply)")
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
