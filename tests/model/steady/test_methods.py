"""MethodResult: the index bookkeeping of putting methods' answers together, written and tested once."""
import numpy as np
import pytest

from beadflow.model.steady.methods import MethodResult


def synthetic(n, base, z_sizes=(4, 8)):
    """``n`` points whose every field encodes ``base + row``; profiles on two node sets (even rows, odd rows)."""
    rows = np.arange(n)
    r = MethodResult.empty(n, status="ok", Q=base + rows, nodes=rows, est=(base + rows) * 1e-3,
                           treatment="exact", edge=base + rows)
    r.iterations = rows.copy()
    r.profiles = []
    for parity, m in zip((0, 1), z_sizes):
        sel = rows[rows % 2 == parity]
        z = np.linspace(0.0, 1.0, m + 1)
        r.profiles.append((z, sel, (base + sel)[:, None] + 0 * z, -(base + sel)[:, None] + 0 * z))
    return r


def profile_of(r, i):
    """(len(z), phi, chi) of row ``i``, asserting it appears exactly once."""
    found = [(len(z), phi[list(rows).index(i)], chi[list(rows).index(i)]) for z, rows, phi, chi in r.profiles
             if i in rows]
    assert len(found) == 1, (i, found)
    return found[0]


def test_take_keeps_each_points_fields_and_profile():
    r = synthetic(7, 100.0)
    sub = r.take(np.array([5, 0, 3]))
    np.testing.assert_array_equal(sub.Q, [105.0, 100.0, 103.0])
    np.testing.assert_array_equal(sub.nodes, [5, 0, 3])
    for j, i in enumerate((5, 0, 3)):
        m, phi, chi = profile_of(sub, j)
        assert m == (9 if i % 2 else 5) and np.all(phi == 100.0 + i) and np.all(chi == -(100.0 + i))


def test_merge_replaces_rows_and_their_profiles_only():
    r = synthetic(6, 0.0)
    other = synthetic(2, 1000.0, z_sizes=(8, 16))
    out = r.merge(np.array([4, 1]), other)
    np.testing.assert_array_equal(out.Q, [0.0, 1001.0, 2.0, 3.0, 1000.0, 5.0])
    np.testing.assert_array_equal(out.edge, out.Q)
    assert profile_of(out, 4)[0] == 9 and np.all(profile_of(out, 4)[1] == 1000.0)  # other's row 0: even -> 8
    assert profile_of(out, 1)[0] == 17 and np.all(profile_of(out, 1)[1] == 1001.0)
    for i in (0, 2, 3, 5):
        assert np.all(profile_of(out, i)[1] == float(i))
    assert {len(z) for z, *_ in out.profiles} == {5, 9, 17}  # groups on the same nodes joined
    np.testing.assert_array_equal(r.Q, np.arange(6.0))  # the original is unchanged


def test_a_row_without_a_profile_loses_the_old_one_and_warnings_join():
    r = synthetic(3, 0.0)
    r.warnings = ["a"]
    none = MethodResult.empty(1, status="no-steady-state", nodes=1, warnings=["a", "b"])
    out = r.merge(np.array([2]), none)
    assert out.status[2] == "no-steady-state" and np.isnan(out.Q[2])
    assert not any(2 in rows for _, rows, _, _ in out.profiles)
    assert out.warnings == ["a", "b"]


def test_assemble_covers_every_point_and_take_undoes_merge():
    a, b = synthetic(3, 10.0), synthetic(2, 20.0)
    ra, rb = np.array([0, 2, 4]), np.array([3, 1])
    out = MethodResult.assemble(5, [(ra, a), (rb, b)])
    np.testing.assert_array_equal(out.Q, [10.0, 21.0, 11.0, 20.0, 12.0])
    back = out.take(ra)
    np.testing.assert_array_equal(back.Q, a.Q)
    for j in range(3):
        assert profile_of(back, j)[0] == profile_of(a, j)[0]
        np.testing.assert_array_equal(profile_of(back, j)[1], profile_of(a, j)[1])


def test_merge_checks_its_sizes():
    with pytest.raises(ValueError, match="2 rows for a result of 1 points"):
        synthetic(3, 0.0).merge(np.array([0, 1]), synthetic(1, 0.0))
