"""Tests of the 1D radial compressible reference (sphmpi.diagnostics.radial_reference).

Cylindrical (planar scene) first, then spherical (axisymmetric scene).

Reference numbers used below (R0 = 100 um, R_S = 5 R0, rho0 = 1000, c0 = 1484,
to R = 0.1 R0), measured with this module up to 3200 cells, Richardson
extrapolated, with q_linear = 0 and 0.1 (they agree to ~3e-6 relative):

    P_inf = 5 MPa:   t_c = 1.93740e-6 s, t_c / t_Eq6(rho = 1000) - 1 = +0.316 %
    P_inf = 50 MPa:  t_c = 6.26270e-7 s, t_c / t_Eq6(rho = 1000) - 1 = +2.545 %

The notes (/work/shared/notes/measured-here.md) quote +0.3 % and +2.6 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import j0, j1, y0, y1

from sphmpi.diagnostics.radial_reference import (
    _richardson,
    compressible_collapse,
    converged_collapse_time,
    initial_mesh,
    lagrangian_boundary_collapse_time,
)
from sphmpi.diagnostics.rayleigh_plesset import rayleigh_collapse_time
from sphmpi.physics.eos import tait_density

R0 = 100e-6  # m
R_S = 5.0 * R0  # m
RHO0 = 1000.0  # kg/m^3
C0 = 1484.0  # m/s

T_C_5MPA = 1.93740e-6  # s, converged (see module docstring)
T_C_50MPA = 6.26270e-7  # s
OFFSET_5MPA = 0.316e-2  # t_c / t_Eq6 - 1
OFFSET_50MPA = 2.545e-2


def test_solution_samples_and_endpoints():
    sol = compressible_collapse(R0, 5e6, R_S, cells=100)
    assert sol.cells == 100
    assert sol.time[0] == 0.0 and sol.radius[0] == R0 and sol.velocity[0] == 0.0
    assert sol.radius[-1] == pytest.approx(0.1 * R0, rel=1e-15)
    assert sol.collapse_time == sol.time[-1]
    assert np.all(np.diff(sol.time) > 0.0)
    assert np.all(np.diff(sol.radius) <= 0.0)  # monotone collapse
    assert sol.time.shape == sol.radius.shape == sol.velocity.shape == (sol.steps + 1,)
    # the crossing lies inside the last step and the final state is past it
    assert sol.time[-2] < sol.collapse_time <= sol.state_time
    assert sol.node_radius[0] <= 0.1 * R0 < sol.radius[-2]
    # interpolation helpers
    assert sol.radius_at(0.0) == R0
    assert np.isnan(sol.radius_at(2.0 * sol.collapse_time))
    assert sol.velocity_at(sol.collapse_time) == pytest.approx(sol.velocity[-1])


def test_mass_conserved_exactly_and_energy_budget():
    p_inf = 50e6
    sol = compressible_collapse(R0, p_inf, R_S, cells=200)
    rho_init = float(tait_density(p_inf, RHO0, C0))
    assert sol.initial_density == pytest.approx(rho_init, rel=1e-15)
    r = sol.node_radius
    area = math.pi * (r[1:] ** 2 - r[:-1] ** 2)
    mass0 = rho_init * math.pi * (R_S**2 - R0**2)
    assert np.sum(sol.cell_density * area) == pytest.approx(mass0, rel=1e-12)
    assert np.sum(sol.cell_mass) == pytest.approx(mass0, rel=1e-12)
    # ... while the liquid did change its area (by -0.3%: the pressure peak that
    # builds up near the collapsing cavity compresses it), so the equality above
    # is not trivially the initial state
    area_change = np.sum(area) / (math.pi * (R_S**2 - R0**2)) - 1.0
    assert abs(area_change) > 1e-3
    assert np.all(np.diff(r) > 0.0)
    # compatible scheme: kinetic + internal + P_inf work + viscous dissipation
    # is conserved to the O(dt^2) leapfrog error
    assert sol.energy_error < 2e-5
    assert 0.0 <= sol.dissipated_energy


def test_collapse_time_converges_with_cells():
    times = [compressible_collapse(R0, 5e6, R_S, cells=n).collapse_time for n in (100, 200, 400)]
    d1, d2 = times[0] - times[1], times[1] - times[2]
    assert d1 > 0.0 and d2 > 0.0  # monotone, from above
    assert d1 / d2 > 2.5  # observed ~3.5 (order ~1.8)
    errors = [abs(t / T_C_5MPA - 1.0) for t in times]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 5e-5
    t_ext, err = _richardson(*times)
    assert err < 1e-4
    assert abs(t_ext / T_C_5MPA - 1.0) < max(err, 1e-5)


def test_richardson_recovers_power_law():
    t_star, c = 2.0e-6, 3.0e-7
    t_ext, err = _richardson(*(t_star + c * h**2 for h in (1.0, 0.5, 0.25)))
    assert t_ext == pytest.approx(t_star, rel=1e-12)
    assert err == pytest.approx(c * 0.25**2 / t_star, rel=1e-9)
    t_ext, err = _richardson(t_star, t_star * (1 + 1e-4), t_star)  # not converging
    assert t_ext == t_star and err == pytest.approx(1e-4, rel=1e-6)


def test_low_mach_limit_is_incompressible_eq6():
    p_inf = 5e6
    t_eq6 = rayleigh_collapse_time(R0, p_inf, RHO0, R_S)
    t_lag = lagrangian_boundary_collapse_time(R0, p_inf, RHO0, R_S)
    # Eq 6 with P_inf on the (slightly inward-moving) material surface: 0.072% faster
    assert t_lag / t_eq6 - 1.0 == pytest.approx(-7.23e-4, abs=1e-6)
    offsets = {}
    for factor in (1.0, 4.0, 10.0):
        sol = compressible_collapse(R0, p_inf, R_S, c0=factor * C0, cells=200)
        offsets[factor] = sol.collapse_time / t_lag - 1.0
    # Mach sqrt(P/rho)/c = 0.048 / 0.012 / 0.0048: measured 0.39% / 0.075% / 0.016%
    assert offsets[1.0] > offsets[4.0] > offsets[10.0] > 0.0
    assert offsets[10.0] < 3e-4
    t_fast = (1.0 + offsets[10.0]) * t_lag
    assert abs(t_fast / t_eq6 - 1.0) < 1e-3  # the brief's criterion (measured -0.052%)


@pytest.mark.parametrize(
    "p_inf, t_ref, offset_ref, notes_offset, notes_tol",
    [(5e6, T_C_5MPA, OFFSET_5MPA, 0.3e-2, 0.2e-2), (50e6, T_C_50MPA, OFFSET_50MPA, 2.6e-2, 0.5e-2)],
)
def test_offset_from_eq6_matches_notes(p_inf, t_ref, offset_ref, notes_offset, notes_tol):
    # 100/200/400 cells: ~0.2 s; the Richardson value is within ~1e-5 of the
    # 3200-cell one, i.e. 0.001 percentage points on the offset
    t_c, err = converged_collapse_time(R0, p_inf, R_S, cells=100)
    assert err < 1e-3
    assert t_c == pytest.approx(t_ref, rel=max(3.0 * err, 2e-5))
    offset = t_c / rayleigh_collapse_time(R0, p_inf, RHO0, R_S) - 1.0
    # our converged figure (tolerance: 10x the spread of the convergence study)
    assert offset == pytest.approx(offset_ref, abs=1e-4)
    # the notes' figure, quoted to 0.1 percentage points
    assert abs(offset - notes_offset) < notes_tol
    # Eq 6 with the initial (compressed) density instead of rho0 is slower by
    # sqrt(rho_init / rho0), leaving a smaller offset (0.20% / 1.47%)
    rho_init = float(tait_density(p_inf, RHO0, C0))
    offset_init = t_c / rayleigh_collapse_time(R0, p_inf, rho_init, R_S) - 1.0
    assert offset_init == pytest.approx((1.0 + offset) * math.sqrt(RHO0 / rho_init) - 1.0, rel=1e-9)
    assert 0.0 < offset_init < offset


def _linear_acoustic_wall_velocity(t, p_inf, r0, r_s, rho, c, modes=4000):
    """Wall velocity (m/s) of the linearised (fixed-geometry) problem, by Bessel modes.

    p' = p - P_inf solves the cylindrical wave equation with p' = -P_inf at r0,
    p' = 0 at r_s, p' = 0 and u = 0 at t = 0. With the static part
    w = ln(r_s/r)/ln(r_s/r0) and the Dirichlet modes psi_n(r) = J0(k r) Y0(k r0)
    - Y0(k r) J0(k r0), psi_n(r_s) = 0: p' = -P w + sum a_n psi_n cos(c k_n t),
    a_n = 2 P r0 psi_n'(r0) / (r_s^2 psi_n'(r_s)^2 - r0^2 psi_n'(r0)^2), and
    rho du/dt = -dp'/dr at r0 integrates to the expression below.
    """
    length = r_s - r0

    def det(k: float) -> float:
        return j0(k * r0) * y0(k * r_s) - y0(k * r0) * j0(k * r_s)

    ks = np.array([brentq(det, (n - 0.5) * math.pi / length, (n + 0.5) * math.pi / length,
                          xtol=1e-13) for n in range(1, modes + 1)])

    def dpsi(r: float) -> np.ndarray:
        return -ks * (j1(ks * r) * y0(ks * r0) - y1(ks * r) * j0(ks * r0))

    d0, ds = dpsi(r0), dpsi(r_s)
    weight = 2.0 * p_inf * r0 * d0 * d0 / (r_s**2 * ds**2 - r0**2 * d0**2)
    t = np.asarray(t, dtype=float)[:, None]
    return (-p_inf * t[:, 0] / (rho * r0 * math.log(r_s / r0))
            - np.sum(weight * np.sin(c * ks * t) / (rho * c * ks), axis=1))


def test_early_wall_motion_acoustics_and_mean_acceleration():
    # low driving pressure: Mach 0.007, the wall moves < 1% of R0 over 3 round trips
    p_inf = 1e5
    sol = compressible_collapse(R0, p_inf, R_S, cells=200, stop_fraction=0.97)
    t_rt = 2.0 * (R_S - R0) / C0  # acoustic round trip between the two surfaces
    u_scale = p_inf / (RHO0 * C0)  # acoustic velocity jump at the released surface
    # first round trip: the wall follows linear cylindrical acoustics (measured
    # within 0.001 P/(rho c)); the rarefaction launched at t = 0 first gives it
    # ~P/(rho c), then it accelerates
    t = np.linspace(0.05, 0.95, 37) * t_rt
    u_lin = _linear_acoustic_wall_velocity(t, p_inf, R0, R_S, RHO0, C0)
    assert np.max(np.abs(sol.velocity_at(t) - u_lin)) < 0.01 * u_scale
    assert sol.velocity_at(0.01 * t_rt) == pytest.approx(-u_scale, rel=0.05)  # -1.034
    # after the transient the wall accelerates on average like the incompressible
    # Rddot(0) = P/(rho R0 ln(R_S/R0)); the reflected waves arrive as steps at
    # multiples of t_rt, so average over whole round trips between mid-steps
    a0 = p_inf / (RHO0 * R0 * math.log(R_S / R0))
    t1, t2 = 0.5 * t_rt, 2.5 * t_rt
    a_mean = -(sol.velocity_at(t2) - sol.velocity_at(t1)) / (t2 - t1)
    a_lin = -np.diff(_linear_acoustic_wall_velocity(np.array([t1, t2]), p_inf, R0, R_S,
                                                    RHO0, C0))[0] / (t2 - t1)
    assert a_mean == pytest.approx(a0, rel=0.05)  # measured 1.025 a0
    assert a_mean == pytest.approx(a_lin, rel=0.01)  # measured 0.4% apart


def test_converged_collapse_time_warns_when_rtol_not_met():
    with pytest.warns(RuntimeWarning, match="only converged"):
        t_c, err = converged_collapse_time(R0, 50e6, R_S, cells=50, rtol=1e-9, max_cells=200)
    assert err > 1e-9
    assert t_c == pytest.approx(T_C_50MPA, rel=1e-3)


def test_initial_mesh_grading():
    r = initial_mesh(R0, R_S, 64, grading=16.0)
    widths = np.diff(r)
    assert r[0] == R0 and r[-1] == R_S and np.all(widths > 0.0)
    assert widths[-1] / widths[0] == pytest.approx(16.0, rel=0.05)
    assert np.allclose(np.diff(initial_mesh(R0, R_S, 8, grading=1.0)), (R_S - R0) / 8)


@pytest.mark.parametrize(
    "kwargs",
    [dict(r_outer=R0), dict(p_inf=0.0), dict(p_inf=-1.0), dict(cells=1),
     dict(stop_fraction=1.0), dict(cfl=0.0), dict(cfl=1.5), dict(c0=-1.0),
     dict(q_linear=-0.1), dict(cavity_radius=float("nan"))],
)
def test_rejects_unphysical_inputs(kwargs):
    args = dict(cavity_radius=R0, p_inf=5e6, r_outer=R_S) | kwargs
    with pytest.raises(ValueError):
        compressible_collapse(**args)


# ---------------------------------------------------------------------------
# Spherical geometry (the axisymmetric scene's reference)
# ---------------------------------------------------------------------------

SPHERE = dict(geometry="spherical")


def _shell_volumes(r: np.ndarray) -> np.ndarray:
    return 4.0 * math.pi / 3.0 * (r[1:] ** 3 - r[:-1] ** 3)


def test_spherical_mass_conserved_exactly_and_energy_budget():
    p_inf = 50e6
    sol = compressible_collapse(R0, p_inf, R_S, cells=200, **SPHERE)
    assert sol.geometry == "spherical"
    mass0 = float(tait_density(p_inf, RHO0, C0)) * 4.0 * math.pi / 3.0 * (R_S**3 - R0**3)
    vol = _shell_volumes(sol.node_radius)
    assert np.sum(sol.cell_density * vol) == pytest.approx(mass0, rel=1e-12)
    assert np.sum(sol.cell_mass) == pytest.approx(mass0, rel=1e-12)
    # the liquid was compressed by the collapse (by -0.08%), so the equality is not trivial
    assert np.sum(vol) / (4.0 * math.pi / 3.0 * (R_S**3 - R0**3)) - 1.0 < -5e-4
    # compatible scheme in the sphere too: kinetic + internal + P_inf work +
    # dissipation conserved to the leapfrog error (measured 1.6e-4)
    assert sol.energy_error < 3e-4
    assert 0.0 <= sol.dissipated_energy


def test_spherical_early_wall_motion_is_linear_acoustics():
    # p' = -P R0 / r behind the front r = R0 + c t is exact linear acoustics for the
    # sphere, so until the reflection from R_S returns the wall moves at
    # u = -P/(rho c) - P t/(rho R0); Mach 0.007, the wall moves < 0.2% of R0
    p_inf = 1e5
    sol = compressible_collapse(R0, p_inf, R_S, cells=200, stop_fraction=0.97, **SPHERE)
    t_rt = 2.0 * (R_S - R0) / C0
    t = np.linspace(0.05, 0.9, 35) * t_rt
    u_lin = -p_inf / (RHO0 * C0) - p_inf * t / (RHO0 * R0)
    # measured within 1.3e-3 (the non-linear terms, of the order of the wall's displacement)
    np.testing.assert_allclose(sol.velocity_at(t), u_lin, rtol=2e-3)
    # the jump at the release: 1.07 P/(rho c) at 0.01 t_rt, where u_lin = 1.08 P/(rho c)
    t_early = 0.01 * t_rt
    u_early = -p_inf / (RHO0 * C0) - p_inf * t_early / (RHO0 * R0)
    assert sol.velocity_at(t_early) == pytest.approx(u_early, rel=0.02)


def test_spherical_low_mach_limit_is_incompressible_rayleigh_plesset():
    p_inf = 5e6
    t_fixed = rayleigh_collapse_time(R0, p_inf, RHO0, R_S, geometry="spherical")
    t_lag = lagrangian_boundary_collapse_time(R0, p_inf, RHO0, R_S, **SPHERE)
    # P_inf on the inward-moving material surface: a little faster than at fixed R_S
    assert -1e-4 < t_lag / t_fixed - 1.0 < 0.0  # measured -2.8e-5
    offsets = {}
    for factor in (1.0, 4.0, 10.0):
        times = [compressible_collapse(R0, p_inf, R_S, c0=factor * C0, cells=n,
                                       **SPHERE).collapse_time for n in (100, 200, 400)]
        offsets[factor] = _richardson(*times)[0] / t_lag - 1.0
    # Mach 0.048 / 0.012 / 0.0048: measured +1.27% / +0.14% / +0.03%
    assert offsets[1.0] > offsets[4.0] > offsets[10.0] > 0.0
    assert offsets[10.0] < 5e-4


def test_spherical_collapse_at_5mpa_against_the_rayleigh_time():
    # the outer surface beyond acoustic reach (round trip 2.6 us > t_c at R_S = 20 R0):
    # the compressible collapse from rest at uniform pressure is faster than
    # Rayleigh's t(0.1 R0) = 0.99830 t_R by ~0.45 Mach (measured -2.17%)
    p_inf = 5e6
    t_rayleigh = rayleigh_collapse_time(R0, p_inf, RHO0, math.inf, geometry="spherical")
    t_c = {}
    for ratio, grading in ((20.0, 128.0), (40.0, 256.0)):
        times = [compressible_collapse(R0, p_inf, ratio * R0, cells=n, grading=grading,
                                       **SPHERE).collapse_time for n in (100, 200, 400)]
        t_c[ratio], err = _richardson(*times)
        assert err < 2e-3
    offset = t_c[20.0] / t_rayleigh - 1.0
    assert -0.025 < offset < -0.019
    # ... and no longer depends on R_S (measured 5e-6 apart)
    assert t_c[40.0] == pytest.approx(t_c[20.0], rel=5e-4)
    # it is close to the incompressible collapse with r_inf at the edge of the
    # rarefaction at collapse, R0 + c0 t_c = 19.7 R0 (measured 0.1% apart)
    r_edge = R0 + C0 * t_c[20.0]
    t_edge = rayleigh_collapse_time(R0, p_inf, RHO0, r_edge, geometry="spherical")
    assert t_c[20.0] == pytest.approx(t_edge, rel=5e-3)


def test_spherical_geometry_is_checked():
    with pytest.raises(ValueError, match="geometry must be one of"):
        compressible_collapse(R0, 5e6, R_S, cells=10, geometry="cylindrical")
    with pytest.raises(ValueError, match="geometry must be one of"):
        lagrangian_boundary_collapse_time(R0, 5e6, RHO0, R_S, geometry="axisymmetric")


def test_unbounded_outer_flow_in_the_sphere():
    """The outer surface as the boundary of the incompressible flow of an unbounded liquid:
    in the low-Mach limit the collapse is Rayleigh's t(0.1 R0) = 0.99830 t_R, whatever
    R_S; at c0 = 1484 m/s and 5 MPa, R_S = 5 R0, compressibility delays it (measured
    +1.86%); beyond acoustic reach (R_S = 20 R0) it is the collapse with P_inf at R_S."""
    p_inf = 5e6
    t_rayleigh = rayleigh_collapse_time(R0, p_inf, RHO0, math.inf, geometry="spherical")
    stiff = [compressible_collapse(R0, p_inf, R_S, c0=10.0 * C0, cells=n, outer="unbounded",
                                   **SPHERE).collapse_time for n in (100, 200, 400)]
    assert _richardson(*stiff)[0] == pytest.approx(t_rayleigh, rel=1e-3)
    sol = compressible_collapse(R0, p_inf, R_S, cells=200, outer="unbounded", **SPHERE)
    # the outer flow's kinetic energy 2 pi rho0 R^3 u^2 is in the budget
    assert sol.energy_error < 3e-4
    assert 0.01 < sol.collapse_time / t_rayleigh - 1.0 < 0.03
    far = {outer: compressible_collapse(R0, p_inf, 20 * R0, cells=200, grading=128.0,
                                        outer=outer, **SPHERE).collapse_time
           for outer in ("pressure", "unbounded")}
    assert far["unbounded"] == pytest.approx(far["pressure"], rel=1e-4)
    with pytest.raises(ValueError, match="spherical"):
        compressible_collapse(R0, p_inf, R_S, cells=10, outer="unbounded")
