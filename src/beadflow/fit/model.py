"""The lmfit model of the rigid-wall fit: the flow of :func:`~beadflow.fit.flow.flow_rate` with ``Phi``
bounded in (0, 1) and ``E_s = 10**log10_E_s`` (the fitted parametrisation)."""
from __future__ import annotations

import numpy as np

from beadflow.fit.flow import flow_rate

#: The fitted parameters (lmfit names).
VARIED = ("Phi", "log10_E_s")
N_PARAMS = len(VARIED)
#: Bounds of the parameters: Phi in the open interval (0, 1); E_s from 10 Pa to 1 GPa.
PHI_BOUNDS = (1e-6, 1.0 - 1e-6)
LOG10_E_S_BOUNDS = (1.0, 9.0)
#: Independent variables of the lmfit model (arrays over the stacked steps; the deformable wall and the relative
#: accuracy of its solves).
INDEPENDENT = ("p_inlet", "weight", "conductance", "stiffness", "bending", "wall", "rtol")


def rigid_flow_model(p_inlet, Phi, E_s, weight, conductance, stiffness, bending, wall="membrane", rtol=1e-8):
    """The fit's model: :func:`~beadflow.fit.flow.flow_rate` (m^3/s), with no flow where no steady state exists.

    lmfit introspects the arguments: ``Phi`` and ``E_s`` are the parameters, the others independent
    variables (Pa, m^3 s^-1 Pa^-1, Pa, -, wall name, relative accuracy of the deformable solves). A
    deformable step without a steady state counts as zero flow, so that region of parameters is penalised
    rather than left undefined.
    """
    q = flow_rate(p_inlet, Phi, E_s, weight, conductance, stiffness, bending, wall=wall, rtol=rtol)
    return np.where(np.isfinite(q), q, 0.0)


def make_model():
    """The lmfit :class:`~lmfit.Model` of :func:`rigid_flow_model`, with ``Phi`` bounded in (0, 1) and
    ``E_s = 10**log10_E_s``."""
    import lmfit

    model = lmfit.Model(rigid_flow_model, independent_vars=list(INDEPENDENT), name="rigid_flow")
    model.set_param_hint("Phi", min=PHI_BOUNDS[0], max=PHI_BOUNDS[1])
    model.set_param_hint("log10_E_s", value=4.0, min=LOG10_E_S_BOUNDS[0], max=LOG10_E_S_BOUNDS[1])
    model.set_param_hint("E_s", expr="10**log10_E_s")
    return model


__all__ = ["VARIED", "N_PARAMS", "PHI_BOUNDS", "LOG10_E_S_BOUNDS", "INDEPENDENT", "rigid_flow_model", "make_model"]
