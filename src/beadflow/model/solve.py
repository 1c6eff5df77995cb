"""The one entry point of the model: groups + effects -> method -> :class:`SteadyResult`."""
from __future__ import annotations

import math
import time

import numpy as np

from beadflow.errors import OptionError, SolverError
from beadflow.model import asymptotics, chebyshev as cheb, diagnostics, existence, kirchhoff, newton_fd
from beadflow.model.options import DEFAULT_RTOL, Options
from beadflow.model.groups import Groups, make_groups
from beadflow.model.laws import make_closure
from beadflow.model.result import FIELD_DTYPES, SCALAR_FIELDS, STRING_FIELDS, SteadyResult, field_array
from beadflow.model.wall import make_wall

#: Profiles of batch results are resampled onto the Chebyshev nodes of this order.
PROFILE_N = 256
RIGID_N = 128
PROFILES_AUTO_MAX = 1000
CHUNK = 8192


def solve(
    P,
    L=0.0,
    S=None,
    T=1e-4,
    Phi=0.05,
    *,
    wall: str = "membrane",
    method: str = "kirchhoff",
    rtol: float | None = None,
    gravity: str = "on",
    bending: str = "on",
    chi_form: str = "auto",
    elastic_law=None,
    permeability_law=None,
    profiles: bool | None = None,
    errors: str = "raise",
    resolution: int | None = None,
    max_nodes: int | None = None,
    P_edge=None,
    progress=None,
) -> SteadyResult:
    """Solve the steady reduced model for one point or a broadcast batch of points.

    Parameters
    ----------
    P : float or array_like
        Imposed pressure drop over the skeleton modulus, ``P*/E_s``.
    L : float or array_like
        Gravity group ``rho g l0 / E_s`` (the bed's weight).
    S : float or array_like
        Membrane-to-skeleton stiffness ratio ``E_b t_w / (E_s r0)``; required unless ``wall="rigid"``.
    T : float or array_like
        Bending parameter ``eps^4 (t_w/r0)^2 / (12 (1 - nu_b^2))``.
    Phi : float or array_like
        Reference porosity, in (0, 1).
    wall : {"membrane", "rigid", "coupled"}
        ``membrane`` is the paper's simplified model (eq. nonDFvk3/F(z)); ``coupled`` solves the full membrane
        equation (eq. nonDFvk2) together with the porosity.
    method : {"kirchhoff", "newton-fd"}
        ``kirchhoff`` (default): spectral solution of the Kirchhoff-transformed problem with an error
        estimate; ``newton-fd``: the paper's finite-difference Newton scheme with grid doubling.
    rtol : float, optional
        Requested relative accuracy of ``Q``: default 1e-8 (kirchhoff); for newton-fd it is the paper's
        grid tolerance on the L1 change of ``phi`` (default 1e-4).
    gravity, bending : {"on", "off"}
        Effects: gravity off drops ``L``; bending off is the ``T -> 0`` limit of the clamped membrane.
    chi_form : {"auto", "exact", "boundary-layer"}
        How the membrane's bending layers are computed (see :class:`~beadflow.model.wall.MembraneWall`).
    elastic_law, permeability_law : str or law instance, optional
        Closures; default the paper's Mackenzie moduli and Kozeny-Carman permeability.
    profiles : bool, optional
        Keep ``phi(z)``, ``chi(z)``, ... (default: for up to 1000 points).
    errors : {"raise", "flag"}
        ``raise``: a point without a converged solution raises :class:`~beadflow.errors.SolverError`;
        ``flag``: its ``status`` says why and its ``Q`` is NaN.
    resolution : int, optional
        Fix the resolution (Chebyshev order for kirchhoff, grid points M for newton-fd) instead of adapting
        it to ``rtol``; for convergence studies and benchmarks.
    max_nodes : int, optional
        Cap on the adaptive resolution (default 2048 Chebyshev nodes, 160000 grid points): a point that
        needs more is reported ``not-converged``. Maps use a lower cap to bound the cost of the few
        points on the edge of existence.
    P_edge : float or array_like, optional
        The edge of existence of each point if already known (:func:`beadflow.existence_limit` ``.P``,
        broadcast with the groups): points with ``P > P_edge (1 + 1e-6)`` are reported ``no-steady-state``
        without being solved (maps compute the edge once per column).
    progress : callable, optional
        Called with the number of points finished after each chunk (for progress bars).

    Returns
    -------
    SteadyResult
        Fields have the broadcast shape of the inputs; scalars in give scalars out.

    Examples
    --------
    >>> r = solve(890.0, S=1e4, T=1e-4, Phi=0.05)
    >>> round(r.Q / r.Q_plateau, 3)
    1.84
    """
    t0 = time.perf_counter()
    opts, wall_obj, closure, effects, described = _setup(wall, method, gravity, bending, chi_form, elastic_law,
                                                          permeability_law)
    if errors not in ("raise", "flag"):
        raise OptionError("errors", errors, ("raise", "flag"))
    deformable = wall_obj.deformable
    bending_on = opts["bending"] == "on"
    if deformable and S is None:
        raise OptionError("S", None, message=f"S is required for wall='{opts['wall']}' (or use wall='rigid')")
    if not deformable:
        S = np.inf if S is None else S
    meth = opts["method"]
    if rtol is None:
        rtol = DEFAULT_RTOL[meth]
    rtol = float(rtol)
    if not (1e-13 <= rtol < 1):
        raise OptionError("rtol", rtol, message=f"rtol={rtol:g} is out of range; need 1e-13 <= rtol < 1 "
                          "(below 1e-13 the result is limited by rounding)")
    if meth == "newton-fd" and deformable and not bending_on:
        raise OptionError("bending", "off", message="bending='off' (zero-width layers) needs method='kirchhoff'; "
                          "the finite-difference scheme needs T > 0")
    if opts["wall"] == "coupled" and not bending_on:
        raise OptionError("bending", "off", message="the coupled wall needs bending on (T > 0); "
                          "use wall='membrane' for the T -> 0 limit")
    g = make_groups(P, L, S, T, Phi, need_S=deformable, need_T=deformable and bending_on)
    shape = g.shape
    flat = g.flat()
    if opts["gravity"] == "off":
        flat = Groups(flat.P, np.zeros_like(flat.L), flat.S, flat.T, flat.Phi)
    edge_in = None
    if P_edge is not None:
        edge_in = np.broadcast_to(np.asarray(P_edge, dtype=float), shape).ravel()
    n = flat.size
    keep = (n <= PROFILES_AUTO_MAX) if profiles is None else bool(profiles)
    native = keep and n == 1

    one_chunk = 0 < n <= CHUNK
    if not one_chunk:
        out = {name: np.empty(n, dtype=object if name in STRING_FIELDS else float) for name in SCALAR_FIELDS}
    prof_out = {}
    z_out = None
    warnings: list[str] = []
    edge = None if one_chunk else np.full(n, np.nan)
    for start in range(0, n, CHUNK):
        sl = slice(start, min(start + CHUNK, n))
        sub = flat if n <= CHUNK else flat.take(sl)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            res = _solve_chunk(sub, wall_obj, closure, meth, rtol, bending_on, resolution, keep, max_nodes,
                               None if edge_in is None else edge_in[sl])
        for w in res["warnings"]:
            if w not in warnings:
                warnings.append(w)
        if one_chunk:
            out = dict(res["scalars"])
            edge = res["edge"]
        else:
            for k, v in res["scalars"].items():
                out[k][sl] = v
            edge[sl] = res["edge"]
        for z, idx, prof in res["profiles"]:
            if native:
                z_out = z
                prof_out = {k: v[0] for k, v in prof.items()}
                continue
            z_out = cheb.nodes(PROFILE_N)
            for k, v in prof.items():
                arr = prof_out.setdefault(k, np.full((n, PROFILE_N + 1), np.nan))
                arr[start + idx] = _to_output_grid(z, v)
        if progress is not None:
            progress(sl.stop - sl.start)

    out["P"], out["L"], out["S"], out["T"], out["Phi"] = flat.P, flat.L, flat.S, flat.T, flat.Phi
    bad = out["status"] != "ok"
    if bad.any() and errors == "raise":
        raise _failure(flat, out, bad, opts, edge)
    if shape == ():
        fields = _scalar_fields(out, bool(bad[0]))
    else:
        for name in _NAN_IF_FAILED:
            out[name] = np.where(bad, np.nan, out[name].astype(float))
        for name in _FALSE_IF_FAILED:
            out[name] = np.where(bad, False, out[name].astype(bool))
        fields = {name: field_array(name, out[name]).reshape(shape) for name in SCALAR_FIELDS}
    if keep and not native:
        prof_out = {k: v.reshape(shape + (PROFILE_N + 1,)) for k, v in prof_out.items()}
    return SteadyResult(**fields, wall=opts["wall"], method=meth, effects=dict(effects), options=dict(described),
                        rtol=rtol, elapsed_s=time.perf_counter() - t0, warnings=warnings, z=z_out, profiles=prof_out)


