"""The steady solver's public entry point; it lives in :mod:`beadflow.model.steady.solver` (re-exported)."""
from beadflow.model.steady.solver import (DEFAULT_SOLVER, METHOD_OPTIONS, METHODS, PROFILE_N, SteadySolver,  # noqa: F401
                                          solve)
