"""The settings of the rigid-wall fit (:class:`FitSettings`), validated when made."""
from __future__ import annotations

from dataclasses import dataclass

from beadflow.errors import OptionError
from beadflow.fit.model import LAWS, LOG10_E_S_BOUNDS, M_BOUNDS, N_BOUNDS, N_PARAMS, PHI_BOUNDS


@dataclass(frozen=True)
class FitSettings:
    """How :func:`fit_rigid` fits.

    Attributes
    ----------
    all_steps : bool
        Use every step with a positive flow, not only the steady ones.
    wall : {"auto", "rigid", "membrane", "coupled"}
        Model of the rigid runs (see :func:`beadflow.fit.flow.model_wall`): ``auto`` is the rigid closed
        form, or the membrane model with the syringe's stiffness when ``run.toml`` has a ``[wall]``.
    gravity, bending : bool
        Effects of the model (the bed's weight; finite bending layers): the pipeline sets them from the
        effects ledger. Off: ``L = 0``; the ``T -> 0`` limit.
    scale_covar : bool
        Rescale the covariance by the reduced chi-square (default False: the standard errors are trusted).
    scan : bool
        Start from the best cell of a coarse chi-square grid (default); False starts from the guess.
    guess_Phi, guess_E_s : float
        Start without the scan (``E_s`` in Pa).
    scan_Phi, scan_E_s : tuple of float
        Range of the scan (``E_s`` in Pa; log-spaced), the "plausible range".
    scan_points : tuple of int
        Grid cells along ``Phi`` and ``E_s``.
    sigmas : tuple of float
        Levels of the profile-likelihood intervals (lmfit ``conf_interval``); empty: none.
    posterior : bool
        Also sample the posterior with lmfit's ``emcee`` method (uniform priors within the bounds).
    seed : int, optional
        Seed of the sampler (the fit itself is deterministic).
    walkers, steps, burn, thin : int
        emcee settings.
    rtol : float
        Relative accuracy of every deformable-wall solve in the fit, its curve and band (the rigid closed
        form is exact); the pipeline passes ``[solver] rtol``.
    law : {"mackenzie", "power", "power-both"}
        The fitted closure (:data:`beadflow.fit.model.LAWS`): the paper's; the stiffness exponent ``n`` of
        ``M = (4/9) phi^-n`` too; ``n`` and the permeability exponent ``m`` of ``k = phi^m``.
    scan_n, scan_m : tuple of float
        The exponents at which the chi-square scan is repeated for a ``power`` (``scan_n``) or
        ``power-both`` fit (every pair); the best cell of all starts the fit.
    """

    all_steps: bool = False
    wall: str = "auto"
    gravity: bool = True
    bending: bool = True
    scale_covar: bool = False
    scan: bool = True
    guess_Phi: float = 0.2
    guess_E_s: float = 1e4
    scan_Phi: tuple = (0.01, 0.7)
    scan_E_s: tuple = (1e2, 1e7)
    scan_points: tuple = (48, 51)
    sigmas: tuple = (1.0, 2.0)
    posterior: bool = False
    seed: int | None = None
    walkers: int = 24
    steps: int = 2000
    burn: int = 300
    thin: int = 10
    rtol: float = 1e-8
    law: str = "mackenzie"
    scan_n: tuple = (0.5, 1.0, 1.5, 2.0, 2.5)
    scan_m: tuple = (2.0, 3.0, 4.0, 5.0)

    def __post_init__(self):
        from beadflow.fit.flow import WALLS

        if self.wall not in WALLS:
            raise OptionError("wall", self.wall, WALLS)
        if self.law not in LAWS:
            raise OptionError("law", self.law, tuple(LAWS))
        for name, values, (lo, hi) in (("scan_n", self.scan_n, N_BOUNDS), ("scan_m", self.scan_m, M_BOUNDS)):
            if not values or any(not lo <= v <= hi for v in values):
                raise OptionError(name, values, message=f"{name} needs at least one exponent, each in [{lo:g}, {hi:g}], "
                                  f"got {values}")
        if self.posterior and self.law != "mackenzie":
            raise OptionError("posterior", self.posterior, message=f"the posterior is sampled for the paper's closure "
                              f"only (law mackenzie), not law {self.law!r}; use the profile intervals")
        if not PHI_BOUNDS[0] < self.guess_Phi < PHI_BOUNDS[1]:
            raise OptionError("guess_Phi", self.guess_Phi, message=f"the Phi guess must be in (0, 1), got {self.guess_Phi!r}")
        if not (10.0 ** LOG10_E_S_BOUNDS[0] <= self.guess_E_s <= 10.0 ** LOG10_E_S_BOUNDS[1]):
            raise OptionError("guess_E_s", self.guess_E_s, message=f"the E_s guess must be between 10 Pa and 1 GPa, "
                              f"got {self.guess_E_s!r} Pa")
        lo, hi = self.scan_Phi
        if not PHI_BOUNDS[0] <= lo < hi <= PHI_BOUNDS[1]:
            raise OptionError("scan_Phi", self.scan_Phi, message=f"the Phi scan range must lie in (0, 1), got {self.scan_Phi}")
        lo, hi = self.scan_E_s
        if not 10.0 ** LOG10_E_S_BOUNDS[0] <= lo < hi <= 10.0 ** LOG10_E_S_BOUNDS[1]:
            raise OptionError("scan_E_s", self.scan_E_s, message=f"the E_s scan range must lie in 10 Pa-1 GPa, got {self.scan_E_s}")
        if not 0.0 < self.rtol < 1.0:
            raise OptionError("rtol", self.rtol, message=f"rtol must be in (0, 1), got {self.rtol!r}")
        if min(self.scan_points) < 3:
            raise OptionError("scan_points", self.scan_points, message="the scan needs at least 3 cells a side")
        if any(not s > 0 for s in self.sigmas):
            raise OptionError("sigmas", self.sigmas, message=f"interval levels must be positive, got {self.sigmas}")
        for name in ("walkers", "steps", "thin"):
            if getattr(self, name) < 1:
                raise OptionError(name, getattr(self, name), message=f"{name} must be at least 1")
        if not 0 <= self.burn < self.steps:
            raise OptionError("burn", self.burn, message=f"burn must be in [0, steps={self.steps}), got {self.burn}")
        if self.walkers < 2 * N_PARAMS:
            raise OptionError("walkers", self.walkers, message=f"emcee needs at least {2 * N_PARAMS} walkers")


__all__ = ["FitSettings"]
