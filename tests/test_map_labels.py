"""A regression check (not an independent truth): the regime label of every cell of the paper's Fig. 5 map
is unchanged against the map computed before the solver learnt to solve up to the edge of existence
(tests/data/regime_labels_PS100.npz, made by tests/data/make_regime_labels.py at commit 0f3a353), except
where that map had no converged solution."""
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data" / "regime_labels_PS100.npz"


def _compute_map(**kw):
    from beadflow.maps import compute_map

    return compute_map(**kw)


@pytest.mark.slow  # a 100 x 100 map: about 20 s on two cores
def test_labels_unchanged_except_not_converged():
    ref = np.load(DATA)
    names = [str(n) for n in ref["names"]]
    m = _compute_map(plane="P-S", L=float(ref["L"]), T=float(ref["T"]), Phi=float(ref["Phi"]),
                     resolution=ref["labels"].shape[0], rtol=float(ref["rtol"]), max_nodes=int(ref["max_nodes"]),
                     executor="process", workers=2)
    np.testing.assert_allclose(m.load, ref["P"], rtol=1e-15)
    np.testing.assert_allclose(m.S, ref["S"], rtol=1e-15)
    cls = m.classes()
    code = np.full(cls.shape, -1)
    for i, name in enumerate(names):
        code[cls == name] = i
    old = ref["labels"]
    was_nc = old == names.index("not-converged")
    assert was_nc.sum() > 0  # the reference really had a fringe of failures
    changed = (code != old) & ~was_nc
    assert not changed.any(), [(m.load[i], m.S[j], names[old[i, j]], cls[i, j]) for i, j in np.argwhere(changed)[:5]]
    assert not np.any(cls == "not-converged")
    # the old failures were existing solutions: they now have a regime, none is beyond the edge
    assert np.all(np.isin(cls[was_nc], ["darcy", "sub-darcy", "plateau", "super-darcy"]))
