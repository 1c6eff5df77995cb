"""The steady solver: validate -> route -> run each method on its rows -> fallbacks -> diagnose -> SteadyResult.

:class:`SteadySolver` owns the state a solve may reuse, an :class:`~beadflow.model.edge.cache.EdgeCache`
of located edges (a cache: it never changes an answer). :func:`solve` is :meth:`SteadySolver.solve` of
the default instance :data:`DEFAULT_SOLVER`; sweeps and maps hand their workers the edges explicitly.
The methods are the entries of :data:`METHODS`; which point goes where is :func:`~beadflow.model.steady.route.route`;
the declared fallbacks are :data:`FALLBACKS`.
"""
from __future__ import annotations

import inspect
import math
import time
from dataclasses import replace
from functools import lru_cache

import numpy as np

from beadflow.errors import OptionError, SolverError
from beadflow.model import asymptotics, chebyshev as cheb
from beadflow.model.edge.cache import EdgeCache
from beadflow.model.edge.limit import existence_limit as _existence_limit
from beadflow.model.groups import Groups, make_groups
from beadflow.model.laws import PHI_MAX, make_closure
from beadflow.model.options import DEFAULT_RTOL, Options
from beadflow.model.result import FIELD_DTYPES, SCALAR_FIELDS, STRING_FIELDS, SteadyResult, field_array
from beadflow.model.steady import diagnostics, kirchhoff, newton_fd, rigid, uform
from beadflow.model.steady.methods import Context, MethodResult
from beadflow.model.steady.route import beyond, route
from beadflow.model.wall import make_wall

#: Every method: name -> function of ``(groups, Context)`` returning a :class:`MethodResult` for them.
METHODS = {
    "rigid": rigid.solve,
    "kirchhoff": kirchhoff.ladder,
    "u-form": uform.method,
    "newton-fd": newton_fd.method,
    "beyond": beyond,
}
#: Declared fallbacks: (method, event) -> the method that takes the point then.
FALLBACKS = {
    ("kirchhoff", "hard point"): "u-form",  # Newton failed once resolved (handed on inside the ladder)
    ("kirchhoff", "failed self-check"): "u-form",  # an answer that breaks a physical bound
    ("u-form", "undecided"): "kirchhoff",  # neither solved nor proved to have no steady state
}
#: Keyword options of the methods (not part of the physics): see :meth:`SteadySolver.solve`.
METHOD_OPTIONS = ("resolution", "max_nodes", "P_edge")

#: Profiles of batch results are resampled onto the Chebyshev nodes of this order.
PROFILE_N = 256
PROFILES_AUTO_MAX = 1000
CHUNK = 8192


