"""beadflow: flow through soft porous media held in rigid tubes or elastic sleeves.

The reduced model of Mcnair, Schirrmann, Juel & Chernyavsky, "Compaction in a deformable porous
cylinder with elastic boundaries", solved fast and to many digits, and a lab pipeline around it.

>>> import beadflow
>>> r = beadflow.solve(890.0, S=1e7, T=1e-4, Phi=0.05)
>>> r.regime
'plateau'

Importing beadflow changes nothing in the caller's process (no thread limits, no matplotlib
backend); the public names load on first use, so ``import beadflow`` is cheap.
"""
from __future__ import annotations

import importlib

from beadflow._version import __version__
from beadflow.errors import BeadflowError, InputError, OptionError, SolverError

#: public name -> module that defines it (loaded on first access, PEP 562)
_LAZY = {
    "solve": "beadflow.model.solve",
    "existence_limit": "beadflow.model.steady.solver",
    "SteadySolver": "beadflow.model.steady.solver",
    "EdgeCache": "beadflow.model.edge.cache",
    "transient": "beadflow.model.transient",
}
#: public names that are modules themselves: ``beadflow.transient.simulate(...)``, ``beadflow.transient.step(...)``
_MODULES = {"transient"}

__all__ = ["BeadflowError", "InputError", "OptionError", "SolverError", "__version__", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        module = importlib.import_module(_LAZY[name])
        value = module if name in _MODULES else getattr(module, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'beadflow' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
