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

``"fixed_shell"`` (the paper's) never moves the ring: in a closed domain the
cavity's area must then come from decompressing the liquid, which only works
for very large R_S (about 21 R0 at 5 MPa).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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
        if kind[i] != LIQUID:
            continue
        r2 = x[i] * x[i] + y[i] * y[i]
        if r2 <= ri2 or r2 >= ro2:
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
