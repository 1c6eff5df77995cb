"""The Kirchhoff method; it lives in :mod:`beadflow.model.steady.kirchhoff` (re-exported)."""
from beadflow.model.steady.kirchhoff import N_MAX, PHI_MAX, ladder, layer_map  # noqa: F401
