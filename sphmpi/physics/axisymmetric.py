"""The axisymmetric (r, z) scene: a spherical cavity on the axis (scene.geometry).

The particles live in the half plane r = x >= 0, z = y, and each stands for the ring
its cell sweeps about the axis. For an axisymmetric flow without swirl the equations
of the liquid are

    D rho / Dt = -rho (dv_r/dr + dv_z/dz) - rho v_r / r
    D v / Dt   = -grad P / rho,   grad = (d/dr, d/dz)

The momentum equation is the planar one: with no swirl there is no centrifugal term.
The continuity equation has one more term, -rho v_r / r, the stretch of a ring's
circumference as it moves out. The in-plane operators are therefore the planar SPH
sums (numerics.rates.compute_rates), with each particle's mass per radian

    mu = m / (2 pi r)    [kg/m],   m = 2 pi r rho A the ring mass [kg] (conserved),

so that mu_j / rho_j is the particle's area A_j in the (r, z) plane and the pair sums
are the planar integrals over the half plane; the ring mass is what is conserved, so
mu follows the particle's current radius. Near the axis the kernel's support is
completed by the mirror images across r = 0, the half domain's mirror plane
(parallel.slabs): P, rho and v_z even, v_r odd, the parities of an axisymmetric field;
this is the reflective treatment of the axis (Garcia-Senz, Relano, Cabezon & Bravo
2009, MNRAS 392, 346). v_r is odd in r, so v_r / r stays finite at the axis; particles
start at r >= dL / 2.

The planar pair forces are equal and opposite for the masses per radian, not for the
ring masses, so the axial momentum of the rings is conserved only up to the SPH
truncation error, O(h / r) near the axis; the mass is conserved exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def ring_masses(mass_per_radian: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Ring masses m = 2 pi r mu [kg] of particles at radius ``r`` [m] with masses per
    radian ``mass_per_radian`` mu [kg/m] (rho A: the planar mass of the lattice cell)."""
    return 2.0 * math.pi * np.abs(r) * mass_per_radian


@njit(cache=True)
def masses_per_radian(ring_mass: np.ndarray, x: np.ndarray, n: int, out: np.ndarray) -> None:
    """out[i] = m_i / (2 pi |x_i|) [kg/m] for i < n: the masses of the planar pair sums.

    ``ring_mass`` m [kg], ``x`` the distance from the axis [m] (negative for the mirror
    images across the axis: their |x| is their source's)."""
    inv_2pi = 1.0 / (2.0 * math.pi)
    for i in range(n):
        out[i] = ring_mass[i] * inv_2pi / abs(x[i])


@njit(cache=True)
def add_hoop_divergence(drho: np.ndarray, rho: np.ndarray, vx: np.ndarray, x: np.ndarray,
                        n: int) -> None:
    """drho[i] -= rho_i v_r,i / r_i [kg m^-3 s^-1] for the owned particles i < n: the
    continuity equation's axisymmetric term, added to the planar rate
    -rho (dv_r/dr + dv_z/dz) of the pair sums (``rho`` [kg/m^3], ``vx`` = v_r [m/s],
    ``x`` = r [m], all at the state the pair sums saw)."""
    for i in range(n):
        drho[i] -= rho[i] * vx[i] / x[i]
