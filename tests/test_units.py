"""beadflow.units: quantities at the boundary, checked with pint's own dimensionality, converted to SI."""
import importlib.util
import math
import subprocess
import sys

import pytest

from beadflow.errors import InputError
from beadflow.units import SI_UNITS, parse_quantity, to_si, unit_factor_to_si, ureg

# value, dimension, SI value worked out by hand
KNOWN = [
    ("91 mm", "[length]", 0.091),
    ("50 mbar", "[pressure]", 5000.0),
    ("12.3 g", "[mass]", 0.0123),
    ("2 min", "[time]", 120.0),
    ("21 degC", "[temperature]", 294.15),
    ("1.2 g/cm^3", "[density]", 1200.0),
    ("1.0 mPa*s", "[viscosity]", 1e-3),
    ("1 mL", "[volume]", 1e-6),
    ("1 mL/min", "[flow]", 1e-6 / 60),
    ("1 g/min", "[mass_flow]", 1e-3 / 60),
    ("0.5", "[dimensionless]", 0.5),
    ("25 %", "[dimensionless]", 0.25),
    ("9.81 m/s^2", "[acceleration]", 9.81),
    ("10 Hz", "[frequency]", 10.0),
]


@pytest.mark.parametrize("value, dimension, si", KNOWN)
def test_every_dimension_converts_to_si(value, dimension, si):
    assert math.isclose(to_si(value, dimension), si, rel_tol=1e-12)


def test_beadflow_s_flow_dimensions_are_pint_dimensions():
    assert ureg.get_dimensionality("[flow]") == ureg.get_dimensionality("m^3/s")
    assert ureg.get_dimensionality("[mass_flow]") == ureg.get_dimensionality("kg/s")
    for dimension, unit in SI_UNITS.items():
        if unit:
            assert ureg.Quantity(1.0, unit).check(dimension), dimension


@pytest.mark.parametrize("value, dimension, message", [
    ("1 m", "[pressure]", "'1 m' is a length, expected a pressure such as '50 mbar'"),
    ("1 mL/min", "[pressure]", "'1 mL/min' is a flow, expected a pressure"),
    ("3 N", "[pressure]", "expected a pressure such as '50 mbar'"),
    ("5", "[length]", "'5' has no unit; expected a length such as '91 mm'"),
    ("5 furlongz", "[length]", "unknown unit 'furlongz'"),
    ("", "[length]", "empty value"),
    ("inf Pa", "[pressure]", "is not a finite number"),
])
def test_wrong_values_say_what_they_are_and_what_was_expected(value, dimension, message):
    with pytest.raises(InputError) as err:
        parse_quantity(value, dimension, key="k")
    assert message in str(err.value) and "k" in str(err.value)


def test_numbers_without_units():
    assert to_si(0.3, "[dimensionless]") == 0.3
    with pytest.raises(InputError, match="has no unit"):
        to_si(3, "[length]")
    with pytest.raises(InputError, match="expected a string with units"):
        to_si(True, "[length]")


def test_unit_factors():
    assert unit_factor_to_si("mbar", "[pressure]") == pytest.approx(100.0, rel=1e-12)
    assert unit_factor_to_si("µl/min", "[flow]") == pytest.approx(1e-9 / 60, rel=1e-12)
    with pytest.raises(InputError, match="is not a pressure"):
        unit_factor_to_si("g", "[pressure]")
    with pytest.raises(InputError, match="unknown unit"):
        unit_factor_to_si("blorp", "[pressure]")


def test_an_unknown_dimension_is_a_programming_error():
    with pytest.raises(ValueError):
        to_si("1 m", "[distance]")


def test_importing_beadflow_leaves_pints_application_registry_alone():
    """A library does not set process-wide state: pint's application registry is the caller's before and after
    (in a fresh process, where nothing has imported beadflow.units yet)."""
    import subprocess
    import sys

    probe = ("import pint; before = pint.get_application_registry().get(); import beadflow.units as u; "
             "after = pint.get_application_registry().get(); "
             "assert after is before and after is not u.ureg, 'pint application registry changed'; "
             "assert u.to_si('50 mbar', '[pressure]') == 5000.0; print('ok')")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


@pytest.mark.skipif(importlib.util.find_spec("dask") is None, reason="dask is not installed: pint cannot import it")
def test_the_registry_comes_without_dask_which_stays_importable():
    code = ("import sys; import beadflow.units as u; print('dask' in sys.modules, u.pint.compat.HAS_DASK); "
            "import dask; print(dask.__name__); print(u.to_si('50 mbar', '[pressure]'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[:3] == ["False False", "dask", "5000.0"]
