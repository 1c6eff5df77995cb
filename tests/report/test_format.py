"""Numbers and units of the report: rounding to the uncertainty (hand-computed), unit factors against pint."""
import math
import random

import pint
import pytest

from beadflow.errors import InputError
from beadflow.report.format import DisplayUnits, UnitOf, interval, number, percent, round_to_uncertainty, value_pm


@pytest.mark.parametrize(("value", "err", "expected"), [
    # the case: Phi 0.14998267907 +- 2.434e-05; leading digits 243 (<= 354) keep two: 0.000024
    (0.14998267907310509, 2.4340856296432633e-05, "0.149983 ± 0.000024"),
    # E_s 25015.197 +- 16.11 Pa: 161 -> two digits, 16; the value to the unit
    (25015.19674396471, 16.112535251979136, "25015 ± 16"),
    # 920 (355..949) keeps one digit: 0.009, value to the thousandth
    (10.3934, 0.0092, "10.393 ± 0.009"),
    # 970 (>= 950) rounds up to the next decade with two digits: 0.010
    (10.3934, 0.0097, "10.393 ± 0.010"),
    # 356 -> one digit (0.04), 354 -> two (0.035)
    (0.15, 0.0356, "0.15 ± 0.04"),
    (0.15, 0.0354, "0.150 ± 0.035"),
    # 500 -> one digit
    (3.14159, 0.5, "3.1 ± 0.5"),
    # a flow in m^3/s: a common power of ten, 1.5377e-10 -> 154 -> two digits at 1e-11
    (1.732277684392055e-07, 1.5376947887266802e-10, "(1.7323 ± 0.0015)e-07"),
    # large: 123456.7 +- 89: 890 -> one digit, 9e1, the value to the ten; from 1e6 against a power of ten
    (123456.7, 89.0, "123460 ± 90"),
    (1234567.8, 89.0, "(1.23457 ± 0.00009)e+06"),
    # an uncertainty larger than the value
    (0.012, 0.25, "0.01 ± 0.25"),
    (-2.5, 0.31, "-2.50 ± 0.31"),
])
def test_value_is_rounded_to_its_uncertainty(value, err, expected):
    assert value_pm(value, err) == expected


def test_rounding_keeps_one_or_two_digits_and_stays_within_half_a_last_digit():
    rng = random.Random(7)
    for _ in range(2000):
        value = rng.uniform(-1, 1) * 10 ** rng.uniform(-8, 7)
        err = abs(value) * 10 ** rng.uniform(-7, 0.5) + 1e-300
        v, e, k = round_to_uncertainty(value, err)
        digits = e.replace(".", "").lstrip("0") if "." in e else e.rstrip("0")  # 2500: two digits, to the hundred
        assert 1 <= len(digits) <= 2, (value, err, e)
        decimals = len(v.split(".")[1]) if "." in v else 0
        assert decimals == (len(e.split(".")[1]) if "." in e else 0)
        place = -decimals if "." in e else len(e) - len(e.rstrip("0"))  # of the last kept digit
        half_ulp = 0.5 * 10 ** (k + place)
        assert abs(float(v) * 10 ** k - value) <= half_ulp * (1 + 1e-9)
        # the printed uncertainty is the true one rounded (up to the next decade at most)
        assert 0.5 * err <= float(e) * 10 ** k <= 1.2 * err


def test_percent_and_plain_numbers():
    assert percent(0.0005583701699481052) == "0.056 %"  # the "rms rel. residual 0.00055837"
    assert percent(0.1396850480772338) == "14 %"
    assert percent(1e-3) == "0.10 %"
    assert percent(None) == "n/a"
    assert number(-0.9824683419410983, 3) == "-0.982"
    assert number(12.30860868324452) == "12.31"
    assert number(float("nan")) == "n/a"
    assert number(3.0e-9, 2) == "3.0e-09"
    assert interval(0.14993400766450138, 0.15003138876020852, 2.434e-05) == "[0.149934, 0.150031]"


def test_display_units_convert_like_pint():
    ureg = pint.UnitRegistry()
    for flow, pressure, modulus in (("mL/min", "mbar", "kPa"), ("uL/h", "psi", "MPa"), ("m^3/s", "Pa", "Pa"),
                                    ("L/h", "kPa", "GPa")):
        u = DisplayUnits.from_settings({"flow_unit": flow, "pressure_unit": pressure, "modulus_unit": modulus})
        for q in (1.732e-7, 3e-10):
            assert u.flow(q) == pytest.approx(ureg.Quantity(q, "m^3/s").to(flow).magnitude, rel=1e-12)
        for p in (3463.58, 1.5e5):
            assert u.pressure(p) == pytest.approx(ureg.Quantity(p, "Pa").to(pressure).magnitude, rel=1e-12)
            assert u.modulus(p) == pytest.approx(ureg.Quantity(p, "Pa").to(modulus).magnitude, rel=1e-12)
    assert DisplayUnits.from_settings({}).to_dict() == {"flow": "mL/min", "pressure": "mbar", "modulus": "kPa"}


@pytest.mark.parametrize(("key", "value", "words"), [("flow_unit", "mbar", "not a flow"),
                                                     ("pressure_unit", "mL/min", "not a pressure"),
                                                     ("flow_unit", "bogons/min", "unknown unit")])
def test_a_wrong_unit_names_the_key(key, value, words):
    with pytest.raises(InputError) as exc:
        DisplayUnits.from_settings({key: value}, path="pipeline.toml")
    assert f"report.{key}" in str(exc.value) and words in str(exc.value)


def test_the_pipeline_schema_refuses_a_unit_of_the_wrong_kind(tmp_path):
    from beadflow.pipeline.config import load
    from tests.report.conftest import prepare_campaign

    path = prepare_campaign(tmp_path)
    load(path)  # the defaults are fine
    text = path.read_text(encoding="utf-8")
    path.write_text(text.replace("[report]\n", '[report]\nflow_unit = "uL/min"\npressure_unit = "kPa"\n'),
                    encoding="utf-8")
    assert load(path).settings["report"]["flow_unit"] == "uL/min"
    path.write_text(text.replace("[report]\n", '[report]\nflow_unit = "mbar"\n'), encoding="utf-8")
    with pytest.raises(InputError) as exc:
        load(path)
    assert "report.flow_unit" in str(exc.value) and "mL/min" in str(exc.value)
    assert "mbar" not in UnitOf("[flow]", ()) and "µL/min" in UnitOf("[flow]", ()) and "" not in UnitOf("[flow]", ())
    assert math.isclose(DisplayUnits(flow_unit="µL/min").flow(1e-9), 60.0)
