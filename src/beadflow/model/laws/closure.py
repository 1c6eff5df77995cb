"""Closures: a pair of laws and everything every method needs of them, as one object.

:class:`Closure` is the general submodel (any :class:`~beadflow.model.laws.family.ElasticLaw` with any
:class:`~beadflow.model.laws.family.PermeabilityLaw`): the flux coefficients from the laws, the potential
``W`` and its inverse from a :class:`~beadflow.model.laws.potential.PotentialTable` per ``Phi``, built on first
use and kept on the object (a cache: the table is a pure function of the laws and ``Phi``).
:class:`PaperClosure` is the paper's pair (Mackenzie with Kozeny-Carman), whose closed forms are its
methods, written nowhere else. ``Closure()`` (and ``Closure(Mackenzie(), KozenyCarman())``) is a
:class:`PaperClosure`.

What a method may ask of any closure: ``G``, ``sigma``, ``outlet_porosity``/``outlet_gap``, ``a``, ``c`` and
their derivatives, ``dc_over_a``, ``W``, ``W_inverse``, ``W_min`` (``W`` at zero porosity: 0, or ``-inf`` for
type-1 media), ``delta_W`` (the rigid flow), ``W_difference`` (between two porosities), ``plateau``
(``W(Phi) - W_min``), ``phi_cap`` (the largest porosity of a steady state), ``c_of_W`` (``c`` as a function of
``W``, for the march), ``kappa`` (``None`` where the potential has no such scale), ``c_minus_a`` with its
``ca_weights`` and ``a_analytic`` (the transient model's interval integrand at its Gauss points, and whether
``a`` may be integrated by them), and :meth:`Closure.supports` (``"u-form"``, ``"asymptotic"``: methods written
for the paper's closure only).
"""
from __future__ import annotations

import math

import numpy as np

from beadflow.model.laws.family import (ELASTIC_SPELLINGS, PERMEABILITY_SPELLINGS, ElasticLaw, KozenyCarman,
                                        Mackenzie, PermeabilityLaw, PowerLawStiffness, parse_elastic,
                                        parse_permeability)
from beadflow.errors import OptionError
from beadflow.model.laws.potential import (_ATANH_C, _GL_T, _GL_WT, PotentialTable, _h_log1p, _w_inverse_analytic, _w_small,
                                           c_of_W_table)

#: Porosities above this mean the reduced model has no steady state (strains far beyond its validity).
PHI_MAX = 0.99
#: How many potential tables (one per ``Phi``) a closure keeps, the most recently used.
TABLES_KEPT = 64
#: The methods written for the paper's closure alone.
PAPER_ONLY = ("u-form", "asymptotic")
_GL16_X, _GL16_W = np.polynomial.legendre.leggauss(16)
_GL16_T, _GL16_WT = 0.5 * (_GL16_X + 1.0), 0.5 * _GL16_W


def _is_paper(elastic, permeability) -> bool:
    el_ok = elastic is None or (type(elastic) in (Mackenzie, PowerLawStiffness) and elastic.n == 1.0)
    return el_ok and (permeability is None or type(permeability) is KozenyCarman)