class SteadySolver:
    """The steady reduced model, with the edges of existence it has located kept for reuse.

    Parameters
    ----------
    edges : EdgeCache or dict, optional
        Edges already located (another solver's, or a map's :meth:`EdgeCache.export`); default empty.
    """

    def __init__(self, edges: EdgeCache | dict | None = None):
        self.edges = edges if isinstance(edges, EdgeCache) else EdgeCache(edges)

    def __repr__(self) -> str:
        return f"SteadySolver({self.edges!r})"

    def existence_limit(self, S, T=1e-4, Phi=0.05, L=0.0, wall: str = "membrane", *, bending: str = "on",
                        rtol: float = 1e-10):
        """:func:`beadflow.model.edge.limit.existence_limit`, keeping edges located at the solver's own
        accuracy in this solver's cache (its dense solves on one BLAS thread, as the u form's)."""
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return _existence_limit(S, T, Phi, L, wall, bending=bending, rtol=rtol, edges=self.edges)

    def solve(self, P, L=0.0, S=None, T=1e-4, Phi=0.05, *, wall: str = "membrane", method: str = "kirchhoff",
              rtol: float | None = None, gravity: str = "on", bending: str = "on", chi_form: str = "auto",
              elastic_law=None, permeability_law=None, profiles: bool | None = None, errors: str = "raise",
              progress=None, **method_options) -> SteadyResult:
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
        progress : callable, optional
            Called with the number of points finished after each chunk (for progress bars).
        **method_options
            The methods' own knobs (:data:`METHOD_OPTIONS`): ``resolution`` (fix the Chebyshev order for
            kirchhoff, grid points M for newton-fd, instead of adapting it to ``rtol``; for convergence
            studies), ``max_nodes`` (cap on the adaptive resolution, default 2048 Chebyshev nodes, 160000 grid
            points: a point that needs more is ``not-converged``; maps use a lower cap) and ``P_edge`` (the
            edge of existence of each point if already known, broadcast with the groups: points with
            ``P > P_edge (1 + 1e-6)`` are ``no-steady-state`` without a solve).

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
        opts, ctx, effects, described = _validate(wall, method, rtol, gravity, bending, chi_form, elastic_law,
                                                  permeability_law, errors, S, method_options)
        if not ctx.wall.deformable:
            S = np.inf if S is None else S
        need = ctx.wall.deformable
        g = make_groups(P, L, S, T, Phi, need_S=need, need_T=need and ctx.bending)
        if need and ctx.bending:
            _check_bending(g)
        shape, flat = g.shape, g.flat()
        if opts["gravity"] == "off":
            flat = Groups(flat.P, np.zeros_like(flat.L), flat.S, flat.T, flat.Phi)
        P_edge = method_options.get("P_edge")
        edge_in = None if P_edge is None else np.broadcast_to(np.asarray(P_edge, dtype=float), shape).ravel()
        n = flat.size
        keep = (n <= PROFILES_AUTO_MAX) if profiles is None else bool(profiles)
        parts = []
        for start in range(0, n, CHUNK):
            sl = slice(start, min(start + CHUNK, n))
            sub = flat if n <= CHUNK else flat.take(sl)
            c = _with(ctx, edges=self.edges, P_edge=None if edge_in is None else edge_in[sl])
            with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
                parts.append(_solve_flat(sub, c, keep))
            if progress is not None:
                progress(sl.stop - sl.start)
        out, edge, warnings, z, prof, native = _join(parts, n, keep)
        out["P"], out["L"], out["S"], out["T"], out["Phi"] = flat.P, flat.L, flat.S, flat.T, flat.Phi
        bad = out["status"] != "ok"
        if bad.any() and errors == "raise":
            raise _failure(flat, out, bad, opts, edge, ctx.closure)
        if shape == ():
            fields = _scalar_fields(out, bool(bad[0]))
        else:
            for name in _NAN_IF_FAILED:
                out[name] = np.where(bad, np.nan, out[name].astype(float))
            for name in _FALSE_IF_FAILED:
                out[name] = np.where(bad, False, out[name].astype(bool))
            fields = {name: field_array(name, out[name]).reshape(shape) for name in SCALAR_FIELDS}
            if keep and not native:
                prof = {k: v.reshape(shape + (v.shape[-1],)) for k, v in prof.items()}
        return SteadyResult(**fields, wall=opts["wall"], method=ctx.method, effects=dict(effects),
                            options=dict(described), rtol=ctx.rtol, elapsed_s=time.perf_counter() - t0,
                            warnings=warnings, z=z, profiles=prof)


#: The solver :func:`solve` and :func:`existence_limit` use.
DEFAULT_SOLVER = SteadySolver()


def solve(P, L=0.0, S=None, T=1e-4, Phi=0.05, **kw) -> SteadyResult:
    return DEFAULT_SOLVER.solve(P, L, S, T, Phi, **kw)


solve.__doc__ = (":meth:`SteadySolver.solve` of :data:`DEFAULT_SOLVER`.\n\n"
                 + inspect.cleandoc(SteadySolver.solve.__doc__))


def existence_limit(S, T=1e-4, Phi=0.05, L=0.0, wall: str = "membrane", *, bending: str = "on",
                    rtol: float = 1e-10):
    """:meth:`SteadySolver.existence_limit` of :data:`DEFAULT_SOLVER`: see
    :func:`beadflow.model.edge.limit.existence_limit`."""
    return DEFAULT_SOLVER.existence_limit(S, T, Phi, L, wall, bending=bending, rtol=rtol)


existence_limit.__doc__ = _existence_limit.__doc__


def _with(ctx, **changes):
    return replace(ctx, **changes)


