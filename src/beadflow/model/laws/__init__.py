"""Constitutive closures: effective stiffness and permeability as swappable laws (submodels).

The reduced model needs, of the porosity ``phi`` (and the reference porosity ``Phi``):

* the axial effective stress ``sigma(phi) = M(phi) (phi - Phi) / (1 - Phi)`` (eq. p_0) and the
  constant shear modulus ``G``;
* the mobility ``lam(phi) = k(phi) (1 - phi) / (1 - Phi)``.

The flux (eq. flowrate) is ``Q = (1 + chi)^4 [ -a(phi) phi' + c(phi) chi' ]`` with
``a = pi lam sigma'`` and ``c = 4 pi G lam``; the Kirchhoff potential is ``W(phi) = int a``.

:mod:`~beadflow.model.laws.family` holds the laws and their spellings (``mackenzie``, ``power:n=<n>``,
``kozeny-carman``, ``power:m=<m>``), :mod:`~beadflow.model.laws.closure` the closures (the general
:class:`Closure` and the paper's :class:`PaperClosure`, whose closed forms live there once) and
:mod:`~beadflow.model.laws.potential` the potential (the paper's ``w(phi)`` and the tables of other laws).
All functions take and return plain floats or numpy arrays (dimensionless groups).
"""
from beadflow.model.laws.closure import PAPER_ONLY, PHI_MAX, Closure, PaperClosure, make_closure
from beadflow.model.laws.family import (ELASTIC_LAWS, ELASTIC_SPELLINGS, PERMEABILITY_LAWS, PERMEABILITY_SPELLINGS,
                                        ElasticLaw, KozenyCarman, Mackenzie, PermeabilityLaw, PowerLawPermeability,
                                        PowerLawStiffness, parse_elastic, parse_permeability)
from beadflow.model.laws.potential import PotentialTable, _h_log1p, _w_inverse_analytic, _w_small

__all__ = ["Closure", "PaperClosure", "make_closure", "PHI_MAX", "PAPER_ONLY", "ElasticLaw", "PermeabilityLaw",
           "Mackenzie", "PowerLawStiffness", "KozenyCarman", "PowerLawPermeability", "parse_elastic",
           "parse_permeability", "ELASTIC_LAWS", "PERMEABILITY_LAWS", "ELASTIC_SPELLINGS", "PERMEABILITY_SPELLINGS",
           "PotentialTable", "_w_small", "_w_inverse_analytic", "_h_log1p"]
