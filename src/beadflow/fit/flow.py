"""The model's dimensional flow rate ``Q*(P*; Phi, E_s)`` for a run, with every ``E_s``-dependent group moving.

A run's scene fixes the quantities that do not depend on the two unknowns (SI floats, see
:class:`RunConstants`): the bed's weight per area ``rho g l0`` (Pa), the hydraulic conductance
``k_bar r0^2 / (mu l0)`` (m^3 s^-1 Pa^-1), the wall's stiffness ``E_b t_w / r0`` (Pa; infinite for a
rigid tube) and the bending group ``T``. For trial values of ``Phi`` and ``E_s`` (Pa) the groups are

* ``P = P* / E_s``, ``L = rho g l0 / E_s``, ``S = (E_b t_w / r0) / E_s``, ``T`` (independent of ``E_s``),

and the flow is ``Q* = Q(P, L, S, T, Phi) * conductance * E_s`` (m^3/s), ``Q`` the model's dimensionless
flow (pi included). In the Darcy regime ``Q ~ pi (P + L) Phi^3/(1-Phi)^2`` and ``E_s`` cancels: only the
compaction away from the Darcy line identifies ``E_s``.

:func:`flow_rate` is the pure function the fit's lmfit model wraps and the prediction evaluates.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from beadflow.errors import InputError, OptionError
from beadflow.lab.scene import Scene
from beadflow.model.asymptotics import Q_darcy, Q_plateau, Q_rigid
from beadflow.model.laws import make_closure

#: Walls of :func:`flow_rate` (``auto`` resolves per scene with :func:`model_wall`).
WALLS = ("auto", "rigid", "membrane", "coupled")


@dataclass(frozen=True)
class RunConstants:
    """The ``Phi``- and ``E_s``-free constants of one run (SI).

    Attributes
    ----------
    weight : float
        ``rho g l0``, Pa (``L = weight / E_s``).
    conductance : float
        ``k_bar r0^2 / (mu l0)``, m^3 s^-1 Pa^-1 (flow scale ``= conductance * E_s``).
    stiffness : float
        ``E_b t_w / r0``, Pa (``S = stiffness / E_s``); ``inf`` for the rigid closed form.
    bending : float
        ``T = eps^4 (t_w/r0)^2 / (12 (1 - nu_b^2))``; 0 for the rigid closed form.
    wall : str
        ``rigid``, ``membrane`` or ``coupled``: the model this run is evaluated with.
    """

    weight: float
    conductance: float
    stiffness: float = np.inf
    bending: float = 0.0
    wall: str = "rigid"

    @classmethod
    def from_scene(cls, scene: Scene, wall: str = "auto", gravity: bool = True, bending: bool = True) -> "RunConstants":
        """Constants of ``scene`` for the model ``wall`` (see :func:`model_wall`).

        ``gravity=False`` leaves out the bed's weight (``weight = 0``); ``bending=False`` uses the
        zero-width bending layers of the ``T -> 0`` limit (``bending = 0``). The pipeline sets both from
        the scene's effects ledger.
        """
        wall = model_wall(scene, wall)
        kw = dict(weight=scene.L(1.0) if gravity else 0.0, conductance=scene.flow_scale(1.0), wall=wall)
        if wall != "rigid":
            kw.update(stiffness=scene.S(1.0), bending=scene.T() if bending else 0.0)
        return cls(**kw)

    def describe(self) -> dict:
        """JSON-ready values with units in the names (``stiffness`` is None for the rigid closed form)."""
        d = asdict(self)
        return {"weight_Pa": d["weight"], "conductance_m3_per_s_Pa": d["conductance"],
                "stiffness_Pa": d["stiffness"] if np.isfinite(d["stiffness"]) else None,
                "bending_T": d["bending"], "wall": d["wall"]}

    def groups(self, p_inlet, Phi, E_s) -> dict:
        """Keyword arguments of :func:`beadflow.solve` (``P, L, Phi`` and ``S, T`` for a deformable wall)."""
        E_s = np.asarray(E_s, dtype=float)
        g = dict(P=np.asarray(p_inlet, dtype=float) / E_s, L=self.weight / E_s, Phi=np.asarray(Phi, dtype=float),
                 wall=self.wall)
        if self.wall != "rigid":
            g.update(S=self.stiffness / E_s, T=self.bending)
        return g

    def darcy_flow(self, p_inlet, Phi):
        """Undeformable-bed (Darcy) flow ``pi (P* + rho g l0) Phi^3/(1-Phi)^2 * conductance`` (m^3/s); no ``E_s``."""
        return Q_darcy(np.asarray(p_inlet, dtype=float), self.weight, Phi) * self.conductance

    def plateau_flow(self, Phi, E_s):
        """Hewitt's compaction plateau ``W(Phi) * conductance * E_s`` (m^3/s)."""
        return Q_plateau(Phi) * self.conductance * np.asarray(E_s, dtype=float)


