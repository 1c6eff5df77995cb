"""The coupled wall's edge of existence (eq. nonDFvk2): resolutions, the Kirchhoff solver, its two kinds of edge."""
import numpy as np
import pytest

from beadflow.model import chebyshev as cheb
from beadflow.model.edge import coupled
from beadflow.model.edge.cache import EdgeCache
from beadflow.model.edge.limit import EDGE_RTOL, edges_of, known_edge
from beadflow.model.steady import uform, usystem
from beadflow.model.steady.route import near_edge
from beadflow.model.steady.solver import DEFAULT_SOLVER, SteadySolver, existence_limit


def solve_hard(*args, **kw):
    """The u form on its own, with a fresh cache of edges."""
    return uform.solve(*args, edges=EdgeCache(), **kw)

EDGE_S = (0.2, 1.0, 10.0, 100.0, 1e4)
T, PHI = 1e-4, 0.05


@pytest.fixture(scope="module")
def edges():
    return existence_limit(np.array(EDGE_S), T, PHI, wall="coupled")


@pytest.fixture(scope="module")
def membrane_edges():
    return existence_limit(np.array(EDGE_S), T, PHI)


@pytest.mark.parametrize("S", EDGE_S)
def test_coupled_edge_agrees_across_resolutions(S):
    """Located from scratch (start, branch, touch or fold) at 64 and 128 nodes, each on its own, and by the
    ladder, which goes on to 256 nodes."""
    one = np.array([1.0])
    got = []
    for N in (64, 128):
        kind, y, _, _, ok = coupled._locate(S * one, T * one, PHI * one, 0 * one, N, 1e-12)
        assert ok[0] and kind[0] in (1, 2)
        got.append(y[0, -1])
    P, *_, nodes, conv, _ = coupled._coupled_edge(S * one, T * one, PHI * one, 0 * one, 0.0)
    assert conv[0] and nodes[0] == 256
    got.append(P[0])
    assert np.ptp(got) <= 1e-6 * got[-1]


def test_two_kinds_of_edge(edges, membrane_edges):
    assert np.all(edges.converged) and np.all(edges.est < 1e-6)
    fold = np.asarray(edges.extra["fold"])
    pm = np.asarray(edges.extra["phi_max"])
    # The coupling makes the interior backward-diffusive once a - c 2G/((1-Phi)(S+6G)) < 0, i.e.
    # phi^2 > (S + 2) Phi / 2 (the bending-free bound): for S < 2/Phi - 2 = 38 that happens before phi = 1,
    # and the branch folds; bending delays it (the fold's porosity is above the bound).
    S = np.array(EDGE_S)
    assert np.array_equal(fold, S < 2.0 / PHI - 2.0)
    assert np.all(pm[fold] < 1.0) and np.all(pm[fold] > np.sqrt((S[fold] + 2.0) * PHI / 2.0))
    assert np.all(pm[~fold] == pytest.approx(1.0, abs=1e-9))
    assert "fold" in edges.certificate(0) and "exceeds 1" in edges.certificate(4)
    # the porosity forcing bulges the wall further: the coupled edge is below the membrane's
    assert np.all(edges.P < membrane_edges.P)


def test_coupled_edge_tends_to_the_membrane_edge_as_the_coupling_fades(edges, membrane_edges):
    # the forcing 2G (phi - Phi)/(1 - Phi) <= 2/3 against P ~ S/3: a relative shift of order 1/S
    rel = (membrane_edges.P - edges.P) / membrane_edges.P
    S = np.array(EDGE_S)
    assert np.all(np.diff(rel) < 0)
    big = S >= 100
    assert np.all((rel[big] > 0.5 / S[big]) & (rel[big] < 2.0 / S[big]))
    assert rel[0] > 0.2  # S = 0.2: a quarter below


