"""The jet speed: the liquid's Shepard-interpolated -v_y on the axis inside the cavity.

- the axis points lie on x = 0 inside the initial cavity, above the wall, staggered;
- a liquid moving down at U everywhere gives U (the interpolant is exact for a
  uniform field), however the particles are jittered;
- one fast particle among liquid at rest moves the jet by its kernel share only,
  not to its own speed (the noise that a single-particle maximum reports);
- points in the cavity (liquid weight below 0.5) do not count;
- mirror images give the sums of the particles they stand for: across x = const with
  the source's v_y, across y = const with it reversed.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_particles

from sphmpi.config import load_config
from sphmpi.diagnostics.probes import (JET_MIN_LIQUID_WEIGHT, jet_speed, liquid_shepard_sums,
                                       make_probe_grids)
from sphmpi.numerics.neighbours import build_neighbour_list
from sphmpi.physics.eos import tait_b
from sphmpi.scene.geometry import scene_geometry

U = 250.0  # m/s


def _scene(sets: list[str]):
    cfg = load_config(overrides=["scene.resolution=20", *sets])
    geo = scene_geometry(cfg)
    return cfg, geo, make_probe_grids(geo, cfg.mirror_planes)


def _axis_sums(cfg, geo, g, ps, image_of=None):
    """(wsum, vw) at the axis points over the particles ``ps``."""
    grid = build_neighbour_list(ps, geo.support, geo.skin, sort=False).grid
    wsum, vw = np.zeros(len(g.axis_y)), np.zeros(len(g.axis_y))
    liquid_shepard_sums(g.axis_x, g.axis_y, ps.x, ps.y, ps.m, ps.rho, ps.kind,
                        np.arange(ps.n_total) if image_of is None else image_of,
                        grid.cell_start, grid.cell_index, grid.x0, grid.y0, grid.size,
                        grid.ncx, grid.ncy, geo.kernel_code, geo.h, geo.support, cfg.sph.rho0,
                        tait_b(cfg.sph.rho0, cfg.sph.c0), wsum, vw, None, 0.0, g.axis_rows,
                        g.axis_spacing, -np.inf, ps.vy)
    return wsum, vw


def _liquid_block(geo, x_range, y_range, seed=3):
    """Liquid on a jittered lattice of the scene's spacing over the given ranges [m]."""
    rng = np.random.default_rng(seed)
    dl = geo.dl
    gx, gy = np.meshgrid(np.arange(*x_range, dl), np.arange(*y_range, dl))
    x = gx.ravel() + rng.uniform(-0.2, 0.2, gx.size) * dl
    y = gy.ravel() + rng.uniform(-0.2, 0.2, gy.size) * dl
    return x, y, rng.uniform(990.0, 1010.0, len(x))


@pytest.mark.parametrize("sets", [[], ["scene.standoff=0.6"],
                                  ["scene.standoff=none", "scene.symmetry=quarter"]])
def test_axis_points_lie_on_the_axis_inside_the_cavity(sets: list[str]) -> None:
    cfg, geo, g = _scene(sets)
    r0 = geo.cavity_radius
    assert len(g.axis_y) > 0 and np.all(g.axis_x == 0.0)
    assert np.all(np.abs(g.axis_y) < r0) and np.all(g.axis_y > geo.wall_y)
    np.testing.assert_allclose(np.diff(g.axis_y), 0.5 * geo.dl, rtol=1e-9)
    assert np.array_equal(g.axis_rows, np.arange(len(g.axis_y) + 1))
    assert not np.any(g.axis_y == 0.0)  # staggered: the halves of a mirror are exact
    if "y" in cfg.mirror_planes:
        assert np.all(g.axis_y > 0)
    elif geo.wall_y < -r0:
        assert len(g.axis_y) == 2 * int(np.ceil(r0 / (0.5 * geo.dl)))


def test_uniform_downward_liquid_gives_its_speed() -> None:
    cfg, geo, g = _scene([])
    r0, reach = geo.cavity_radius, geo.support + geo.dl
    x, y, rho = _liquid_block(geo, (-reach, reach), (-r0 - reach, r0 + reach))
    ps = make_particles(x, y, vy=np.full(len(x), -U), rho=rho, dl=geo.dl)
    wsum, vw = _axis_sums(cfg, geo, g, ps)
    assert np.all(wsum > JET_MIN_LIQUID_WEIGHT)
    np.testing.assert_allclose(vw / wsum, U, rtol=1e-12)
    assert jet_speed(wsum, vw) == pytest.approx(U, rel=1e-12)


