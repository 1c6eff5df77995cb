"""The compiled single-point ladder (beadflow.model.kernel) against the numpy path it mirrors.

The numpy Kirchhoff ladder is the second method here: every comparison solves the same point with
the kernel and with ``BEADFLOW_KERNEL=numpy``. Over the bench panel and 400 seeded random regular
points the flow rates agree to 2e-15 relative (measured worst 1.2e-15; asserted 1e-12), with the
same status, resolution and Newton iterations; points the kernel declines are solved by the numpy
path from scratch, so there every field is the same number.
"""
import math
import shutil

import numpy as np
import pytest

from beadflow.model import kernel
from beadflow.model.laws import _w_inverse_analytic
from beadflow.model.result import FIELD_DTYPES, SCALAR_FIELDS
from beadflow.model.solve import solve

needs_kernel = pytest.mark.skipif(not kernel.available(), reason="the compiled kernel is not built")

#: bench_solver.CASES: (P, L, S) at T = 1e-4, Phi = 0.05
PANEL = [(10.0, 0.0, 1e7), (890.0, 0.0, 1e7), (890.0, 0.0, 1e4), (0.1, 0.0, 0.2), (0.0, 1350.0, 1e4)]
#: fields computed from the profiles: rounding of phi and chi, amplified where they are differences
PROFILE_FIELDS = ("max_strain", "contact_margin", "length_change")


@pytest.fixture
def calls(monkeypatch):
    """Records what each call of the kernel returned (``True``: solved, ``False``: declined)."""
    monkeypatch.delenv("BEADFLOW_KERNEL", raising=False)
    seen = []
    ladder = kernel.ladder

    def recorded(*args, **kw):
        out = ladder(*args, **kw)
        seen.append(out is not None)
        return out

    monkeypatch.setattr(kernel, "ladder", recorded)
    return seen


def numpy_path(monkeypatch, *args, **kw):
    with monkeypatch.context() as m:
        m.setenv("BEADFLOW_KERNEL", "numpy")
        return solve(*args, **kw)


def assert_same_point(a, b, P, L, q_rel=1e-12):
    """``a`` (kernel) and ``b`` (numpy) are the same solution: identical labels and counts, flow rates to
    ``q_rel``, reference values to rounding, profile-derived values to rounding of ``P + L``."""
    for name in SCALAR_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert type(x) is type(y), name
        if FIELD_DTYPES[name] is not float:
            assert x == y, name
        elif name == "estimated_rel_error":  # a difference of two flow rates: relative to Q
            assert abs(x - y) <= 1e-12 + 1e-6 * abs(y), name
        elif name in PROFILE_FIELDS:
            assert abs(x - y) <= 1e-12 * (P + L + abs(y)), name
        elif name == "Q":
            assert x == pytest.approx(y, rel=q_rel, abs=1e-300), name
        else:
            assert x == pytest.approx(y, rel=1e-15, abs=0.0), name
    assert a.warnings == b.warnings


def assert_same_profiles(a, b, P, L):
    assert list(a.profiles) == list(b.profiles) and np.array_equal(a.z, b.z)
    phi_a, phi_b = a.profiles["phi"], b.profiles["phi"]
    # each profile to 1e-11 of the size of the terms it is made of: eps_zz = (phi - Phi)/(1 - Phi) - 2 chi
    # (and D_z, its integral) cancel where the bed is hardly strained. Where the outlet is compacted W ~ phi^2
    # is resolved to an absolute accuracy (diagnostics.self_check): phi there agrees to that (relatively
    # 7e-8 at phi = 6e-7), far below 1e-11 of max phi
    terms = np.max(phi_b) / (1.0 - b.Phi) + 2.0 * np.max(np.abs(b.profiles["chi"]))
    scale = {"phi": np.max(phi_b), "chi": np.max(np.abs(b.profiles["chi"])), "eps_zz": terms, "D_z": terms,
             "u_z": np.max(np.abs(b.profiles["u_z"]))}
    for name in a.profiles:
        if name != "p":
            np.testing.assert_allclose(a.profiles[name], b.profiles[name], rtol=1e-11, atol=1e-11 * scale[name],
                                       err_msg=name)
    # p = P + L (1 - z) + M(phi) (phi - Phi)/(1 - Phi) - 4G chi, M = 4/(9 phi): to rounding of its terms, plus
    # what the difference of phi implies (at a compacted outlet M Phi ~ P + L turns the relative difference of
    # phi there into one of p)
    M_Phi = 4.0 * b.Phi / (9.0 * phi_b * (1.0 - b.Phi))
    terms = P + L + M_Phi + 4.0 / 3.0 * np.abs(b.profiles["chi"])
    implied = 2.0 * M_Phi * np.abs(phi_a - phi_b) / phi_b
    assert np.all(np.abs(a.profiles["p"] - b.profiles["p"]) <= 1e-12 * terms + implied)