@pytest.mark.parametrize("k", range(len(EDGE_S)))
def test_kirchhoff_and_u_form_agree_below_the_edge(edges, k):
    from beadflow.model.solve import solve

    S, Pe = EDGE_S[k], edges.P[k]
    fr = np.array([0.9, 0.99, 0.999, 1.01])
    r = solve_hard(fr * Pe, 0.0, S, T, PHI, rtol=1e-8, wall="coupled")
    assert list(r["status"]) == ["ok", "ok", "ok", "no-steady-state"]
    assert np.all(np.diff(r["phi_max"][:3]) > 0) and r["phi_max"][2] < edges.extra["phi_max"][k]
    # towards the edge's largest porosity: like sqrt(P* - P) at a fold, like P* - P where phi reaches 1
    gap = edges.extra["phi_max"][k] - r["phi_max"][:3]
    assert gap[2] < 0.5 * gap[1] < 0.5 * gap[0]
    k_sol = solve(0.9 * Pe, S=S, T=T, Phi=PHI, wall="coupled", errors="flag")
    assert k_sol.status == "ok"
    tol = 10 * (k_sol.estimated_rel_error + r["est"][0]) + 1e-12
    assert abs(k_sol.Q - r["Q"][0]) <= tol * r["Q"][0]
    idx, phi, _ = next(v for v in r["profiles"].values() if 0 in v[0])
    assert np.max(k_sol.profiles["phi"]) == pytest.approx(np.max(phi[list(idx).index(0)]), abs=1e-3)


@pytest.mark.parametrize("S", [0.2, 10.0])
def test_fold_is_where_the_branch_turns(edges, S):
    """At a fold ``max phi`` rises like ``sqrt(P* - P)``: the gaps at 1e-4, 1e-5, 1e-6 below P* shrink by
    sqrt(10) each (a P* off by more than ~1e-7 would break the law at the last ones)."""
    k = EDGE_S.index(S)
    d = np.array([1e-4, 1e-5, 1e-6])
    r = solve_hard((1 - d) * edges.P[k], 0.0, S, T, PHI, rtol=1e-10, wall="coupled")
    assert np.all(r["status"] == "ok")
    gap = edges.extra["phi_max"][k] - r["phi_max"]
    ratio = gap[:-1] / gap[1:]
    assert np.all(np.abs(ratio - np.sqrt(10.0)) < 0.3)


def test_beyond_a_touching_edge_the_u_form_has_only_porosity_above_one(edges):
    """Past an edge where phi reaches 1 the u form still has a solution, and its porosity exceeds 1."""
    S = 100.0
    k = EDGE_S.index(S)
    e = existence_limit(S, T, PHI, wall="coupled", rtol=EDGE_RTOL)
    N = 128
    one = np.ones(1)
    mem = usystem._Coupled(N, S * one, T * one, PHI * one)
    st = edges_of(EdgeCache(), S * one, T * one, PHI * one, 0 * one, wall="coupled")[2][0]
    x = np.concatenate([cheb.resample(st[0][None], N), [[st[1]]]], axis=1)
    for f in (0.999, 1.001):
        u, _, _, ok = usystem._newton(x, f * edges.P[k] * one, 0 * one, PHI * one, mem, edge=False, tol=1e-12)
        assert ok[0]
        top = usystem.phi_of_u(usystem._largest(u, N)[0])[0]
        assert (top < 1.0) if f < 1 else (top > 1.0)
    assert e.P == pytest.approx(edges.P[k], rel=1e-4)


def test_vectorised_with_gravity():
    S = np.array([10.0, 100.0])
    L = np.array([[0.0], [0.5]])
    e = existence_limit(S, T, PHI, L=L, wall="coupled", rtol=1e-8)
    assert e.P.shape == (2, 2) and np.all(e.converged)
    one = existence_limit(100.0, T, PHI, L=0.5, wall="coupled", rtol=1e-8)
    assert abs(one.P - e.P[1, 1]) <= 1e-7 * one.P
    assert np.all(e.P[1] < e.P[0])


