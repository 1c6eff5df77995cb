"""Constitutive closures: effective stiffness and permeability as swappable laws.

The reduced model needs, of the porosity ``phi`` (and the reference porosity ``Phi``):

* the axial effective stress ``sigma(phi) = M(phi) (phi - Phi) / (1 - Phi)`` (eq. p_0) and the
  constant shear modulus ``G``;
* the mobility ``lam(phi) = k(phi) (1 - phi) / (1 - Phi)``.

The flux (eq. flowrate) is ``Q = (1 + chi)^4 [ -a(phi) phi' + c(phi) chi' ]`` with
``a = pi lam sigma'`` and ``c = 4 pi G lam``; the Kirchhoff potential is ``W(phi) = int_0^phi a``.

:class:`Closure` combines an :class:`ElasticLaw` and a :class:`PermeabilityLaw`. The paper's pair,
Mackenzie moduli ``M = 4/(9 phi)``, ``G = 1/3`` with Kozeny-Carman ``k = phi^3/(1-phi)^2``, has closed
forms for everything (``W = kappa (-phi - ln(1-phi))``, ``kappa = 4 pi Phi / (9 (1-Phi)^2)``); any other
pair is handled by quadrature and Newton iterations that are tested against the closed forms.
All functions take and return plain floats or numpy arrays (dimensionless groups).
"""
from __future__ import annotations

import re

import numpy as np

from beadflow.errors import OptionError

_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)
_GL_T = 0.5 * (_GL_X + 1.0)
_GL_WT = 0.5 * _GL_W
# int_0^1 f(t) dt with t = u^3: tames the algebraic behaviour of a(phi) ~ phi^(2-n) at phi = 0
_GL_T3 = _GL_T**3
_GL_WT3 = _GL_WT * 3.0 * _GL_T**2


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

    def sigma(self, phi, Phi):
        """Axial effective stress ``M(phi) (phi - Phi)/(1 - Phi)`` (negative in compression)."""
        return self.M(phi, Phi) * (phi - Phi) / (1.0 - Phi)

    def dsigma(self, phi, Phi):
        return (self.dM(phi, Phi) * (phi - Phi) + self.M(phi, Phi)) / (1.0 - Phi)

    def d2sigma(self, phi, Phi):
        return (self.d2M(phi, Phi) * (phi - Phi) + 2.0 * self.dM(phi, Phi)) / (1.0 - Phi)

    def d3sigma(self, phi, Phi):
        return (self.d3M(phi, Phi) * (phi - Phi) + 3.0 * self.d2M(phi, Phi)) / (1.0 - Phi)

    def describe(self) -> str:
        return self.name


class Mackenzie(ElasticLaw):
    """Mackenzie (1950) moduli of an incompressible skeleton: ``M = 4/(9 phi)``, ``G = 1/3``."""

    name = "mackenzie"

    def M(self, phi, Phi):
        return 4.0 / (9.0 * phi)

    def dM(self, phi, Phi):
        return -4.0 / (9.0 * phi * phi)

    def d2M(self, phi, Phi):
        return 8.0 / (9.0 * phi**3)

    def d3M(self, phi, Phi):
        return -24.0 / (9.0 * phi**4)


class PowerLawStiffness(ElasticLaw):
    """``M = (4/9) phi^(-n)``, ``G = 1/3``: the family of Bouckley et al.; ``n = 1`` is Mackenzie.

    Spelled ``power:n=<n>`` (:func:`parse_elastic`); any ``n > 0``.
    """

    def __init__(self, n: float = 1.0):
        n = float(n)
        if not (np.isfinite(n) and n > 0.0):
            raise ValueError(f"PowerLawStiffness needs a finite n > 0, not n={n!r}")
        self.n = n
        self.name = f"power:n={_number(n)}"

    def M(self, phi, Phi):
        return 4.0 / 9.0 * phi ** (-self.n)

    def dM(self, phi, Phi):
        return -self.n * 4.0 / 9.0 * phi ** (-self.n - 1.0)

    def d2M(self, phi, Phi):
        return self.n * (self.n + 1.0) * 4.0 / 9.0 * phi ** (-self.n - 2.0)

    def d3M(self, phi, Phi):
        return -self.n * (self.n + 1.0) * (self.n + 2.0) * 4.0 / 9.0 * phi ** (-self.n - 3.0)


