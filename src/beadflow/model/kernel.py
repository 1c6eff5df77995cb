"""The compiled single-point Kirchhoff ladder (``beadflow.model._kernel``, a C extension), if built.

A single regular point of the membrane wall with bending and the paper's closure spends about 1,500
numpy calls on arrays of 33-65 values in :func:`beadflow.model.kirchhoff.solve`; the kernel runs the
same ladder (wall shape, end values, starting guess, damped Newton, porosity inversion, resolution
doubling, error estimate) in C, operation by operation as the numpy code does, so that results agree
to rounding. It declines anything not regular (a Newton failure at any level, the resolution cap of
:data:`N_MAX`, a flagged boundary-layer form): the numpy path then solves the point from scratch.

The extension is optional (``setup.py`` builds it when a C compiler is present; it costs nothing at
import). ``BEADFLOW_KERNEL=numpy`` in the environment forces the numpy path (read at every call, so
tests and benchmarks can compare both in one process).
"""
from __future__ import annotations

import os
from functools import lru_cache

import numpy as np

from beadflow.model import chebyshev as cheb

try:
    from beadflow.model import _kernel
except ImportError:  # not built (no C compiler at install): the numpy path
    _kernel = None

#: The kernel's resolution cap: its cumulative integrals are dense matrix products, O(N^2) in time and
#: in the memory of the cached matrices (2 MB at 512, 8 MB at 1024). At 512 nodes a point still costs
#: 1.8 ms against the numpy path's 11 ms; the rare point that needs more goes to numpy.
N_MAX = 512

#: ``chi_form`` codes of the extension.
CHI_FORMS = {"auto": 0, "exact": 1, "boundary-layer": 2}


def available() -> bool:
    """Whether the compiled extension is built and importable."""
    return _kernel is not None


def enabled() -> bool:
    """Whether solves use the kernel now: built, and ``BEADFLOW_KERNEL`` is not ``numpy``."""
    return _kernel is not None and os.environ.get("BEADFLOW_KERNEL") != "numpy"


@lru_cache(maxsize=16)
def _level(N: int):
    """``(z, J, K)`` of resolution ``N``: nodes, cumulative-integral matrix, and the interpolation from
    the nodes of ``N // 2`` to those of ``N``, transposed (row ``j``: the weights of node ``j``)."""
    K = np.ascontiguousarray(cheb._resample_matrix(N // 2, N).T) if N >= 4 else None
    return cheb.nodes(N), np.ascontiguousarray(cheb.cumint_matrix(N)), K


def ladder(P: float, L: float, S: float, T: float, Phi: float, rtol: float, chi_form: str, n_max: int,
           profiles: bool = False):
    """Solve one point; ``None`` if it is not regular (or the chi form is unknown to the kernel).

    Returns ``(Q, N, iterations, est, treatment, phi, chi, summary, prof)``: the flow-rate magnitude, the
    final resolution, Newton iterations over all levels, the estimated relative error, ``"exact"`` or
    ``"boundary-layer"``, the porosity and ``chi`` on the ``N + 1`` nodes, ``summary = (max |eps_zz|,
    min contact margin, min p, max p, max phi, D_z(1), 0 < phi < 1 everywhere, every p and eps finite)``
    (what :func:`beadflow.model.diagnostics.point_summary` needs) and, with ``profiles``, the other
    profiles of :func:`beadflow.model.diagnostics.profiles` (``p, D_z, u_z, eps_zz``; else ``None``).
    """
    code = CHI_FORMS.get(chi_form)
    if code is None:
        return None
    out = _kernel.ladder(P, L, S, T, Phi, rtol, code, min(int(n_max), N_MAX), _level, int(profiles))
    if out is None:
        return None
    Q, N, it, est, exact, phi, chi, summary, prof = out
    if prof is not None:
        prof = dict(zip(("p", "D_z", "u_z", "eps_zz"), map(np.frombuffer, prof)))
    return (Q, N, it, est, "exact" if exact else "boundary-layer", np.frombuffer(phi), np.frombuffer(chi), summary,
            prof)