def test_coupled_and_membrane_edges_do_not_mix_in_the_cache(monkeypatch):
    solver = SteadySolver()
    S, Tv, Phiv, Lv = (np.array([v]) for v in (1.0, T, PHI, 0.0))
    m = solver.existence_limit(1.0, T, PHI, rtol=EDGE_RTOL)
    assert np.isnan(known_edge(solver.edges, S, Tv, Phiv, Lv, wall="coupled")[0][0])
    c = solver.existence_limit(1.0, T, PHI, wall="coupled", rtol=EDGE_RTOL)
    assert known_edge(solver.edges, S, Tv, Phiv, Lv)[0][0] == pytest.approx(m.P, rel=1e-4)
    assert known_edge(solver.edges, S, Tv, Phiv, Lv, wall="coupled")[0][0] == pytest.approx(c.P, rel=1e-4)
    assert c.P < 0.8 * m.P
    assert len(solver.edges) == 2 and {k[0] for k in solver.edges.export()} == {1.0, "coupled"}
    # a point between the two edges: the membrane has a steady state there, the coupled wall has none
    P = 0.5 * (m.P + c.P)
    assert solve_hard(P, 0.0, 1.0, T, PHI, wall="coupled")["status"][0] == "no-steady-state"
    assert solve_hard(P, 0.0, 1.0, T, PHI)["status"][0] == "ok"


def test_near_edge_flags_every_point_beyond_the_coupled_edge():
    S = np.logspace(-2, 6, 25)
    e = existence_limit(S, T, PHI, wall="coupled", rtol=1e-4)
    assert np.all(e.converged)
    for f in (1.0, 1.01, 2.0):
        assert np.all(near_edge(f * e.P, 0.0, S, T, PHI, wall="coupled"))
    # and it is a screen, not everything: far below, nothing is flagged
    assert not np.any(near_edge(0.5 * e.P, 0.0, S, T, PHI, wall="coupled"))


@pytest.mark.parametrize("k", [1, 3])
def test_solve_routes_the_coupled_wall_near_its_edge(edges, k, monkeypatch):
    """``solve(wall="coupled")`` right up to the edge and beyond it, each point a first call (empty edge
    cache): ok at 0.99 and 0.999 of the edge with the u form's flow rate, no steady state at 1.01 with the
    coupled wall's reason, like the u form (which the Kirchhoff iteration alone could not decide)."""
    from beadflow.errors import SolverError
    from beadflow.model.solve import solve

    S, Pe = EDGE_S[k], edges.P[k]
    ref = solve_hard(np.array([0.99, 0.999]) * Pe, 0.0, S, T, PHI, rtol=1e-8, wall="coupled")
    for j, f in enumerate((0.99, 0.999)):
        monkeypatch.setattr(DEFAULT_SOLVER, "edges", EdgeCache())
        r = solve(f * Pe, S=S, T=T, Phi=PHI, wall="coupled", errors="flag")
        assert r.status == "ok" and abs(r.Q - ref["Q"][j]) <= 10 * (r.estimated_rel_error + ref["est"][j]) * r.Q
    monkeypatch.setattr(DEFAULT_SOLVER, "edges", EdgeCache())
    assert solve(1.01 * Pe, S=S, T=T, Phi=PHI, wall="coupled", errors="flag").status == "no-steady-state"
    with pytest.raises(SolverError, match="coupled wall") as exc:
        solve(1.01 * Pe, S=S, T=T, Phi=PHI, wall="coupled")
    assert f"P* = {Pe:.6g}"[:10] in str(exc.value)


def test_a_coupled_map_draws_the_coupled_edge():
    """The P-S map of the coupled wall locates each column's coupled edge (the line, and the points above
    it not solved), and leaves no cell not converged."""
    from beadflow.maps import compute_map

    m = compute_map("P-S", wall="coupled", resolution=(12, 3), S_range=(1.0, 100.0), load_range=(1e-2, 1e3),
                    executor="serial", workers=1)
    ref = existence_limit(m.S, T, PHI, wall="coupled", rtol=EDGE_RTOL)
    assert np.allclose(m.edge, ref.P, rtol=1e-10)
    above = m.load[:, None] > m.edge[None, :] * 1.01
    assert above.any() and np.all(m.status[above] == "no-steady-state")
    assert not np.any(m.status == "not-converged") and np.all(m.status[~above] == "ok")