def model_wall(scene: Scene, wall: str = "auto") -> str:
    """The model wall for ``scene``.

    ``auto``: a rigid run without ``[wall]`` uses the rigid closed form; a rigid run whose ``run.toml``
    gives the syringe's wall properties uses the membrane model with that (finite) stiffness; a flexible
    run uses the membrane model. ``rigid``, ``membrane`` and ``coupled`` force a model (a deformable one
    needs the ``[wall]`` table: :class:`~beadflow.errors.InputError` naming the key otherwise).
    """
    if wall not in WALLS:
        raise OptionError("wall", wall, WALLS)
    if wall == "auto":
        wall = "membrane" if (scene.wall == "flexible" or scene.has_wall_properties) else "rigid"
    if wall != "rigid" and not scene.has_wall_properties:
        scene.groups(1.0)  # raises InputError naming run.toml and the [wall] table for a flexible run
        raise InputError(f"the {wall} wall needs the wall's youngs_modulus, thickness and poisson_ratio; add a "
                         f"[wall] table", path=scene.source, key="wall")
    return wall


def flow_rate(p_inlet, Phi, E_s, weight, conductance, stiffness=np.inf, bending=0.0, wall="membrane",
              rtol=1e-8, elastic_law=None, permeability_law=None):
    """Steady dimensional flow rate of the reduced model, m^3/s.

    Parameters
    ----------
    p_inlet : array_like
        Inlet pressure above the outlet ``P*``, Pa.
    Phi : float or array_like
        Reference porosity, in (0, 1).
    E_s : float or array_like
        Skeleton Young's modulus, Pa.
    weight : float or array_like
        ``rho g l0``, Pa.
    conductance : float or array_like
        ``k_bar r0^2 / (mu l0)``, m^3 s^-1 Pa^-1.
    stiffness : float or array_like
        Wall stiffness ``E_b t_w / r0``, Pa; ``inf`` (the default) gives the rigid closed form
        (:func:`beadflow.model.asymptotics.Q_rigid`), exact and vectorised.
    bending : float or array_like
        Bending group ``T`` (deformable points only); 0 means the ``T -> 0`` limit (bending off).
    wall : {"membrane", "coupled"}
        Model of the points with a finite ``stiffness``.
    rtol : float
        Relative accuracy of the deformable solves.
    elastic_law, permeability_law : str or law instance, optional
        The closure (as :func:`beadflow.solve` takes them; default the paper's).

    Returns
    -------
    ndarray
        ``Q*`` of the broadcast shape; NaN where the deformable model has no steady state (or did not
        converge).
    """
    p, Phi, E_s, weight, conductance, stiffness, bending = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (p_inlet, Phi, E_s, weight, conductance, stiffness, bending)))
    Q = np.empty(p.shape)
    rigid = ~np.isfinite(stiffness)
    if rigid.any():
        closure = None if elastic_law is None and permeability_law is None else make_closure(elastic_law, permeability_law)
        Q[rigid] = Q_rigid(p[rigid] / E_s[rigid], weight[rigid] / E_s[rigid], Phi[rigid], closure)
    from beadflow.model.solve import solve
    for soft, layers in ((~rigid & (bending > 0), "on"), (~rigid & (bending == 0), "off")):
        if not soft.any():
            continue
        E = E_s[soft]
        T = bending[soft] if layers == "on" else 1.0
        r = solve(p[soft] / E, L=weight[soft] / E, S=stiffness[soft] / E, T=T, Phi=Phi[soft],
                           wall=wall, bending=layers, rtol=rtol, errors="flag", profiles=False,
                           elastic_law=elastic_law, permeability_law=permeability_law)
        Q[soft] = r.Q
    return Q * conductance * E_s


__all__ = ["RunConstants", "model_wall", "flow_rate", "WALLS"]