#: Options given as names (or left out), validated once: ``(Options, wall, closure, effects, described)``.
_SETUPS: dict = {}


def _setup(wall, method, gravity, bending, chi_form, elastic_law, permeability_law):
    """The validated options, wall and closure of a call; kept per argument tuple when every option is a
    name (the laws and walls are stateless, and the result gets copies of the two dictionaries)."""
    key = (wall, method, gravity, bending, chi_form, elastic_law, permeability_law)
    named = all(v is None or type(v) is str for v in key)
    got = _SETUPS.get(key) if named else None
    if got is not None:
        return got
    opts = Options(wall=wall, method=method, gravity=gravity, bending=bending, chi_form=chi_form,
                   elastic_law=elastic_law, permeability_law=permeability_law)
    wall_obj = make_wall(opts["wall"], chi_form=opts["chi_form"])
    closure = make_closure(opts["elastic_law"], opts["permeability_law"])
    got = (opts, wall_obj, closure, opts.effects(), opts.describe())
    if named:
        _SETUPS[key] = got  # validated names only: a bounded set
    return got


_NAN_IF_FAILED = ("Q", "max_strain", "contact_margin", "length_change", "estimated_rel_error")
_FALSE_IF_FAILED = ("contact_ok", "compacted", "valid_small_strain")
_PYTHON_TYPE = {float: float, bool: bool, int: int}


