"""The old name of :mod:`beadflow.fit.holdcheck` (the hold check), kept for the callers that import it."""
from beadflow.fit.holdcheck import BIAS_LIMIT, hold_check, model_groups, run_protocol

__all__ = ["BIAS_LIMIT", "hold_check", "model_groups", "run_protocol"]
