"""The time-dependent reduced model: consolidation of the bed after every change of the pressure.

Physics (the paper's eqs. mainJacobianeq, VelTimeDep, varphieqGen; derivation in ``docs/transient.md``).
Solid conservation gives the Jacobian ``J = (1 - Phi)/(1 - phi)``; the fluid volume per reference volume is
``J phi = J - (1 - Phi)``, so fluid conservation in the Lagrangian coordinate, integrated over the
reference cross-section (area ``pi``), reads

    pi dJ(phi)/dt = -dQ/dz,      Q = (1 + chi)^4 [ c(phi) chi' - W(phi)' ]   (Q = pi U_z0, eq. VelTimeDep)

with the Kirchhoff potential ``W(phi) = int_0^phi a`` of the steady solver. Time is scaled by
``mu l0^2 / (k_bar E_s)``. The wall is quasi-static in the instantaneous load ``P(t)`` (its inertia and
the membrane's own relaxation are absent from the reduced model), the outlet porosity follows
``P(t) + L`` instantly (eq. varphieqGen: the total stress is uniform along the column), and
``phi(1, t) = Phi``. With a rigid wall this is the nonlinear diffusion ``dJ/dt = (1/pi) W''``.

Method. Finite volumes whose faces are the Chebyshev nodes of order ``N`` (clustered like ``1/N^2`` at both
ends, where the outlet compaction layer and the bending layers sit); the unknowns are the cell values of
``J`` and the fluxes are two-point differences of ``W`` (monotone: the porosity stays between its boundary
values) plus the wall term. The state also carries the cumulative outflow and inflow, so that the
integrator's own quadrature gives the fluid expelled and the balance ``pi d/dt sum h J = Q_in - Q_out``
closes to rounding (a linear invariant of BDF). Time integration: scipy's BDF (variable order, error
control in time) with the analytic tridiagonal Jacobian (dense for the coupled wall, whose ``chi`` depends on
the whole porosity profile), restarted at every knot of the pressure history. The error estimate is the
difference from a rerun at half the cells and ten times the time tolerance, as the steady solver reports
the difference of two resolutions.
"""
from __future__ import annotations

from beadflow.model.transient.column import N_DEFAULT, RTOL_DEFAULT  # noqa: F401
from beadflow.model.transient.integrate import simulate, step  # noqa: F401
from beadflow.model.transient.protocol import Protocol  # noqa: F401
from beadflow.model.transient.result import TransientResult  # noqa: F401
from beadflow.model.transient.settling import (  # noqa: F401
    SETTLING_KEYS, SETTLING_LEVELS, _level_key, consolidation_series, linear_diffusivity, relaxation_time,
)

__all__ = ["Protocol", "TransientResult", "simulate", "step", "consolidation_series", "linear_diffusivity",
           "relaxation_time", "N_DEFAULT", "RTOL_DEFAULT", "SETTLING_LEVELS", "SETTLING_KEYS"]
