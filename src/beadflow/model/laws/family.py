"""The laws of the family: effective stiffness ``M(phi)``, shear modulus ``G`` and permeability ``k(phi)``.

Elastic: :class:`Mackenzie` (``M = 4/(9 phi)``, ``G = 1/3``) and :class:`PowerLawStiffness`
(``M = (4/9) phi^-n``; ``n = 1`` is Mackenzie). Permeability: :class:`KozenyCarman`
(``k = phi^3/(1-phi)^2``) and :class:`PowerLawPermeability` (``k = phi^m``). Their spellings
(``mackenzie``, ``power:n=<n>``, ``kozeny-carman``, ``power:m=<m>``) are read by :mod:`beadflow.model.lawspec`
(:func:`parse_elastic` and :func:`parse_permeability` build the laws); a law's ``name`` is its canonical spelling.

Besides the law and its derivatives each law states what the closure needs to know about its ends:
``exponent`` (``M ~ phi^-exponent``, ``k ~ phi^exponent`` as ``phi -> 0``) and, for the elastic laws,
``peak_porosity`` (where the stress-porosity law stops increasing, ``sigma' = 0``).
"""
from __future__ import annotations

import numpy as np

from beadflow.model import lawspec
from beadflow.model.lawspec import ELASTIC_SPELLINGS, PERMEABILITY_SPELLINGS, number  # noqa: F401 (re-exported)

def _power(law: str, symbol: str, value) -> tuple[float, str]:
    """A power law's exponent, checked (finite, > 0), and its spelling ``power:<symbol>=<value>``."""
    x = float(value)
    if not (np.isfinite(x) and x > 0.0):
        raise ValueError(f"{law} needs a finite {symbol} > 0, not {symbol}={x!r}")
    return x, f"power:{symbol}={number(x)}"


class ElasticLaw:
    """Effective longitudinal modulus ``M(phi)`` and shear modulus ``G`` (both / E_s)."""

    name = "elastic"

    def M(self, phi, Phi):
        raise NotImplementedError

    def dM(self, phi, Phi):
        raise NotImplementedError

    def d2M(self, phi, Phi):
        raise NotImplementedError

    def d3M(self, phi, Phi):
        raise NotImplementedError

    def G(self, Phi):
        """Shear modulus / E_s (a constant at leading order)."""
        return 1.0 / 3.0

    @property
    def exponent(self) -> float:
        """``n`` with ``M ~ phi^-n`` as ``phi -> 0`` (measured from ``M`` unless the law states it)."""
        return float(np.log(self.M(1e-12, 0.5) / self.M(1e-11, 0.5)) / np.log(10.0))

    def peak_porosity(self, Phi):
        """The porosity above ``Phi`` where ``sigma'`` first vanishes (``inf`` if it stays positive).

        Beyond it the law would soften (a larger porosity carries less tension): no steady state of the
        reduced model reaches it. Located by a scan and bisection unless the law has a closed form.
        """
        Phi = np.asarray(Phi, dtype=float)
        grid = Phi[..., None] + (1.0 - Phi[..., None]) * np.linspace(0.0, 1.0, 2001)[1:-1]
        neg = self.dsigma(grid, Phi[..., None]) <= 0
        j = np.argmax(neg, axis=-1)
        found = neg.any(axis=-1)
        hi = np.take_along_axis(grid, j[..., None], axis=-1)[..., 0]
        lo = np.maximum(hi - (1.0 - Phi) / 2000.0, Phi)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            down = self.dsigma(mid, Phi) <= 0
            hi, lo = np.where(down, mid, hi), np.where(down, lo, mid)
        return np.where(found, lo, np.inf)

    def sigma(self, phi, Phi):
        """Axial effective stress ``M(phi) (phi - Phi)/(1 - Phi)`` (negative in compression)."""
        return self.M(phi, Phi) * (phi - Phi) / (1.0 - Phi)

    def dsigma(self, phi, Phi):
        return (self.dM(phi, Phi) * (phi - Phi) + self.M(phi, Phi)) / (1.0 - Phi)

    def d2sigma(self, phi, Phi):
        return (self.d2M(phi, Phi) * (phi - Phi) + 2.0 * self.dM(phi, Phi)) / (1.0 - Phi)

    def d3sigma(self, phi, Phi):
        return (self.d3M(phi, Phi) * (phi - Phi) + 3.0 * self.d2M(phi, Phi)) / (1.0 - Phi)

    def outlet_porosity(self, load, Phi):
        """Porosity ``varphi`` where the effective stress carries ``load`` (eq. varphieqGen): ``load + sigma = 0``."""
        return self._outlet(load, Phi)[0]

    def outlet_gap(self, load, Phi):
        """``Phi - varphi``, without cancellation as the load tends to 0."""
        return self._outlet(load, Phi)[1]

    def _outlet(self, load, Phi):
        """``(varphi, Phi - varphi)``, each to full relative precision: safeguarded Newton on the gap ``x = |d|``
        (``|load| = M(Phi - d) |d| / (1 - Phi)``, bracketed: ``M`` falls as ``phi`` grows, so under compression
        ``x`` lies between ``load (1 - Phi)/M(Phi)`` and the same with ``M`` at ``Phi`` minus that), then, where
        the bed is compacted below ``Phi/2``, Newton in ``log(varphi)``. ``sigma`` is monotone below its peak."""
        load = np.asarray(load, dtype=float)
        Phi = np.asarray(Phi, dtype=float)
        shape = np.broadcast(load, Phi).shape
        load, Phi = np.broadcast_to(load, shape), np.broadcast_to(Phi, shape)
        s = np.where(load >= 0, 1.0, -1.0)
        top = np.minimum(self.peak_porosity(Phi), 1.0 - 1e-12)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            x1 = np.abs(load) * (1.0 - Phi) / self.M(Phi, Phi)
            x0 = np.abs(load) * (1.0 - Phi) / self.M(np.maximum(Phi - x1, 1e-300), Phi)
            comp = load >= 0
            lo = np.where(comp, np.minimum(x0, Phi) * (1.0 - 1e-12), np.minimum(x1, top - Phi) * (1.0 - 1e-12))
            hi = np.where(comp, np.minimum(x1, Phi), top - Phi)
            lo = np.where(np.isfinite(lo) & (lo >= 0), lo, 0.0)
            x = _safe_newton(lambda x: np.abs(load) - self.M(Phi - s * x, Phi) * x / (1.0 - Phi),  # no cancellation
                             lambda x: -self.dsigma(Phi - s * x, Phi), np.minimum(x1, hi), lo, hi, False)
            gap = s * x
            varphi = Phi - gap
            far = comp & (x > 0.5 * Phi)
            if far.any():
                u0 = np.log(np.maximum(Phi - x, 1e-300))
                u = _safe_newton(lambda u: load + self.sigma(np.exp(u), Phi),
                                 lambda u: self.dsigma(np.exp(u), Phi) * np.exp(u), u0,
                                 np.full(shape, np.log(1e-300)), np.log(Phi), True, absolute=True)
                varphi = np.where(far, np.exp(u), varphi)
                gap = np.where(far, Phi - varphi, gap)
        return varphi, gap

    def describe(self) -> str:
        return self.name