def _validate(wall, method, rtol, gravity, bending, chi_form, elastic_law, permeability_law, errors, S, knobs):
    """The options of a call, validated: ``(Options, Context, effects, described)``."""
    opts, wall_obj, closure, effects, described = _setup(wall, method, gravity, bending, chi_form, elastic_law,
                                                          permeability_law)
    if errors not in ("raise", "flag"):
        raise OptionError("errors", errors, ("raise", "flag"))
    unknown = sorted(set(knobs) - set(METHOD_OPTIONS))
    if unknown:
        raise OptionError(unknown[0], knobs[unknown[0]], list(METHOD_OPTIONS),
                          message=f"unknown option '{unknown[0]}'")
    meth, on = opts["method"], opts["bending"] == "on"
    if wall_obj.deformable and S is None:
        raise OptionError("S", None, message=f"S is required for wall='{opts['wall']}' (or use wall='rigid')")
    rtol = float(DEFAULT_RTOL[meth] if rtol is None else rtol)
    if not (1e-13 <= rtol < 1):
        raise OptionError("rtol", rtol, message=f"rtol={rtol:g} is out of range; need 1e-13 <= rtol < 1 "
                          "(below 1e-13 the result is limited by rounding)")
    if meth == "newton-fd" and wall_obj.deformable and not on:
        raise OptionError("bending", "off", message="bending='off' (zero-width layers) needs method='kirchhoff'; "
                          "the finite-difference scheme needs T > 0")
    if opts["wall"] == "coupled" and not on:
        raise OptionError("bending", "off", message="the coupled wall needs bending on (T > 0); "
                          "use wall='membrane' for the T -> 0 limit")
    ctx = Context(wall=wall_obj, closure=closure, rtol=rtol, bending=on, method=meth,
                  resolution=knobs.get("resolution"), max_nodes=knobs.get("max_nodes"))
    return opts, ctx, effects, described


#: The bending-layer parameter ``Omega = ((S + 6G)/(4 S T))^(1/4)`` the solver resolves: below it the
#: bending length exceeds the column by ``1/Omega`` (the wall is the rigid tube to rounding), above it the
#: clamping layers are thinner than ``1/Omega`` of the column (the ``T -> 0`` limit, bending off).
OMEGA_RANGE = (1e-12, 1e8)


def _check_bending(g):
    """Refuse points whose bending layers are out of :data:`OMEGA_RANGE`, naming the limit to use instead."""
    with np.errstate(all="ignore"):
        Om = np.atleast_1d(g.Omega())
    lo, hi = OMEGA_RANGE
    bad = ~((Om >= lo) & (Om <= hi))
    if not bad.any():
        return
    i = int(np.flatnonzero(bad)[0])
    T, S, om = float(np.ravel(g.T)[i]), float(np.ravel(g.S)[i]), float(Om[i])
    if om < lo:
        raise OptionError("T", T, message=(
            f"T={T:g} (S={S:g}) is out of range: the bending length is {1 / om:.3g} column lengths, so the "
            "clamped wall does not bend (the rigid limit, chi below rounding); use wall='rigid'"))
    raise OptionError("T", T, message=(
        f"T={T:g} (S={S:g}) is out of range: the clamping layers are thinner than {1 / hi:g} of the column "
        f"(Omega = ((S + 2)/(4 S T))^(1/4) > {hi:g}), far below what the solver resolves (the T -> 0 limit); "
        "use bending='off' (zero-width layers)"))


@lru_cache(maxsize=64)
def _named_setup(key):
    opts = Options(**dict(zip(("wall", "method", "gravity", "bending", "chi_form", "elastic_law",
                                "permeability_law"), key)))
    wall_obj = make_wall(opts["wall"], chi_form=opts["chi_form"])
    closure = make_closure(opts["elastic_law"], opts["permeability_law"])
    return opts, wall_obj, closure, opts.effects(), opts.describe()


def _setup(*key):
    """The validated options, wall and closure of a call: a pure function of the names (the laws and walls
    are stateless; the result gets copies of the two dictionaries), kept per tuple of names."""
    if all(v is None or type(v) is str for v in key):
        return _named_setup(key)
    return _named_setup.__wrapped__(key)


