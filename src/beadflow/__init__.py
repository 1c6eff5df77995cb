"""beadflow: flow through soft porous media held in rigid tubes or elastic sleeves.

The reduced model of Mcnair, Schirrmann, Juel & Chernyavsky, "Compaction in a deformable porous
cylinder with elastic boundaries", solved fast and to many digits, and a lab pipeline around it.

>>> import beadflow
>>> r = beadflow.solve(890.0, S=1e4, T=1e-4, Phi=0.05)
>>> r.regime
'plateau'
"""
from __future__ import annotations

import os as _os

# The kernels work on many small matrices: threaded BLAS only adds contention (measured: a 129x129
# complex LU takes 0.6 ms on one thread and 160 ms with two threads on a busy 2-core machine).
# Effective when beadflow is imported before numpy (the CLI); the caller's environment wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"

from beadflow.errors import BeadflowError, InputError, OptionError, SolverError  # noqa: E402
from beadflow.model.solve import solve  # noqa: E402

__all__ = ["solve", "BeadflowError", "InputError", "OptionError", "SolverError", "__version__"]
