"""The one pint unit registry of beadflow, and conversion at the boundary.

Only the lab layer and the CLI see quantities; numerical kernels take plain SI floats. The registry is
beadflow's own: importing beadflow leaves pint's application registry (the caller's) as it was.
"""
from __future__ import annotations

import math
import sys

from beadflow.errors import InputError


def _import_pint():
    """pint, imported without its dask support. pint (0.25) imports ``dask.base`` whenever dask is installed
    (beadflow's ``dask`` extra installs it), some 0.3-0.5 s a process, for quantities wrapping dask arrays,
    which beadflow never makes: its quantities are converted at the boundary. ``dask`` is hidden from that
    one import, then importable as before (``beadflow sweep --executor dask``)."""
    hide = "dask" not in sys.modules
    if hide:
        sys.modules["dask"] = None  # importlib.util.find_spec then says "not installed"
    try:
        import pint
    finally:
        if hide and sys.modules.get("dask", 0) is None:
            del sys.modules["dask"]
    return pint


pint = _import_pint()

ureg = pint.UnitRegistry(autoconvert_offset_to_baseunit=True)
#: The two dimensions beadflow names that pint's default registry does not (the others are pint's own).
ureg.define("[flow] = [length] ** 3 / [time]")
ureg.define("[mass_flow] = [mass] / [time]")
Q_ = ureg.Quantity

#: SI units used for every dimension beadflow converts to.
SI_UNITS = {
    "[length]": "m",
    "[pressure]": "Pa",
    "[mass]": "kg",
    "[time]": "s",
    "[temperature]": "K",
    "[density]": "kg/m^3",
    "[viscosity]": "Pa*s",
    "[volume]": "m^3",
    "[flow]": "m^3/s",
    "[mass_flow]": "kg/s",
    "[dimensionless]": "",
    "[acceleration]": "m/s^2",
    "[frequency]": "Hz",
}



def _check(q, dimension: str) -> bool:
    """Whether quantity ``q`` has ``dimension`` (pint's dimensionality; ``[dimensionless]`` is pint's ``[]``)."""
    return q.check("[]" if dimension == "[dimensionless]" else dimension)


def parse_quantity(value, dimension: str, *, key: str | None = None, path=None, line: int | None = None):
    """Parse ``value`` (a string such as ``"91 mm"``) into a pint quantity of ``dimension``.

    Parameters
    ----------
    value : str
        Number and unit. A bare number is refused unless ``dimension`` is ``"[dimensionless]"``.
    dimension : str
        One of the keys of :data:`SI_UNITS`.
    key, path, line :
        Where the value came from, for the error message.

    Raises
    ------
    InputError
        If the text is not a quantity, the unit is unknown, or the dimension is wrong.
    """
    if dimension not in SI_UNITS:
        raise ValueError(f"unknown dimension {dimension}")
    where = dict(key=key, path=path, line=line)
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise InputError(f"expected a string with units such as '{_example(dimension)}', got {value!r}", **where)
    if not isinstance(value, str):
        if dimension == "[dimensionless]":
            return Q_(float(value), "")
        raise InputError(
            f"{value!r} has no unit; write it as a string with units, e.g. '{_example(dimension)}'", **where
        )
    text = value.strip()
    if not text:
        raise InputError(f"empty value; expected e.g. '{_example(dimension)}'", **where)
    try:
        q = ureg.Quantity(text)
    except pint.errors.UndefinedUnitError as exc:
        names = ", ".join(map(repr, getattr(exc, "unit_names", ()) or ())) or str(exc)
        raise InputError(f"unknown unit {names} in {value!r}", **where) from None
    except Exception:
        raise InputError(f"cannot read {value!r} as a quantity; expected e.g. '{_example(dimension)}'", **where) from None
    if not isinstance(q, pint.Quantity):
        q = Q_(float(q), "")
    if dimension != "[dimensionless]" and q.dimensionless:
        raise InputError(f"{value!r} has no unit; expected a {dimension.strip('[]')} such as '{_example(dimension)}'", **where)
    if not _check(q, dimension):
        raise InputError(
            f"{value!r} is a {_describe(q)}, expected a {dimension.strip('[]')} such as '{_example(dimension)}'",
            **where,
        )
    if not math.isfinite(float(q.magnitude)):
        raise InputError(f"{value!r} is not a finite number", **where)
    return q


def to_si(value, dimension: str, **where) -> float:
    """Parse ``value`` as in :func:`parse_quantity` and return its magnitude in SI units."""
    q = parse_quantity(value, dimension, **where)
    return float(q.to(SI_UNITS[dimension]).magnitude) if SI_UNITS[dimension] else float(q.to("").magnitude)


def unit_factor_to_si(unit_text: str, dimension: str, **where) -> float:
    """Factor that turns a number in ``unit_text`` (e.g. ``"mbar"``, ``"µl/min"``) into SI."""
    try:
        u = ureg.Unit(unit_text.strip())
    except Exception:
        raise InputError(f"unknown unit {unit_text!r}", **where) from None
    q = Q_(1.0, u)
    if not _check(q, dimension):
        raise InputError(f"unit {unit_text!r} is not a {dimension.strip('[]')}", **where)
    return float(q.to(SI_UNITS[dimension]).magnitude)


def _describe(q) -> str:
    dims = str(q.dimensionality)
    for name in SI_UNITS:
        if name != "[dimensionless]" and _check(q, name):
            return name.strip("[]")
    return dims


def _example(dimension: str) -> str:
    return {
        "[length]": "91 mm",
        "[pressure]": "50 mbar",
        "[mass]": "12.3 g",
        "[time]": "10 s",
        "[temperature]": "21 degC",
        "[density]": "998 kg/m^3",
        "[viscosity]": "1.0 mPa*s",
        "[volume]": "1 mL",
        "[flow]": "1 mL/min",
        "[mass_flow]": "1 g/min",
        "[dimensionless]": "0.5",
        "[acceleration]": "9.81 m/s^2",
        "[frequency]": "10 Hz",
    }[dimension]