class PermeabilityLaw:
    """Dimensionless permeability ``k(phi) = k*(phi) / k_bar``."""

    name = "permeability"

    def k(self, phi):
        raise NotImplementedError

    def dk(self, phi):
        raise NotImplementedError

    def d2k(self, phi):
        raise NotImplementedError

    def describe(self) -> str:
        return self.name


class KozenyCarman(PermeabilityLaw):
    """Kozeny-Carman ``k = phi^3 / (1 - phi)^2``."""

    name = "kozeny-carman"

    def k(self, phi):
        return phi**3 / (1.0 - phi) ** 2

    def dk(self, phi):
        return phi**2 * (3.0 - phi) / (1.0 - phi) ** 3

    def d2k(self, phi):
        return 6.0 * phi / (1.0 - phi) ** 4


class PowerLawPermeability(PermeabilityLaw):
    """``k = phi^m``, spelled ``power:m=<m>`` (:func:`parse_permeability`); any ``m > 0``."""

    def __init__(self, m: float = 3.0):
        m = float(m)
        if not (np.isfinite(m) and m > 0.0):
            raise ValueError(f"PowerLawPermeability needs a finite m > 0, not m={m!r}")
        self.m = m
        self.name = f"power:m={_number(m)}"

    def k(self, phi):
        return phi**self.m

    def dk(self, phi):
        return self.m * phi ** (self.m - 1.0)

    def d2k(self, phi):
        return self.m * (self.m - 1.0) * phi ** (self.m - 2.0)


