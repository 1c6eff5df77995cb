"""The edge of existence and the u form, by their old path (re-exported).

The edge lives in :mod:`beadflow.model.edge` and the u form in :mod:`beadflow.model.steady.uform`; the
functions here that keep edges use the default solver's cache (:data:`beadflow.model.steady.solver.DEFAULT_SOLVER`).
"""
from beadflow.model.edge.limit import EDGE_RTOL, ExistenceLimit  # noqa: F401
from beadflow.model.edge.membrane import edge_without_bending  # noqa: F401
from beadflow.model.steady.route import near_edge  # noqa: F401
from beadflow.model.steady.solver import DEFAULT_SOLVER, existence_limit  # noqa: F401
from beadflow.model.steady.usystem import phi_of_u, u_of_phi  # noqa: F401
