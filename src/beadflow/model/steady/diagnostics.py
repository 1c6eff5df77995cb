"""Profiles and validity diagnostics shared by both solution methods.

From ``phi(z)`` and ``chi(z)`` on any nodes: axial strain ``eps_zz = (phi - Phi)/(1 - Phi) - 2 chi``,
pore pressure ``p = P + L(1-z) + sigma(phi) - 4G chi`` (eq. p_0), axial displacement
``D_z = int_0^z eps_zz``, Eulerian Darcy velocity ``u_z = F_zz U_z / J`` with ``F_zz = 1 + eps_zz``,
``J = (1-Phi)/(1-phi)``, ``|U_z| = |Q|/pi``, and the contact margin of eq. contcondnond.
"""
from __future__ import annotations

import numpy as np

from beadflow.model import chebyshev as cheb
from beadflow.model.result import STRAIN_LIMIT


def profiles(z, phi, chi, Q, P, L, Phi, closure, *, spectral: bool, velocity: bool = True):
    """All profiles, shape ``(n, nz)``, for ``n`` points with column parameters ``(n,)``, and the contact margin.

    ``velocity=False`` leaves out ``u_z``, which neither :func:`self_check` nor :func:`summarise` needs.
    """
    col = lambda x: np.asarray(x, dtype=float)[:, None]
    Pc, Lc, Phic = col(P), col(L), col(Phi)
    G = closure.G(Phi)
    eps = (phi - Phic) / (1.0 - Phic) - 2.0 * chi
    p = Pc + Lc * (1.0 - z) + closure.sigma(np.maximum(phi, 1e-300), Phic) - 4.0 * G * chi
    if spectral:
        Dz = cheb.cumint(eps)
    else:
        from scipy.integrate import cumulative_trapezoid

        Dz = cumulative_trapezoid(eps, z, axis=-1, initial=0.0)
    margin = Pc + Lc * (1.0 - z) + 2.0 * G * (phi - Phic) / (1.0 - Phic) - 6.0 * G * chi
    prof = dict(phi=phi, chi=chi, p=p, D_z=Dz)
    if velocity:
        prof["u_z"] = (1.0 + eps) * (1.0 - phi) / (1.0 - Phic) * col(Q) / np.pi
    prof["eps_zz"] = eps
    return prof, margin


#: A strain this large is no solution of any kind (the issue-12 garbage had 1675).
STRAIN_FAILURE = 10.0


def self_check(prof, P, L):
    """Which solutions are unphysical: ``(bad, reasons)``, per point.

    A steady solution has ``0 < phi < 1``; its pore pressure runs from ``p(0) = 0`` to ``p(1) = P``
    (``p' = -Q / (pi lam (1 + chi)^4)`` has one sign) and stays in ``[0, P + L]``, here with a slack of
    ``0.1 (P + L)``: both methods resolve ``W ~ phi^2`` to an absolute accuracy, so where the outlet is
    compacted to ``phi ~ 1e-8`` its relative error is large, and ``p = P + sigma(phi)`` multiplies it by
    ``P`` (``Q`` is not affected). And ``|eps_zz| <= 10``: strains of order one are the model used beyond
    small strain (flagged by ``valid_small_strain``), ten times more is a numerical failure. A solver's
    answer that breaks any of these is not a solution, whatever its iterations said.
    """
    P = np.asarray(P, dtype=float)
    load = P + np.asarray(L, dtype=float)
    slack = 0.1 * load + 1e-300
    phi, p, eps = prof["phi"], prof["p"], prof["eps_zz"]
    checks = (
        (~((phi > 0) & (phi < 1)).all(axis=-1), "porosity outside (0, 1)"),
        ((p.min(axis=-1) < -slack) | (p.max(axis=-1) > load + slack), "pore pressure outside [0, P + L]"),
        (np.abs(eps).max(axis=-1) > STRAIN_FAILURE, f"axial strain |eps_zz| > {STRAIN_FAILURE:g}"),
        (~(np.isfinite(p) & np.isfinite(eps)).all(axis=-1), "non-finite profile"),
    )
    bad = checks[0][0] | checks[1][0] | checks[2][0] | checks[3][0]
    reasons = np.full(np.shape(P), "", dtype=object)
    if not bad.any():
        return bad, reasons
    bad = np.zeros(np.shape(P), dtype=bool)
    for fail, text in checks:
        reasons = np.where(fail & ~bad, text, reasons)
        bad |= fail
    return bad, reasons


def summarise(prof, margin, P, L, Phi, rtol):
    """Scalar diagnostics per point from :func:`profiles`.

    Contact holds where the margin is ``>= 0`` up to rounding (``1e-9 (P + L)``): at the inlet the
    margin is exactly ``P``, which is 0 for gravity-driven flow.
    """
    eps = prof["eps_zz"]
    max_strain = np.abs(eps).max(axis=-1)
    contact_margin = margin.min(axis=-1)
    slack = 1e-9 * (np.asarray(P, dtype=float) + np.asarray(L, dtype=float)) + 1e-15
    excess = prof["phi"].max(axis=-1) - np.asarray(Phi, dtype=float)
    compacted = excess <= max(10.0 * rtol, 1e-12) * np.asarray(Phi, dtype=float)
    return dict(
        max_strain=max_strain,
        contact_margin=contact_margin,
        contact_ok=contact_margin >= -slack,
        compacted=compacted,
        valid_small_strain=max_strain <= STRAIN_LIMIT,
        length_change=prof["D_z"][..., -1],
    )
