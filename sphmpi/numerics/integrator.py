"""Kick-drift-kick leapfrog for liquid particles, and the time-step choice.

One step of size dt, with rates a^n, drho^n from the previous evaluation:

    v^{n+1/2}   = v^n + dt/2 a^n,        rho^{n+1/2} = rho^n + dt/2 drho^n
    x^{n+1}     = x^n + dt v^{n+1/2}
    v*, rho*    = v^{n+1/2} + dt/2 a^n,  rho^{n+1/2} + dt/2 drho^n   (predicted)
    a^{n+1}, drho^{n+1} = rates(x^{n+1}, v*, rho*)
    v^{n+1}     = v^{n+1/2} + dt/2 a^{n+1},  rho^{n+1} = rho^{n+1/2} + dt/2 drho^{n+1}

Second order in dt, as LAMMPS's ``fix sph``. Wall particles never move; with
``dynamic_wall`` their density follows the continuity equation (the dynamic
boundary particles of Crespo et al. 2007, LAMMPS's ``fix sph/stationary``),
so the wall pushes back as the liquid approaches and lets go as it leaves;
otherwise they keep the density of P_inf (the paper's shell). Far-field ring
particles drift with their prescribed velocity and keep their density (see
``scene.boundary``).

Adaptive step (``time.dt = "cfl"``), over liquid particles:

    dt = cfl * min( h / max_i(c_i + |v_i|),  sqrt(h / max_i |a_i|) )

the acoustic (CFL) and force criteria of Monaghan (1992). The viscous
criterion of Monaghan's artificial viscosity, dt < 0.125 h^2 / nu with
nu ~ alpha h c / 8, is h / (alpha c): for alpha <= 1 it never binds before the
acoustic one, so it is not evaluated separately.
"""

from __future__ import annotations

import math

from numba import njit

from sphmpi.scene.particles import FARFIELD, LIQUID, WALL


@njit(cache=True)
def kick_drift(x, y, vx, vy, rho, ax, ay, drho, kind, vxe, vye, rhoe, n, dt, dynamic_wall):
    """First half kick, drift and prediction for particles 0..n-1."""
    hdt = 0.5 * dt
    for i in range(n):
        k = kind[i]
        if k == WALL and dynamic_wall:
            rho[i] += hdt * drho[i]
            rhoe[i] = rho[i] + hdt * drho[i]
            vxe[i] = 0.0
            vye[i] = 0.0
        elif k == LIQUID:
            vx[i] += hdt * ax[i]
            vy[i] += hdt * ay[i]
            rho[i] += hdt * drho[i]
            x[i] += dt * vx[i]
            y[i] += dt * vy[i]
            vxe[i] = vx[i] + hdt * ax[i]
            vye[i] = vy[i] + hdt * ay[i]
            rhoe[i] = rho[i] + hdt * drho[i]
        else:
            if k == FARFIELD:
                x[i] += dt * vx[i]
                y[i] += dt * vy[i]
            vxe[i] = vx[i]
            vye[i] = vy[i]
            rhoe[i] = rho[i]


@njit(cache=True)
def reflect_at_plane(q, vq, vqe, n):
    """Specular reflection at the symmetry plane q = 0 for particles 0..n-1:
    a particle that crossed to q < 0 in the drift comes back with its normal
    velocity reversed (the mirror ghosts repel it, but a step can jump over)."""
    for i in range(n):
        if q[i] < 0.0:
            q[i] = -q[i]
            vq[i] = -vq[i]
            vqe[i] = -vqe[i]


@njit(cache=True)
def final_kick(vx, vy, rho, ax, ay, drho, kind, n, dt, dynamic_wall):
    """Second half kick for liquid particles 0..n-1 (and wall density if dynamic)."""
    hdt = 0.5 * dt
    for i in range(n):
        k = kind[i]
        if k == LIQUID:
            vx[i] += hdt * ax[i]
            vy[i] += hdt * ay[i]
            rho[i] += hdt * drho[i]
        elif k == WALL and dynamic_wall:
            rho[i] += hdt * drho[i]


@njit(cache=True)
def cfl_limits(vx, vy, cs, ax, ay, kind, n):
    """max(c + |v|) [m/s] and max |a| [m/s^2] over liquid particles 0..n-1."""
    vmax = 0.0
    amax = 0.0
    for i in range(n):
        if kind[i] == LIQUID:
            s = cs[i] + math.sqrt(vx[i] * vx[i] + vy[i] * vy[i])
            if s > vmax:
                vmax = s
            a = ax[i] * ax[i] + ay[i] * ay[i]
            if a > amax:
                amax = a
    return vmax, math.sqrt(amax)


def cfl_time_step(cfl: float, h: float, signal_speed: float, max_accel: float) -> float:
    """Adaptive time step [s] from the two criteria above."""
    dt_acoustic = h / signal_speed if signal_speed > 0 else math.inf
    dt_force = math.sqrt(h / max_accel) if max_accel > 0 else math.inf
    return cfl * min(dt_acoustic, dt_force)
