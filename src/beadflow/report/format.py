"""Numbers and units as the report prints them (report.json keeps SI floats; only the text is rounded).

- :func:`round_to_uncertainty` / :func:`value_pm`: a value rounded to its uncertainty, which keeps one
  or two significant digits (the Particle Data Group's rule, *Review of Particle Physics*, sec. 5.3);
- :func:`percent`, :func:`number`: plain numbers with sensible digits;
- :class:`DisplayUnits`: the one unit system of a report (``pipeline.toml`` ``[report]``), factors from pint;
- :class:`UnitOf`: the ``allowed`` entry of a pipeline schema key whose value must be a unit of one dimension.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from beadflow.errors import InputError


def unit_factor_to_si(unit_text: str, dimension: str, **where) -> float:
    """:func:`beadflow.units.unit_factor_to_si`, imported on first use (pint is slow to import)."""
    from beadflow.units import unit_factor_to_si as factor

    return factor(unit_text, dimension, **where)

PM = "\u00b1"  # ±
MINUS = "-"


def _sig_digits_of_uncertainty(err: float) -> tuple[int, float]:
    """(significant digits to keep, the uncertainty rounded to them): 2 if its three leading digits are
    100-354, 1 if 355-949, 2 of the next decade if 950-999 (PDG rounding rule)."""
    exp = math.floor(math.log10(err))
    lead = round(err / 10 ** (exp - 2))  # three leading digits, 100..1000
    if lead >= 1000:
        exp, lead = exp + 1, lead // 10
    if lead <= 354:
        return 2, round(err, -(exp - 1))
    if lead <= 949:
        return 1, round(err, -exp)
    return 2, round(10.0 ** (exp + 1), -exp)


def round_to_uncertainty(value: float, err: float) -> tuple[str, str, int]:
    """``value`` and ``err`` as decimal strings with the same last digit, and the power of ten used.

    The uncertainty keeps one or two significant digits (PDG rule), the value is rounded to the same
    decimal place. Numbers whose magnitude is outside [1e-3, 1e6) are written against a common power
    of ten ``k`` (the returned third element; 0 otherwise): ``value = mantissa * 10**k``.

    Examples
    --------
    >>> round_to_uncertainty(0.14998267907, 2.434e-05)
    ('0.149983', '0.000024', 0)
    >>> round_to_uncertainty(25015.19674, 16.1125)
    ('25015', '16', 0)
    """
    value, err = float(value), abs(float(err))
    if not math.isfinite(value):
        return number(value), number(err), 0
    if not math.isfinite(err) or err == 0:
        return number(value, 6), number(err), 0
    n, e_rounded = _sig_digits_of_uncertainty(err)
    last = math.floor(math.log10(e_rounded)) - (n - 1)  # decimal place of the last kept digit
    big = max(abs(value), e_rounded)
    k = 0
    if big >= 1e6 or big < 1e-3:
        k = math.floor(math.log10(big))
    scale = 10.0 ** k
    places = k - last  # decimal places of the mantissa; negative: rounded to tens, hundreds, ...
    v = round(value / scale, places)
    e = round(e_rounded / scale, places)
    return _fixed(v, max(0, places)), _fixed(e, max(0, places)), k


def _fixed(x: float, decimals: int) -> str:
    s = f"{x:.{decimals}f}"
    return "0" + s[2:] if s.startswith("-0") and float(s) == 0 else s


def value_pm(value: float, err: float, unit: str = "") -> str:
    """``"0.149983 ± 0.000024"``, ``"(1.7323 ± 0.0015)e-07 m^3/s"``: a value with its rounded uncertainty."""
    v, e, k = round_to_uncertainty(value, err)
    text = f"{v} {PM} {e}" if k == 0 else f"({v} {PM} {e})e{k:+03d}"
    return f"{text} {unit}".rstrip()


def number(x, sig: int = 4) -> str:
    """A plain number with ``sig`` significant digits (no exponent between 1e-3 and 1e6); ``n/a`` for None/NaN."""
    if x is None:
        return "n/a"
    x = float(x)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0:
        return "0"
    exp = math.floor(math.log10(abs(x)))
    if -3 <= exp < 6:
        decimals = max(0, sig - 1 - exp)
        return _fixed(round(x, decimals), decimals)
    return f"{x:.{sig - 1}e}"


def column(values, sig: int = 4) -> list:
    """A table column of plain numbers with one precision: every value with the decimals that give the
    smallest nonzero magnitude ``sig`` significant digits (at most 6; ``n/a`` for None/NaN).

    >>> column([34.64, 100.8, 2012.0])
    ['34.64', '100.80', '2012.00']
    """
    xs = [None if v is None or not math.isfinite(float(v)) else float(v) for v in values]
    mags = [abs(x) for x in xs if x is not None and x != 0]
    if not mags:
        return [number(x) for x in xs]
    exp = math.floor(math.log10(min(mags)))
    if not -3 <= exp < 6 or max(mags) >= 1e6:
        return [number(x, sig) for x in xs]
    decimals = min(6, max(0, sig - 1 - exp))
    return ["n/a" if x is None else _fixed(round(x, decimals), decimals) for x in xs]


def percent(fraction, sig: int = 2) -> str:
    """A fraction as a percentage with ``sig`` significant digits: ``0.00055837`` -> ``"0.056 %"``; a nonzero
    fraction below 1e-5 is ``"below 0.001 %"`` (no exponents in the report's text)."""
    if fraction is None or (isinstance(fraction, float) and math.isnan(fraction)):
        return "n/a"
    if 0 < abs(float(fraction)) < 1e-5:
        return "below 0.001 %"
    return f"{number(100.0 * float(fraction), sig)} %"


def interval(lo, hi, err: float) -> str:
    """``[lo, hi]`` with both ends rounded like a value of uncertainty ``err``."""
    a, _, k = round_to_uncertainty(lo, err)
    b, _, k2 = round_to_uncertainty(hi, err)
    if k == k2 == 0:
        return f"[{a}, {b}]"
    return f"[{number(lo, 6)}, {number(hi, 6)}]"


#: ``[report]`` unit settings: key -> (dimension, default, examples, what it applies to)
UNIT_SETTINGS = {"flow_unit": ("[flow]", "mL/min", ("mL/min", "uL/min", "L/h", "m^3/s"), "flow rate"),
                 "pressure_unit": ("[pressure]", "mbar", ("mbar", "kPa", "Pa", "psi"), "pressure"),
                 "modulus_unit": ("[pressure]", "kPa", ("kPa", "MPa", "Pa"), "modulus")}


def unit_schema() -> dict:
    """The ``[report]`` unit keys as entries of the pipeline schema (type, default, allowed, help)."""
    return {key: (str, default, UnitOf(dim, examples), f"unit of every {what} in the report's tables and figures")
            for key, (dim, default, examples, what) in UNIT_SETTINGS.items()}


class UnitOf:
    """The ``allowed`` entry of a schema key that must name a unit of ``dimension`` (checked with pint).

    ``value in UnitOf("[flow]")`` is true for every flow unit pint knows; iterating gives examples, for
    the error message of a refused value.
    """

    def __init__(self, dimension: str, examples: tuple):
        self.dimension, self.examples = dimension, examples

    def __contains__(self, value) -> bool:
        try:
            unit_factor_to_si(str(value), self.dimension)
        except InputError:
            return False
        return bool(str(value).strip())

    def __iter__(self):
        yield from self.examples
        yield f"or any other {self.dimension.strip('[]')} unit pint knows"


@dataclass(frozen=True)
class DisplayUnits:
    """The unit system of a report: every flow, pressure and modulus it prints or plots.

    Attributes are the unit texts as given in ``pipeline.toml`` (``flow_unit = "mL/min"``); ``flow``,
    ``pressure`` and ``modulus`` turn SI numbers (m^3/s, Pa) into the display unit.
    """

    flow_unit: str = "mL/min"
    pressure_unit: str = "mbar"
    modulus_unit: str = "kPa"

    @classmethod
    def from_settings(cls, report: dict, path=None) -> DisplayUnits:
        """From the ``[report]`` table; an unknown unit or a wrong dimension raises InputError naming the key."""
        kw = {}
        for key, (dim, default, _, _) in UNIT_SETTINGS.items():
            text = str(report.get(key, default)).strip()
            unit_factor_to_si(text, dim, key=f"report.{key}", path=path)
            kw[key] = text
        return cls(**kw)

    def _factor(self, unit: str, dim: str) -> float:
        return unit_factor_to_si(unit, dim)

    def flow(self, q_si):
        """Flow in m^3/s -> the display flow unit."""
        return q_si / self._factor(self.flow_unit, "[flow]")

    def pressure(self, p_si):
        """Pressure in Pa -> the display pressure unit."""
        return p_si / self._factor(self.pressure_unit, "[pressure]")

    def modulus(self, e_si):
        """Modulus in Pa -> the display modulus unit."""
        return e_si / self._factor(self.modulus_unit, "[pressure]")

    def to_dict(self) -> dict:
        return {"flow": self.flow_unit, "pressure": self.pressure_unit, "modulus": self.modulus_unit}