class Closure:
    """A pair of laws and everything the solvers need of them.

    Parameters
    ----------
    elastic : ElasticLaw, optional
        Default :class:`Mackenzie`.
    permeability : PermeabilityLaw, optional
        Default :class:`KozenyCarman`.

    Notes
    -----
    ``Closure(...)`` of the paper's pair returns a :class:`PaperClosure` (its closed forms).
    """

    analytic = False

    def __new__(cls, elastic=None, permeability=None):
        if cls is Closure and _is_paper(elastic, permeability):
            cls = PaperClosure
        return super().__new__(cls)

    def __init__(self, elastic: ElasticLaw | None = None, permeability: PermeabilityLaw | None = None):
        self.elastic = elastic if elastic is not None else Mackenzie()
        self.permeability = permeability if permeability is not None else KozenyCarman()
        self._tables = {}
        finite = self.permeability.exponent > self.elastic.exponent
        self.W_min = 0.0 if finite else -np.inf

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.elastic.name!r}, {self.permeability.name!r})"

    def describe(self) -> dict:
        return {"elastic_law": self.elastic.describe(), "permeability_law": self.permeability.describe()}

    def supports(self, method: str) -> bool:
        """Whether ``method`` (one of :data:`PAPER_ONLY`) is written for this closure."""
        return method not in PAPER_ONLY

    def refuse(self, method: str, what: str):
        """Raise the one-line refusal of a paper-only method for this closure."""
        if not self.supports(method):
            raise OptionError("elastic_law", self.elastic.name, message=(
                f"{what} is written for the paper's closure (mackenzie with kozeny-carman), not for "
                f"elastic_law='{self.elastic.name}', permeability_law='{self.permeability.name}'"))

    def G(self, Phi):
        return self.elastic.G(Phi)

    # ------------------------------------------------------------------ stress and outlet
    def sigma(self, phi, Phi):
        return self.elastic.sigma(phi, Phi)

    def outlet_porosity(self, load, Phi):
        """Porosity ``varphi`` where the effective stress carries ``load`` (eq. varphieqGen)."""
        return self.elastic.outlet_porosity(load, Phi)

    def outlet_gap(self, load, Phi):
        """``Phi - varphi`` computed without cancellation (matters as the load tends to 0)."""
        return self.elastic.outlet_gap(load, Phi)

    def phi_cap(self, Phi):
        """The largest porosity a steady state may reach: :data:`PHI_MAX`, or the law's stress peak below it."""
        return np.minimum(PHI_MAX, self.elastic.peak_porosity(Phi))

    # ------------------------------------------------------------------ mobility and flux coefficients
    def lam(self, phi, Phi):
        return self.permeability.k(phi) * (1.0 - phi) / (1.0 - Phi)

    def c(self, phi, Phi):
        """Coefficient of ``chi'`` in the flux: ``4 pi G lam(phi)``."""
        return 4.0 * np.pi * self.G(Phi) * self.lam(phi, Phi)

    def dc(self, phi, Phi):
        k, dk = self.permeability.k(phi), self.permeability.dk(phi)
        return 4.0 * np.pi * self.G(Phi) * (dk * (1.0 - phi) - k) / (1.0 - Phi)

    def d2c(self, phi, Phi):
        dk, d2k = self.permeability.dk(phi), self.permeability.d2k(phi)
        return 4.0 * np.pi * self.G(Phi) * (d2k * (1.0 - phi) - 2.0 * dk) / (1.0 - Phi)

    def a(self, phi, Phi):
        """Coefficient of ``-phi'`` in the flux: ``pi lam sigma'`` (= ``dW/dphi``)."""
        return np.pi * self.lam(phi, Phi) * self.elastic.dsigma(phi, Phi)

    def da(self, phi, Phi):
        k, dk = self.permeability.k(phi), self.permeability.dk(phi)
        lam = k * (1.0 - phi) / (1.0 - Phi)
        dlam = (dk * (1.0 - phi) - k) / (1.0 - Phi)
        return np.pi * (dlam * self.elastic.dsigma(phi, Phi) + lam * self.elastic.d2sigma(phi, Phi))

    def d2a(self, phi, Phi):
        k, dk, d2k = self.permeability.k(phi), self.permeability.dk(phi), self.permeability.d2k(phi)
        lam = k * (1.0 - phi) / (1.0 - Phi)
        dlam = (dk * (1.0 - phi) - k) / (1.0 - Phi)
        d2lam = (d2k * (1.0 - phi) - 2.0 * dk) / (1.0 - Phi)
        el = self.elastic
        return np.pi * (d2lam * el.dsigma(phi, Phi) + 2.0 * dlam * el.d2sigma(phi, Phi) + lam * el.d3sigma(phi, Phi))

    #: Whether ``a`` is analytic on ``[0, 1)`` (its one pole at ``phi = 1``), so that a few Gauss points integrate
    #: it across any interval the transient model's cells span: then that model takes ``W(phi_b) - W(phi_a)``
    #: from the flux's own points (:meth:`c_minus_a`); otherwise (``a`` may be singular at ``phi = 0``) from
    #: :meth:`W_difference`.
    a_analytic = False

    def ca_weights(self, Phi, wc, wa):
        """The weights :meth:`c_minus_a` takes for ``wc`` and ``wa``: prepared once for many evaluations (the
        closed form's constants folded in); here the weights themselves."""
        return wc, wa

    def c_minus_a(self, phi, Phi, wc, wa):
        """``wc c(phi) - wa a(phi)`` elementwise, the weights prepared by :meth:`ca_weights`: the integrand of an
        interval's flux, ``int (c chi' - a phi') dz``, at its Gauss points."""
        return wc * self.c(phi, Phi) - wa * self.a(phi, Phi)

    def dc_over_a(self, phi, Phi):
        """``c'(phi)/a(phi) = dc/dW`` (0 where ``a`` vanishes)."""
        a = self.a(phi, Phi)
        return np.where(a > 0, self.dc(phi, Phi) / np.where(a > 0, a, 1.0), 0.0)

    # ------------------------------------------------------------------ Kirchhoff potential
    def kappa(self, Phi):
        """The scale of ``W`` where it has one (the paper's closure); ``None`` here."""
        return None

    def table(self, Phi) -> PotentialTable:
        """The potential's table for ``Phi`` (built once, kept on this closure: the last :data:`TABLES_KEPT`)."""
        key = float(Phi)
        t = self._tables.pop(key, None)
        if t is None:
            t = PotentialTable(self, key)
            while len(self._tables) >= TABLES_KEPT:  # a fit over Phi asks for a new one at every step
                self._tables.pop(next(iter(self._tables)))
        self._tables[key] = t  # most recent last
        return t

    def _per_Phi(self, fn, x, Phi, *more):
        """``fn(table, x, *more)`` with ``x`` broadcast against ``Phi``, one table per distinct ``Phi``."""
        x = np.asarray(x, dtype=float)
        Phi = np.asarray(Phi, dtype=float)
        first = Phi.flat[0] if Phi.size else 0.5
        if Phi.size <= 1 or np.all(Phi == first):
            out = fn(self.table(first), x, *more)
            shape = np.broadcast_shapes(x.shape, Phi.shape)
            return out if out.shape == shape else np.broadcast_to(out, shape).copy()
        xb, Pb = np.broadcast_arrays(x, Phi)
        more = [None if m is None else np.broadcast_to(m, xb.shape) for m in more]
        out = np.empty(xb.shape)
        for v in np.unique(Pb):
            sel = Pb == v
            out[sel] = fn(self.table(v), xb[sel], *[None if m is None else m[sel] for m in more])
        return out

    def W(self, phi, Phi):
        """Kirchhoff potential ``W(phi) = int a``, from ``phi = 0`` (or from ``Phi`` where that diverges)."""
        return self._per_Phi(lambda t, p: t.W(p), phi, Phi)

    def W_inverse(self, y, Phi, guess=None):
        """Porosity with ``W(phi) = y`` (0 at or below :attr:`W_min`); ``guess`` a previous porosity."""
        return self._per_Phi(lambda t, v, g: t.W_inverse(v, g), y, Phi, guess)

    def plateau(self, Phi):
        """``W(Phi) - W(0)``: Hewitt's compaction plateau (``inf`` for type-1 media, which have none)."""
        return self.W(Phi, Phi) - self.W_min

    def W_difference(self, phi_a, phi_b, dphi, Phi):
        """``W(phi_b) - W(phi_a)`` given ``dphi = phi_b - phi_a`` as well (no cancellation for close porosities:
        a 16-point Gauss rule on ``a`` there, the table's difference otherwise)."""
        phi_a, phi_b, dphi = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (phi_a, phi_b, dphi)))
        close = np.abs(dphi) <= 0.25 * np.minimum(phi_a, phi_b)
        out = np.empty(phi_a.shape)
        if close.any():
            pa, d = phi_a[close], dphi[close]
            s = pa[..., None] + d[..., None] * _GL16_T
            out[close] = d * np.sum(_GL16_WT * self.a(s, Phi), axis=-1)
        if (~close).any():
            out[~close] = self.W(phi_b[~close], Phi) - self.W(phi_a[~close], Phi)
        return out

    def delta_W(self, load, Phi):
        """``W(Phi) - W(varphi)`` for an outlet load, without cancellation as the load tends to 0.

        This is the rigid-wall flow rate magnitude (Hewitt's plateau as the load grows).
        """
        load = np.asarray(load, dtype=float)
        Phi = np.asarray(Phi, dtype=float)
        d = self.outlet_gap(load, Phi)  # Phi - varphi, without cancellation
        varphi = Phi - d
        Phi_b = np.broadcast_to(Phi, d.shape)[..., None]
        s = Phi_b - d[..., None] * _GL_T
        val = d * np.sum(_GL_WT * self.a(s, Phi_b), axis=-1)
        far = varphi < 0.5 * Phi  # no cancellation: the table, which handles phi -> 0
        if np.any(far):
            val = np.where(far, self.W(Phi, Phi) - self.W(varphi, Phi), val)
        return val

    def c_of_W(self, Phi, cap):
        """``w -> c(phi(w))`` for ``w`` clipped to ``[W_min, cap]`` (rows of ``Phi``, warm-started)."""
        guess = [None]

        def c_of(w):
            phi = self.W_inverse(np.clip(w, self.W_min, cap), Phi, guess[0])
            guess[0] = phi
            return self.c(phi, Phi)

        return c_of


