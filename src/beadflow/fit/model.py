"""The lmfit models of the rigid-wall fit: the flow of :func:`~beadflow.fit.flow.flow_rate` with ``Phi``
bounded in (0, 1) and ``E_s = 10**log10_E_s`` (the fitted parametrisation), for each fitted law.

The law of the fit (:data:`LAWS`):

* ``mackenzie``: the paper's closure (Mackenzie stiffness, Kozeny-Carman permeability); ``Phi``, ``E_s``.
* ``power``: the stiffness ``M = (4/9) phi^-n`` with Kozeny-Carman; ``Phi``, ``E_s`` and ``n`` (``n = 1`` is
  the paper's closure, so the two fits are nested).
* ``power-both``: also the permeability ``k = phi^m``; ``Phi``, ``E_s``, ``n`` and ``m``.
"""
from __future__ import annotations

import numpy as np

from beadflow.fit.flow import flow_rate

#: The fitted parameters of the paper's closure (lmfit names).
VARIED = ("Phi", "log10_E_s")
N_PARAMS = len(VARIED)
#: The laws of the fit and the exponents each adds to :data:`VARIED`.
LAWS = {"mackenzie": (), "power": ("n",), "power-both": ("n", "m")}
#: Bounds of the parameters: Phi in the open interval (0, 1); E_s from 10 Pa to 1 GPa; the exponents.
PHI_BOUNDS = (1e-6, 1.0 - 1e-6)
LOG10_E_S_BOUNDS = (1.0, 9.0)
N_BOUNDS = (0.1, 5.0)
M_BOUNDS = (0.5, 10.0)
#: Start values of the exponents (the paper's closure: Mackenzie; Kozeny-Carman ~ phi^3 at small phi).
N_START, M_START = 1.0, 3.0
#: Independent variables of the lmfit model (arrays over the stacked steps; the deformable wall and the relative
#: accuracy of its solves).
INDEPENDENT = ("p_inlet", "weight", "conductance", "stiffness", "bending", "wall", "rtol")


def varied(law: str = "mackenzie") -> tuple:
    """The fitted parameters (lmfit names) of ``law``: :data:`VARIED` and its exponents."""
    return VARIED + LAWS[law]


def bounds(law: str = "mackenzie") -> dict:
    """``{name: (lo, hi)}`` of the fitted parameters of ``law``."""
    b = {"Phi": PHI_BOUNDS, "log10_E_s": LOG10_E_S_BOUNDS, "n": N_BOUNDS, "m": M_BOUNDS}
    return {k: b[k] for k in varied(law)}


def law_specs(n=None, m=None) -> dict:
    """``{"elastic_law": ..., "permeability_law": ...}`` of exponents (None: the paper's law of that kind).

    The law objects of :mod:`beadflow.model.laws` (``M = (4/9) phi^-n``, ``k = phi^m``), as
    :func:`beadflow.solve` takes them.
    """
    from beadflow.model.laws import PowerLawPermeability, PowerLawStiffness

    return {"elastic_law": None if n is None else PowerLawStiffness(float(n)),
            "permeability_law": None if m is None else PowerLawPermeability(float(m))}


def law_names(n=None, m=None) -> dict:
    """The spelling of :func:`law_specs` (``mackenzie``, ``power:n=<n>``, ``kozeny-carman``, ``power:m=<m>``)."""
    specs = law_specs(n, m)
    return {"elastic_law": "mackenzie" if n is None else specs["elastic_law"].name,
            "permeability_law": "kozeny-carman" if m is None else specs["permeability_law"].name}


def rigid_flow_model(p_inlet, Phi, E_s, weight, conductance, stiffness, bending, wall="membrane", rtol=1e-8):
    """The fit's model: :func:`~beadflow.fit.flow.flow_rate` (m^3/s), with no flow where no steady state exists.

    lmfit introspects the arguments: ``Phi`` and ``E_s`` are the parameters, the others independent
    variables (Pa, m^3 s^-1 Pa^-1, Pa, -, wall name, relative accuracy of the deformable solves). A
    deformable step without a steady state counts as zero flow, so that region of parameters is penalised
    rather than left undefined.
    """
    q = flow_rate(p_inlet, Phi, E_s, weight, conductance, stiffness, bending, wall=wall, rtol=rtol)
    return np.where(np.isfinite(q), q, 0.0)


def rigid_flow_model_power(p_inlet, Phi, E_s, n, weight, conductance, stiffness, bending, wall="membrane",
                           rtol=1e-8):
    """:func:`rigid_flow_model` with the stiffness ``M = (4/9) phi^-n`` (Kozeny-Carman permeability)."""
    q = flow_rate(p_inlet, Phi, E_s, weight, conductance, stiffness, bending, wall=wall, rtol=rtol, **law_specs(n))
    return np.where(np.isfinite(q), q, 0.0)


def rigid_flow_model_power_both(p_inlet, Phi, E_s, n, m, weight, conductance, stiffness, bending, wall="membrane",
                                rtol=1e-8):
    """:func:`rigid_flow_model` with ``M = (4/9) phi^-n`` and ``k = phi^m``."""
    q = flow_rate(p_inlet, Phi, E_s, weight, conductance, stiffness, bending, wall=wall, rtol=rtol,
                  **law_specs(n, m))
    return np.where(np.isfinite(q), q, 0.0)


#: The model function of each law (lmfit's ``load_modelresult`` needs them by name).
MODEL_FUNCTIONS = {"mackenzie": rigid_flow_model, "power": rigid_flow_model_power,
                   "power-both": rigid_flow_model_power_both}
FUNCDEFS = {f.__name__: f for f in MODEL_FUNCTIONS.values()}


def make_model(law: str = "mackenzie"):
    """The lmfit :class:`~lmfit.Model` of ``law`` (:data:`MODEL_FUNCTIONS`), with ``Phi`` bounded in (0, 1),
    ``E_s = 10**log10_E_s`` and the exponents within :data:`N_BOUNDS` and :data:`M_BOUNDS`."""
    import lmfit

    name = "rigid_flow" if law == "mackenzie" else f"rigid_flow_{law}"
    model = lmfit.Model(MODEL_FUNCTIONS[law], independent_vars=list(INDEPENDENT), name=name)
    model.set_param_hint("Phi", min=PHI_BOUNDS[0], max=PHI_BOUNDS[1])
    model.set_param_hint("log10_E_s", value=4.0, min=LOG10_E_S_BOUNDS[0], max=LOG10_E_S_BOUNDS[1])
    model.set_param_hint("E_s", expr="10**log10_E_s")
    if "n" in LAWS[law]:
        model.set_param_hint("n", value=N_START, min=N_BOUNDS[0], max=N_BOUNDS[1])
    if "m" in LAWS[law]:
        model.set_param_hint("m", value=M_START, min=M_BOUNDS[0], max=M_BOUNDS[1])
    return model


__all__ = ["VARIED", "N_PARAMS", "LAWS", "PHI_BOUNDS", "LOG10_E_S_BOUNDS", "N_BOUNDS", "M_BOUNDS", "N_START",
           "M_START", "INDEPENDENT", "varied", "bounds", "law_specs", "law_names", "rigid_flow_model",
           "rigid_flow_model_power", "rigid_flow_model_power_both", "MODEL_FUNCTIONS", "FUNCDEFS", "make_model"]
