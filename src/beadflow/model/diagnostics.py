"""The profiles' diagnostics; they live in :mod:`beadflow.model.steady.diagnostics` (re-exported)."""
from beadflow.model.steady.diagnostics import STRAIN_FAILURE, profiles, self_check, summarise  # noqa: F401
