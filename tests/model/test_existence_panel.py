"""newton-fd and kirchhoff agree on existence over a random panel of the whole parameter space."""
import numpy as np
import pytest

import beadflow

N_POINTS = 300


def panel(n, seed=12):
    rng = np.random.default_rng(seed)
    logu = lambda lo, hi: 10.0 ** rng.uniform(np.log10(lo), np.log10(hi), n)
    L = np.where(rng.uniform(size=n) < 0.3, 0.0, logu(1e-3, 1e4))
    return logu(1e-9, 1e9), L, logu(1e-3, 1e8), logu(1e-12, 1.0), logu(1e-4, 0.6)


@pytest.mark.slow
def test_methods_never_contradict_each_other_on_existence():
    P, L, S, T, Phi = panel(N_POINTS)
    k = beadflow.solve(P, L=L, S=S, T=T, Phi=Phi, rtol=1e-6, errors="flag", profiles=False)
    ks = np.asarray(k.status)
    fd_status, fd_Q = [], []
    for i in range(N_POINTS):
        r = beadflow.solve(P[i], L=L[i], S=S[i], T=T[i], Phi=Phi[i], method="newton-fd", resolution=625,
                           errors="flag", profiles=False)
        fd_status.append(r.status)
        fd_Q.append(r.Q)
    fs, fq = np.array(fd_status), np.array(fd_Q)
    # the reference method never reports a solution where kirchhoff proves there is none ...
    assert not np.any((ks == "no-steady-state") & (fs == "ok")), np.flatnonzero((ks == "no-steady-state") & (fs == "ok"))
    # ... and where both have one, it is the same one (first order in M: a few per cent at M = 625)
    both = (ks == "ok") & (fs == "ok")
    assert both.sum() >= 0.2 * N_POINTS and np.sum(ks == "no-steady-state") >= 0.1 * N_POINTS
    rel = np.abs(fq[both] - np.asarray(k.Q)[both]) / np.asarray(k.Q)[both]
    assert np.median(rel) < 1e-2 and np.all(rel < 0.2), np.sort(rel)[-5:]
    # kirchhoff decides nearly every point of the panel (the rest: bending layers of width T^(1/4) ~ 1e-3
    # next to the resolution cap)
    assert np.mean(np.isin(ks, ["ok", "no-steady-state"])) >= 0.98, dict(zip(*np.unique(ks, return_counts=True)))
