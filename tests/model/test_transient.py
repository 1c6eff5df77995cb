"""The time-dependent reduced model against independent truths: the steady solver, the linear
consolidation series, the fluid balance, and hard cases that must stay bounded and physical."""
import numpy as np
import pytest

from beadflow.errors import InputError, OptionError
from beadflow.model.solve import solve
from beadflow.model.transient import (
    Protocol, TransientResult, consolidation_series, linear_diffusivity, simulate, step,
)

PHI = 0.12


@pytest.mark.parametrize("wall,S,cells", [("rigid", None, 128), ("membrane", 100.0, 128), ("coupled", 100.0, 96)])
def test_long_hold_returns_the_steady_flow(wall, S, cells):
    r = step(0.5, 1.0, 2000.0, wall=wall, S=S, T=1e-4, Phi=PHI, cells=cells, error_estimate=False)
    Q_ss = solve(1.0, S=S, T=1e-4, Phi=PHI, wall=wall, rtol=1e-10).Q
    assert abs(r.Q_out[-1] / Q_ss - 1) < 1e-6
    assert abs(r.Q_in[-1] / Q_ss - 1) < 1e-6
    assert r.diagnostics["steps"] < 1000  # the implicit integrator takes its Jacobian right (a wrong one stalls it)
    # the initial state is the steady state at P0: the inflow starts at the old steady flow
    Q0 = solve(0.5, S=S, T=1e-4, Phi=PHI, wall=wall, rtol=1e-10).Q
    r0 = step(0.5, 0.5, 10.0, wall=wall, S=S, T=1e-4, Phi=PHI, cells=cells, error_estimate=False)
    assert np.max(np.abs(r0.Q_out / Q0 - 1)) < 1e-6
    assert np.max(np.abs(r0.volume_change)) < 1e-9 * Q0


@pytest.mark.parametrize("wall,S,cells", [("rigid", None, 64), ("membrane", 100.0, 64), ("coupled", 100.0, 64)])
def test_the_collected_volume_is_the_time_integral_of_the_outflow(wall, S, cells):
    # the cumulative volume rides along in the integration; checked against a quadrature of Q_out on a fine
    # grid (an independent route): a volume left out of the error control came out as garbage (1e34) on
    # the coupled wall
    t = np.linspace(0.0, 30.0, 3001)
    r = step(0.5, 1.5, 30.0, wall=wall, S=S, T=1e-4, Phi=PHI, cells=cells, times=t, error_estimate=False)
    Q = np.asarray(r.Q_out, dtype=float)
    V = np.asarray(r.fluid_expelled, dtype=float)
    quad = np.concatenate([[0.0], np.cumsum(0.5 * (Q[1:] + Q[:-1]) * np.diff(r.t))])
    assert np.all(np.isfinite(V))
    k = np.searchsorted(r.t, 1.0)  # from t = 1 on: the outflow right after the step is singular for the trapezoid
    # rigid and membrane agree to 1e-6 (bounded at 1e-4). The coupled wall's differ by 7e-4 of the volume:
    # the integration error of its collected volume (docs/transient.md, "Validation"): 2.4e-6 at rtol 1e-8,
    # its outflow right to 5e-8 at rtol 1e-6; bounded here so that it cannot grow unseen
    tol = 2e-3 if wall == "coupled" else 1e-4
    assert np.max(np.abs((V[k:] - V[k]) - (quad[k:] - quad[k]))) < tol * (quad[-1] - quad[k])


@pytest.mark.parametrize("wall", ["membrane", "coupled"])
def test_the_numerator_as_one_gauss_sum_agrees_with_W_difference(wall):
    # the paper closure's interval numerator is one Gauss sum of c chi' - a phi'; the same laws as a generic
    # closure (not the class the closed forms recognise) take Delta W from W_difference instead: two routes
    from tests.model.test_laws import GenericKC, GenericMackenzie

    kw = dict(wall=wall, S=5.0, T=1e-4, Phi=PHI, cells=48, rtol=1e-10, error_estimate=False,
              times=np.geomspace(1e-4, 20.0, 40))
    fast = step(0.3, 1.0, 20.0, **kw)
    slow = step(0.3, 1.0, 20.0, elastic_law=GenericMackenzie(), permeability_law=GenericKC(), **kw)
    # measured: 2e-13 (membrane) and 1.4e-13 (coupled) of the outflow, 1e-15 of the inflow, 978 steps both
    assert np.max(np.abs(fast.Q_out / slow.Q_out - 1)) < 1e-11
    assert np.max(np.abs(fast.Q_in - slow.Q_in)) < 1e-11 * np.max(np.abs(slow.Q_in))


