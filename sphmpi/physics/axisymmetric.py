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

from sphmpi.physics.kernels import kernel_dwdr_over_r_pre, kernel_gradient_constants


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


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def add_hoop_divergence(drho: np.ndarray, x: np.ndarray, y: np.ndarray, vx: np.ndarray,
                        rho: np.ndarray, mass_per_radian: np.ndarray, pair_start: np.ndarray,
                        pair_j: np.ndarray, n_total: int, n_local: int, kernel_code: int,
                        h: float, support: float, grad_scale: float,
                        hoop: np.ndarray) -> None:
    """drho[i] -= rho_i <v_r / r>_i [kg m^-3 s^-1] for the owned particles i < n_local:
    the continuity equation's axisymmetric term, added to the planar rate
    -rho (dv_r/dr + dv_z/dz) of the pair sums.

    The 3D divergence is (1/r) d(r v_r)/dr + dv_z/dz; with the SPH gradient of r v_r,

        (1/r_i) sum_j V_j (r_j v_r,j - r_i v_r,i) dW_ij/dr_i
            = sum_j V_j (v_r,j - v_r,i) dW_ij/dr_i + <v_r / r>_i,
        <v_r / r>_i = (1/r_i) sum_j V_j (r_j - r_i) v_r,j dW_ij/dr_i,

    V_j = mu_j / rho_j the particle's area [m^2]. The first sum is the planar rate's;
    the second is a kernel average of v_r,j with the weights V_j (r_j - r_i) dW_ij/dr_i
    >= 0, whose sum is 1 on the lattice with the lattice gradient correction
    (``grad_scale``): it equals v_r / r for v_r linear in r, and near the axis, where
    r v_r is even across it, the mirror images complete it. Averaged over the support
    as the planar rate is, it does not answer to the particle-scale noise of v_r that
    the particle's own v_r / r would amplify by 1 / r next to the axis.
    ``hoop`` is a scratch (>= n_total,) [1/s]; the half list is that of the pair
    passes (numerics.neighbours), over the same state (x, y, vx = vxe, rho = rhoe).
    """
    for i in range(n_total):
        hoop[i] = 0.0
    s2 = support * support
    inv_h, cf = kernel_gradient_constants(kernel_code, h)
    cf *= grad_scale
    for i in range(n_total):
        xi = x[i]
        yi = y[i]
        wi = mass_per_radian[i] / rho[i] * vx[i]
        acc = 0.0
        for k in range(np.uint64(pair_start[i]), np.uint64(pair_start[i + 1])):
            j = pair_j[k]
            dx = xi - x[j]
            dy = yi - y[j]
            r2 = dx * dx + dy * dy
            if r2 >= s2:
                continue
            # (r_j - r_i) dW_ij/dr_i = -dx^2 (dW/dr)/r, the same for (i, j) and (j, i)
            w = -dx * dx * kernel_dwdr_over_r_pre(kernel_code, math.sqrt(r2), inv_h, cf)
            acc += w * mass_per_radian[j] / rho[j] * vx[j]
            hoop[j] += w * wi
        hoop[i] += acc
    for i in range(n_local):
        drho[i] -= rho[i] * hoop[i] / x[i]
