"""beadflow: flow through soft porous media held in rigid tubes or elastic sleeves.

The reduced model of Mcnair, Schirrmann, Juel & Chernyavsky, "Compaction in a deformable porous
cylinder with elastic boundaries", solved fast and to many digits, and a lab pipeline around it.

>>> import beadflow
>>> r = beadflow.solve(890.0, S=1e4, T=1e-4, Phi=0.05)
>>> r.regime
'plateau'
"""
from __future__ import annotations

__version__ = "0.1.0"

from beadflow.errors import BeadflowError, InputError, OptionError, SolverError  # noqa: E402
from beadflow.model.solve import solve  # noqa: E402

__all__ = ["solve", "BeadflowError", "InputError", "OptionError", "SolverError", "__version__"]
