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

Two things of the (r, z) plane have no planar counterpart, and both grow where a
spherical collapse ends:

- A liquid ring's area A = mu / rho in the plane grows as the ring moves towards the
  centre (its volume 2 pi r A is conserved, and r shrinks with the distance s from the
  centre: A ~ 1/s), so the particles thin out in the plane and a fixed h loses its
  neighbours: late in the collapse gaps wider than the support open along the axis
  (benchmarks/axisymmetric_dilution.py measures them). A particle whose area exceeds
  ``DILUTED_AREA`` dL^2 therefore takes the second resolution level (twice h in its
  own pairs, 1.5 h with a fine partner; physics.kernels.PAIR_CLASS_SCALE), decided at
  the list check of every step (:func:`count_diluted`; the list is rebuilt then, and
  :func:`promote_diluted` promotes it): a smoothing length that grows with the
  particle's area, in the two steps the pair loops already have.
- A particle that drifts to r -> 0 (the jet on the axis pulls the liquid in) would
  carry mu ~ 1/r and the hoop term ~ 1/r: the planar weight of the particles nearer
  than ``AXIS_MIN_RADIUS`` dL to the axis is that of one at that distance
  (:func:`masses_per_radian`), and within ``AXIS_BLEND`` h of the axis the hoop term's
  v_r / r gives way to dv_r/dr, its limit on the axis, where v_r is odd
  (:func:`apply_hoop_divergence`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sphmpi.scene.particles import LIQUID

#: area A = mu / rho [dL^2] above which a liquid particle takes the coarse level's h: low
#: enough that the rings on a collapsing cavity's surface keep their neighbours, chosen
#: by the free collapse's R(t) (docs/design-notes.md, 'Axisymmetric scene')
DILUTED_AREA = 1.5
#: distance from the axis [dL] below which a particle's planar weight stops growing: the
#: lattice starts at dL/2, so only particles that drift to the axis are bounded
AXIS_MIN_RADIUS = 0.4
#: width [h] of the band next to the axis where v_r / r blends into dv_r/dr
AXIS_BLEND = 1.0


def ring_masses(mass_per_radian: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Ring masses m = 2 pi r mu [kg] of particles at radius ``r`` [m] with masses per
    radian ``mass_per_radian`` mu [kg/m] (rho A: the planar mass of the lattice cell)."""
    return 2.0 * math.pi * np.abs(r) * mass_per_radian


@njit(cache=True, inline="always")
def _mass_per_radian(ring_mass: float, x: float, r_min: float) -> float:
    """m / (2 pi max(|x|, r_min)) [kg/m] (see :func:`masses_per_radian`)."""
    return ring_mass * (1.0 / (2.0 * math.pi)) / max(abs(x), r_min)


@njit(cache=True)
def masses_per_radian(ring_mass: np.ndarray, x: np.ndarray, n: int, out: np.ndarray,
                      r_min: float = 0.0) -> None:
    """out[i] = m_i / (2 pi max(|x_i|, r_min)) [kg/m] for i < n: the masses of the planar
    pair sums.

    ``ring_mass`` m [kg], ``x`` the distance from the axis [m] (negative for the mirror
    images across the axis: their |x| is their source's); ``r_min`` [m] bounds the
    planar weight of a particle that drifts to the axis (AXIS_MIN_RADIUS dL in a run)."""
    for i in range(n):
        out[i] = _mass_per_radian(ring_mass[i], x[i], r_min)


@njit(cache=True, inline="always")
def _diluted(ring_mass: float, x: float, rho: float, kind: int, level: int,
             area_limit: float, r_min: float) -> bool:
    """A liquid particle at level 0 whose area mu / rho [m^2] exceeds ``area_limit``."""
    return (kind == LIQUID and level == 0
            and _mass_per_radian(ring_mass, x, r_min) > area_limit * rho)


@njit(cache=True)
def count_diluted(ring_mass: np.ndarray, x: np.ndarray, rho: np.ndarray, kind: np.ndarray,
                  level: np.ndarray, n: int, area_limit: float, r_min: float) -> int:
    """How many of the particles i < n :func:`promote_diluted` would promote."""
    count = 0
    for i in range(n):
        if _diluted(ring_mass[i], x[i], rho[i], kind[i], level[i], area_limit, r_min):
            count += 1
    return count


@njit(cache=True)
def promote_diluted(ring_mass: np.ndarray, x: np.ndarray, rho: np.ndarray, kind: np.ndarray,
                    level: np.ndarray, n: int, area_limit: float, r_min: float) -> int:
    """level[i] = 1 for the liquid particles i < n whose area mu_i / rho_i [m^2] (ring mass
    m [kg], distance from the axis x [m], mu as :func:`masses_per_radian` with ``r_min``
    [m]) exceeds ``area_limit`` [m^2] (a particle keeps level 1 once it has it); returns
    how many were promoted. Called at a list build, before the halo, so that ghosts and
    images carry the level."""
    promoted = 0
    for i in range(n):
        if _diluted(ring_mass[i], x[i], rho[i], kind[i], level[i], area_limit, r_min):
            level[i] = 1
            promoted += 1
    return promoted


@njit(cache=True, inline="always")
def add_hoop_pair(hoop: np.ndarray, dvr: np.ndarray, j: int, dx: float, f: float,
                  vx_i: float, vx_j: float, wi: float, vol_i: float,
                  vol_j: float) -> tuple[float, float]:
    """One listed pair (i, j) of the hoop sums of :func:`apply_hoop_divergence`: adds
    j's terms to ``hoop[j]`` [m/s] and ``dvr[j]`` [1/s] and returns i's.

    ``dx`` = r_i - r_j [m]; ``f`` = (dW/dr)/r of the pair [m^-4] (0 beyond the support);
    ``vx_i``, ``vx_j`` the radial velocities [m/s]; ``wi`` = V_i v_r,i [m^3/s]; ``vol_i``,
    ``vol_j`` = V [m^2], the particles' areas mu / rho in the (r, z) plane. Returns the
    pair's terms of r_i <v_r / r>_i [m/s] and of (dv_r/dr)_i [1/s]. The weight
    (r_j - r_i) dW_ij/dr_i = -dx^2 (dW/dr)/r is the same for (i, j) and (j, i), and
    g = (v_r,j - v_r,i) dW_ij/dr_i enters both particles' dv_r/dr.
    """
    w = -dx * dx * f
    g = (vx_j - vx_i) * f * dx
    hoop[j] += w * wi
    dvr[j] += vol_i * g
    return w * vol_j * vx_j, vol_j * g


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def apply_hoop_divergence(drho: np.ndarray, x: np.ndarray, rho: np.ndarray,
                          hoop: np.ndarray, dvr: np.ndarray, n_local: int,
                          r_blend: float) -> None:
    """drho[i] -= rho_i <v_r / r>_i [kg m^-3 s^-1] for the owned particles i < n_local:
    the continuity equation's axisymmetric term, added to the planar rate
    -rho (dv_r/dr + dv_z/dz) of the pair sums.

    The 3D divergence is (1/r) d(r v_r)/dr + dv_z/dz; with the SPH gradient of r v_r,

        (1/r_i) sum_j V_j (r_j v_r,j - r_i v_r,i) dW_ij/dr_i
            = sum_j V_j (v_r,j - v_r,i) dW_ij/dr_i + <v_r / r>_i,
        <v_r / r>_i = (1/r_i) sum_j V_j (r_j - r_i) v_r,j dW_ij/dr_i,

    V_j = mu_j / rho_j the particle's area [m^2]. The first sum is the planar rate's;
    the second is a kernel average of v_r,j with the weights V_j (r_j - r_i) dW_ij/dr_i
    >= 0, whose sum is 1 on the lattice with the lattice gradient correction: it equals
    v_r / r for v_r linear in r, and near the axis, where r v_r is even across it, the
    mirror images complete it. Averaged over the support as the planar rate is, it does
    not answer to the particle-scale noise of v_r that the particle's own v_r / r would
    amplify by 1 / r next to the axis.

    Within ``r_blend`` [m] of the axis the average's 1 / r_i gives way to the limit of
    v_r / r on the axis, dv_r/dr (v_r is odd in r), with the weight w = r_i / r_blend:

        <v_r / r>_i = w <v_r / r>_i + (1 - w) (dv_r/dr)_i,
        (dv_r/dr)_i = sum_j V_j (v_r,j - v_r,i) dW_ij/dr_i,

    bounded as r_i -> 0 and, for v_r linear in r, equal to v_r / r at every r_i.

    ``hoop`` [m/s] holds r_i <v_r / r>_i and ``dvr`` [1/s] (dv_r/dr)_i, summed over the
    half list by the continuity pair pass (numerics.rates.compute_rates with ``hoop``
    and ``dvr``, :func:`add_hoop_pair` per pair) at the pass's state (x, vx = vxe,
    rho = rhoe [kg/m^3]).
    """
    for i in range(n_local):
        r_i = abs(x[i])
        if r_i < r_blend:
            drho[i] -= rho[i] * (hoop[i] / r_blend + (1.0 - r_i / r_blend) * dvr[i])
        else:
            drho[i] -= rho[i] * hoop[i] / x[i]
