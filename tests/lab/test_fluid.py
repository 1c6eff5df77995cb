import numpy as np
import pytest

from beadflow.errors import InputError
from beadflow.lab.fluid import water_density, water_properties, water_viscosity

# IAPWS R12-08 (2008), Table 4: check values of mu0 mu1 (no critical enhancement), in micro Pa s.
IAPWS_CHECK = [
    (298.15, 998.0, 889.735100), (298.15, 1200.0, 1437.649467), (373.15, 1000.0, 307.883622),
    (433.15, 1.0, 14.538324), (433.15, 1000.0, 217.685358), (873.15, 1.0, 32.619287),
    (873.15, 100.0, 35.802262), (873.15, 600.0, 77.430195), (1173.15, 1.0, 44.217245),
    (1173.15, 100.0, 47.640433), (1173.15, 400.0, 64.154608),
]
# Tanaka et al. (2001), Table 5 (kg/m^3, air-free SMOW, 101 325 Pa).
TANAKA_TABLE = [(0.0, 999.8428), (4.0, 999.9750), (10.0, 999.7026), (20.0, 998.2067), (25.0, 997.0470),
                (30.0, 995.6488), (40.0, 992.2152)]
# Viscosity of liquid water at 0.1 MPa (IAPWS 2008 release, Table 5 / Huber et al. 2009), micro Pa s.
VISCOSITY_0_1MPA = [(10.0, 1305.9), (20.0, 1001.6), (25.0, 890.0), (40.0, 652.7)]


@pytest.mark.parametrize("T, rho, expected", IAPWS_CHECK)
def test_viscosity_matches_the_iapws_check_values(T, rho, expected):
    assert water_viscosity(T, rho) * 1e6 == pytest.approx(expected, abs=5e-7)  # the table has 6 decimals


@pytest.mark.parametrize("t_c, expected", TANAKA_TABLE)
def test_density_matches_the_tanaka_table(t_c, expected):
    assert water_density(t_c + 273.15) == pytest.approx(expected, abs=2e-4)


@pytest.mark.parametrize("t_c, expected", VISCOSITY_0_1MPA)
def test_viscosity_of_liquid_water_at_atmospheric_pressure(t_c, expected):
    assert water_viscosity(t_c + 273.15) * 1e6 == pytest.approx(expected, abs=0.15)


def test_density_maximum_is_near_4_degC():
    t = np.linspace(0, 10, 1001)
    assert t[np.argmax(water_density(t + 273.15))] == pytest.approx(3.98, abs=0.02)


def test_arrays_broadcast_and_scalars_stay_scalars():
    assert isinstance(water_density(293.15), float)
    assert water_viscosity(np.array([283.15, 293.15])).shape == (2,)


def test_outside_the_correlation_range_is_an_input_error():
    with pytest.raises(InputError, match="fluid.temperature"):
        water_properties(273.15 + 60.0, path="run.toml")