@pytest.mark.parametrize("wall", ["rigid", "membrane", "coupled"])
def test_the_end_flows_are_the_fluxes_end_intervals(wall):
    # the histories and the settling analysis take Q_out and Q_in from the two end intervals alone
    from beadflow.model.groups import make_groups
    from beadflow.model.laws import make_closure
    from beadflow.model.transient.column import _Column, _initial_profile, _steady_state
    from beadflow.model.wall import make_wall

    col = _Column(48, make_groups(1.0, 0.03, 100.0, 1e-4, PHI), make_wall(wall), make_closure())
    e = _steady_state(col, 0.5, _initial_profile(col, 0.5))
    E = e * (1.0 + 0.1 * np.random.default_rng(3).standard_normal((7, e.size)))
    P = np.linspace(0.2, 3.0, 7)
    F = col.fluxes(E, P)[0]
    Q_out, Q_in = col.end_flows(E, P)
    if wall == "coupled":  # the porosity response summed over the end intervals' points alone: rounding apart
        assert np.allclose(Q_out, -F[:, 0], rtol=1e-12, atol=0) and np.allclose(Q_in, -F[:, -1], rtol=1e-12, atol=0)
        E2 = E.copy()
        E2[:, 3] *= 3.0  # a cell off the end interval: the coupled wall's outflow sees it through chi
        Q2 = col.end_flows(E2, P)[0]
        assert np.allclose(Q2, -col.fluxes(E2, P)[0][:, 0], rtol=1e-12, atol=0)
        assert not np.allclose(Q2, Q_out, rtol=1e-9, atol=0)
    else:
        assert np.array_equal(Q_out, -F[:, 0]) and np.array_equal(Q_in, -F[:, -1])


def test_a_stack_of_columns_is_the_columns_side_by_side():
    # the error estimate's rerun rides in one integration with the run: the stacked right-hand side and
    # Jacobian must be exactly the columns' own, one after the other (the pinned cells between them inert)
    from beadflow.model.groups import make_groups
    from beadflow.model.laws import make_closure
    from beadflow.model.transient.column import _Column, _initial_profile, _Segment, _steady_state
    from beadflow.model.wall import make_wall

    rng = np.random.default_rng(5)
    for wall in ("rigid", "membrane"):
        g = make_groups(1.0, 0.03, 100.0, 1e-4, PHI)
        cols = [_Column(n, g, make_wall(wall), make_closure()) for n in (40, 20)]
        e0 = [_steady_state(c, 0.5, _initial_profile(c, 0.5)) for c in cols]
        stack = _Column.stack(cols)
        for seg in [(0.0, 1.0, 1.3, 1.3), (0.0, 1.0, 0.5, 2.0)]:
            one = [_Segment(c, seg, e) for c, e in zip(cols, e0)]
            both = _Segment(stack, seg, np.concatenate([e0[0], [0.0, 0.0], e0[1]]))
            y = [0.01 * rng.standard_normal(c.N + 2) for c in cols]
            assert np.array_equal(both.rhs(np.concatenate(y), 0.3), np.concatenate([s.rhs(x, 0.3) for s, x in zip(one, y)]))
            assert np.array_equal(both.jac(np.concatenate(y), 0.3), np.concatenate([s.jac(x, 0.3) for s, x in zip(one, y)], axis=1))


def test_small_step_from_rest_follows_the_linear_consolidation_series():
    D = linear_diffusivity(PHI)
    assert D == pytest.approx(4 * PHI**2 / (9 * (1 - PHI) ** 2), rel=1e-14)
    tD = np.geomspace(0.02, 2.0, 40)
    r = step(0.0, 1e-6, 3.0 / D, wall="rigid", Phi=PHI, times=tD / D, cells=256, rtol=1e-8, error_estimate=False)
    Q_ss = solve(1e-6, Phi=PHI, wall="rigid").Q
    # relative to the step's steady flow: Q_in itself starts near 0 (the series is ~3e-5 at tD = 0.02)
    out = (r.Q_out - Q_ss * consolidation_series(r.t, D)) / Q_ss
    inl = (r.Q_in - Q_ss * consolidation_series(r.t, D, inlet=True)) / Q_ss
    assert np.max(np.abs(out)) < 1e-4
    assert np.max(np.abs(inl)) < 1e-4
    # settling to 1%: 2 exp(-pi^2 D t) = 0.01 (the n >= 2 terms are 1e-9 there)
    t1 = np.log(200.0) / (np.pi**2 * D)
    assert r.settling_time["1%"] == pytest.approx(t1, rel=2e-3)
    assert r.settling_time["0.1%"] == pytest.approx(np.log(2000.0) / (np.pi**2 * D), rel=2e-3)