def _scalar_fields(out, failed: bool) -> dict:
    """The fields of a single point as Python scalars (what ``field_array(...).item()`` gives)."""
    fields = {}
    for name in SCALAR_FIELDS:
        v = out[name][0]
        if failed and name in _NAN_IF_FAILED:
            v = np.nan
        elif failed and name in _FALSE_IF_FAILED:
            v = False
        kind = FIELD_DTYPES[name]
        if kind is object:
            fields[name] = v
        elif kind is int and not math.isfinite(v):
            fields[name] = field_array(name, [v]).item()
        else:
            fields[name] = _PYTHON_TYPE[kind](v)
    return fields


def _to_output_grid(z, v):
    """Rows ``v`` on nodes ``z`` to the output Chebyshev grid (spectral resampling, or linear for FD grids)."""
    N = len(z) - 1
    if len(z) > 2 and np.allclose(z, cheb.nodes(N)):
        return cheb.resample(v, PROFILE_N)
    return np.stack([np.interp(cheb.nodes(PROFILE_N), z, row) for row in np.atleast_2d(v)])


def _solve_chunk(g, wall, closure, meth, rtol, bending_on, resolution, keep, max_nodes=None, P_edge=None):
    """Solve one chunk; returns scalars, and profiles grouped by node set: ``[(z, indices, {name: rows})]``."""
    n = g.size
    warnings = []
    edge = np.full(n, np.nan)
    varphi = closure.outlet_porosity(g.P + g.L, g.Phi)
    if not wall.deformable and meth == "kirchhoff":
        N = resolution or RIGID_N
        z = cheb.nodes(N)
        W0 = closure.W(varphi, g.Phi)
        Q = closure.delta_W(g.P + g.L, g.Phi)
        phi = closure.W_inverse(W0[:, None] + Q[:, None] * z, g.Phi[:, None])
        phi[:, -1] = g.Phi
        groups = [(z, np.arange(n), phi, np.zeros_like(phi))]
        N_arr, it, est = np.full(n, N), np.zeros(n, dtype=int), np.full(n, 1e-15)
        status, treatment = np.full(n, "ok", dtype=object), np.full(n, "none", dtype=object)
        spectral = True
    elif meth == "kirchhoff":
        r = kirchhoff.solve(g, wall, closure, rtol=rtol, bending=bending_on, fixed_N=resolution, P_edge=P_edge,
                            n_max=max_nodes or kirchhoff.N_MAX)
        warnings += r["warnings"]
        Q, N_arr, it, est, status, treatment = r["Q"], r["N"], r["iterations"], r["est"], r["status"], r["treatment"]
        groups = [(cheb.nodes(N), idx, phi, chi) for N, (idx, phi, chi) in sorted(r["profiles"].items())]
        spectral = True
        edge = r["edge"].copy()
        Q, status, treatment = Q.copy(), status.copy(), treatment.copy()
    else:
        r = newton_fd.solve(g, wall, closure, tol_grid=rtol, fixed_M=resolution,
                            m_max=max_nodes or newton_fd.M_MAX)
        warnings += r["warnings"]
        Q, N_arr, it, est, status, treatment = r["Q"], r["M"], r["iterations"], r["est"], r["status"], r["treatment"]
        status = status.copy()
        groups = [(r["z"][i], np.array([i]), r["phi"][i][None, :], r["chi"][i][None, :])
                  for i in range(n) if r["z"][i] is not None]
        spectral = False
    scal = {k: np.full(n, np.nan) for k in ("max_strain", "contact_margin", "length_change")}
    flags = {k: np.zeros(n, dtype=bool) for k in ("contact_ok", "compacted", "valid_small_strain")}
    out_profiles = []
    retry = []  # points whose answer failed the self-check and that the u form can solve
    u_form = meth == "kirchhoff" and closure.analytic and bending_on and wall.deformable

    def diagnose(z, idx, phi, chi, final):
        prof, margin = diagnostics.profiles(z, phi, chi, Q[idx], g.P[idx], g.L[idx], g.Phi[idx], closure,
                                            spectral=spectral, velocity=keep)
        bad, why = diagnostics.self_check(prof, g.P[idx], g.L[idx])
        bad &= status[idx] == "ok"
        if bad.any() and not final and u_form:
            retry.append(idx[bad])
            keep_rows = ~bad
            idx, phi, chi = idx[keep_rows], phi[keep_rows], chi[keep_rows]
            prof = {k: v[keep_rows] for k, v in prof.items()}
            margin, bad = margin[keep_rows], bad[keep_rows]
        if bad.any():
            status[idx[bad]] = "not-converged"
            j = int(np.flatnonzero(bad)[0])
            text = f"self-check ({meth}): {why[j]} at P={g.P[idx[j]]:g}; the answer was discarded"
            if text not in warnings:
                warnings.append(text)
        if idx.size == 0:
            return
        summ = diagnostics.summarise(prof, margin, g.P[idx], g.L[idx], g.Phi[idx], rtol)
        for k in scal:
            scal[k][idx] = summ[k]
        for k in flags:
            flags[k][idx] = summ[k]
        if keep:
            out_profiles.append((z, idx, prof))

    for z, idx, phi, chi in groups:
        diagnose(z, idx, phi, chi, final=False)
    if retry:
        # the Kirchhoff answer broke a physical bound: solve those points again in the u form
        idx = np.concatenate(retry)
        h = g.take(idx)
        r2 = existence.solve_hard(h.P, h.L, h.S, h.T, h.Phi, rtol=rtol, n_max=existence.u_form_cap(max_nodes or kirchhoff.N_MAX),
                                  wall="coupled" if getattr(wall, "coupled", False) else "membrane")
        Q[idx], N_arr[idx], est[idx], status[idx] = r2["Q"], r2["N"], r2["est"], r2["status"]
        treatment[idx] = "exact"
        edge[idx] = np.where(np.isfinite(r2["edge"]), r2["edge"], edge[idx])
        for N, (j, phi, chi) in sorted(r2["profiles"].items()):
            diagnose(cheb.nodes(N), idx[j], phi, chi, final=True)
    Q_D = asymptotics.Q_darcy(g.P, g.L, g.Phi, closure)
    Q_p = asymptotics.Q_plateau(g.Phi, closure)
    regime = asymptotics.classify(Q, Q_D, Q_p)
    regime[status != "ok"] = "none"
    scalars = dict(
        Q=Q, Q_darcy=Q_D, Q_plateau=Q_p,
        Q_asymptotic=asymptotics.Q_asymptotic(g.P, g.S if wall.deformable else np.full(n, np.inf), g.Phi),
        asymptotic_valid=asymptotics.asymptotic_valid(g.P, g.L, g.S, g.T, g.Phi) if wall.deformable else np.zeros(n, bool),
        varphi=varphi, regime=regime,
        nodes=N_arr, iterations=it, estimated_rel_error=est, status=status, chi_treatment=treatment,
        **scal, **flags,
    )
    return dict(scalars=scalars, profiles=out_profiles, warnings=warnings, edge=edge)