def _number(x: float) -> str:
    """The shortest spelling of ``x`` that reads back to it (``2``, ``1.5``, ``0.1``)."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


#: The spellings of the laws, as error messages list them.
ELASTIC_SPELLINGS = ("mackenzie", "power:n=<n> (M = (4/9) phi^-n, G = 1/3, n > 0)")
PERMEABILITY_SPELLINGS = ("kozeny-carman", "power:m=<m> (k = phi^m, m > 0)")
_SPEC = re.compile(r"^power:\s*([a-z]+)\s*=\s*(\S+)$")


def _parse(spec, option, named, symbol, family, spellings):
    text = spec.strip().lower() if isinstance(spec, str) else spec
    if isinstance(text, str):
        if text in named:
            return named[text]()
        match = _SPEC.match(text)
        if match and match.group(1) == symbol:
            try:
                return family(float(match.group(2)))
            except ValueError:
                pass
    raise OptionError(option, spec, spellings)


def parse_elastic(spec: str) -> ElasticLaw:
    """The elastic law a spelling names: ``"mackenzie"`` or ``"power:n=<n>"``.

    Raises :class:`~beadflow.errors.OptionError` (listing the spellings) for anything else.

    >>> parse_elastic("power:n=1.5").name
    'power:n=1.5'
    """
    return _parse(spec, "elastic_law", ELASTIC_LAWS, "n", PowerLawStiffness, ELASTIC_SPELLINGS)


def parse_permeability(spec: str) -> PermeabilityLaw:
    """The permeability law a spelling names: ``"kozeny-carman"`` or ``"power:m=<m>"``.

    >>> parse_permeability("power:m=3").name
    'power:m=3'
    """
    return _parse(spec, "permeability_law", PERMEABILITY_LAWS, "m", PowerLawPermeability, PERMEABILITY_SPELLINGS)


ELASTIC_LAWS = {"mackenzie": Mackenzie}
PERMEABILITY_LAWS = {"kozeny-carman": KozenyCarman}


#: Coefficients ``1/(2k + 3)``, ``k = 0..9``, of the odd series ``atanh t - t = t^3 sum_k t^(2k) / (2k + 3)``.
_ATANH_C = 1.0 / (2.0 * np.arange(10) + 3.0)
_ATANH_K = tuple(_ATANH_C[::-1][1:])
#: Up to this many values a series is one product with a table of powers (few numpy calls); above, Horner's
#: rule (fewer passes over memory: the strided cumulative product is slow on long arrays).
_SERIES_TABLE_MAX = 1024


def _powers(x, n):
    """``x^0 .. x^(n-1)`` along a new last axis (one cumulative product)."""
    out = np.empty(np.shape(x) + (n,))
    out[..., 0] = 1.0
    out[..., 1:] = np.asarray(x)[..., None]
    return np.multiply.accumulate(out, axis=-1, out=out)


def _w_small(phi):
    """``w(phi) = -phi - ln(1 - phi)`` to a few ulp for all phi in [0, 1).

    Below 0.2 it uses ``t = phi/(2 - phi)`` (so ``-ln(1 - phi) = 2 atanh t``):
    ``w = 2 t^2/(1 + t) + 2 (atanh t - t)`` with the odd series of ``atanh t - t``: all terms positive,
    no cancellation. Above, the direct form loses at most a factor ``2/phi <= 10``. For short arrays the
    series is one product of the powers of ``t^2`` with its coefficients (a handful of numpy calls: this
    runs inside every Newton step of a single solve), for long ones Horner's rule.
    """
    phi = np.asarray(phi, dtype=float)
    all_small = phi.size > 0 and phi.max() < 0.2
    p = phi if all_small else np.minimum(phi, 0.2)
    t = p / (2.0 - p)
    t2 = t * t
    if t2.size <= _SERIES_TABLE_MAX:
        acc = _powers(t2, 10) @ _ATANH_C
    else:
        acc = t2 * _ATANH_C[-1]
        acc += _ATANH_K[0]
        for k in _ATANH_K[1:]:
            acc *= t2
            acc += k
    series = 2.0 * t2 / (1.0 + t) + 2.0 * t * t2 * acc
    if all_small:
        return series
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(phi < 0.2, series, -phi - np.log1p(-phi))


#: ``1/(j + 2)``, ``j = 0..16``: ``log1p(x) - x = -x^2 sum_j (-x)^j / (j + 2)``.
_LOG1P_C = 1.0 / (np.arange(17) + 2.0)


def _h_log1p(x):
    """``log1p(x) - x`` accurate for small ``x`` (series) and large (direct)."""
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < 0.05
    p = np.where(small, x, 0.0)
    series = -(_powers(-p, 17) @ _LOG1P_C) * p * p
    direct = np.log1p(np.where(small, 0.0, x)) - x
    return np.where(small, series, direct)


class Closure:
    """A pair of laws and everything the solvers need of them.

    Parameters
    ----------
    elastic : ElasticLaw, optional
        Default :class:`Mackenzie`.
    permeability : PermeabilityLaw, optional
        Default :class:`KozenyCarman`.
    """

    def __init__(self, elastic: ElasticLaw | None = None, permeability: PermeabilityLaw | None = None):
        self.elastic = elastic if elastic is not None else Mackenzie()
        self.permeability = permeability if permeability is not None else KozenyCarman()
        self._mackenzie = type(self.elastic) is Mackenzie or (type(self.elastic) is PowerLawStiffness
                                                               and self.elastic.n == 1.0)
        self.analytic = self._mackenzie and type(self.permeability) is KozenyCarman

    def describe(self) -> dict:
        return {"elastic_law": self.elastic.describe(), "permeability_law": self.permeability.describe()}

    def G(self, Phi):
        return self.elastic.G(Phi)

    # ------------------------------------------------------------------ stress and outlet
    def sigma(self, phi, Phi):
        return self.elastic.sigma(phi, Phi)

    def outlet_porosity(self, load, Phi):
        """Porosity ``varphi`` where the effective stress carries ``load`` (eq. varphieqGen).

        Solves ``load + sigma(varphi) = 0``; with Mackenzie moduli
        ``varphi = Phi / (1 + 9 load (1 - Phi)/4)`` (eq. varphieqn).
        """
        load = np.asarray(load, dtype=float)
        Phi = np.asarray(Phi, dtype=float)
        if self._mackenzie:
            return Phi / (1.0 + 9.0 * load * (1.0 - Phi) / 4.0)
        # monotone in phi: bisection in log(phi). scipy.optimize.elementwise.find_root (Chandrupatla) was
        # measured 25-40x slower here for the same residual (1000 loads: 36 ms vs 1.4 ms; one load: 24 ms
        # vs 0.6 ms, scipy 1.17), its per-iteration overhead dominating a residual this cheap
        lo = np.full(np.broadcast(load, Phi).shape, 1e-300)
        hi = np.broadcast_to(np.where(load >= 0, Phi, 1.0 - 1e-12), lo.shape).copy()
        lo = np.where(load >= 0, lo, np.broadcast_to(Phi, lo.shape))
        for _ in range(200):
            mid = np.sqrt(lo * hi)
            f = load + self.elastic.sigma(mid, Phi)
            lo = np.where(f < 0, mid, lo)
            hi = np.where(f < 0, hi, mid)
            if np.all(hi - lo <= 1e-15 * hi):
                break
        return 0.5 * (lo + hi)

    def outlet_gap(self, load, Phi):
        """``Phi - varphi`` computed without cancellation (matters as the load tends to 0)."""
        load = np.asarray(load, dtype=float)
        if self._mackenzie:
            u = 9.0 * load * (1.0 - Phi) / 4.0
            return Phi * u / (1.0 + u)
        return Phi - self.outlet_porosity(load, Phi)

    # ------------------------------------------------------------------ mobility and flux coefficients
    def lam(self, phi, Phi):
        return self.permeability.k(phi) * (1.0 - phi) / (1.0 - Phi)

    def c(self, phi, Phi):
        """Coefficient of ``chi'`` in the flux: ``4 pi G lam(phi)``."""
        if self.analytic:
            return 4.0 * np.pi * (phi * phi * phi) / (3.0 * (1.0 - phi) * (1.0 - Phi))  # phi**3 would call pow
        return 4.0 * np.pi * self.G(Phi) * self.lam(phi, Phi)

    def dc(self, phi, Phi):
        if self.analytic:
            return 4.0 * np.pi * phi**2 * (3.0 - 2.0 * phi) / (3.0 * (1.0 - phi) ** 2 * (1.0 - Phi))
        k, dk = self.permeability.k(phi), self.permeability.dk(phi)
        return 4.0 * np.pi * self.G(Phi) * (dk * (1.0 - phi) - k) / (1.0 - Phi)

    def d2c(self, phi, Phi):
        if self.analytic:
            return 8.0 * np.pi * phi * (3.0 - 3.0 * phi + phi**2) / (3.0 * (1.0 - phi) ** 3 * (1.0 - Phi))
        dk, d2k = self.permeability.dk(phi), self.permeability.d2k(phi)
        return 4.0 * np.pi * self.G(Phi) * (d2k * (1.0 - phi) - 2.0 * dk) / (1.0 - Phi)

    def a(self, phi, Phi):
        """Coefficient of ``-phi'`` in the flux: ``pi lam sigma'`` (= ``dW/dphi``)."""
        if self.analytic:
            return 4.0 * np.pi * Phi * phi / (9.0 * (1.0 - Phi) ** 2 * (1.0 - phi))
        return np.pi * self.lam(phi, Phi) * self.elastic.dsigma(phi, Phi)

    def da(self, phi, Phi):
        if self.analytic:
            return 4.0 * np.pi * Phi / (9.0 * (1.0 - Phi) ** 2 * (1.0 - phi) ** 2)
        k, dk = self.permeability.k(phi), self.permeability.dk(phi)
        lam = k * (1.0 - phi) / (1.0 - Phi)
        dlam = (dk * (1.0 - phi) - k) / (1.0 - Phi)
        return np.pi * (dlam * self.elastic.dsigma(phi, Phi) + lam * self.elastic.d2sigma(phi, Phi))

    def d2a(self, phi, Phi):
        if self.analytic:
            return 8.0 * np.pi * Phi / (9.0 * (1.0 - Phi) ** 2 * (1.0 - phi) ** 3)
        k, dk, d2k = self.permeability.k(phi), self.permeability.dk(phi), self.permeability.d2k(phi)
        lam = k * (1.0 - phi) / (1.0 - Phi)
        dlam = (dk * (1.0 - phi) - k) / (1.0 - Phi)
        d2lam = (d2k * (1.0 - phi) - 2.0 * dk) / (1.0 - Phi)
        el = self.elastic
        return np.pi * (d2lam * el.dsigma(phi, Phi) + 2.0 * dlam * el.d2sigma(phi, Phi) + lam * el.d3sigma(phi, Phi))

    # ------------------------------------------------------------------ Kirchhoff potential
    def kappa(self, Phi):
        """``4 pi Phi / (9 (1 - Phi)^2)``: the scale of W for the paper's closure."""
        return 4.0 * np.pi * Phi / (9.0 * (1.0 - Phi) ** 2)

    def W(self, phi, Phi):
        """Kirchhoff potential ``W(phi) = int_0^phi a``; for the paper's closure ``kappa (-phi - ln(1-phi))``."""
        phi = np.asarray(phi, dtype=float)
        if self.analytic:
            return self.kappa(Phi) * _w_small(phi)
        phi_b, Phi_b = np.broadcast_arrays(phi, np.asarray(Phi, dtype=float))
        s = phi_b[..., None] * _GL_T3
        return phi_b * np.sum(_GL_WT3 * self.a(s, Phi_b[..., None]), axis=-1)

    def delta_W(self, load, Phi):
        """``W(Phi) - W(varphi)`` for an outlet load, without cancellation as the load tends to 0.

        This is the rigid-wall flow rate magnitude (Hewitt's plateau as the load grows).
        """
        load = np.asarray(load, dtype=float)
        Phi = np.asarray(Phi, dtype=float)
        if self.analytic:
            d = self.outlet_gap(load, Phi)  # Phi - varphi >= 0
            x = d / (1.0 - Phi)
            # W(Phi) - W(varphi) = kappa [ -(Phi - varphi) + ln((1 - varphi)/(1 - Phi)) ]
            return self.kappa(Phi) * (d * Phi / (1.0 - Phi) + _h_log1p(x))
        varphi = self.outlet_porosity(load, Phi)
        lo, hi = np.broadcast_arrays(np.minimum(varphi, Phi), np.maximum(varphi, Phi))
        s = lo[..., None] + (hi - lo)[..., None] * _GL_T
        Phi_b = np.broadcast_to(Phi, lo.shape)[..., None]
        val = (hi - lo) * np.sum(_GL_WT * self.a(s, Phi_b), axis=-1)
        val = np.where(varphi <= Phi, val, -val)
        # far from Phi the difference has no cancellation, and W's own quadrature handles phi -> 0
        far = varphi < 0.5 * Phi
        if np.any(far):
            val = np.where(far, self.W(Phi, Phi) - self.W(varphi, Phi), val)
        return val

    def W_inverse(self, y, Phi, guess=None, max_iter: int = 60):
        """Porosity with ``W(phi) = y``; Newton from ``phi ~ sqrt(2 y / kappa)`` (or ``guess``).

        ``y < 0`` gives 0 (no porosity): callers check for it. Converges to ~1 ulp.
        """
        y = np.asarray(y, dtype=float)
        Phi = np.asarray(Phi, dtype=float)
        if self.analytic:
            return _w_inverse_analytic(y / self.kappa(Phi), guess)
        yb, Phib = np.broadcast_arrays(y, Phi)
        phi = np.clip(np.sqrt(2.0 * np.maximum(yb, 0.0) / self.kappa(Phib)), 1e-300, 0.999) if guess is None else guess.copy()
        lo = np.zeros_like(phi)
        hi = np.ones_like(phi)
        for _ in range(max_iter):
            f = self.W(phi, Phib) - yb
            lo = np.where(f < 0, phi, lo)
            hi = np.where(f < 0, hi, phi)
            step = f / np.maximum(self.a(phi, Phib), 1e-300)
            new = phi - step
            bad = (new <= lo) | (new >= hi) | ~np.isfinite(new)
            new = np.where(bad, 0.5 * (lo + hi), new)
            done = np.abs(new - phi) <= 4e-16 * np.abs(new)
            phi = new
            if np.all(done):
                break
        return np.where(yb > 0, phi, 0.0)