@needs_kernel
@pytest.mark.parametrize("P, L, S", PANEL)
@pytest.mark.parametrize("rtol", [1e-4, 1e-8, 1e-10])
def test_bench_panel_matches_the_numpy_path(P, L, S, rtol, calls, monkeypatch):
    b = numpy_path(monkeypatch, P, L=L, S=S, T=1e-4, Phi=0.05, rtol=rtol)
    assert not calls  # the numpy path does not touch the kernel
    a = solve(P, L=L, S=S, T=1e-4, Phi=0.05, rtol=rtol)
    assert calls == [True]
    assert a.status == "ok"
    assert_same_point(a, b, P, L)
    assert_same_profiles(a, b, P, L)


def random_regular_points(n, seed):
    """Points far enough from the edge that the routing leaves them to the Kirchhoff ladder:
    ``P + L <= 0.6 (S + 2)/3``, below the near-edge screen ``0.8 (S + 2)/3`` of kirchhoff._near_edge."""
    rng = np.random.default_rng(seed)
    S = 10 ** rng.uniform(-1, 8, n)
    T = 10 ** rng.uniform(-8, -2, n)
    Phi = 10 ** rng.uniform(-3, np.log10(0.5), n)
    rtol = 10 ** rng.uniform(-10, -4, n)
    lim = 0.3 * (S + 2.0) / 3.0
    P = np.exp(rng.uniform(np.log(1e-6), np.log(lim)))
    L = np.where(rng.uniform(size=n) < 1 / 3, 0.0, np.exp(rng.uniform(np.log(1e-4), np.log(np.minimum(1e3, lim)))))
    return list(zip(P, L, S, T, Phi, rtol))


@needs_kernel
@pytest.mark.parametrize("seed, profiles", [(12, False), (13, True)])
def test_random_regular_points_match_the_numpy_path(seed, profiles, calls, monkeypatch):
    worst = 0.0
    for P, L, S, T, Phi, rtol in random_regular_points(200, seed):
        kw = {"L": L, "S": S, "T": T, "Phi": Phi, "rtol": rtol, "errors": "flag", "profiles": profiles}
        b = numpy_path(monkeypatch, P, **kw)
        calls.clear()
        a = solve(P, **kw)
        assert calls == [True], (P, L, S, T, Phi, rtol)
        assert_same_point(a, b, P, L)
        if profiles:
            assert_same_profiles(a, b, P, L)
        worst = max(worst, abs(a.Q / b.Q - 1.0))
    assert worst < 1e-12


@needs_kernel
@pytest.mark.parametrize("P, S", [(1.3, 1.0), (1.5, 1.0), (43.26, 100.0), (1.2, 1.0)])
def test_the_kernel_declines_where_newton_fails_and_the_answer_is_the_numpy_one(P, S, calls, monkeypatch):
    # at and near the edge the Kirchhoff iteration fails: the kernel says so rather than answer
    assert kernel.ladder(P, 0.0, S, 1e-4, 0.05, 1e-8, "auto", 2048) is None
    b = numpy_path(monkeypatch, P, S=S, rtol=1e-8, errors="flag", profiles=False)
    calls.clear()
    a = solve(P, S=S, rtol=1e-8, errors="flag", profiles=False)
    assert not any(calls)  # routed to the u form (or beyond a known edge) before, or declined
    for name in SCALAR_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)), name


@needs_kernel
def test_the_resolution_cap_hands_the_point_to_numpy(calls, monkeypatch):
    kw = {"S": 1e8, "T": 1e-11, "rtol": 1e-10, "profiles": False}
    b = numpy_path(monkeypatch, 10.0, **kw)
    assert b.nodes == 256
    monkeypatch.setattr(kernel, "N_MAX", 128)
    a = solve(10.0, **kw)
    assert calls == [False]
    assert (a.Q, a.nodes, a.iterations, a.estimated_rel_error) == (b.Q, b.nodes, b.iterations, b.estimated_rel_error)


@needs_kernel
def test_a_capped_ladder_ends_not_converged_as_before(calls, monkeypatch):
    kw = {"S": 1e4, "rtol": 1e-10, "max_nodes": 32, "errors": "flag", "profiles": False}
    b = numpy_path(monkeypatch, 890.0, **kw)
    a = solve(890.0, **kw)
    assert calls == [False] and a.status == b.status == "not-converged"
    assert (a.nodes, a.iterations) == (b.nodes, b.iterations)


@needs_kernel
def test_a_flagged_boundary_layer_form_keeps_its_warning(calls, monkeypatch):
    kw = {"S": 0.2, "T": 1e-2, "chi_form": "boundary-layer", "errors": "flag", "profiles": False}
    b = numpy_path(monkeypatch, 0.1, **kw)
    a = solve(0.1, **kw)
    assert calls == [False] and b.warnings and a.warnings == b.warnings and a.Q == b.Q