def test_one_fast_particle_moves_the_jet_by_its_kernel_share() -> None:
    cfg, geo, g = _scene([])
    r0, reach = geo.cavity_radius, geo.support + geo.dl
    x, y, rho = _liquid_block(geo, (-reach, reach), (-r0 - reach, r0 + reach))
    vy = np.zeros(len(x))
    fast = int(np.argmin(np.hypot(x, y - 0.3 * r0)))
    vy[fast] = -10.0 * U
    ps = make_particles(x, y, vy=vy, rho=rho, dl=geo.dl)
    wsum, vw = _axis_sums(cfg, geo, g, ps)
    jet = jet_speed(wsum, vw)
    assert 0.0 < jet < 0.5 * 10.0 * U
    # the largest share: the particle's (m/rho) W at its nearest axis point, over wsum
    assert jet == pytest.approx(float((vw / wsum).max()), rel=1e-12)


def test_points_in_the_cavity_do_not_count() -> None:
    cfg, geo, g = _scene([])
    r0, reach = geo.cavity_radius, geo.support + geo.dl
    # liquid only above the cavity's top, moving down; fast "spray" of one particle
    # alone inside the cavity, whose own weight stays below the liquid threshold
    x, y, rho = _liquid_block(geo, (-reach, reach), (0.5 * r0, r0 + reach))
    vy = np.full(len(x), -U)
    x = np.append(x, 0.0)
    y = np.append(y, -0.5 * r0)
    vy = np.append(vy, -20.0 * U)
    ps = make_particles(x, y, vy=vy, rho=np.append(rho, 1000.0), dl=geo.dl)
    wsum, vw = _axis_sums(cfg, geo, g, ps)
    below = g.axis_y < 0.0
    assert np.all(wsum[below] < JET_MIN_LIQUID_WEIGHT) and np.any(wsum[below] > 0.0)
    assert jet_speed(wsum, vw) == pytest.approx(U, rel=1e-12)
    assert jet_speed(np.zeros(3), np.ones(3)) == 0.0  # no liquid on the axis: no jet


@pytest.mark.parametrize("flip", ["x", "y"])
def test_mirror_images_give_the_sums_of_the_particles_they_image(flip: str) -> None:
    cfg, geo, g = _scene([])
    r0, reach = geo.cavity_radius, geo.support + geo.dl
    rng = np.random.default_rng(5)
    if flip == "x":  # owned at x > 0, images at -x with the source's v_y
        x, y, rho = _liquid_block(geo, (0.5 * geo.dl, reach), (-r0, r0))
        xi, yi = -x, y
    else:  # owned at y > 0, images at -y with v_y reversed
        x, y, rho = _liquid_block(geo, (-reach, reach), (0.25 * geo.dl, r0))
        xi, yi = x, -y
    vy = rng.uniform(-2.0 * U, U, len(x))
    vyi = vy if flip == "x" else -vy
    n = len(x)
    full = make_particles(np.concatenate([x, xi]), np.concatenate([y, yi]),
                          vy=np.concatenate([vy, vyi]), rho=np.concatenate([rho, rho]),
                          dl=geo.dl)
    # the same positions, the images' v_y and rho not set: they come from their sources
    images = make_particles(np.concatenate([x, xi]), np.concatenate([y, yi]),
                            vy=np.concatenate([vy, np.full(n, np.nan)]),
                            rho=np.concatenate([rho, np.full(n, np.nan)]), dl=geo.dl,
                            n_local=n)
    images.m[n:] = images.m[:n]
    image_of = np.concatenate([np.arange(n), np.arange(n)])
    w_full, v_full = _axis_sums(cfg, geo, g, full)
    w_img, v_img = _axis_sums(cfg, geo, g, images, image_of)
    assert np.any(w_full > JET_MIN_LIQUID_WEIGHT)
    np.testing.assert_allclose(w_img, w_full, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v_img, v_full, rtol=1e-12, atol=1e-9 * U)