#: ``2/(2k + 3)``: the odd series ``2 (atanh u - u) = u^3 sum_k 2 u^(2k)/(2k + 3)`` (Delta W of the paper's closure),
#: and 1 and 2, as 0-d arrays: a ufunc takes those faster than Python floats (the same bits).
_ATANH_2C, _ONE, _TWO = tuple(np.array(c) for c in 2.0 * _ATANH_C), np.array(1.0), np.array(2.0)

class PaperClosure(Closure):
    """The paper's closure: Mackenzie moduli ``M = 4/(9 phi)``, ``G = 1/3`` with Kozeny-Carman
    ``k = phi^3/(1-phi)^2``. Everything has a closed form: ``W = kappa (-phi - ln(1-phi))``,
    ``kappa = 4 pi Phi / (9 (1-Phi)^2)``, ``a = kappa phi/(1 - phi)``, ``c = 4 pi phi^3/(3 (1-phi)(1-Phi))``."""

    analytic = True

    def supports(self, method: str) -> bool:
        return True

    def c(self, phi, Phi):
        # phi**3 would call pow; the constant apart, on temporaries (the transient's flux function runs this on
        # six points of every interval per call)
        r = phi * phi
        r *= phi
        r /= np.subtract(_ONE, phi)
        return r * (4.0 * np.pi / (3.0 * (1.0 - Phi)))

    def dc(self, phi, Phi):
        return 4.0 * np.pi * phi**2 * (3.0 - 2.0 * phi) / (3.0 * (1.0 - phi) ** 2 * (1.0 - Phi))

    #: ``a = kappa phi/(1 - phi)``: analytic on ``[0, 1)``.
    a_analytic = True

    def ca_weights(self, Phi, wc, wa):
        """``(4 pi/(3 (1 - Phi))) wc`` and ``kappa wa``: the constants of ``c`` and ``a``."""
        return wc * (4.0 * np.pi / (3.0 * (1.0 - Phi))), wa * self.kappa(Phi)

    def c_minus_a(self, phi, Phi, wc, wa):
        # c = C phi^3/(1 - phi), a = kappa phi/(1 - phi): phi/(1 - phi) (C wc phi^2 - kappa wa), six array operations
        # (the transient's flux function runs this on six points of every interval per call)
        t = phi * phi
        t *= wc
        t -= wa
        r = np.subtract(_ONE, phi)
        np.divide(phi, r, out=r)
        t *= r
        return t

    def d2c(self, phi, Phi):
        return 8.0 * np.pi * phi * (3.0 - 3.0 * phi + phi**2) / (3.0 * (1.0 - phi) ** 3 * (1.0 - Phi))

    def a(self, phi, Phi):
        return 4.0 * np.pi * Phi * phi / (9.0 * (1.0 - Phi) ** 2 * (1.0 - phi))

    def da(self, phi, Phi):
        return 4.0 * np.pi * Phi / (9.0 * (1.0 - Phi) ** 2 * (1.0 - phi) ** 2)

    def d2a(self, phi, Phi):
        return 8.0 * np.pi * Phi / (9.0 * (1.0 - Phi) ** 2 * (1.0 - phi) ** 3)

    def dc_over_a(self, phi, Phi):
        # c'/a = 3 phi (3 - 2 phi)(1 - Phi) / ((1 - phi) Phi)
        return 3.0 * phi * (3.0 - 2.0 * phi) * (1.0 - Phi) / ((1.0 - phi) * Phi)

    def phi_cap(self, Phi):
        return PHI_MAX

    def kappa(self, Phi):
        """``4 pi Phi / (9 (1 - Phi)^2)``: the scale of W."""
        return 4.0 * np.pi * Phi / (9.0 * (1.0 - Phi) ** 2)

    def W(self, phi, Phi):
        return self.kappa(Phi) * _w_small(np.asarray(phi, dtype=float))

    def W_inverse(self, y, Phi, guess=None):
        """Safeguarded Halley iterations on ``w(phi) = y / kappa`` (:func:`_w_inverse_analytic`)."""
        return _w_inverse_analytic(np.asarray(y, dtype=float) / self.kappa(np.asarray(Phi, dtype=float)), guess)

    def plateau(self, Phi):
        Phi = np.asarray(Phi, dtype=float)
        return self.W(Phi, Phi)

    def W_difference(self, phi_a, phi_b, dphi, Phi):
        # W(b) - W(a) = kappa [ln((1 - a)/(1 - b)) - (b - a)] = kappa [2 atanh u - dphi], u = dphi/(2 - a - b),
        # = kappa [u (a + b) + 2 (atanh u - u)]: both terms have the sign of u, no cancellation. 2 (atanh u - u)
        # by its odd series below |u| = 0.1, with as many terms as the largest u needs (the transient's flux
        # function runs this per call, its neighbouring porosities close: a few terms), directly above (losing
        # at most 3/u^2 <= 300 ulp of a term that is then at least a sixth of the sum)
        ab = np.add(phi_a, phi_b)
        u = dphi / np.subtract(_TWO, ab)
        v = u * u
        v_max = float(np.maximum.reduce(v, axis=None))
        small = v_max < 0.01
        # the first term left out, v^n/(2n + 3), below 1e-17 of the first, 1/3
        n = max(1, min(9, math.ceil(-17.0 / math.log10(v_max)))) if 0.0 < v_max and small else (1 if small else 9)
        acc = v * _ATANH_2C[n - 1]  # 2 (atanh u - u)/u
        for k in _ATANH_2C[n - 2::-1] if n > 1 else ():
            acc += k
            acc *= v
        if not small:
            with np.errstate(divide="ignore", invalid="ignore"):
                acc = np.where(v >= 0.01, 2.0 * (np.arctanh(u) - u) / u, acc)
        acc += ab
        acc *= u
        return self.kappa(Phi) * acc

    def delta_W(self, load, Phi):
        load = np.asarray(load, dtype=float)
        Phi = np.asarray(Phi, dtype=float)
        d = self.outlet_gap(load, Phi)  # Phi - varphi >= 0
        x = d / (1.0 - Phi)
        # W(Phi) - W(varphi) = kappa [ -(Phi - varphi) + ln((1 - varphi)/(1 - Phi)) ]
        return self.kappa(Phi) * (d * Phi / (1.0 - Phi) + _h_log1p(x))

    def c_of_W(self, Phi, cap):
        """``c`` from a spline of the universal ``phi^3/(1-phi)`` against ``sqrt(W/kappa)``."""
        table = c_of_W_table(PHI_MAX)
        kappa = self.kappa(Phi)
        pref = 4.0 * np.pi / (3.0 * (1.0 - Phi))

        def c_of(w):
            s = np.sqrt(np.minimum(np.maximum(w, 0.0), cap) / kappa)
            return pref * s**3 * table(s)

        return c_of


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