def test_consolidation_series_limits():
    D = 0.3
    assert consolidation_series(np.array([100.0]), D)[0] == pytest.approx(1.0, abs=1e-12)
    # small times: Jacobi's imaginary transformation, 1 + 2 sum q^(n^2) = sqrt(1/(pi D t)) (1 + ...)
    t = 1e-3 / D
    assert consolidation_series(np.array([t]), D)[0] == pytest.approx(np.sqrt(1.0 / (np.pi * D * t)), rel=1e-10)


@pytest.mark.slow
def test_fluid_balance_closes():
    from scipy.integrate import simpson

    u = np.linspace(np.log(1e-14), np.log(300.0), 4001)
    tt = np.concatenate([[0.0], np.exp(u)])
    tt[-1] = 300.0
    p = Protocol.step(0.5, 2.0, 300.0)
    r = simulate(p, S=100.0, T=1e-4, Phi=PHI, times=tt, cells=128, rtol=1e-9, error_estimate=False)
    # independent quadrature of the reported flows: Simpson in ln t (the flows vary over decades of t);
    # before 1e-14 the outflow is bounded by its value on the finest cell: that interval adds < 1e-10
    q = r.Q_out[1:] - r.Q_in[1:]
    integral = simpson(q * tt[1:], x=u) + tt[1] * q[0]
    total = abs(r.volume_change[-1])
    assert abs(integral + r.volume_change[-1]) < 1e-6 * total
    # and the integrator's own volumes close it to rounding
    assert np.max(np.abs(r.volume_change - (r.fluid_in - r.fluid_expelled))) < 1e-12 * total
    # volume change from the profiles themselves (the cells' J), independent of the fluxes
    from beadflow.model.chebyshev import nodes

    J = (1 - PHI) / (1 - r.phi[-1, 1:-1])
    h = np.diff(nodes(r.cells))  # the cells' widths (faces at the Chebyshev nodes)
    assert abs(np.pi * np.sum(h * (J - 1)) - np.pi * np.sum(h * ((1 - PHI) / (1 - r.phi[0, 1:-1]) - 1)) - r.volume_change[-1]) < 1e-9 * total


HARD = {
    "plateau 0 -> 100 (thin outlet layer)": dict(protocol=Protocol.step(0.0, 100.0, 400.0), wall="rigid"),
    "plateau 0 -> 100, membrane S = 1e4": dict(protocol=Protocol.step(0.0, 100.0, 400.0), S=1e4),
    "step down 3 -> 0.5": dict(protocol=Protocol.step(3.0, 0.5, 400.0), S=100.0),
    "soft wall S = 0.5": dict(protocol=Protocol.step(0.0, 0.2, 400.0), S=0.5),
    "S = 1e7": dict(protocol=Protocol.step(0.5, 2.0, 400.0), S=1e7),
    "12 up, 12 down": dict(protocol=Protocol.from_steps([(p, 300.0) for p in np.r_[np.linspace(0.25, 3, 12), np.linspace(3, 0.25, 12)]]), S=100.0),
}


@pytest.mark.parametrize("name", list(HARD))
def test_hard_cases_stay_bounded_and_physical(name):
    kw = dict(HARD[name])
    r = simulate(kw.pop("protocol"), T=1e-4, Phi=PHI, cells=96, **kw)
    assert r.status == "ok"
    assert 0.0 < r.diagnostics["phi_min"] and r.diagnostics["phi_max"] < 1.0
    assert np.all((r.phi > 0) & (r.phi < 1))
    # bounded work per hold: flux evaluations (VODE's steps are cheaper than scipy BDF's: ~1.4 evaluations each)
    assert r.diagnostics["nfev"] < 1000 * len(r.holds)
    assert r.estimated_rel_error < 0.2  # dominated by the first output times after each step
    for h in r.holds:  # every hold is long enough to end within 1e-3 of its steady flow
        assert abs(h["bias"]) < 1e-3, h
        assert h["settled"]["0.1%"] and 0 < h["settling_time"]["1%"] < h["settling_time"]["0.1%"] < h["t_end"] - h["t_start"]
    assert np.max(np.abs(r.volume_change - (r.fluid_in - r.fluid_expelled))) <= 1e-11 * max(1.0, np.max(np.abs(r.fluid_expelled)))


def test_step_down_decompacts_and_the_inflow_leads():
    r = step(3.0, 0.5, 200.0, S=100.0, Phi=PHI, cells=96, error_estimate=False)
    assert r.volume_change[-1] > 0  # the bed takes fluid up
    early = r.t < 5.0
    assert np.all(r.Q_in[early] >= r.Q_out[early] - 1e-12)


def test_error_estimate_bounds_the_error_against_a_fine_run():
    p = Protocol.step(0.5, 2.0, 100.0)
    times = np.geomspace(0.05, 100.0, 30)
    r = simulate(p, S=100.0, Phi=PHI, times=times, cells=64)
    fine = simulate(p, S=100.0, Phi=PHI, times=times, cells=512, rtol=1e-8, error_estimate=False)
    err = np.max(np.abs(r.Q_out - fine.Q_out) / fine.Q_out)
    assert 0 < err <= r.estimated_rel_error