class PowerLawStiffness(ElasticLaw):
    """``M = (4/9) phi^(-n)``, ``G = 1/3``: the family of Bouckley et al.; ``n = 1`` is Mackenzie.

    Spelled ``power:n=<n>`` (:func:`parse_elastic`); any finite ``n > 0``. With ``n = 1`` every function
    is Mackenzie's to the last bit.
    """

    def __init__(self, n: float = 1.0):
        self.n, self.name = _power(type(self).__name__, "n", n)

    @property
    def exponent(self) -> float:
        return self.n

    def M(self, phi, Phi):
        if self.n == 1.0:
            return 4.0 / (9.0 * phi)
        return 4.0 / 9.0 * phi ** (-self.n)

    def dM(self, phi, Phi):
        if self.n == 1.0:
            return -4.0 / (9.0 * phi * phi)
        return -self.n * 4.0 / 9.0 * phi ** (-self.n - 1.0)

    def d2M(self, phi, Phi):
        if self.n == 1.0:
            return 8.0 / (9.0 * phi**3)
        return self.n * (self.n + 1.0) * 4.0 / 9.0 * phi ** (-self.n - 2.0)

    def d3M(self, phi, Phi):
        if self.n == 1.0:
            return -24.0 / (9.0 * phi**4)
        return -self.n * (self.n + 1.0) * (self.n + 2.0) * 4.0 / 9.0 * phi ** (-self.n - 3.0)

    def peak_porosity(self, Phi):
        """``n Phi / (n - 1)`` for ``n > 1`` (``sigma' = M (n Phi - (n - 1) phi)/(phi (1 - Phi))``), else inf."""
        Phi = np.asarray(Phi, dtype=float)
        if self.n <= 1.0:
            return np.full(Phi.shape, np.inf)
        return self.n * Phi / (self.n - 1.0)

    def outlet_porosity(self, load, Phi):
        """The porosity where ``load + sigma = 0``: Mackenzie's closed form ``Phi / (1 + 9 load (1 - Phi)/4)``
        (eq. varphieqn) for ``n = 1``, else bisection."""
        if self.n != 1.0:
            return super().outlet_porosity(load, Phi)
        load = np.asarray(load, dtype=float)
        Phi = np.asarray(Phi, dtype=float)
        return Phi / (1.0 + 9.0 * load * (1.0 - Phi) / 4.0)

    def outlet_gap(self, load, Phi):
        if self.n != 1.0:
            return super().outlet_gap(load, Phi)
        load = np.asarray(load, dtype=float)
        u = 9.0 * load * (1.0 - Phi) / 4.0
        return Phi * u / (1.0 + u)


