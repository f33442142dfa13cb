"""Far-field boundary that holds P_inf at R_S while the liquid follows the collapse.

``scene.boundary = "pressure"`` (default). The ring R_S < r < R_S + shell keeps
the density of P_inf, so the liquid inside always feels P_inf at R_S, as the
2D Rayleigh-Plesset model assumes (paper Eq 6 with r_inf = R_S). Its particles
move with the incompressible far field of a line sink at the cavity centre,
plus its mirror image at (0, -2d) when there is a wall (so the flow is
tangential at the wall):

    u(x) = Q g(x),  g(x) = -1/(2 pi) [ (x - c)/|x - c|^2 + (x - c')/|x - c'|^2 ]

Without the image this is u_r = u_S R_S / r. In the axisymmetric scene (r, z) the
sink is a point sink on the axis, and the flow that of a sphere:

    g(x) = -1/(4 pi) [ (x - c)/|x - c|^3 + (x - c')/|x - c'|^3 ],   u_r = u_S R_S^2 / r^2,

with Q [m^3/s] a volume per unit time. The sink strength Q [m^2/s]
(area per unit time; planar) is fitted by least squares to the velocities of the
liquid in a band one kernel support wide just inside the ring's current inner
radius (the ring moves in by about R0^2/(2 R_S) during the collapse; a band
fixed at R_S would empty at high resolution and stop the ring):
Q = sum(v . g) / sum(g . g). The sums are returned separately so that the
parallel layer can add them over ranks before dividing.

``"unbounded"`` (axisymmetric scene only) continues the liquid beyond the ring to
infinity as incompressible potential flow, so that the cavity collapses as in an
unbounded liquid (Rayleigh's time, Rattray's prolongation) rather than in a sphere
of liquid held at P_inf on its surface, which shortens the incompressible collapse
by 8.5% at R_S = 5 R0. With the point sink and its image, the outer flow is
u = Q g = grad(Q phi1), phi1 = (1/(4 pi)) (1/|x - c| + 1/|x - c'|), and the unsteady
Bernoulli equation, with the liquid at rest and at P_inf far away, gives its pressure

    p(x) = P_inf - rho0 (dQ/dt phi1(x) + Q^2 |g(x)|^2 / 2).

The band of liquid just inside the ring sets dQ/dt by least squares on that
equation, dQ/dt = sum(phi1 e) / sum(phi1^2) with e = (P_inf - p)/rho0 - Q^2 |g|^2/2
(``outer_flow_fit_sums``): the outer liquid takes the acceleration that the
pressure at its boundary gives it, and Q is integrated in time (a state of the
run). The ring particles move with u = Q g and take the density of p(x)
(``set_outer_flow``), so the band meets the outer flow's pressure: the outer liquid
is an added mass of 4 pi rho0 R_S^3 behind the ring, moved by the band, not a
velocity read off it. A line sink's potential grows without bound with r, so the
planar scene has no such continuation: an unbounded cylinder of liquid does not
collapse in finite time under a finite pressure.

``"fixed_shell"`` (the paper's) never moves the ring: in a closed domain the
cavity's area must then come from decompressing the liquid, which only works
for very large R_S (about 21 R0 at 5 MPa).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sphmpi.physics.eos import tait_density_b
from sphmpi.scene.particles import FARFIELD, LIQUID


@njit(cache=True, inline="always")
def _sink_field(x: float, y: float, image_y: float, has_image: bool,
                spherical: bool = False) -> tuple[float, float]:
    """g(x) of the line sink (planar) or point sink (``spherical``) and its image."""
    r2 = x * x + y * y
    d = r2 * math.sqrt(r2) if spherical else r2
    gx = x / d
    gy = y / d
    if has_image:
        yi = y - image_y
        ri2 = x * x + yi * yi
        di = ri2 * math.sqrt(ri2) if spherical else ri2
        gx += x / di
        gy += yi / di
    s = -1.0 / (4.0 * math.pi) if spherical else -1.0 / (2.0 * math.pi)
    return s * gx, s * gy


@njit(cache=True, inline="always")
def _in_liquid_band(x: float, y: float, kind: int, ri2: float, ro2: float) -> bool:
    """True for a liquid particle at (x, y) [m] with r_inner^2 < r^2 < r_outer^2 [m^2]:
    the band of liquid whose flow sets the outer boundary's sink."""
    r2 = x * x + y * y
    return kind == LIQUID and ri2 < r2 < ro2


