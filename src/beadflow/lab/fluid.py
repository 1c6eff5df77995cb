"""Density and viscosity of liquid water at atmospheric pressure, from its temperature.

Density: Tanaka, Girard, Davis, Peuto & Bignell (2001), "Recommended table for the density of
water between 0 C and 40 C based on recent experimental reports", Metrologia 38, 301-309,
eq. (1) for air-free SMOW at 101 325 Pa, valid 0-40 degC (stated uncertainty below 1 ppm).

Viscosity: the IAPWS 2008 formulation, Huber, Perkins, Laesecke, Friend, Sengers, Assael,
Metaxa, Vogel, Mares & Miyagawa (2009), "New international formulation for the viscosity of
H2O", J. Phys. Chem. Ref. Data 38, 101-125, eqs. (10)-(12) with Tables 1-2, without the
critical enhancement (``mu_2 = 1``, exact to far better than 1e-6 away from the critical point).
"""
from __future__ import annotations

import numpy as np

from beadflow.errors import InputError

#: Range (degC) of the Tanaka et al. correlation.
DENSITY_RANGE_C = (0.0, 40.0)

_TANAKA = dict(a1=-3.983035, a2=301.797, a3=522528.9, a4=69.34881, a5=999.974950)

_T_STAR = 647.096  # K
_RHO_STAR = 322.0  # kg/m^3
_MU_STAR = 1e-6  # Pa s
_H0 = np.array([1.67752, 2.20462, 0.6366564, -0.241605])
#: H1[i, j] multiplies (1/Tbar - 1)^i (rhobar - 1)^j (Huber et al. 2009, Table 2).
_H1 = np.array([
    [5.20094e-1, 2.22531e-1, -2.81378e-1, 1.61913e-1, -3.25372e-2, 0.0, 0.0],
    [8.50895e-2, 9.99115e-1, -9.06851e-1, 2.57399e-1, 0.0, 0.0, 0.0],
    [-1.08374, 1.88797, -7.72479e-1, 0.0, 0.0, 0.0, 0.0],
    [-2.89555e-1, 1.26613, -4.89837e-1, 0.0, 6.98452e-2, 0.0, -4.35673e-3],
    [0.0, 0.0, -2.57040e-1, 0.0, 0.0, 8.72102e-3, 0.0],
    [0.0, 1.20573e-1, 0.0, 0.0, 0.0, 0.0, -5.93264e-4],
])


def water_density(temperature_K):
    """Density of air-free water at 101 325 Pa (Tanaka et al. 2001).

    Parameters
    ----------
    temperature_K : float or array_like
        Temperature in K, within 273.15-313.15 K (0-40 degC).

    Returns
    -------
    float or ndarray
        Density in kg/m^3.

    Raises
    ------
    ValueError
        Outside the correlation's range.
    """
    t = np.asarray(temperature_K, dtype=float) - 273.15
    if np.any((t < DENSITY_RANGE_C[0]) | (t > DENSITY_RANGE_C[1])):
        raise ValueError(f"water density correlation holds for 0-40 degC, got {np.min(t):g}-{np.max(t):g} degC")
    c = _TANAKA
    rho = c["a5"] * (1.0 - (t + c["a1"]) ** 2 * (t + c["a2"]) / (c["a3"] * (t + c["a4"])))
    return rho.item() if rho.ndim == 0 else rho


def water_viscosity(temperature_K, density=None):
    """Dynamic viscosity of water (IAPWS 2008, Huber et al. 2009, without critical enhancement).

    Parameters
    ----------
    temperature_K : float or array_like
        Temperature in K.
    density : float or array_like, optional
        Density in kg/m^3; default :func:`water_density` (liquid at atmospheric pressure).

    Returns
    -------
    float or ndarray
        Viscosity in Pa s.
    """
    T = np.asarray(temperature_K, dtype=float)
    rho = water_density(T) if density is None else np.asarray(density, dtype=float)
    Tb = T / _T_STAR
    rb = np.asarray(rho, dtype=float) / _RHO_STAR
    mu0 = 100.0 * np.sqrt(Tb) / sum(h / Tb**i for i, h in enumerate(_H0))
    x = 1.0 / Tb - 1.0
    y = rb - 1.0
    s = sum(_H1[i, j] * x**i * y**j for i in range(6) for j in range(7) if _H1[i, j])
    mu = _MU_STAR * mu0 * np.exp(rb * s)
    return mu.item() if np.ndim(mu) == 0 else mu


def water_properties(temperature_K, *, path=None, key="fluid.temperature"):
    """``(density kg/m^3, viscosity Pa s)`` of water at ``temperature_K``; InputError outside 0-40 degC."""
    try:
        rho = water_density(temperature_K)
    except ValueError as exc:
        raise InputError(f"{exc}; give fluid.density and fluid.viscosity explicitly", path=path, key=key) from None
    return rho, water_viscosity(temperature_K, rho)