class Mackenzie(PowerLawStiffness):
    """Mackenzie (1950) moduli of an incompressible skeleton: ``M = 4/(9 phi)``, ``G = 1/3``."""

    def __init__(self):
        super().__init__(1.0)
        self.name = "mackenzie"


class PermeabilityLaw:
    """Dimensionless permeability ``k(phi) = k*(phi) / k_bar``."""

    name = "permeability"

    def k(self, phi):
        raise NotImplementedError

    def dk(self, phi):
        raise NotImplementedError

    def d2k(self, phi):
        raise NotImplementedError

    @property
    def exponent(self) -> float:
        """``m`` with ``k ~ phi^m`` as ``phi -> 0`` (measured from ``k`` unless the law states it)."""
        return float(np.log(self.k(1e-11) / self.k(1e-12)) / np.log(10.0))

    def describe(self) -> str:
        return self.name


class KozenyCarman(PermeabilityLaw):
    """Kozeny-Carman ``k = phi^3 / (1 - phi)^2``."""

    name = "kozeny-carman"
    exponent = 3.0

    def k(self, phi):
        return phi**3 / (1.0 - phi) ** 2

    def dk(self, phi):
        return phi**2 * (3.0 - phi) / (1.0 - phi) ** 3

    def d2k(self, phi):
        return 6.0 * phi / (1.0 - phi) ** 4


class PowerLawPermeability(PermeabilityLaw):
    """``k = phi^m``, spelled ``power:m=<m>`` (:func:`parse_permeability`); any ``m > 0``."""

    def __init__(self, m: float = 3.0):
        self.m, self.name = _power(type(self).__name__, "m", m)

    @property
    def exponent(self) -> float:
        return self.m

    def k(self, phi):
        return phi**self.m

    def dk(self, phi):
        return self.m * phi ** (self.m - 1.0)

    def d2k(self, phi):
        return self.m * (self.m - 1.0) * phi ** (self.m - 2.0)


def _safe_newton(F, dF, x, lo, hi, increasing: bool, absolute: bool = False, max_iter: int = 200):
    """Newton's method on a monotone ``F`` kept inside its bracket ``[lo, hi]`` (bisection where a step leaves
    it), elementwise, to a relative (or ``absolute``) change of 1e-15."""
    lo, hi, x = lo.copy(), hi.copy(), x.copy()
    for _ in range(max_iter):
        f = F(x)
        below = (f < 0) if increasing else (f > 0)
        lo = np.where(below, x, lo)
        hi = np.where(below, hi, x)
        new = x - f / dF(x)
        bad = ~((new >= lo) & (new <= hi))
        new = np.where(bad, 0.5 * (lo + hi), new)
        scale = 1.0 if absolute else np.abs(new)
        done = (f == 0) | (np.abs(new - x) <= 1e-15 * scale) | (hi - lo <= 1e-15 * scale)
        x = new
        if done.all():
            break
    return x


def parse_elastic(spec: str) -> ElasticLaw:
    """The elastic law a spelling names: ``"mackenzie"`` or ``"power:n=<n>"``.

    Raises :class:`~beadflow.errors.OptionError` (listing the spellings) for anything else.

    >>> parse_elastic("power:n=1.5").name
    'power:n=1.5'
    """
    name, n = lawspec.read(spec, "elastic_law")
    return ELASTIC_LAWS[name]() if n is None else PowerLawStiffness(n)


def parse_permeability(spec: str) -> PermeabilityLaw:
    """The permeability law a spelling names: ``"kozeny-carman"`` or ``"power:m=<m>"``.

    >>> parse_permeability("power:m=3").name
    'power:m=3'
    """
    name, m = lawspec.read(spec, "permeability_law")
    return PERMEABILITY_LAWS[name]() if m is None else PowerLawPermeability(m)


ELASTIC_LAWS = {"mackenzie": Mackenzie}
PERMEABILITY_LAWS = {"kozeny-carman": KozenyCarman}