def test_result_round_trips_through_a_dict():
    r = step(0.0, 1.0, 50.0, S=100.0, Phi=PHI, cells=32)
    d = r.to_dict()
    import json

    back = TransientResult.from_dict(json.loads(json.dumps(d, allow_nan=False)))
    np.testing.assert_array_equal(back.Q_out, r.Q_out)
    np.testing.assert_array_equal(back.phi, r.phi)
    assert json.dumps(back.to_dict()) == json.dumps(d)
    assert back.protocol.to_dict() == r.protocol.to_dict()


def test_protocol_from_samples_keeps_steps_and_drops_noise():
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 90.0, 0.1)
    P_true = np.where(t < 30, 0.5, np.where(t < 60, 1.0, 1.5))
    P = P_true + 1e-5 * rng.standard_normal(t.size)
    pr = Protocol.from_samples(t, P, tol=1e-3)
    assert pr.t.size < 12
    np.testing.assert_allclose(pr.pressure(t), P_true, atol=2e-3)
    assert len(pr.holds()) >= 3


def test_protocol_validation():
    with pytest.raises(InputError):
        Protocol([0.0, 1.0], [1.0], 0.0)
    with pytest.raises(InputError):
        Protocol([1.0, 0.0], [1.0, 1.0], 0.0)
    with pytest.raises(InputError):
        Protocol.from_steps([(1.0, -2.0)])
    with pytest.raises(OptionError):
        step(0.0, 1.0, 1.0, wall="membrane", S=None)
    pr = Protocol.from_steps([(1.0, 2.0), (2.0, 3.0)])
    assert pr.pressure(np.array([0.0, 1.99, 2.0, 4.9]))[2] == 2.0
    assert [h[2] for h in pr.holds()] == [1.0, 2.0]
    np.testing.assert_array_equal(pr.jump_times(), [0.0, 2.0])


def test_the_answer_does_not_depend_on_the_callers_blas_threads():
    # the coupled column's dense solves run on one BLAS thread inside the call: a threaded LU rounded
    # differently (4e-8 apart in the example sleeve's window flows), so a pipeline run in-process and one
    # from the command line disagreed; the caller's setting is back afterwards
    from threadpoolctl import threadpool_info, threadpool_limits

    before = [i["num_threads"] for i in threadpool_info()]
    a = step(0.5, 1.5, 5.0, wall="coupled", S=100.0, T=1e-4, Phi=PHI, cells=64, error_estimate=False)
    assert [i["num_threads"] for i in threadpool_info()] == before
    with threadpool_limits(limits=1):
        b = step(0.5, 1.5, 5.0, wall="coupled", S=100.0, T=1e-4, Phi=PHI, cells=64, error_estimate=False)
    assert np.array_equal(a.Q_out, b.Q_out) and np.array_equal(a.fluid_expelled, b.fluid_expelled)


def test_the_error_estimate_leaves_out_the_jump_instants_within_rounding():
    """Knots summed from holds of 347.437... land an ulp beside the uniform output grid's ``t_end k/n``: that
    output time is the jump's instant, where the outflow is unbounded (the estimate said 0.75 there, on a run
    accurate to 6e-5). Such times are neither default output times nor in the estimate, which still bounds the
    error against a fine run."""
    from beadflow.model.transient.integrate import _at_jumps, _default_times

    hold = 347.4372147882603
    proto = Protocol.from_steps([(P, hold) for P in (0.158, 0.192, 0.240, 0.309, 0.398, 0.535)])
    grid = np.linspace(0.0, proto.t_end, 241)  # the default times' uniform part
    knots = proto.jump_times()
    assert np.any([np.any((g != knots) & (np.abs(g - knots) <= 1e-12 * g)) for g in grid])  # the case exists
    times = _default_times(proto)
    assert not np.any(_at_jumps(times, proto))
    assert np.all(_at_jumps(knots * (1 + 2e-16), proto)) and not np.any(_at_jumps(knots[1:] * (1 + 1e-9), proto))
    kw = dict(L=0.0356, S=8.4, T=1.6e-7, Phi=0.15, wall="membrane")
    r = simulate(proto, **kw)
    fine = simulate(proto, cells=512, rtol=1e-8, error_estimate=False, **kw)
    scale = np.maximum(np.maximum(np.abs(r.Q_out), np.abs(r.Q_in)), min(abs(h["Q_steady"]) for h in r.holds))
    true = float(np.max(np.maximum(np.abs(r.Q_out - fine.Q_out), np.abs(r.Q_in - fine.Q_in)) / scale))
    assert true <= r.estimated_rel_error <= 1e-3
