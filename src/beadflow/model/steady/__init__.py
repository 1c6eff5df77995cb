"""The steady reduced model: the solver (:mod:`.solver`), the routing of points (:mod:`.route`), the methods
(:mod:`.rigid`, :mod:`.kirchhoff`, :mod:`.uform` on the system of :mod:`.usystem`, :mod:`.newton_fd`),
their common result (:mod:`.methods`) and the profiles' diagnostics (:mod:`.diagnostics`).

``from beadflow.model.steady import solve, SteadySolver`` (imported on first use, so that the edge
package can use :mod:`.usystem` without importing the solver).
"""
from __future__ import annotations

_LAZY = ("solve", "SteadySolver", "DEFAULT_SOLVER", "existence_limit", "METHODS")


def __getattr__(name):
    if name in _LAZY:
        from beadflow.model.steady import solver

        return getattr(solver, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
