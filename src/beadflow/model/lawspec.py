"""The spelling of the constitutive laws, read in one place (no numpy: the options table and the CLI's help use it).

Elastic: ``mackenzie`` or ``power:n=<n>``; permeability: ``kozeny-carman`` or ``power:m=<m>`` (any finite
positive exponent). :func:`read` turns a spelling into ``(name, exponent)`` and :func:`canonical` into the
form results record (``power:n=1.50`` -> ``power:n=1.5``); :mod:`beadflow.model.laws` builds the law objects.
"""
from __future__ import annotations

import math
import re

from beadflow.errors import OptionError

#: The spellings of the laws, as error messages list them.
ELASTIC_SPELLINGS = ("mackenzie", "power:n=<n> (M = (4/9) phi^-n, G = 1/3, n > 0)")
PERMEABILITY_SPELLINGS = ("kozeny-carman", "power:m=<m> (k = phi^m, m > 0)")
#: option -> (the named law, the power law's symbol, the spellings)
KINDS = {"elastic_law": ("mackenzie", "n", ELASTIC_SPELLINGS),
         "permeability_law": ("kozeny-carman", "m", PERMEABILITY_SPELLINGS)}
_SPEC = re.compile(r"^power:\s*([a-z]+)\s*=\s*(\S+)$")


def number(x: float) -> str:
    """The shortest spelling of ``x`` that reads back to it (``2``, ``1.5``, ``0.1``)."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


def read(spec, option: str) -> tuple[str, float | None]:
    """``(name, exponent)`` of a spelling for ``option`` (``elastic_law`` or ``permeability_law``):
    ``("mackenzie", None)``, ``("power", 1.5)``; an :class:`~beadflow.errors.OptionError` listing the
    spellings for anything else.

    >>> read("power:n=1.5", "elastic_law")
    ('power', 1.5)
    """
    named, symbol, spellings = KINDS[option]
    if isinstance(spec, str):
        text = spec.strip().lower()
        if text == named:
            return named, None
        match = _SPEC.match(text)
        if match and match.group(1) == symbol:
            try:
                value = float(match.group(2))
            except ValueError:
                value = math.nan
            if math.isfinite(value) and value > 0:
                return "power", value
    raise OptionError(option, spec, spellings)


def canonical(spec, option: str) -> str:
    """The recorded form of a spelling (``power:n=1.50`` -> ``power:n=1.5``)."""
    name, value = read(spec, option)
    return name if value is None else f"power:{KINDS[option][1]}={number(value)}"