@njit(cache=True)
def sink_fit_sums(x, y, vx, vy, kind, n, r_inner, r_outer, image_y, has_image,
                  spherical=False):
    """sum(v.g) and sum(g.g) over liquid particles 0..n-1 with r_inner < r < r_outer
    (``spherical``: the point sink's g)."""
    num = 0.0
    den = 0.0
    ri2 = r_inner * r_inner
    ro2 = r_outer * r_outer
    for i in range(n):
        if not _in_liquid_band(x[i], y[i], kind[i], ri2, ro2):
            continue
        gx, gy = _sink_field(x[i], y[i], image_y, has_image, spherical)
        num += vx[i] * gx + vy[i] * gy
        den += gx * gx + gy * gy
    return num, den


@njit(cache=True)
def ring_inner_radius(x, y, kind, n):
    """Smallest radius [m] of the far-field ring particles 0..n-1 (inf if none)."""
    best = np.inf
    for i in range(n):
        if kind[i] == FARFIELD:
            r2 = x[i] * x[i] + y[i] * y[i]
            if r2 < best:
                best = r2
    return math.sqrt(best)


@njit(cache=True)
def set_farfield_velocity(x, y, vx, vy, kind, n, q, image_y, has_image, spherical=False):
    """v = Q g(x) for far-field ring particles 0..n-1 (``spherical``: the point sink)."""
    for i in range(n):
        if kind[i] == FARFIELD:
            gx, gy = _sink_field(x[i], y[i], image_y, has_image, spherical)
            vx[i] = q * gx
            vy[i] = q * gy


@njit(cache=True, inline="always")
def _point_sink_potential(x: float, y: float, image_y: float, has_image: bool) -> float:
    """phi1(x) [1/m] of the point sink and its image: u = Q grad(phi1)."""
    phi = 1.0 / math.sqrt(x * x + y * y)
    if has_image:
        yi = y - image_y
        phi += 1.0 / math.sqrt(x * x + yi * yi)
    return phi / (4.0 * math.pi)


@njit(cache=True)
def outer_flow_fit_sums(x, y, p, kind, n, r_inner, r_outer, image_y, has_image, q, p_inf,
                        rho0):
    """sum(phi1 e) and sum(phi1^2) over liquid particles 0..n-1 with r_inner < r <
    r_outer, e = (P_inf - p)/rho0 - q^2 |g|^2 / 2 [m^2/s^2] (q [m^3/s]: the sink's
    strength now); their ratio is dQ/dt [m^3/s^2] (module docstring)."""
    num = 0.0
    den = 0.0
    ri2 = r_inner * r_inner
    ro2 = r_outer * r_outer
    for i in range(n):
        if not _in_liquid_band(x[i], y[i], kind[i], ri2, ro2):
            continue
        gx, gy = _sink_field(x[i], y[i], image_y, has_image, True)
        phi = _point_sink_potential(x[i], y[i], image_y, has_image)
        e = (p_inf - p[i]) / rho0 - 0.5 * q * q * (gx * gx + gy * gy)
        num += phi * e
        den += phi * phi
    return num, den


@njit(cache=True)
def set_outer_flow(x, y, vx, vy, rho, kind, n, q, qdot, image_y, has_image, p_inf, rho0, b):
    """Far-field ring particles 0..n-1: v = q g(x) and the density of the outer flow's
    pressure p(x) = P_inf - rho0 (qdot phi1 + q^2 |g|^2 / 2) [Pa] (inverse Tait EOS,
    B = b [Pa]); q [m^3/s], qdot [m^3/s^2]."""
    for i in range(n):
        if kind[i] == FARFIELD:
            gx, gy = _sink_field(x[i], y[i], image_y, has_image, True)
            vx[i] = q * gx
            vy[i] = q * gy
            phi = _point_sink_potential(x[i], y[i], image_y, has_image)
            pressure = p_inf - rho0 * (qdot * phi + 0.5 * q * q * (gx * gx + gy * gy))
            rho[i] = tait_density_b(pressure, rho0, b)
