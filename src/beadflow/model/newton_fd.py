"""The paper's finite-difference scheme; it lives in :mod:`beadflow.model.steady.newton_fd` (re-exported)."""
from beadflow.model.steady.newton_fd import M_MAX, fd_bending, solve  # noqa: F401
