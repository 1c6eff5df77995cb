"""The steady solver object: answers that do not depend on history, the hostile panel, BLAS threads."""
import math

import numpy as np
import pytest

from beadflow.bench import HOSTILE, decide
from beadflow.errors import OptionError
from beadflow.model.edge.cache import EdgeCache
from beadflow.model.result import SCALAR_FIELDS
from beadflow.model.steady import solver as solver_module
from beadflow.model.steady.solver import SteadySolver, solve


def assert_same(a, b, q_rel=1e-12):
    """Every scalar field equal (Q to ``q_rel``; NaN equal to NaN), and the same warnings."""
    for name in SCALAR_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert type(x) is type(y), name
        if isinstance(x, float) and math.isnan(x):
            assert math.isnan(y), name
        elif name == "Q":
            assert x == pytest.approx(y, rel=q_rel), name
        elif name == "estimated_rel_error":
            assert x == pytest.approx(y, rel=1e-6, abs=1e-12), name  # a difference of two flows: rounding
        elif isinstance(x, float):
            assert x == pytest.approx(y, rel=1e-9, abs=1e-12), name
        else:
            assert x == y, name


#: (wall, P, S): below, beyond and far below the edge of either wall at S = 1, T = 1e-4, Phi = 0.05
#: (existence_limit: membrane P* = 1.30633, coupled 1.01702)
CASES = [("membrane", 0.97 * 1.30633, 1.0), ("membrane", 1.05 * 1.30633, 1.0), ("membrane", 0.5 * 1.30633, 1.0),
         ("coupled", 0.97 * 1.01702, 1.0), ("coupled", 1.05 * 1.01702, 1.0), ("coupled", 0.5 * 1.01702, 1.0)]


@pytest.mark.parametrize("wall, P, S", CASES)
def test_cold_warm_alone_and_in_a_batch_give_the_same_fields(wall, P, S):
    kw = dict(S=S, T=1e-4, Phi=0.05, wall=wall, errors="flag", profiles=False)
    s = SteadySolver()
    cold = s.solve(P, **kw)
    assert cold.status == ("no-steady-state" if P > 1.02 * (1.0 if wall == "coupled" else 1.3) else "ok")
    warm = s.solve(P, **kw)
    assert_same(cold, warm)
    # warmed by another call first: the edge located at the solver's accuracy by existence_limit
    other = SteadySolver()
    other.existence_limit(S, wall=wall, rtol=1e-4)
    assert_same(cold, other.solve(P, **kw))
    # in a batch with its neighbours, cold
    batch = SteadySolver().solve(np.array([0.3 * P, P, P]), **kw)
    assert_same(cold, batch[1])
    assert_same(cold, batch[2])


def test_the_issue_17_point_is_the_same_cold_and_warm():
    """solve(1.5, S=1, T=1e-4, Phi=0.05, errors="flag") had chi_treatment "exact" cold and "" warm."""
    s = SteadySolver()
    a, b = s.solve(1.5, S=1.0, errors="flag"), s.solve(1.5, S=1.0, errors="flag")
    assert a.status == b.status == "no-steady-state" and a.chi_treatment == b.chi_treatment == ""
    assert_same(a, b)


def test_the_default_solver_keeps_edges_and_a_new_one_starts_empty(monkeypatch):
    monkeypatch.setattr(solver_module.DEFAULT_SOLVER, "edges", EdgeCache())
    solve(1.5, S=1.0, errors="flag")
    assert len(solver_module.DEFAULT_SOLVER.edges) == 1 and len(SteadySolver().edges) == 0


def test_method_options_are_keywords_and_unknown_ones_are_refused():
    r = solve(1.0, S=10.0, resolution=32)
    assert r.nodes == 32
    with pytest.raises(OptionError, match="unknown option 'nodes'"):
        solve(1.0, S=10.0, nodes=32)


@pytest.mark.parametrize("name, groups, decision", [
    pytest.param(*case, marks=pytest.mark.slow) if case[0].startswith(("issue 17: S = 1e-12", "S = 1e-12"))
    else case for case in HOSTILE])
def test_the_hostile_panel_is_decided(name, groups, decision):
    got, detail = decide(groups)
    assert got == decision, (name, detail)
    if got == "refused":
        assert "out of range" in detail and "use " in detail  # names the regime and what to try
    elif got == "ok":
        assert detail.Q >= 0 and math.isfinite(detail.Q)
    else:
        assert math.isnan(detail.Q)


def test_the_u_form_runs_on_one_blas_thread_and_restores_the_callers_setting(monkeypatch):
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from beadflow.model.steady import usystem

    blas = lambda: [d["num_threads"] for d in threadpoolctl.threadpool_info() if d["user_api"] == "blas"]
    if not blas():
        pytest.skip("no BLAS library visible to threadpoolctl")
    seen = []
    real = usystem._jacobian

    def spy(*a, **k):  # the u form's Jacobian, assembled for each of its dense solves
        seen.append(blas())
        return real(*a, **k)

    monkeypatch.setattr(usystem, "_jacobian", spy)
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        before = blas()
        r = SteadySolver().solve(1.2, S=1.0, errors="flag")  # near the edge: the u form
        after = blas()
    assert r.chi_treatment == "exact" and seen
    assert all(n == [1] * len(n) for n in seen)
    assert before == after and set(before) == {min(2, max(before))}