@needs_kernel
@pytest.mark.parametrize("chi_form", ["exact", "boundary-layer"])
def test_the_chi_forms_match(chi_form, calls, monkeypatch):
    # Omega = 71: the boundary-layer form is exact to far below the tolerance
    kw = {"S": 1e4, "T": 1e-8, "chi_form": chi_form, "profiles": False}
    b = numpy_path(monkeypatch, 890.0, **kw)
    a = solve(890.0, **kw)
    assert calls == [True] and a.chi_treatment == chi_form
    assert_same_point(a, b, 890.0, 0.0)


@needs_kernel
def test_an_array_of_one_point_and_the_switches_take_the_same_paths(calls, monkeypatch):
    one = solve(890.0, S=1e4, L=3.0, gravity="off", profiles=False)
    assert calls == [True] and one.L == 0.0
    zero_d = solve(np.array(890.0), S=1e4, L=3.0, gravity="off", profiles=False)  # the general path, n = 1
    assert calls == [True, True] and zero_d.Q == one.Q
    b = numpy_path(monkeypatch, 890.0, S=1e4, L=0.0, profiles=False)
    assert_same_point(one, b, 890.0, 0.0)


@needs_kernel
def test_batches_do_not_take_the_kernel(calls):
    solve(np.array([1.0, 10.0]), S=1e4, profiles=False)
    assert not calls


@needs_kernel
def test_porosity_inversion_matches_laws():
    rng = np.random.default_rng(3)
    y = np.concatenate([[0.0, 1e-300, 1e-30, 1e-12, 0.125, 0.5, 1.0, 30.0], 10 ** rng.uniform(-20, 1.5, 2000)])
    out = np.empty_like(y)
    kernel._kernel.w_inverse(y, out)
    ref = _w_inverse_analytic(y)
    np.testing.assert_allclose(out, ref, rtol=4.5e-16, atol=0.0)
    # and it inverts w(phi) = -phi - ln(1 - phi) (where that is well conditioned: phi not close to 1)
    mid = (y > 1e-3) & (y < 3.0)
    np.testing.assert_allclose(-out[mid] - np.log1p(-out[mid]), y[mid], rtol=1e-13)


def test_the_extension_is_built_where_a_compiler_is():
    """CI installs with ``pip install -e .``, which builds the extension; it must not go missing silently."""
    if not (shutil.which("cc") or shutil.which("gcc")):
        pytest.skip("no C compiler (cc or gcc) on PATH: the numpy path is the only one here")
    assert kernel.available(), ("beadflow.model._kernel is not built although a C compiler is present: "
                                "pip install -e . (or python setup.py build_ext --inplace) builds it")


def test_the_switch_forces_the_numpy_path(monkeypatch):
    monkeypatch.setenv("BEADFLOW_KERNEL", "numpy")
    assert not kernel.enabled()
    monkeypatch.delenv("BEADFLOW_KERNEL")
    assert kernel.enabled() == kernel.available()


@pytest.mark.parametrize("P,L,S", [(1.5, 0.0, 1.0), (50.0, 0.0, 100.0), (5000.0, 2.0, 1e4)])
def test_a_point_beyond_a_located_edge_is_the_general_paths_answer(monkeypatch, P, L, S):
    """Past an edge located before (a curve of single calls crossing it) a point is decided without a solve:
    every field, and the error raised, as the general (numpy) path gives them."""
    from beadflow.errors import SolverError

    monkeypatch.delenv("BEADFLOW_KERNEL", raising=False)
    first = solve(P, L=L, S=S, T=1e-4, Phi=0.05, errors="flag")  # locates the edge
    assert first.status == "no-steady-state"
    fast = solve(P, L=L, S=S, T=1e-4, Phi=0.05, errors="flag")
    slow = numpy_path(monkeypatch, P, L=L, S=S, T=1e-4, Phi=0.05, errors="flag")
    for name in SCALAR_FIELDS:
        x, y = getattr(fast, name), getattr(slow, name)
        assert type(x) is type(y) and (x == y or (x != x and y != y)), name
    assert (fast.wall, fast.method, fast.effects, fast.options, fast.warnings) == \
        (slow.wall, slow.method, slow.effects, slow.options, slow.warnings)
    with pytest.raises(SolverError) as a:
        solve(P, L=L, S=S, T=1e-4, Phi=0.05)
    with pytest.raises(SolverError) as b:
        numpy_path(monkeypatch, P, L=L, S=S, T=1e-4, Phi=0.05)
    assert str(a.value) == str(b.value) and "steady states end at P*" in str(a.value)
