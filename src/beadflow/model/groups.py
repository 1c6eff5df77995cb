"""The five dimensionless groups of the reduced model, validated and broadcast.

==========  =====================================  ==========================================
symbol      definition                             meaning
==========  =====================================  ==========================================
``P``       ``P* / E_s``                           imposed pressure drop
``L``       ``rho g l0 / E_s``                     gravity (the bed's own weight)
``S``       ``E_b t_w / (E_s r0)``                 membrane-to-skeleton stiffness ratio
``T``       ``eps^4 (t_w/r0)^2 / (12 (1-nu_b^2))``  bending parameter, ``eps = r0/l0``
``Phi``     reference porosity                     undeformed porosity, in (0, 1)
==========  =====================================  ==========================================

Derived: ``Omega = ((S + 6G)/(4 S T))^(1/4)`` (bending-layer scale), ``gamma = 2 P/(S + 2)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beadflow.errors import OptionError


@dataclass(frozen=True)
class Groups:
    """Broadcast arrays of ``P, L, S, T, Phi`` (all the same shape)."""

    P: np.ndarray
    L: np.ndarray
    S: np.ndarray
    T: np.ndarray
    Phi: np.ndarray

    @property
    def shape(self):
        return self.P.shape

    @property
    def size(self) -> int:
        return int(self.P.size)

    def flat(self) -> "Groups":
        return Groups(*(np.ravel(getattr(self, n)) for n in ("P", "L", "S", "T", "Phi")))

    def take(self, idx) -> "Groups":
        return Groups(*(getattr(self, n)[idx] for n in ("P", "L", "S", "T", "Phi")))

    def Omega(self, G=1.0 / 3.0) -> np.ndarray:
        """Bending-layer parameter ``((S + 6G)/(4 S T))^(1/4)`` (inf where ``T = 0``)."""
        with np.errstate(divide="ignore"):
            return ((self.S + 6.0 * G) / (4.0 * self.S * self.T)) ** 0.25

    def gamma(self, G=1.0 / 3.0) -> np.ndarray:
        """``2 P / (S + 2)`` (for Mackenzie ``G``): the wall strain scale of the asymptotic solution."""
        return 2.0 * self.P / (self.S + 6.0 * G)


def make_groups(P, L=0.0, S=np.inf, T=1e-4, Phi=0.05, *, need_S: bool = True, need_T: bool = True) -> Groups:
    """Validate and broadcast the groups; raise :class:`~beadflow.errors.OptionError` naming the bad one."""
    arrays = {}
    for name, value in (("P", P), ("L", L), ("S", S), ("T", T), ("Phi", Phi)):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise OptionError(name, value, message=f"{name} must be a number or an array of numbers, got {value!r}") from None
        arrays[name] = arr
    try:
        b = np.broadcast_arrays(*arrays.values())
    except ValueError:
        shapes = ", ".join(f"{k}{v.shape}" for k, v in arrays.items())
        raise OptionError("shape", shapes, message=f"the groups do not broadcast together: {shapes}") from None
    P, L, S, T, Phi = (np.array(x, dtype=float) for x in b)
    _check(P, "P", "P >= 0 (the imposed pressure drop over E_s)", lambda x: np.isfinite(x) & (x >= 0))
    _check(L, "L", "L >= 0 (rho g l0 / E_s)", lambda x: np.isfinite(x) & (x >= 0))
    _check(Phi, "Phi", "0 < Phi < 1 (the reference porosity)", lambda x: np.isfinite(x) & (x > 0) & (x < 1))
    if need_S:
        _check(S, "S", "S > 0 and finite (E_b t_w / (E_s r0)); use wall='rigid' for a rigid tube",
               lambda x: np.isfinite(x) & (x > 0))
    if need_T:
        _check(T, "T", "T > 0 and finite (the bending parameter); bending='off' is the T -> 0 limit",
               lambda x: np.isfinite(x) & (x > 0))
    return Groups(P, L, S, T, Phi)


def _check(arr, name, rule, ok):
    good = ok(arr)
    if not np.all(good):
        bad = float(arr[~good].ravel()[0])
        raise OptionError(name, bad, message=f"{name}={bad:g} is out of range; need {rule}")
