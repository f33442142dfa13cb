"""The axisymmetric (r, z) operators near the axis (sphmpi.physics.axisymmetric).

A block of particles on the lattice next to the axis x = r = 0, with their mirror
images across it (x -> -x, v_r -> -v_r, as parallel.slabs makes them), and the planar
pair sums (numerics.rates.compute_rates) with the masses per radian: the continuity
equation with the hoop term must give the 3D divergence of an axisymmetric field, the
momentum equation the in-plane pressure gradient, both to the lattice's accuracy up to
the first row next to the axis.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sphmpi.config import ConfigError, load_config
from sphmpi.numerics.rates import compute_rates, update_eos
from sphmpi.physics.axisymmetric import (AXIS_BLEND, AXIS_MIN_RADIUS, apply_hoop_divergence,
                                         masses_per_radian, promote_diluted, ring_masses)
from sphmpi.physics.kernels import WENDLAND_C2, lattice_gradient_factor

DL = 5e-6
H = 1.3 * DL
SUPPORT = 2.0 * H
RHO = 1000.0
C = 8.0 * (100e-6) ** 2  # point sink: |v| = 8 m/s at 100 um [m^3/s / (4 pi)]


def block_with_axis_images(vx, vy, pob2=None):
    """16 x 24 particles at x = (i + 1/2) dL, y = 100 um + (k + 1/2) dL, their mirror
    images across x = 0, the half list, and the rates (drho, ax, ay) of the owned ones.
    ``vx``, ``vy``: callables of (x, y) [m/s]; ``pob2``: of (x, y) [Pa m^6/kg^2] (None:
    the Tait value of RHO)."""
    xs = (np.arange(16) + 0.5) * DL
    ys = 100e-6 + (np.arange(24) + 0.5) * DL
    gx, gy = np.meshgrid(xs, ys)
    x0, y0 = gx.ravel(), gy.ravel()
    n = x0.size
    x, y = np.r_[x0, -x0], np.r_[y0, y0]
    u, v = vx(x, y), vy(x, y)
    rho = np.full(2 * n, RHO)
    m = ring_masses(rho * DL * DL, x)
    mu = np.empty(2 * n)
    masses_per_radian(m, x, 2 * n, mu, AXIS_MIN_RADIUS * DL)
    p, b2, cs = np.empty(2 * n), np.empty(2 * n), np.empty(2 * n)
    update_eos(rho, p, b2, cs, 2 * n, RHO, 1484.0, RHO * 1484.0**2 / 7.0, -np.inf)
    if pob2 is not None:
        b2 = pob2(x, y)
    pairs = cKDTree(np.c_[x, y]).query_pairs(SUPPORT + 0.4 * DL, output_type="ndarray")
    pairs.sort(axis=1)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    start = np.zeros(2 * n + 1, np.int64)
    np.add.at(start, pairs[:, 0] + 1, 1)
    start = np.cumsum(start)
    ax, ay, drho = np.zeros(2 * n), np.zeros(2 * n), np.zeros(2 * n)
    pair_j = pairs[:, 1].astype(np.uint32)
    grad_scale = 1.0 / lattice_gradient_factor("wendland_c2", 1.3)
    # the owned particles first: the list's rows i >= n (the images) are empty, as the
    # solver's half list has none for ghosts
    start[n + 1:] = start[n]
    hoop, dvr = np.zeros(2 * n), np.zeros(2 * n)
    compute_rates(x, y, u, v, rho, b2, cs, mu, start, pair_j, 2 * n, WENDLAND_C2, H, SUPPORT,
                  0.1, 0.01, ax, ay, drho, grad_scale, 0.0, None, True, True, None, None, False,
                  hoop, dvr)
    planar = drho[:n].copy()
    apply_hoop_divergence(drho, x, rho, hoop, dvr, n, AXIS_BLEND * H)
    # rows away from the block's edges; every column from the axis on
    inner = (y0 > 100e-6 + 4 * DL) & (y0 < 100e-6 + 20 * DL) & (x0 < 12 * DL)
    return x0, y0, u[:n], planar, drho[:n], ax[:n], ay[:n], inner


def test_quiescent_liquid_next_to_the_axis_stays_at_rest():
    zero = lambda x, y: np.zeros_like(x)  # noqa: E731
    x, _, _, _, drho, ax, ay, inner = block_with_axis_images(zero, zero)
    scale = 5e6 / (RHO * DL)  # a pressure difference of P_inf over one spacing [m/s^2]
    assert np.all(drho[inner] == 0.0)
    assert np.abs(ax[inner]).max() < 1e-9 * scale
    assert np.abs(ay[inner]).max() < 1e-9 * scale
    assert np.any(inner & (x < DL))  # the row next to the axis is among them


def test_point_sink_flow_is_divergence_free_up_to_the_axis():
    """v = -C x / |x|^3 (a point sink below the block): incompressible in 3D, while its
    planar divergence is -v_r / r: the planar rate is +rho v_r / r, and the hoop term
    must cancel it."""
    r3 = lambda x, y: np.hypot(x, y) ** 3  # noqa: E731
    x, _, u, planar, drho, _, _, inner = block_with_axis_images(
        lambda x, y: -C * x / r3(x, y), lambda x, y: -C * y / r3(x, y))
    hoop = RHO * u / x  # rho v_r / r
    for col in range(4):  # the rows next to the axis, one by one
        sel = inner & np.isclose(x, (col + 0.5) * DL)
        np.testing.assert_allclose(planar[sel] / hoop[sel], 1.0, atol=0.01)
        assert np.abs(drho[sel] / hoop[sel]).max() < 0.01


def test_pressure_gradient_next_to_the_axis():
    """P = P_inf - K |x|^-4 (even in r): a = -grad P / rho = -4 K x / (rho |x|^6)."""
    k = 0.5 * RHO * C**2 * 1e4
    x, y, _, _, _, ax, ay, inner = block_with_axis_images(
        lambda x, y: np.zeros_like(x), lambda x, y: np.zeros_like(x),
        lambda x, y: (5e6 - k / np.hypot(x, y) ** 4) / RHO**2)
    r6 = np.hypot(x, y) ** 6
    np.testing.assert_allclose(ax[inner], -4 * k * x[inner] / (RHO * r6[inner]), rtol=0.01)
    np.testing.assert_allclose(ay[inner], -4 * k * y[inner] / (RHO * r6[inner]), rtol=0.01)


@pytest.mark.parametrize("sets, words", [
    (["scene.symmetry=none"], "scene.symmetry"),
    (["scene.standoff=1.0", "sph.wall=adami"], "mirror wall"),
    (["scene.fine_radius=2.0"], "planar only"),
])
def test_axisymmetric_scene_rules(sets, words):
    with pytest.raises(ConfigError, match=words):
        load_config(None, ["scene.geometry=axisymmetric", *sets])


def test_ring_masses_and_masses_per_radian_invert():
    x = np.array([0.5, 1.5, -2.5]) * DL
    planar = np.full(3, RHO * DL * DL)
    m = ring_masses(planar, x)
    np.testing.assert_allclose(m, 2 * np.pi * np.abs(x) * planar)
    mu = np.empty(3)
    masses_per_radian(m, x, 3, mu)
    np.testing.assert_allclose(mu, planar)


@pytest.mark.mpi
@pytest.mark.slow
def test_one_and_two_ranks_give_the_same_axisymmetric_run(tmp_path):
    """The free spherical collapse in unbounded liquid at R0/dL 20 over its first 1.22 us
    on 1 and 2 ranks, into the stage where the diluted rings near the cavity take the
    coarse level's h: the outer flow's sink strength is a sum over ranks."""
    import subprocess
    import sys
    from pathlib import Path

    import xarray as xr

    mpiexec = Path(sys.executable).parent / "mpiexec"
    # balance by work: the cuts by measured time follow the machine's load, and a cut
    # moves the round-off, which a ring's level threshold and the void grid can turn
    # into a step of their own late in the collapse
    sets = ["scene.geometry=axisymmetric", "scene.standoff=none", "scene.resolution=20",
            "scene.boundary=unbounded", "time.t_end=1.22e-6", "parallel.balance=work"]
    for n in (1, 2):
        cmd = [str(mpiexec), "-n", str(n), sys.executable, "-m", "sphmpi.cli", "run",
               "--out", str(tmp_path / f"n{n}")]
        for s in sets:
            cmd += ["--set", s]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
    a = xr.open_dataset(tmp_path / "n1" / "timeseries.nc")
    b = xr.open_dataset(tmp_path / "n2" / "timeseries.nc")
    assert a.sizes["time"] == b.sizes["time"] >= 20
    assert a["equivalent_radius"].values[-1] < 0.5 * 100e-6  # rings diluted past 1.5 dL^2
    for name in ("equivalent_radius", "kinetic_energy", "max_speed", "min_density",
                 "max_density", "liquid_mass"):
        x, y = a[name].values, b[name].values
        assert np.max(np.abs(x - y)) <= 1e-8 * np.max(np.abs(x)), name
    # the ring masses add up to the liquid's density times the shell's volume,
    # 4/3 pi (R_S^3 - R0^3) with R_S = 5 R0: the whole sphere, not a mass per depth
    from sphmpi.physics.eos import tait_density
    shell = 4.0 / 3.0 * np.pi * ((5 * 100e-6) ** 3 - (100e-6) ** 3)
    expected = float(tait_density(5e6, 1000.0, 1484.0)) * shell
    assert a["liquid_mass"].values[0] == pytest.approx(expected, rel=0.02)


def test_wall_force_of_a_uniform_excess_is_the_disc_area_times_it():
    """The wall line from the axis out to R, staggered at (k + 1/2) dr: an excess dp
    over every point pushes on the wall disc with F = dp pi R^2 [N] (midpoint rule,
    exact for the annuli)."""
    from sphmpi.diagnostics.wall_load import WallLoad

    dr, n, dp, p_inf = 2.5e-6, 120, 3e6, 5e6
    radii = (np.arange(n) + 0.5) * dr
    load = WallLoad(p_inf, 0.1, dr, True, n, annulus_radii=radii)
    load.add([0.0], [p_inf], np.full((1, n), p_inf + dp))
    assert load.last_force == pytest.approx(dp * np.pi * (n * dr) ** 2, rel=1e-12)


def test_probe_mean_weighs_the_points_by_their_rings():
    from sphmpi.diagnostics.probes import mean_probe_pressure

    wsum = np.ones((1, 2))
    pw = np.array([[1.0, 3.0]])  # Shepard pressures 1 and 3 Pa at r = 1 and 3
    assert mean_probe_pressure(wsum, pw)[0] == pytest.approx(2.0)
    assert mean_probe_pressure(wsum, pw, np.array([1.0, 3.0]))[0] == pytest.approx(2.5)


def test_campaign_cube_carries_the_spheres_units(tmp_path):
    """A one-case axisymmetric campaign (and its no-wall reference) at R0/dL 10: the cube
    writes the wall force in N and the spherical reference time."""
    import subprocess
    import sys

    import xarray as xr

    toml = tmp_path / "axi.toml"
    toml.write_text('[campaign]\nname = "axi"\ndescription = "units"\nranks = 1\n'
                    "standoff = [1.0]\np_inf = [5e6]\nresolution = [10]\n\n"
                    '[scene]\ngeometry = "axisymmetric"\n\n[time]\nt_end = 3e-7\n')
    r = subprocess.run([sys.executable, "-m", "sphmpi.cli", "campaign", "run", str(toml),
                        "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    ds = xr.open_dataset(tmp_path / "out" / "cube.nc")
    assert ds["peak_wall_force"].attrs["units"] == "N"
    assert ds["wall_force"].attrs["units"] == "N"
    assert ds["peak_wall_force_reference"].attrs["units"] == "N"
    assert "spherical" in ds["rayleigh_plesset_collapse_time"].attrs["long_name"]
    assert "spherical" in ds["equivalent_radius_ratio"].attrs["long_name"]
    assert ds.attrs["scene_geometry"] == "axisymmetric"
    assert "void volume" in ds["collapse_time"].attrs["long_name"]
    assert "spherical cavity" in ds.attrs["title"]


def _linear_stretch(a):
    """v_r = a r, v_z = -2 a (z - 100 um): divergence-free in 3D ((1/r) d(r v_r)/dr = 2a)."""
    return (lambda x, y: a * x), (lambda x, y: -2.0 * a * (y - 100e-6))


def test_uniform_stretch_is_divergence_free_up_to_the_axis():
    """v_r linear in r: the blend of v_r / r into dv_r/dr next to the axis gives v_r / r."""
    a = 1e5  # [1/s]
    x, _, _, _, drho, _, _, inner = block_with_axis_images(*_linear_stretch(a))
    assert np.abs(drho[inner]).max() < 0.01 * RHO * a
    assert np.any(inner & (x < AXIS_BLEND * H))  # the blended rows are among them


def test_diluted_liquid_takes_the_coarse_level():
    # rings at 1 m from the axis with rho = 1: mu / rho = m / (2 pi) [m^2]
    m = 2.0 * np.pi * np.array([1.0, 1.6, 1.6, 2.0, 1.2, 1.0])
    x = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.5])  # the last ring is nearer the axis
    rho = np.ones(6)
    kind = np.array([0, 0, 2, 0, 0, 0], np.int8)  # LIQUID, LIQUID, WALL, LIQUID, ...
    level = np.array([0, 0, 0, 1, 0, 0], np.int8)
    assert promote_diluted(m, x, rho, kind, level, 6, 1.5, 0.0) == 2
    assert level.tolist() == [0, 1, 0, 1, 0, 1]  # liquid past the limit; a level stays
    level[5] = 0  # with r_min = 0.8 m the ring at 0.5 m weighs as one at 0.8 m: 1.25 m^2
    assert promote_diluted(m, x, rho, kind, level, 6, 1.5, 0.8) == 0


def test_free_spherical_collapse_follows_rayleigh_plesset(tmp_path):
    """R0/dL 40, 5 MPa, R_S = 5 R0: the collapse completes, its t_c within 1.5% of the
    spherical Rayleigh-Plesset equation at R_S and R_eq(t) within 1% R0 of it to 0.2 R0."""
    from sphmpi.diagnostics.rayleigh_plesset import solve_rayleigh_plesset
    from sphmpi.solver import Simulation

    cfg = load_config(None, ["scene.geometry=axisymmetric", "scene.standoff=none",
                             "scene.resolution=40", f"output.dir={tmp_path}"])
    sim = Simulation(cfg)
    summary = sim.run()
    assert summary["status"] == "done", summary["message"]
    assert summary["units"]["peak_wall_force"] == "N"  # the whole wall's, not per depth
    r0 = cfg.scene.cavity_radius
    sol = solve_rayleigh_plesset(r0, cfg.scene.p_inf, cfg.sph.rho0, sim.geo.liquid_radius,
                                 geometry="spherical")
    assert summary["collapse_time"] == pytest.approx(sol.collapse_time, rel=0.015)
    series = sim.series_arrays()
    t, r_eq = series["time"], series["equivalent_radius"]
    ref = sol.radius_at(np.minimum(t, sol.collapse_time))
    upto = (t < sol.collapse_time) & (ref >= 0.2 * r0)
    assert np.sqrt(np.mean(((r_eq[upto] - ref[upto]) / r0) ** 2)) < 0.01


def test_collapse_time_near_a_wall_is_the_first_volume_minimum():
    """The sphere's t_c is R_eq = 0.1 R0 (a void volume of 0.1%) or, for a cavity that
    rebounds first (pierced by its jet near a wall), the time of its first minimum."""
    from sphmpi.diagnostics.collapse import series_collapse_time

    r0 = 100e-6
    t = np.linspace(0.0, 2e-6, 201)
    pierced = r0 * (0.15 + 0.85 * np.abs(t - 1.3e-6) / 1.3e-6)  # lowest 0.15 R0 at 1.3 us
    series = {"time": t, "equivalent_radius": pierced, "void_area": pierced ** 2}
    assert series_collapse_time(series, axisymmetric=True) == pytest.approx(1.3e-6)
    # the planar scene keeps its area rule: 0.15^2 of the area is never reached
    assert np.isnan(series_collapse_time(series, axisymmetric=False))
    spherical = r0 * np.maximum(1.0 - t / 1.2e-6, 0.0) ** 0.4 + 1e-9  # through 0.1 R0
    series = {"time": t, "equivalent_radius": spherical, "void_area": spherical ** 2}
    crossing = 1.2e-6 * (1.0 - 0.1 ** 2.5)  # R_eq = 0.1 R0
    assert series_collapse_time(series, axisymmetric=True) == pytest.approx(crossing, rel=1e-3)


def test_resume_continues_the_axisymmetric_run_bit_for_bit(tmp_path):
    """Killed at step 400 of the free collapse in unbounded liquid (R0/dL 20), after rings
    have taken level 1 and after its checkpoint at step 350, and resumed: the same run as
    one left alone (the outer flow's sink strength is checkpointed)."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    import xarray as xr

    sphmpi = [sys.executable, "-m", "sphmpi.cli", "run"]
    sets = []
    for s in ("scene.geometry=axisymmetric", "scene.standoff=none", "scene.resolution=20",
              "scene.boundary=unbounded", "time.t_end=1.22e-6",
              "output.checkpoint_every=350"):
        sets += ["--set", s]
    ref, cut = tmp_path / "reference", tmp_path / "resumed"
    r = subprocess.run([*sphmpi, "--out", str(ref), *sets], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([*sphmpi, "--out", str(cut), *sets], capture_output=True, text=True,
                       timeout=600, env={**os.environ, "SPHMPI_FAULT": "0:400"})
    assert r.returncode != 0 and not (cut / "summary.json").exists()
    r = subprocess.run([*sphmpi, "--resume", str(cut)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert "resumed from" in r.stderr and "at step 350" in r.stderr
    a = json.loads(Path(ref / "summary.json").read_text())
    b = json.loads(Path(cut / "summary.json").read_text())
    assert a["n_steps"] > 400 and a["n_steps"] == b["n_steps"]
    assert a["final_time"] == b["final_time"]
    with xr.open_dataset(ref / "timeseries.nc") as x, xr.open_dataset(cut / "timeseries.nc") as y:
        assert x["equivalent_radius"].values[-1] < 0.6 * 100e-6  # past the first promotions
        for name in x.data_vars:
            np.testing.assert_array_equal(x[name].values, y[name].values, err_msg=name)


@pytest.mark.parametrize("wall", [False, True])
def test_outer_flow_fit_recovers_the_sinks_acceleration(wall):
    """Liquid in a band at R_S with the pressure of the outer potential flow,
    p = P_inf - rho0 (dQ/dt phi1 + Q^2 |g|^2 / 2) (sink, and image below a wall at
    z = -gamma R0): the fit gives dQ/dt back, and ring particles set from it carry
    v = Q g and the density of that pressure."""
    from sphmpi.physics.eos import liquid_pressure, tait_b
    from sphmpi.scene.boundary import outer_flow_fit_sums, set_outer_flow
    from sphmpi.scene.particles import FARFIELD, LIQUID

    r0, p_inf, rho0, b = 100e-6, 5e6, 1000.0, tait_b(1000.0, 1484.0)
    image_y = -3.0 * r0 if wall else 0.0
    q, qdot = 2.0e-7, 3.0e-1  # [m^3/s], [m^3/s^2]
    angle = np.linspace(0.05, np.pi - 0.05, 40)
    radius = np.r_[np.full(40, 4.9 * r0), np.full(40, 5.1 * r0)]
    x, y = radius * np.sin(np.r_[angle, angle]), radius * np.cos(np.r_[angle, angle])
    kind = np.r_[np.full(40, LIQUID), np.full(40, FARFIELD)].astype(np.int8)
    d1 = np.hypot(x, y)
    d2 = np.hypot(x, y - image_y)
    phi1 = (1.0 / d1 + (1.0 / d2 if wall else 0.0)) / (4.0 * np.pi)
    gx = -(x / d1**3 + (x / d2**3 if wall else 0.0)) / (4.0 * np.pi)
    gy = -(y / d1**3 + ((y - image_y) / d2**3 if wall else 0.0)) / (4.0 * np.pi)
    p = p_inf - rho0 * (qdot * phi1 + 0.5 * q * q * (gx**2 + gy**2))
    num, den = outer_flow_fit_sums(x, y, p, kind, 80, 4.8 * r0, 5.0 * r0, image_y, wall, q,
                                   p_inf, rho0)
    assert num / den == pytest.approx(qdot, rel=1e-9)
    vx, vy, rho = np.zeros(80), np.zeros(80), np.full(80, rho0)
    set_outer_flow(x, y, vx, vy, rho, kind, 80, q, qdot, image_y, wall, p_inf, rho0, b)
    ring = kind == FARFIELD
    np.testing.assert_allclose(vx[ring], q * gx[ring], rtol=1e-12)
    np.testing.assert_allclose(vy[ring], q * gy[ring], rtol=1e-12)
    ring_p = [liquid_pressure(r, rho0, b, -np.inf) for r in rho[ring]]
    np.testing.assert_allclose(ring_p, p[ring], rtol=1e-9)
    assert np.all(rho[~ring] == rho0)  # the liquid's densities are left as they are


def test_unbounded_outer_flow_is_for_the_sphere_only():
    with pytest.raises(ConfigError, match="axisymmetric"):
        load_config(None, ["scene.boundary=unbounded"])
    cfg = load_config(None, ["scene.geometry=axisymmetric", "scene.boundary=unbounded"])
    assert cfg.scene.boundary == "unbounded"


def test_free_spherical_collapse_in_unbounded_liquid_follows_rayleigh(tmp_path):
    """R0/dL 40, 5 MPa, the liquid beyond R_S = 5 R0 as the unbounded outer flow: t_c
    within 1.5% of Rayleigh's t(R = 0.1 R0) = 0.99830 x 0.91468 R0 sqrt(rho/P_inf) =
    1.2914 us, and R_eq(t) within 2% R0 (RMS) of the spherical Rayleigh-Plesset curve
    with P_inf at infinity down to 0.2 R0; P_inf at R_S instead collapses 8% sooner."""
    import math

    from sphmpi.diagnostics.rayleigh_plesset import rayleigh_collapse_time, solve_rayleigh_plesset
    from sphmpi.solver import Simulation

    cfg = load_config(None, ["scene.geometry=axisymmetric", "scene.standoff=none",
                             "scene.resolution=40", "scene.boundary=unbounded",
                             f"output.dir={tmp_path}"])
    sim = Simulation(cfg)
    summary = sim.run()
    assert summary["status"] == "done", summary["message"]
    r0, p_inf, rho = cfg.scene.cavity_radius, cfg.scene.p_inf, cfg.sph.rho0
    assert summary["rayleigh_plesset_collapse_time"] == pytest.approx(1.2914e-6, rel=1e-4)
    assert summary["collapse_time"] == pytest.approx(1.2914e-6, rel=0.015)
    at_r_s = rayleigh_collapse_time(r0, p_inf, rho, 5 * r0, geometry="spherical")
    assert at_r_s < 0.93 * summary["collapse_time"]
    sol = solve_rayleigh_plesset(r0, p_inf, rho, math.inf, geometry="spherical")
    series = sim.series_arrays()
    t, r_eq = series["time"], series["equivalent_radius"]
    ref = sol.radius_at(np.minimum(t, sol.collapse_time))
    upto = (t < sol.collapse_time) & (ref >= 0.2 * r0)
    assert np.sqrt(np.mean(((r_eq[upto] - ref[upto]) / r0) ** 2)) < 0.02