def _solve_flat(g, ctx, keep):
    """Route the points ``g``, run each method on its rows, the declared fallbacks, and diagnose once.
    Returns ``(scalar fields, edge, [(z, rows, profiles)], warnings)``."""
    res, by = _run(g, ctx)
    diag, prof, bad, why = _diagnose(g, res, ctx, keep)
    retry = bad & (by == "kirchhoff") & ctx.u_form
    if retry.any():  # the declared fallback of a failed self-check: the u form
        ids = np.flatnonzero(retry)
        res = res.merge(ids, METHODS[FALLBACKS["kirchhoff", "failed self-check"]](g.take(ids), ctx))
        d2, prof2, bad[ids], why[ids] = _diagnose(g, res.take(ids), ctx, keep, offset=ids)
        for k in diag:
            diag[k][ids] = d2[k]
        prof = [_drop(p, ids) for p in prof] + prof2
    warnings = list(res.warnings)
    if bad.any():
        res.status[bad] = "not-converged"
        j = int(np.flatnonzero(bad)[0])
        warnings.append(f"self-check ({ctx.method}): {why[j]} at P={g.P[j]:g}; the answer was discarded")
    return _fields(g, res, diag, ctx), res.edge, prof, warnings


def _run(g, ctx):
    """Each method of :func:`route` on its rows (the u form's undecided points join the Kirchhoff ladder's,
    which hands its hard points to the u form): the joined :class:`MethodResult` and which method answered."""
    routes = route(g, ctx, ctx.edges)
    res = MethodResult.empty(g.size)
    by = np.full(g.size, "", dtype=object)
    undecided_u = set()  # points the u form has already left undecided
    for name in ("rigid", "newton-fd", "beyond", "u-form"):
        rows = routes.get(name)
        if rows is None or rows.size == 0:
            continue
        r = METHODS[name](g.take(rows), ctx)
        if name == "u-form":
            undecided = r.status == "not-converged"
            routes["kirchhoff"] = np.union1d(routes["kirchhoff"], rows[undecided])
            undecided_u = set(_points(g.take(rows[undecided])))
            rows, r = rows[~undecided], r.take(np.flatnonzero(~undecided))
        res = res.merge(rows, r)
        by[rows] = name
    rows = routes.get("kirchhoff")
    if rows is not None and rows.size:
        fallback = METHODS[FALLBACKS["kirchhoff", "hard point"]]
        hand = (lambda h: _hand_off(fallback, h, ctx, undecided_u)) if ctx.u_form else None
        res = res.merge(rows, METHODS["kirchhoff"](g.take(rows), _with(ctx, hand_off=hand)))
        by[rows] = "kirchhoff"
    return res, by


def _points(g):
    return zip(*(getattr(g, k).tolist() for k in ("P", "L", "S", "T", "Phi")))


def _hand_off(fallback, h, ctx, undecided):
    """The fallback on the hard points ``h``, except those it has already left undecided in this call
    (its answer is a pure function of the point and the edge cache: it would leave them undecided again)."""
    new = np.array([p not in undecided for p in _points(h)], dtype=bool)
    if new.all():
        return fallback(h, ctx)
    out = MethodResult.empty(h.size)
    if new.any():
        ids = np.flatnonzero(new)
        out = out.merge(ids, fallback(h.take(ids), ctx))
    return out


def _drop(group, ids):
    z, r, prof = group
    k = ~np.isin(r, ids)
    return z, r[k], {name: v[k] for name, v in prof.items()}


def _fields(g, res, diag, ctx) -> dict:
    """The scalar fields of the points ``g`` from their method result and diagnostics."""
    n, cl = g.size, ctx.closure
    Q_D = asymptotics.Q_darcy(g.P, g.L, g.Phi, cl)
    Q_p = asymptotics.Q_plateau(g.Phi, cl)
    regime = asymptotics.classify(res.Q, Q_D, Q_p)
    regime[res.status != "ok"] = "none"
    deformable = ctx.wall.deformable
    paper = cl.supports("asymptotic")  # the asymptotic solution is the paper's closure's
    return dict(
        Q=res.Q, Q_darcy=Q_D, Q_plateau=Q_p,
        Q_asymptotic=(asymptotics.Q_asymptotic(g.P, g.S if deformable else np.full(n, np.inf), g.Phi) if paper
                      else np.full(n, np.nan)),
        asymptotic_valid=(asymptotics.asymptotic_valid(g.P, g.L, g.S, g.T, g.Phi) if deformable and paper
                          else np.zeros(n, bool)),
        varphi=cl.outlet_porosity(g.P + g.L, g.Phi), regime=regime, nodes=res.nodes, iterations=res.iterations,
        estimated_rel_error=res.est, status=res.status, chi_treatment=res.treatment, **diag)