def _w_inverse_analytic(y, guess=None):
    """Solve ``-phi - ln(1 - phi) = y`` for ``phi`` in [0, 1) by safeguarded Halley iterations.

    The Lambert-W form ``phi = 1 + W0(-exp(-1-y))`` loses all precision for small ``y``, so it is not used.
    Start: ``guess`` where it is within 1% (a previous iterate), else the series ``s - s^2/3 + s^3/36``,
    ``s = sqrt(2 y)``, or ``1 - exp(-1 - y)`` for large ``y``; cubic convergence to a few ulp.
    """
    y = np.asarray(y, dtype=float)
    yp = np.maximum(y, 0.0)

    def fresh():
        s = np.sqrt(2.0 * yp)
        start = np.where(yp < 0.5, s - s * s / 3.0 + s**3 / 36.0, 1.0 - np.exp(-1.0 - yp))
        return np.minimum(np.maximum(start, 1e-300), 1.0 - 1e-16)

    if guess is None:
        phi = fresh()
        f = _w_small(phi) - yp
    else:
        phi = np.minimum(np.maximum(np.asarray(guess, dtype=float), 1e-300), 1.0 - 1e-16)
        f = _w_small(phi) - yp
        far = np.abs(f) > 1e-2 * yp
        if far.any():
            phi = np.where(far, fresh(), phi)
            f = _w_small(phi) - yp
    zero = yp == 0  # phi is 0 there, whatever the iterations give
    for _ in range(30):
        om = 1.0 - phi
        d = phi / om  # w'
        d2 = 1.0 / om**2  # w''
        step = f / d / (1.0 - 0.5 * f * d2 / (d * d))
        new = phi - step
        # cubic convergence: a relative step below 1e-8 leaves an error far below 1 ulp. A step that small
        # also stays inside (0, 1) unless it reaches 1: one test for both is the common exit
        small = np.abs(new - phi) <= 1e-8 * new
        if ((small & (new < 1.0)) | zero).all():
            phi = new
            break
        new = np.where(new <= 0.0, 0.5 * phi, new)
        new = np.where(new >= 1.0, 0.5 * (1.0 + phi), new)
        done = (np.abs(new - phi) <= 1e-8 * new) | zero
        phi = new
        if done.all():
            break
        f = _w_small(phi) - yp
    return np.where(y > 0, phi, 0.0)


def make_closure(elastic=None, permeability=None) -> Closure:
    """A :class:`Closure` from law objects or spellings (:func:`parse_elastic`, :func:`parse_permeability`).

    >>> make_closure("power:n=1.5", "power:m=3").describe()
    {'elastic_law': 'power:n=1.5', 'permeability_law': 'power:m=3'}
    """

    def pick(value, parse, base, label, spellings):
        if value is None or isinstance(value, base):
            return value
        if isinstance(value, str):
            return parse(value)
        raise OptionError(label, value, list(spellings) + [f"a {base.__name__} instance"])

    return Closure(pick(elastic, parse_elastic, ElasticLaw, "elastic_law", ELASTIC_SPELLINGS),
                   pick(permeability, parse_permeability, PermeabilityLaw, "permeability_law", PERMEABILITY_SPELLINGS))
