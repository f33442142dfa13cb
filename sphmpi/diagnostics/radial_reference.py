r"""1D radial Lagrangian compressible reference for the cavity collapse (cylinder or sphere).

The same Tait liquid as the SPH model (:mod:`sphmpi.physics.eos`)::

    P = B [(rho / rho0)**7 - 1],   B = rho0 c0**2 / 7

fills the annulus (``geometry = "planar"``: the cylindrical cavity of the 2D
scene) or the spherical shell (``"spherical"``: the cavity of the axisymmetric
scene) ``R(t) < r < R_out(t)``. At ``t = 0`` it lies between ``R0``
and ``R_S``, at rest, at the uniform pressure ``P_inf`` (density
``rho0 (1 + P_inf / B)**(1/7)``). The inner boundary is the surface of an
empty cavity (pressure ``P_b``, default 0); the outer boundary is the material
surface that starts at ``R_S``, held at the pressure ``P_inf`` while it moves
with the liquid (what sphmpi's far-field ring approximates). Compared with the
incompressible 2D Rayleigh-Plesset equation (paper Eq 6, ``r_inf = R_S``, see
:mod:`sphmpi.diagnostics.rayleigh_plesset`) the extra physics is the liquid's
compressibility (plus, tiny, the outer surface moving inwards, see
:func:`lagrangian_boundary_collapse_time`), so the difference between the two
collapse times is what a converged weakly-compressible model should show, not
a numerical error of that model.

Measured (``R0 = 100 um``, ``rho0 = 1000``, ``c0 = 1484``, to ``R = 0.1 R0``;
:func:`converged_collapse_time`, estimated error <= 1e-4; ``t_Eq6`` at
``rho = 1000``, in brackets at the initial density)::

    R_S / R0   P_inf    t_c [s]       t_c / t_Eq6 - 1
    3          5 MPa    1.64248e-6    +0.04 %  (-0.07 %)
    3          50 MPa   5.27068e-7    +1.52 %  (+0.46 %)
    5          5 MPa    1.93741e-6    +0.32 %  (+0.20 %)
    5          50 MPa   6.26273e-7    +2.54 %  (+1.47 %)
    10         5 MPa    2.26286e-6    +0.05 %  (-0.06 %)
    10         50 MPa   6.59760e-7    -7.76 %  (-8.72 %)

The offset is not a simple function of the Mach number: the rarefaction sent
out by the release at ``t = 0`` rings between the two constant-pressure
surfaces with the period ``2 (R_S - R0) / c``, and the result depends on how
many round trips fit in the collapse (about 6, 3.6 and 1.9 at 5 MPa for
``R_S = 3, 5, 10 R0``). At ``R_S = 10 R0`` and 50 MPa the reflection from
``R_S`` does not get back before the collapse (round trip 1.2 us, collapse
0.66 us): the cavity only feels the liquid within ~``c t`` of it, in effect a
nearer ``r_inf`` than Eq 6 assumes, and collapses earlier.

Spherical geometry (same set-up; ``t_RP`` is the spherical Rayleigh-Plesset
time at ``rho = 1000``, with ``r_inf = R_S`` and unbounded; the unbounded
``t_RP = 1.29136e-6 s`` at 5 MPa and ``4.08364e-7 s`` at 50 MPa; initial
grading 16 at ``R_S = 5 R0``, 128 at ``20 R0``)::

    R_S / R0   P_inf    t_c [s]       t_c / t_RP - 1 (r_inf = R_S)   (unbounded)
    5          5 MPa    1.19641e-6    +1.29 %                        -7.35 %
    5          50 MPa   3.81890e-7    +2.24 %                        -6.48 %
    20         5 MPa    1.26352e-6    -0.10 %                        -2.16 %
    20         50 MPa   3.81891e-7    -4.52 %                        -6.48 %

A finite ``r_inf`` matters much more around a sphere than the logarithm does
around a cylinder: the kinetic energy ``2 pi rho R**3 Rdot**2 (1 - R / r_inf)``
of the incompressible flow makes the collapse to ``0.1 R0`` faster than
Rayleigh's by 8.5%, 4.2% and 2.1% for ``r_inf = 5, 10, 20 R0``. Once the
outer surface is beyond acoustic reach (round trip ``2 (R_S - R0) / c``
longer than the collapse: ``R_S >~ 10 R0`` at 5 MPa, ``>~ 3 R0`` at 50 MPa)
``t_c`` no longer depends on ``R_S``: the compressible collapse from a
uniform state at rest in an unbounded liquid is faster than Rayleigh's, by
``~0.45 M`` with the Mach number ``M = sqrt(P_inf / rho0) / c0`` (2.2% at
5 MPa, 6.5% at 50 MPa). It behaves like the incompressible collapse with
``r_inf`` at the edge of the rarefaction, ``R0 + c t``, beyond which the
liquid is still at rest at ``P_inf``.

Discretisation
--------------
A staggered Lagrangian finite-volume scheme in cylindrical geometry (per unit
length along the axis) or spherical geometry (written below for the cylinder;
for the sphere the volume is ``(4 pi / 3) r**3`` and ``dV/dr = 4 pi r**2``):

* nodes ``r_0 = R < r_1 < ... < r_N = R_out`` carry the velocities ``u_j``;
  cell ``i`` lies between nodes ``i`` and ``i + 1`` with the fixed mass per unit
  length ``m_i = rho_i pi (r_{i+1}**2 - r_i**2)`` (so mass is conserved
  exactly), the density ``rho_i = m_i / (pi (r_{i+1}**2 - r_i**2))`` and the
  pressure ``p_i + q_i`` (Tait plus artificial viscosity);
* node ``j`` has the mass ``M_j = (m_{j-1} + m_j) / 2`` (half a cell at the two
  boundaries) and the force per unit length
  ``F_j = 2 pi r_j (P_{j-1} - P_j)``, with ``P_{-1} = P_b`` and
  ``P_N = P_inf``. ``2 pi r_j = dV/dr_j`` is the p dA term of the cylindrical
  geometry; this choice is the "compatible" one, so with ``q = 0`` the total
  energy (kinetic + Tait internal + ``P_inf pi R_out**2``) is conserved up
  to the time-integration error, and a uniform pressure exerts no force;
* von Neumann-Richtmyer viscosity in compressing cells
  (``div u = (dV/dt) / V < 0``)::

      q_i = rho_i [c_quad (l_i div u)**2 + c_lin c_i l_i |div u|],  l_i = r_{i+1} - r_i

  with ``c_quad = 1`` and ``c_lin = 0.1`` by default. The collapse to
  ``0.1 R0`` has no shock: the quadratic term is there for the late stages or
  harsher settings, the linear one damps the grid-scale ringing that the
  discontinuous start (pressure ``P_inf`` against the empty cavity) excites
  at the wall; without it the wall velocity carries noise of ~0.2
  ``P_inf / (rho c)`` that does not shrink with the mesh. It costs ~1e-5 in
  the collapse time at 400-3200 cells (and makes the asymptotic convergence
  closer to first than second order at those levels);
* kick-drift-kick leapfrog (second order; ``q`` at the closing kick uses the
  velocities extrapolated to the end of the step), with the step
  ``dt = cfl min_i l_i / (max(1, 2 c_lin) c_i + (1 + 2 c_quad) |u_{i+1} - u_i|)``;
* the time at which ``R = stop_fraction R0`` is found on the cubic Hermite
  interpolant of ``(t, R, dR/dt)`` over the last step.

The initial grid is graded geometrically, finest at the cavity (the ratio of
the outermost to the innermost cell width is ``grading``); the inner cells are
stretched radially by ``~R0 / R`` during the collapse, so the cavity side needs
the resolution. In the sphere the collapse time converges at about first order
at 100-800 cells, and a large ``R_S`` needs a larger ``grading`` (128 at
``R_S = 20 R0``) for :func:`converged_collapse_time` to reach ``rtol = 1e-3``
within :data:`MAX_CELLS`.

All quantities are SI (m, s, Pa, kg/m^3); masses, momenta and energies are per
unit length of the cylinder, or of the whole sphere.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from sphmpi.diagnostics.rayleigh_plesset import dimensionless_acceleration
from sphmpi.physics.eos import tait_b, tait_density

__all__ = [
    "RadialSolution",
    "compressible_collapse",
    "converged_collapse_time",
    "lagrangian_boundary_collapse_time",
    "initial_mesh",
    "DEFAULT_CELLS",
    "DEFAULT_BASE_CELLS",
    "DEFAULT_GRADING",
    "DEFAULT_Q_LINEAR",
]

#: default number of cells of :func:`compressible_collapse`
DEFAULT_CELLS = 400
#: default coarsest level N of :func:`converged_collapse_time` (runs N, 2N, 4N)
DEFAULT_BASE_CELLS = 200
#: default ratio of the outermost to the innermost initial cell width
DEFAULT_GRADING = 16.0
#: default coefficient of the linear artificial viscosity (damps the grid-scale
#: ringing that the discontinuous start excites at the cavity wall)
DEFAULT_Q_LINEAR = 0.1
#: :func:`converged_collapse_time` does not refine beyond this many cells by default
MAX_CELLS = 3200

_CHUNK_STEPS = 200_000  # steps per call of the compiled kernel (sample buffer size)
_MAX_STEPS = 200_000_000  # safety cap on the total number of steps

# kernel status codes
_RUNNING = 0
_REACHED = 1
_TANGLED = 2


# ---------------------------------------------------------------------------
# compiled kernel
# ---------------------------------------------------------------------------


@njit(cache=True)
def _shell_volume(r_in, r_out, spherical):
    """Volume between the radii ``r_in < r_out``: m^2 per unit length (cylinder) or m^3.

    ``pi (r_out**2 - r_in**2)`` or ``(4 pi / 3) (r_out**3 - r_in**3)``, factored
    so that a thin shell is not the difference of two large numbers.
    """
    if spherical:
        return (4.0 * math.pi / 3.0) * (r_out - r_in) * (r_out * r_out + r_out * r_in
                                                          + r_in * r_in)
    return math.pi * (r_out - r_in) * (r_out + r_in)


@njit(cache=True)
def _radius_power(r, spherical):
    """``r**(d - 1)``: the surface ``dV/dr`` is ``2 pi r`` (cylinder) or ``4 pi r**2`` (sphere)."""
    if spherical:
        return r * r
    return r


@njit(cache=True)
def _forces(r, u, m, inv_mass, rho0, b, c0, p_inf, p_b, c_quad, c_lin, spherical,
            added_mass, acc, pres, visc, vol, sound):
    """Accelerations ``acc`` (m/s^2) of the nodes at positions ``r``, velocities ``u``.

    ``m`` is the cell mass and ``inv_mass`` the inverse node mass (per unit
    length of the cylinder, or of the whole sphere when ``spherical``). The
    force on node ``j`` is ``dV/dr_j (P_{j-1} - P_j)`` with ``dV/dr = 2 pi r``
    or ``4 pi r**2``.

    Fills, per cell, the Tait pressure ``pres`` (Pa), the artificial viscosity
    ``visc`` (Pa), the volume ``vol`` (m^2 per unit length, or m^3) and the
    sound speed ``sound`` (m/s). Returns False if a cell has a non-positive
    volume (tangled mesh) or the state is not finite.

    ``added_mass`` [kg/m^3] (0: none) makes the outer node the boundary of the
    incompressible flow of an unbounded liquid beyond it (sphere only): the outer
    flow's pressure there is P_inf + rho0 (R a + 3/2 u^2), so the node moves as
    (m_node + added_mass R^3) a = 4 pi R^2 (P_last - P_inf - 3/2 rho0 u^2), with
    added_mass = 4 pi rho0.
    """
    n = m.shape[0]
    surface = 4.0 * math.pi if spherical else 2.0 * math.pi  # dV/dr / r**(d - 1)
    p_left = p_b
    for i in range(n):
        r_in = r[i]
        r_out = r[i + 1]
        v = _shell_volume(r_in, r_out, spherical)
        if not v > 0.0:
            return False
        vol[i] = v
        rho = m[i] / v
        x = rho / rho0
        x3 = x * x * x
        pres[i] = b * (x3 * x3 * x - 1.0)
        sound[i] = c0 * x3
        # l div u = l (dV/dt) / V
        ldiv = surface * (r_out - r_in) * (_radius_power(r_out, spherical) * u[i + 1]
                                           - _radius_power(r_in, spherical) * u[i]) / v
        q = 0.0
        if ldiv < 0.0:
            q = rho * ldiv * (c_quad * ldiv - c_lin * c0 * x3)
        visc[i] = q
        p_right = pres[i] + q
        acc[i] = surface * _radius_power(r_in, spherical) * (p_left - p_right) * inv_mass[i]
        p_left = p_right
    if added_mass > 0.0:
        rn, un = r[n], u[n]
        acc[n] = (surface * rn * rn * (p_left - p_inf - 1.5 * rho0 * un * un)
                  / (1.0 / inv_mass[n] + added_mass * rn * rn * rn))
    else:
        acc[n] = surface * _radius_power(r[n], spherical) * (p_left - p_inf) * inv_mass[n]
    return math.isfinite(acc[0]) and math.isfinite(acc[n])


@njit(cache=True)
def _time_step(r, u, sound, c_quad, c_lin, cfl):
    """CFL time step (s) from the node state and the cell sound speeds.

    ``dt = cfl min_i l_i / (max(1, 2 c_lin) c_i + (1 + 2 c_quad) |u_{i+1} - u_i|)``:
    the sound speed, the quadratic-viscosity signal speed and, for large
    ``c_lin``, the explicit-diffusion limit of the linear viscosity.
    """
    n = sound.shape[0]
    dt = np.inf
    kq = 1.0 + 2.0 * c_quad
    kl = max(1.0, 2.0 * c_lin)
    for i in range(n):
        dt_i = (r[i + 1] - r[i]) / (kl * sound[i] + kq * abs(u[i + 1] - u[i]))
        if dt_i < dt:
            dt = dt_i
    return cfl * dt


@njit(cache=True)
def _hermite_crossing(t0, dt, y0, y1, v0, v1, target):
    """Time and velocity where the cubic Hermite interpolant of y reaches ``target``.

    ``y0 > target >= y1`` on the step ``[t0, t0 + dt]``; bisection on the
    dimensionless step fraction (the interpolant is monotone for a collapsing
    wall on one CFL step).
    """
    lo = 0.0
    hi = 1.0
    s = 1.0
    for _ in range(80):
        s = 0.5 * (lo + hi)
        s2 = s * s
        s3 = s2 * s
        y = ((2.0 * s3 - 3.0 * s2 + 1.0) * y0 + (s3 - 2.0 * s2 + s) * dt * v0
             + (-2.0 * s3 + 3.0 * s2) * y1 + (s3 - s2) * dt * v1)
        if y > target:
            lo = s
        else:
            hi = s
    s = 0.5 * (lo + hi)
    s2 = s * s
    dydt = ((6.0 * s2 - 6.0 * s) * y0 + (3.0 * s2 - 4.0 * s + 1.0) * dt * v0
            + (-6.0 * s2 + 6.0 * s) * y1 + (3.0 * s2 - 2.0 * s) * dt * v1) / dt
    return t0 + s * dt, dydt


@njit(cache=True)
def _advance(r, u, acc, vol, sound, m, inv_mass, t, rho0, b, c0, p_inf, p_b, c_quad, c_lin,
             spherical, added_mass, cfl, target, max_steps, ts, rs, vs):
    """Advance the leapfrog up to ``max_steps`` steps or until ``r[0] <= target``.

    ``r``, ``u``, and ``acc``, ``vol``, ``sound`` (those of the current state,
    from :func:`_forces`) are updated in place; the wall samples
    ``(t, R, dR/dt)`` after each step are written to ``ts``, ``rs``, ``vs``.
    Returns ``(status, n_samples, t, dissipated, t_cross, v_cross)``:
    ``dissipated`` is the work of ``q`` (J/m, or J for a sphere) over these steps;
    ``t_cross``/``v_cross`` are the interpolated time and wall velocity at
    ``R = target`` when ``status == 1``.
    """
    n = m.shape[0]
    u_half = np.empty(n + 1)
    u_pred = np.empty(n + 1)
    pres = np.empty(n)
    visc = np.empty(n)
    vol_old = np.empty(n)
    dissipated = 0.0
    for step in range(max_steps):
        dt = _time_step(r, u, sound, c_quad, c_lin, cfl)
        r0_old = r[0]
        u0_old = u[0]
        vol_old[:] = vol
        for j in range(n + 1):
            u_half[j] = u[j] + 0.5 * dt * acc[j]
            r[j] += dt * u_half[j]
            u_pred[j] = u_half[j] + 0.5 * dt * acc[j]
        ok = _forces(r, u_pred, m, inv_mass, rho0, b, c0, p_inf, p_b, c_quad, c_lin, spherical,
                     added_mass, acc, pres, visc, vol, sound)
        if not ok:
            return _TANGLED, step, t, dissipated, 0.0, 0.0
        for j in range(n + 1):
            u[j] = u_half[j] + 0.5 * dt * acc[j]
        for i in range(n):
            if visc[i] > 0.0:
                dissipated -= visc[i] * (vol[i] - vol_old[i])
        t += dt
        ts[step] = t
        rs[step] = r[0]
        vs[step] = u[0]
        if r[0] <= target:
            t_cross, v_cross = _hermite_crossing(t - dt, dt, r0_old, r[0], u0_old, u[0], target)
            return _REACHED, step + 1, t, dissipated, t_cross, v_cross
    return _RUNNING, max_steps, t, dissipated, 0.0, 0.0


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RadialSolution:
    """Compressible 1D radial collapse of an empty cylindrical or spherical cavity.

    Masses and energies are per unit length for the cylinder (``"planar"``:
    kg/m, J/m) and of the whole sphere for ``"spherical"`` (kg, J).

    Attributes
    ----------
    time : np.ndarray
        Times in s, shape ``(n,)``: 0, then the end of every time step, the
        last entry being ``collapse_time``.
    radius : np.ndarray
        Cavity radius ``R(t)`` in m, shape ``(n,)``; ``radius[0] = R0`` and
        ``radius[-1] = stop_fraction * R0``.
    velocity : np.ndarray
        Cavity wall velocity ``dR/dt`` in m/s, shape ``(n,)`` (negative while
        collapsing; smooth with the default ``q_linear``, grid-scale noisy at
        early times with ``q_linear = 0``).
    collapse_time : float
        Time in s at which ``R = stop_fraction * R0`` (Hermite-interpolated
        within the last step).
    cells : int
        Number of radial cells.
    steps : int
        Number of time steps taken.
    cavity_radius, outer_radius : float
        Initial inner (``R0``) and outer (``R_S``) radii of the liquid in m.
    p_inf : float
        Initial liquid pressure and pressure at the outer boundary, Pa.
    initial_density : float
        ``rho0 (1 + P_inf / B)**(1/7)`` in kg/m^3.
    node_radius, node_velocity : np.ndarray
        Final state (after the last step, at ``state_time``): node radii in m
        and velocities in m/s, shape ``(cells + 1,)``; ``node_radius[0]`` is
        the cavity wall, ``node_radius[-1]`` the outer material surface.
    cell_mass : np.ndarray
        Mass of each cell in kg/m (cylinder) or kg (sphere), shape
        ``(cells,)`` (constant in time).
    cell_density, cell_pressure : np.ndarray
        Final density in kg/m^3 and Tait pressure in Pa of each cell.
    state_time : float
        Time in s of the final state (the end of the step that crossed
        ``stop_fraction * R0``, so ``>= collapse_time``).
    energy_error : float
        ``|E(state_time) - E(0)| / KE(state_time)``, where ``E`` is the
        kinetic + Tait internal energy of the liquid + ``P_inf V(R_out)``
        (``V = pi r**2`` or ``(4 pi / 3) r**3``) + the energy dissipated by
        the artificial viscosity; a check of the discretisation
        (dimensionless).
    dissipated_energy : float
        Work done by the artificial viscosity, J/m (cylinder) or J (sphere).
    geometry : str
        ``"planar"`` (cylinder) or ``"spherical"``.
    """

    time: np.ndarray
    radius: np.ndarray
    velocity: np.ndarray
    collapse_time: float
    cells: int
    steps: int
    cavity_radius: float
    outer_radius: float
    p_inf: float
    initial_density: float
    node_radius: np.ndarray
    node_velocity: np.ndarray
    cell_mass: np.ndarray
    cell_density: np.ndarray
    cell_pressure: np.ndarray
    state_time: float
    energy_error: float
    dissipated_energy: float
    geometry: str

    def radius_at(self, t: np.ndarray | float) -> np.ndarray:
        """Cavity radius in m at times ``t`` (s, any shape), linearly interpolated.

        NaN where ``t`` is outside ``[0, collapse_time]``.
        """
        t_arr = np.asarray(t, dtype=float)
        out = np.interp(t_arr, self.time, self.radius)
        return np.where((t_arr >= 0.0) & (t_arr <= self.collapse_time), out, np.nan)

    def velocity_at(self, t: np.ndarray | float) -> np.ndarray:
        """Wall velocity in m/s at times ``t`` (s, any shape), linearly interpolated.

        NaN where ``t`` is outside ``[0, collapse_time]``.
        """
        t_arr = np.asarray(t, dtype=float)
        out = np.interp(t_arr, self.time, self.velocity)
        return np.where((t_arr >= 0.0) & (t_arr <= self.collapse_time), out, np.nan)


def _check_positive(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _check_cells(cells: int) -> int:
    if isinstance(cells, bool) or not isinstance(cells, (int, np.integer)) or cells < 2:
        raise ValueError(f"cells must be an integer >= 2, got {cells!r}")
    return int(cells)


def initial_mesh(cavity_radius: float, r_outer: float, cells: int,
                 grading: float = DEFAULT_GRADING) -> np.ndarray:
    """Initial node radii, graded geometrically from the cavity outwards.

    Parameters
    ----------
    cavity_radius, r_outer : float
        Inner (``R0``) and outer (``R_S``) radius in m.
    cells : int
        Number of cells (>= 2).
    grading : float, optional
        Ratio of the outermost to the innermost cell width (> 0; 1 = uniform;
        default :data:`DEFAULT_GRADING`).

    Returns
    -------
    np.ndarray
        Node radii in m, shape ``(cells + 1,)``, increasing from ``R0`` to
        ``R_S``. The nodes of the ``N``-cell mesh are nodes of the
        ``2N``-cell mesh, so doubling ``cells`` is a nested refinement.
    """
    cells = _check_cells(cells)
    grading = _check_positive("grading", grading)
    xi = np.linspace(0.0, 1.0, cells + 1)
    if abs(grading - 1.0) < 1e-12:
        f = xi
    else:
        lg = math.log(grading)
        f = np.expm1(lg * xi) / math.expm1(lg)  # width ~ grading**xi
    r = cavity_radius + (r_outer - cavity_radius) * f
    r[0], r[-1] = cavity_radius, r_outer
    return r


def _internal_energy(rho: np.ndarray, rho_ref: float, rho0: float, b: float) -> np.ndarray:
    """Tait specific internal energy e(rho) - e(rho_ref) in J/kg (e' = p / rho^2)."""
    # e = B [rho^6 / (6 rho0^7) + 1 / rho]; differences written without cancellation
    x = rho / rho0
    x_ref = rho_ref / rho0
    six = (x ** 6 - x_ref ** 6) / 6.0
    inv = (x_ref - x) / (x * x_ref)
    return b / rho0 * (six + inv)


#: the radial geometries: name -> (c, d) with the volume ``c r**d`` inside the
#: radius ``r`` (per unit length for the cylinder of the planar scene)
_GEOMETRY = {"planar": (math.pi, 2), "spherical": (4.0 * math.pi / 3.0, 3)}


def _check_collapse_ranges(r0: float, r_s: float, p_inf: float, p_b: float, b: float,
                           stop_fraction: float, cfl: float, q_quadratic: float,
                           q_linear: float, geometry: str, outer: str) -> None:
    """Raise ValueError (one line naming the input) if the collapse set-up is unphysical."""
    if not isinstance(geometry, str) or geometry not in _GEOMETRY:
        raise ValueError(f"geometry must be one of {tuple(_GEOMETRY)}, got {geometry!r}")
    if outer not in ("pressure", "unbounded"):
        raise ValueError(f'outer must be "pressure" or "unbounded", got {outer!r}')
    if outer == "unbounded" and geometry != "spherical":
        raise ValueError('outer = "unbounded" needs geometry = "spherical": the flow of a '
                         "line sink has no finite energy in an unbounded liquid")
    if not (math.isfinite(p_inf) and math.isfinite(p_b)):
        raise ValueError(f"p_inf and p_b must be finite, got p_inf={p_inf!r}, p_b={p_b!r}")
    if p_inf <= p_b:
        raise ValueError(
            f"p_inf must be > p_b for a collapse, got p_inf={p_inf!r} Pa, p_b={p_b!r} Pa")
    if p_b < -b:
        raise ValueError(f"p_b must be >= -B = {-b:.6g} Pa, got {p_b!r}")
    if r_s <= r0:
        raise ValueError(
            f"r_outer must be > cavity_radius, got r_outer={r_s!r} m, cavity_radius={r0!r} m")
    if not 0.0 < float(stop_fraction) < 1.0:
        raise ValueError(f"stop_fraction must satisfy 0 < stop_fraction < 1, got {stop_fraction!r}")
    if cfl > 0.9:
        raise ValueError(f"cfl must be <= 0.9, got {cfl!r}")
    for name, value in (("q_quadratic", q_quadratic), ("q_linear", q_linear)):
        if not (math.isfinite(float(value)) and float(value) >= 0.0):
            raise ValueError(f"{name} must be finite and >= 0, got {value!r}")


def _initial_state(r0: float, r_s: float, cells: int, grading: float, rho_init: float,
                   geometry: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Node radii (m), cell masses and node masses (kg/m, or kg for a sphere) at rest."""
    factor, power = _GEOMETRY[geometry]
    r = initial_mesh(r0, r_s, cells, grading)
    m = rho_init * factor * (r[1:] ** power - r[:-1] ** power)
    node_mass = np.empty(cells + 1)
    node_mass[0] = 0.5 * m[0]
    node_mass[1:-1] = 0.5 * (m[:-1] + m[1:])
    node_mass[-1] = 0.5 * m[-1]
    return r, m, node_mass


def _integrate(r, u, m, node_mass, rho0, b, c0, p_inf, p_b, c_quad, c_lin, spherical,
               added_mass, cfl, target):
    """Leapfrog from the initial state ``(r, u)`` (advanced in place) until ``R <= target`` (m).

    Returns ``(time, radius, velocity, t_cross, state_time, dissipated, steps)``:
    the wall history (s, m, m/s) whose last sample is the interpolated crossing
    of ``target`` at ``t_cross``, the time of the final state, the work of the
    artificial viscosity and the number of steps.
    """
    n = m.shape[0]
    inv_mass = 1.0 / node_mass
    acc = np.empty(n + 1)
    vol = np.empty(n)
    sound = np.empty(n)
    _forces(r, u, m, inv_mass, rho0, b, c0, p_inf, p_b, c_quad, c_lin, spherical, added_mass,
            acc, np.empty(n), np.empty(n), vol, sound)
    t_chunks = [np.zeros(1)]
    r_chunks = [np.array([r[0]])]
    v_chunks = [np.array([u[0]])]
    t = 0.0
    dissipated = 0.0
    steps = 0
    ts = np.empty(_CHUNK_STEPS)
    rs = np.empty(_CHUNK_STEPS)
    vs = np.empty(_CHUNK_STEPS)
    while True:
        status, k, t, diss, t_cross, v_cross = _advance(
            r, u, acc, vol, sound, m, inv_mass, t, rho0, b, c0, p_inf, p_b, c_quad, c_lin,
            spherical, added_mass, cfl, target, _CHUNK_STEPS, ts, rs, vs)
        dissipated += diss
        steps += k
        if status == _TANGLED:
            raise RuntimeError(
                f"radial mesh tangled at t = {t:.6g} s (R = {r[0]:.6g} m); "
                f"try more cells or a smaller cfl")
        t_chunks.append(ts[:k].copy())
        r_chunks.append(rs[:k].copy())
        v_chunks.append(vs[:k].copy())
        if status == _REACHED:
            break
        if steps >= _MAX_STEPS:
            raise RuntimeError(
                f"radial reference did not reach R = {target:.6g} m in {steps} steps "
                f"(t = {t:.6g} s, R = {r[0]:.6g} m)")
    time = np.concatenate(t_chunks)
    radius = np.concatenate(r_chunks)
    velocity = np.concatenate(v_chunks)
    # replace the sample that overshot the target by the interpolated crossing
    time[-1], radius[-1], velocity[-1] = t_cross, target, v_cross
    return time, radius, velocity, float(t_cross), float(t), dissipated, int(steps)


def _boundary_work(r_in: float, r_out: float, r0: float, r_s: float, p_inf: float, p_b: float,
                   geometry: str) -> float:
    """Work (J/m, or J for a sphere) done on the surroundings since the start.

    ``P_inf`` acts on the outer surface (moved from ``r_s`` to ``r_out``),
    ``p_b`` on the cavity (moved from ``r0`` to ``r_in``).
    """
    if geometry == "spherical":
        c = 4.0 * math.pi / 3.0
        return p_inf * c * (r_out ** 3 - r_s ** 3) - p_b * c * (r_in ** 3 - r0 ** 3)
    return (p_inf * (math.pi * r_out ** 2 - math.pi * r_s * r_s)
            - p_b * math.pi * (r_in ** 2 - r0 * r0))


def _energy_error(r: np.ndarray, u: np.ndarray, m: np.ndarray, node_mass: np.ndarray,
                  rho: np.ndarray, rho_init: float, rho0: float, b: float, added_mass: float,
                  r0: float, r_s: float, p_inf: float, p_b: float, geometry: str,
                  dissipated: float) -> float:
    """Energy balance of the final state, relative to its kinetic energy (dimensionless).

    Kinetic + internal energy + work done on the boundaries + viscous dissipation is
    zero for an exact solution; ``added_mass * R_out^3 u_out^2 / 2`` is the kinetic
    energy of the outer flow of an unbounded liquid (zero with a pressure boundary).
    """
    kinetic = 0.5 * float(np.sum(node_mass * u * u))
    kinetic += 0.5 * added_mass * r[-1] ** 3 * u[-1] ** 2
    internal = float(np.sum(m * _internal_energy(rho, rho_init, rho0, b)))
    work = _boundary_work(r[0], r[-1], r0, r_s, p_inf, p_b, geometry)
    energy = kinetic + internal + work + dissipated
    return float(abs(energy) / kinetic if kinetic > 0.0 else math.inf)


def compressible_collapse(
    cavity_radius: float,
    p_inf: float,
    r_outer: float,
    rho0: float = 1000.0,
    c0: float = 1484.0,
    stop_fraction: float = 0.1,
    cells: int | None = None,
    cfl: float = 0.4,
    *,
    p_b: float = 0.0,
    grading: float = DEFAULT_GRADING,
    q_quadratic: float = 1.0,
    q_linear: float = DEFAULT_Q_LINEAR,
    geometry: str = "planar",
    outer: str = "pressure",
) -> RadialSolution:
    """Collapse of an empty cylindrical or spherical cavity in a compressible Tait liquid (1D).

    Parameters
    ----------
    cavity_radius : float
        Initial cavity radius ``R0`` in m (> 0).
    p_inf : float
        Initial uniform liquid pressure in Pa, kept at the outer material
        boundary (> ``p_b``).
    r_outer : float
        Initial radius ``R_S`` of the outer boundary in m (> ``cavity_radius``).
    rho0 : float, optional
        Tait reference density in kg/m^3 (default 1000).
    c0 : float, optional
        Tait reference sound speed in m/s (default 1484).
    stop_fraction : float, optional
        Stop when ``R = stop_fraction * R0``; ``0 < stop_fraction < 1`` (default 0.1).
    cells : int, optional
        Number of radial cells (default :data:`DEFAULT_CELLS`).
    cfl : float, optional
        Courant number of the time step, ``0 < cfl <= 0.9`` (default 0.4).
    p_b : float, optional
        Cavity pressure in Pa (default 0, an empty cavity); ``>= -B``.
    grading : float, optional
        Ratio of the outermost to the innermost initial cell width
        (default :data:`DEFAULT_GRADING`; 1 = uniform).
    q_quadratic, q_linear : float, optional
        Coefficients of the quadratic and linear artificial viscosity
        (dimensionless, >= 0; defaults 1 and :data:`DEFAULT_Q_LINEAR` = 0.1).
        With ``q_linear = 0`` the wall velocity carries grid-scale ringing of
        ~0.2 ``P_inf / (rho c)`` excited by the discontinuous start; ``0.1`` removes
        it at a cost of ~1e-5 (relative) in the collapse time at 400-3200 cells.
    geometry : str, optional
        ``"planar"`` (the cylindrical cavity of the 2D scene, per unit length)
        or ``"spherical"`` (the axisymmetric scene's cavity); default
        ``"planar"``.
    outer : str, optional
        ``"pressure"`` (default): the outer material surface is held at ``P_inf``.
        ``"unbounded"`` (spherical only): it bounds the incompressible flow of an
        unbounded liquid, at rest and at ``P_inf`` far away, whose kinetic energy
        ``2 pi rho0 R_out^3 u_out^2`` enters the energy balance. These are
        sphmpi's ``scene.boundary`` values of the same names.

    Returns
    -------
    RadialSolution
        Wall history from ``t = 0`` to ``collapse_time`` and the final state.

    Raises
    ------
    ValueError
        If an input is unphysical (one-line message naming the input).
    RuntimeError
        If the mesh tangles or the step cap is reached before the collapse.
    """
    r0, r_s, rho0, c0, cfl, grading = (_check_positive(name, value) for name, value in (
        ("cavity_radius", cavity_radius), ("r_outer", r_outer), ("rho0", rho0), ("c0", c0),
        ("cfl", cfl), ("grading", grading)))
    p_inf, p_b = float(p_inf), float(p_b)
    b = tait_b(rho0, c0)
    _check_collapse_ranges(r0, r_s, p_inf, p_b, b, stop_fraction, cfl, q_quadratic, q_linear,
                           geometry, outer)
    n = DEFAULT_CELLS if cells is None else _check_cells(cells)
    added_mass = 4.0 * math.pi * rho0 if outer == "unbounded" else 0.0

    rho_init = float(tait_density(p_inf, rho0, c0))
    r, m, node_mass = _initial_state(r0, r_s, n, grading, rho_init, geometry)
    u = np.zeros(n + 1)
    time, radius, velocity, t_cross, state_time, dissipated, steps = _integrate(
        r, u, m, node_mass, rho0, b, c0, p_inf, p_b, float(q_quadratic), float(q_linear),
        geometry == "spherical", added_mass, cfl, float(stop_fraction) * r0)

    factor, power = _GEOMETRY[geometry]
    rho = m / (factor * (r[1:] ** power - r[:-1] ** power))
    energy_error = _energy_error(r, u, m, node_mass, rho, rho_init, rho0, b, added_mass,
                                 r0, r_s, p_inf, p_b, geometry, dissipated)
    return RadialSolution(
        time=time, radius=radius, velocity=velocity, collapse_time=t_cross, cells=n,
        steps=steps, cavity_radius=r0, outer_radius=r_s, p_inf=p_inf,
        initial_density=rho_init, node_radius=r.copy(), node_velocity=u.copy(), cell_mass=m,
        cell_density=rho, cell_pressure=b * ((rho / rho0) ** 7 - 1.0), state_time=state_time,
        energy_error=energy_error,
        dissipated_energy=float(dissipated), geometry=geometry)


def converged_collapse_time(
    cavity_radius: float,
    p_inf: float,
    r_outer: float,
    rho0: float = 1000.0,
    c0: float = 1484.0,
    stop_fraction: float = 0.1,
    cells: int | None = None,
    cfl: float = 0.4,
    rtol: float = 1e-3,
    *,
    max_cells: int = MAX_CELLS,
    **kwargs,
) -> tuple[float, float]:
    """Grid-converged compressible collapse time by Richardson extrapolation.

    Runs :func:`compressible_collapse` with ``N``, ``2N`` and ``4N`` cells
    (``N = cells``, default :data:`DEFAULT_BASE_CELLS`; the time step follows the
    CFL condition, so it is refined with the mesh). With the observed order
    ``p = log2((t_N - t_2N) / (t_2N - t_4N))`` (clipped to ``[1, 4]``) the
    extrapolated time is ``t_4N + (t_4N - t_2N) / (2**p - 1)`` and the error
    estimate is ``|t_ext - t_4N| / t_ext`` (the correction itself, a
    conservative bound on the error of ``t_ext``). While the estimate exceeds
    ``rtol`` the mesh is doubled again, up to ``max_cells``.

    Parameters
    ----------
    cavity_radius, p_inf, r_outer, rho0, c0, stop_fraction, cfl
        As for :func:`compressible_collapse` (SI units).
    cells : int, optional
        Coarsest number of cells ``N`` (default :data:`DEFAULT_BASE_CELLS`).
    rtol : float, optional
        Target relative error of the returned time (default 1e-3).
    max_cells : int, optional
        Largest mesh tried (default :data:`MAX_CELLS`).
    **kwargs
        Passed on to :func:`compressible_collapse` (``p_b``, ``grading``,
        ``q_quadratic``, ``q_linear``, ``geometry``, ``outer``).

    Returns
    -------
    tuple of float
        ``(t_c, rel_err)``: the extrapolated collapse time in s and its
        estimated relative error (dimensionless). A ``RuntimeWarning`` is
        issued if ``rel_err > rtol`` at ``max_cells``.
    """
    rtol = _check_positive("rtol", rtol)
    n = DEFAULT_BASE_CELLS if cells is None else _check_cells(cells)
    max_cells = _check_cells(max_cells)
    times: list[float] = []
    levels: list[int] = []
    while True:
        sol = compressible_collapse(cavity_radius, p_inf, r_outer, rho0, c0, stop_fraction,
                                    n, cfl, **kwargs)
        times.append(sol.collapse_time)
        levels.append(n)
        if len(times) >= 3:
            t_ext, err = _richardson(times[-3], times[-2], times[-1])
            if err <= rtol or 2 * n > max_cells:
                break
        n *= 2
    if err > rtol:
        warnings.warn(
            f"radial reference collapse time only converged to {err:.2g} (rtol {rtol:.2g}) "
            f"with {levels[-1]} cells", RuntimeWarning, stacklevel=2)
    return t_ext, err


def _richardson(t1: float, t2: float, t3: float) -> tuple[float, float]:
    """Extrapolate times on meshes N, 2N, 4N; return (t_ext, relative error estimate).

    Monotone convergence (``t1 - t2`` and ``t2 - t3`` of one sign, shrinking)
    gives the observed order ``p = log2((t1 - t2) / (t2 - t3))``, clipped to
    ``[1, 4]``, and ``t_ext = t3 - (t2 - t3) / (2**p - 1)`` with the error
    estimate ``|t_ext - t3| / t_ext``. Otherwise ``t3`` is returned with the
    larger of the two differences as the error estimate.
    """
    d1 = t1 - t2
    d2 = t2 - t3
    if d1 * d2 > 0.0 and abs(d1) > abs(d2):
        order = min(max(math.log2(d1 / d2), 1.0), 4.0)
        t_ext = t3 - d2 / (2.0 ** order - 1.0)
        return t_ext, abs(t_ext - t3) / abs(t_ext)
    return t3, max(abs(d1), abs(d2)) / abs(t3)


def lagrangian_boundary_collapse_time(
    cavity_radius: float,
    p_inf: float,
    rho: float,
    r_outer: float,
    p_b: float = 0.0,
    stop_fraction: float = 0.1,
    *,
    geometry: str = "planar",
) -> float:
    """Incompressible limit of this model: Rayleigh-Plesset with ``P_inf`` on the moving surface.

    The Rayleigh-Plesset equations (Eq 6 for the cylinder and its spherical
    counterpart, :func:`sphmpi.diagnostics.rayleigh_plesset.dimensionless_acceleration`)
    integrate the radial momentum equation of the incompressible flow from
    ``R`` to the radius where the pressure is ``P_inf``; they hold at each
    instant for a moving radius too. Here that radius is the material surface
    that starts at ``R_S`` and, the liquid volume being conserved, is at
    ``r_inf(R) = (R_S**d - R0**d + R**d)**(1/d)`` (``d = 2`` cylinder, 3
    sphere; slightly inside ``R_S``, so the collapse is a little faster than
    with ``r_inf = R_S``: for the cylinder by 0.27%, 0.072% and 0.014% for
    ``R_S = 3, 5, 10 R0`` at ``stop_fraction = 0.1``).
    :func:`compressible_collapse` tends to this as ``c0 -> infinity``.

    Parameters
    ----------
    cavity_radius : float
        Initial cavity radius ``R0`` in m (> 0).
    p_inf : float
        Pressure on the outer surface in Pa (> ``p_b``).
    rho : float
        Liquid density in kg/m^3 (> 0).
    r_outer : float
        Initial radius ``R_S`` of the outer surface in m (> ``cavity_radius``).
    p_b : float, optional
        Cavity pressure in Pa (default 0).
    stop_fraction : float, optional
        Stop at ``R = stop_fraction R0``, ``0 < stop_fraction < 1`` (default 0.1).
    geometry : str, optional
        ``"planar"`` (cylinder, default) or ``"spherical"``.

    Returns
    -------
    float
        Time in s from rest at ``R0`` to ``stop_fraction R0`` (DOP853,
        ``rtol = 1e-12``, dimensionless like the Rayleigh-Plesset solver).
    """
    r0 = _check_positive("cavity_radius", cavity_radius)
    rho = _check_positive("rho", rho)
    r_s = _check_positive("r_outer", r_outer)
    dp = float(p_inf) - float(p_b)
    if not (math.isfinite(dp) and dp > 0.0):
        raise ValueError(
            f"p_inf must be > p_b for a collapse, got p_inf={p_inf!r} Pa, p_b={p_b!r} Pa")
    if r_s <= r0:
        raise ValueError(
            f"r_outer must be > cavity_radius, got r_outer={r_s!r} m, cavity_radius={r0!r} m")
    f = float(stop_fraction)
    if not 0.0 < f < 1.0:
        raise ValueError(f"stop_fraction must satisfy 0 < stop_fraction < 1, got {stop_fraction!r}")
    if not isinstance(geometry, str) or geometry not in _GEOMETRY:
        raise ValueError(f"geometry must be one of {tuple(_GEOMETRY)}, got {geometry!r}")
    power = _GEOMETRY[geometry][1]
    liquid = (r_s / r0) ** power - 1.0  # liquid volume / cavity's initial volume

    def rhs(_tau: float, y: np.ndarray) -> np.ndarray:
        x, v = y
        eps = (liquid + x ** power) ** (-1.0 / power)  # R0 / r_inf
        return np.array([v, dimensionless_acceleration(x, v, eps, geometry)])

    def reached(_tau: float, y: np.ndarray) -> float:
        return y[0] - f

    reached.terminal = True  # type: ignore[attr-defined]
    reached.direction = -1.0  # type: ignore[attr-defined]
    tau_max = 10.0 * (1.0 + math.sqrt(math.log(r_s / (r0 * f))))
    res = solve_ivp(rhs, (0.0, tau_max), np.array([1.0, 0.0]), method="DOP853",
                    rtol=1e-12, atol=1e-14, events=reached)
    if res.status != 1 or len(res.t_events[0]) == 0:
        raise RuntimeError(f"moving-boundary Rayleigh-Plesset did not reach R = {f} R0: "
                           f"{res.message}")
    return r0 * math.sqrt(rho / dp) * float(res.t_events[0][0])
