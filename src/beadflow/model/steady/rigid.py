"""The rigid tube's closed form: ``W(phi(z)) = W(varphi) + Q z`` with ``Q = W(Phi) - W(varphi)``."""
from __future__ import annotations

import numpy as np

from beadflow.model import chebyshev as cheb
from beadflow.model.steady.methods import MethodResult

#: Chebyshev order of the rigid profiles (the closed form is exact; this only samples it).
RIGID_N = 128


def solve(g, ctx) -> MethodResult:
    """The closed form for the points ``g`` (exact: ``est`` 1e-15, no iterations)."""
    n = g.size
    N = ctx.resolution or RIGID_N
    z = cheb.nodes(N)
    cl = ctx.closure
    W0 = cl.W(cl.outlet_porosity(g.P + g.L, g.Phi), g.Phi)
    Q = cl.delta_W(g.P + g.L, g.Phi)
    phi = cl.W_inverse(W0[:, None] + Q[:, None] * z, g.Phi[:, None])
    phi[:, -1] = g.Phi
    return MethodResult.empty(n, status="ok", Q=Q, nodes=N, est=1e-15, treatment="none",
                              profiles=[(z, np.arange(n), phi, np.zeros_like(phi))])