def _failure(g, out, bad, opts, edge):
    i = int(np.flatnonzero(bad)[0])
    nbad = int(np.sum(bad))
    where = f"P={g.P[i]:g}, L={g.L[i]:g}, S={g.S[i]:g}, T={g.T[i]:g}, Phi={g.Phi[i]:g}"
    more = f" ({nbad} of {g.size} points)" if g.size > 1 else ""
    if out["status"][i] == "no-steady-state":
        chi_scale = (g.P[i] + g.L[i]) / (g.S[i] + 2.0) if np.isfinite(g.S[i]) else 0.0
        why = (f"that the porosity would have to exceed {kirchhoff.PHI_MAX} somewhere" if opts["wall"] != "coupled"
               else "that no steady state is left (on the coupled wall the porosity's push on the wall ends the "
                    "branch of steady states, at a fold or where the porosity reaches 1)")
        return SolverError(
            f"no steady state at {where}{more}: the wall bulges so far (chi ~ {chi_scale:.3g}) {why}; the reduced "
            f"model does not apply here (strains far above 0.2)" + (
                f"; steady states end at P* = {edge[i]:.6g} for these S, T, Phi, L" if np.isfinite(edge[i]) else ""),
            regime="wall-driven dilation", hint="a stiffer sleeve (larger S) or a lower P",
        )
    other = "the kirchhoff method" if opts["method"] != "kirchhoff" else "method='newton-fd' as a cross-check"
    return SolverError(
        f"did not converge at {where}{more} (method {opts['method']}, status {out['status'][i]})",
        regime="solver", hint=f"a looser rtol, or {other}",
    )
