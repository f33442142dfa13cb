"""Tait equation of state for water (barotropic, so no energy equation).

    P = B [(rho/rho0)^7 - 1],   B = rho0 c0^2 / 7
    c = c0 (rho/rho0)^3         (sound speed, c^2 = dP/drho)
    rho = rho0 (1 + P/B)^(1/7)  (inverse, used for the initial density at P_inf)
"""

from __future__ import annotations

import numpy as np
from numba import njit

TAIT_GAMMA = 7.0


def tait_b(rho0: float, c0: float) -> float:
    """Tait stiffness B = rho0 c0^2 / 7 [Pa]."""
    return rho0 * c0 * c0 / TAIT_GAMMA


@njit(cache=True, inline="always")
def tait_pressure(rho: float, rho0: float, b: float) -> float:
    """Pressure [Pa] at density ``rho`` [kg/m^3]."""
    r = rho / rho0
    r2 = r * r
    return b * (r2 * r2 * r2 * r - 1.0)


@njit(cache=True, inline="always")
def tait_sound_speed(rho: float, rho0: float, c0: float) -> float:
    """Sound speed c0 (rho/rho0)^3 [m/s]."""
    r = rho / rho0
    return c0 * r * r * r


def _tait_inverse(p: float | np.ndarray, rho0: float, b: float) -> float | np.ndarray:
    """rho0 (1 + p/B)^(1/7) [kg/m^3]: the one expression of the inverse EOS, for
    numpy arrays (``tait_density``) and jitted scalars (``tait_density_b``)."""
    return rho0 * (1.0 + p / b) ** (1.0 / TAIT_GAMMA)


#: jitted scalar inverse EOS: density [kg/m^3] at pressure p [Pa], given rho0 and B [Pa]
tait_density_b = njit(cache=True, inline="always")(_tait_inverse)


def tait_density(p: float | np.ndarray, rho0: float, c0: float) -> float | np.ndarray:
    """Density [kg/m^3] at pressure ``p`` [Pa]: the inverse of the Tait EOS."""
    return _tait_inverse(np.asarray(p), rho0, tait_b(rho0, c0))