def _join(parts, n, keep):
    """The chunks' fields as arrays of ``n`` points, the edges, warnings and the output profiles (native nodes
    for a single point, else resampled onto :data:`PROFILE_N`)."""
    if len(parts) == 1:
        out, edge, groups, warnings = parts[0]
        out = dict(out)
        chunks = [(0, groups)]
    else:
        out = {name: np.empty(n, dtype=object if name in STRING_FIELDS else float) for name in SCALAR_FIELDS
               if name not in ("P", "L", "S", "T", "Phi")}
        edge, warnings, chunks, start = np.full(n, np.nan), [], [], 0
        for fields, e, groups, w in parts:
            m = e.size
            for k, v in fields.items():
                out[k][start:start + m] = v
            edge[start:start + m] = e
            warnings += [x for x in w if x not in warnings]
            chunks.append((start, groups))
            start += m
    z, prof = None, {}
    if keep and n == 1:
        if chunks[0][1]:
            z, _, p = chunks[0][1][0]
            prof = {k: v[0] for k, v in p.items()}
        return out, edge, warnings, z, prof, True
    if keep:
        z = cheb.nodes(PROFILE_N)
        for start, groups in chunks:
            for zg, idx, p in groups:
                for k, v in p.items():
                    arr = prof.setdefault(k, np.full((n, PROFILE_N + 1), np.nan))
                    arr[start + idx] = _to_output_grid(zg, v)
    return out, edge, warnings, z, prof, False


_SUMMARY = ("max_strain", "contact_margin", "length_change", "contact_ok", "compacted", "valid_small_strain")


def _diagnose(g, res, ctx, keep, offset=None):
    """Profiles, self-check and summary of every point with a profile in ``res`` (rows of ``g``, or
    ``offset[rows]`` for a sub-result). Returns ``(summary fields, [(z, rows, profiles)], bad, why)``."""
    n = res.size
    rows_of = (lambda r: r) if offset is None else (lambda r: offset[r])
    diag = {k: np.full(n, np.nan) for k in _SUMMARY[:3]}
    diag.update({k: np.zeros(n, dtype=bool) for k in _SUMMARY[3:]})
    bad, why = np.zeros(n, dtype=bool), np.full(n, "", dtype=object)
    out = []
    for z, r, phi, chi in res.profiles:
        i = rows_of(r)
        prof, margin = diagnostics.profiles(z, phi, chi, res.Q[r], g.P[i], g.L[i], g.Phi[i], ctx.closure,
                                            spectral=res.spectral, velocity=keep)
        b, w = diagnostics.self_check(prof, g.P[i], g.L[i])
        b &= res.status[r] == "ok"
        bad[r], why[r] = b, w
        summ = diagnostics.summarise(prof, margin, g.P[i], g.L[i], g.Phi[i], ctx.rtol)
        for k in _SUMMARY:
            diag[k][r] = summ[k]
        if keep:
            out.append((z, i, prof))
    return diag, out, bad, why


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


def _failure(g, out, bad, opts, edge, closure):
    i = int(np.flatnonzero(bad)[0])
    nbad = int(np.sum(bad))
    where = f"P={g.P[i]:g}, L={g.L[i]:g}, S={g.S[i]:g}, T={g.T[i]:g}, Phi={g.Phi[i]:g}"
    more = f" ({nbad} of {g.size} points)" if g.size > 1 else ""
    if out["status"][i] == "no-steady-state":
        chi_scale = (g.P[i] + g.L[i]) / (g.S[i] + 2.0) if np.isfinite(g.S[i]) else 0.0
        cap = float(np.broadcast_to(closure.phi_cap(g.Phi[i]), ()))
        peak = " (where this elastic law's stress peaks, sigma' = 0)" if cap < PHI_MAX else ""
        why = (f"that the porosity would have to exceed {cap:.6g} somewhere{peak}" if opts["wall"] != "coupled"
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
