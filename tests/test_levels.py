"""Two resolution levels (scene.fine_radius): layout, pair list, rates, interpolation,
and the collapse against the uniform scene and the Rayleigh-Plesset equation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import make_particles
from sphmpi.config import (AUTO_FINE_RADIUS, Config, ConfigError, estimated_particles,
                           load_config)
from sphmpi.diagnostics.probes import fluid_fraction_at_points, liquid_shepard_sums
from sphmpi.numerics.neighbours import (_candidate_bound, _index_sorted, build_neighbour_list,
                                       list_is_stale, list_radii, make_grid,
                                       max_displacement2, near_coarse_cells,
                                       sort_owned_by_cell)
from sphmpi.numerics.rates import compute_rates, pair_class_constants, update_eos
from sphmpi.physics.eos import tait_b
from sphmpi.physics.kernels import KERNEL_CODES, PAIR_CLASS_SCALE, kernel_w
from sphmpi.scene.geometry import build_particles, scene_geometry
from sphmpi.scene.particles import LIQUID, WALL
from sphmpi.solver import Simulation
from test_neighbours import (SKIN, SUPPORT, _brute_force_pairs, _cloud, _collapse_like_motion,
                            _list_pairs)

WENDLAND = KERNEL_CODES["wendland_c2"]


def _with_levels(ps, seed: int, layout: str = "mixed"):
    """Random levels ("mixed": every cell near a coarse particle, two-cell stencils
    everywhere) or coarse beyond x = 3e-5 m ("split": one-cell stencils on the left)."""
    if layout == "mixed":
        ps.level[:] = np.random.default_rng(seed).integers(0, 2, ps.n_total)
    else:
        ps.level[:] = ps.x > 3e-5
    return ps


def _brute_force_level_pairs(ps, radius=None) -> set[tuple[int, int]]:
    """Pairs within the radius of their class (radius[t]; default the list radii,
    list_radii), from the single-radius brute force."""
    radius = list_radii(SUPPORT, SKIN) if radius is None else radius
    lev = dict(zip(ps.pid.tolist(), ps.level.tolist()))
    wide = _brute_force_pairs(ps.x, ps.y, ps.kind, ps.pid, ps.n_local, radius[2])
    pos = {int(p): (ps.x[i], ps.y[i]) for i, p in enumerate(ps.pid)}
    out = set()
    for a, b in wide:
        r = math.dist(pos[a], pos[b])
        if r < radius[lev[a] + lev[b]]:
            out.add((a, b))
    return out


@pytest.mark.parametrize("layout", ["mixed", "split"])
def test_stale_test_with_levels_never_misses_a_pair(layout: str) -> None:
    """With two levels, list_is_stale False => every pair within its class's support
    at the moved positions is in the old list (the fine particles' motion cells, and
    the coarse ones' against everyone's on the wider cells), for the motions of
    test_neighbours._collapse_like_motion (gentler strains: the coarse cells are
    wider); some trials kept beyond the skin, some stale for the relative test
    alone."""
    supports = tuple(SUPPORT * c for c in PAIR_CLASS_SCALE)
    rng = np.random.default_rng(12)
    kept_beyond_skin = stale_by_relative_test = kept = 0
    for trial in range(120):
        ps = _with_levels(_cloud(300 + trial, 500, 60, kinds=(LIQUID, WALL)), trial, layout)
        nl = build_neighbour_list(ps, SUPPORT, SKIN, refined=True)
        assert nl.coarse_motion is not None
        old = {(min(int(ps.pid[i]), int(ps.pid[j])), max(int(ps.pid[i]), int(ps.pid[j])))
               for i, j in _list_pairs(ps, nl)}
        _collapse_like_motion(ps, rng, trial, strains=(0.001, 0.005, 0.02))
        d2 = max_displacement2(ps.x, ps.y, ps.xb, ps.yb, ps.n_total)
        if list_is_stale(ps, nl, SKIN):
            stale_by_relative_test += d2 <= nl.max_motion**2
            continue
        now = _brute_force_level_pairs(ps, supports)
        assert now <= old, f"trial {trial}: {len(now - old)} pairs missed"
        kept += 1
        kept_beyond_skin += d2 > SKIN**2
    assert kept >= 10 and kept_beyond_skin >= 2, (kept, kept_beyond_skin)
    assert stale_by_relative_test >= 10, stale_by_relative_test


@pytest.mark.parametrize("sort", [True, False])
@pytest.mark.parametrize(("seed", "n_ghost", "layout"),
                         [(1, 0, "mixed"), (2, 150, "mixed"), (3, 300, "mixed"),
                          (4, 0, "split"), (5, 200, "split")])
def test_level_pair_list_equals_brute_force(seed: int, n_ghost: int, layout: str,
                                            sort: bool) -> None:
    ps = _with_levels(_cloud(seed, 700, n_ghost), seed, layout)
    expected = _brute_force_level_pairs(ps)
    nl = build_neighbour_list(ps, SUPPORT, SKIN, sort=sort, refined=True)
    assert nl.radius == pytest.approx(2 * SUPPORT + SKIN)  # the largest (coarse pairs)
    assert nl.grid.size == pytest.approx(SUPPORT + SKIN) and nl.grid.near is not None
    pairs = _list_pairs(ps, nl)
    got = [(min(int(ps.pid[i]), int(ps.pid[j])), max(int(ps.pid[i]), int(ps.pid[j])))
           for i, j in pairs]
    assert len(set(got)) == len(got)
    assert set(got) == expected
    classes = {ps.level[i] + ps.level[j] for i, j in pairs}
    assert classes == {0, 1, 2}  # every pair class is exercised
    if layout == "split":  # both stencil widths are
        assert 0 < nl.grid.near.mean() < 0.8


@pytest.mark.parametrize(("seed", "n_ghost", "layout"),
                         [(1, 0, "mixed"), (2, 150, "split"), (3, 300, "split")])
def test_near_flags_and_candidate_bound_equal_their_definitions(seed: int, n_ghost: int,
                                                                layout: str) -> None:
    """near_coarse_cells flags exactly the cells within two (in x and y) of a cell with a
    coarse particle; _candidate_bound equals the count of candidates the sorted build
    visits, particle by particle (it sizes the build's buffer: no slack for a miss)."""
    ps = _with_levels(_cloud(seed, 700, n_ghost), seed, layout)
    sort_owned_by_cell(ps, SUPPORT + SKIN, refined=True)
    grid, cells = make_grid(ps, SUPPORT + SKIN, 2)
    ncx, ncy, n, nl = grid.ncx, grid.ncy, ps.n_total, ps.n_local
    near = np.empty(ncx * ncy, dtype=np.uint8)
    near_coarse_cells(cells, ps.level, n, ncx, ncy, near)
    coarse = {(c % ncx, c // ncx) for c in cells[ps.level[:n] > 0]}
    expected = [any(abs(cx - bx) <= 2 and abs(cy - by) <= 2 for bx, by in coarse)
                for cy in range(ncy) for cx in range(ncx)]
    assert np.array_equal(near.astype(bool), expected) and 0 < near.mean() < 1
    _, _, ostart, gstart, _ = _index_sorted(cells, n, nl, ncx * ncy)
    visited = 0
    for i in range(nl):  # the candidates of _half_list_sorted's row i
        c = int(cells[i])
        w = 2 if near[c] else 1
        visited += ostart[c + w + 1] - (i + 1)
        for dy in range(1, w + 1):
            visited += ostart[c + dy * ncx + w + 1] - ostart[c + dy * ncx - w]
        for dy in range(-w, w + 1):
            if 0 <= c // ncx + dy < ncy:
                c0 = c + dy * ncx
                visited += gstart[c0 + w + 1] - gstart[max(c0 - w, 0)]
    assert _candidate_bound(cells, nl, ostart, gstart, ncx, ncy, near) == visited > 0


def _rates(ps, nl, h: float, support: float, level) -> tuple[np.ndarray, ...]:
    b = tait_b(1000.0, 1484.0)
    update_eos(ps.rho, ps.p, ps.pob2, ps.cs, ps.n_total, 1000.0, 1484.0, b, -np.inf)
    compute_rates(ps.x, ps.y, ps.vx, ps.vy, ps.rho, ps.pob2, ps.cs, ps.m, nl.pair_start,
                  nl.pair_j, ps.n_total, WENDLAND, h, support, 0.1, 0.01, ps.ax, ps.ay,
                  ps.drho, 1.0, 0.0, None, True, True, level,
                  None if level is None else
                  pair_class_constants(WENDLAND, h, support, 0.1, 0.01, 1.0, 0.0))
    return ps.ax.copy(), ps.ay.copy(), ps.drho.copy()


def test_mixed_pair_uses_the_mean_smoothing_length() -> None:
    """A fine and a coarse particle interact as two particles of h_ij = 1.5 h, and
    not at all beyond 1.5 supports; two fine ones stop at one support."""
    h = SUPPORT / 2.0
    for r_over_s, levels, scale in [(1.2, (0, 1), 1.5), (0.7, (0, 1), 1.5),
                                    (1.6, (0, 1), None), (1.2, (0, 0), None),
                                    (1.7, (1, 1), 2.0)]:
        x = np.array([0.0, r_over_s * SUPPORT])
        y = np.array([0.0, 0.03 * SUPPORT])  # off the x axis: both components count
        ps = make_particles(x, y, vx=np.array([3.0, -2.0]), vy=np.array([0.5, 1.0]),
                            rho=np.array([1001.0, 1003.0]), m=np.array([1e-9, 4e-9]))
        ps.level[:] = levels
        nl = build_neighbour_list(ps, SUPPORT, 0.0, sort=False, refined=True)
        got = _rates(ps, nl, h, SUPPORT, ps.level)
        if scale is None:
            assert all(np.all(a == 0.0) for a in got)
            continue
        ref_ps = make_particles(x, y, vx=ps.vx, vy=ps.vy, rho=ps.rho, m=ps.m)
        ref_nl = build_neighbour_list(ref_ps, scale * SUPPORT, 0.0, sort=False)
        ref = _rates(ref_ps, ref_nl, scale * h, scale * SUPPORT, None)
        assert np.all(got[0] != 0.0)
        for a, b in zip(got, ref):
            np.testing.assert_allclose(a, b, rtol=1e-12)


def test_level_rates_conserve_momentum() -> None:
    ps = _with_levels(_cloud(7, 800, 0), 7)
    ps.m[:] = 1e-9 * 4.0 ** ps.level
    ps.rho[:] = 1000.0 + np.random.default_rng(1).uniform(-5, 5, ps.n_total)
    ps.vx[:] = np.random.default_rng(2).normal(0, 5, ps.n_total)
    ps.vy[:] = np.random.default_rng(3).normal(0, 5, ps.n_total)
    nl = build_neighbour_list(ps, SUPPORT, SKIN, refined=True)
    ax, ay, _ = _rates(ps, nl, SUPPORT / 2.0, SUPPORT, ps.level)
    scale = np.sum(np.abs(ps.m * ax))
    assert scale > 0
    assert abs(np.sum(ps.m * ax)) < 1e-12 * scale
    assert abs(np.sum(ps.m * ay)) < 1e-12 * scale


@pytest.mark.parametrize("layout", ["mixed", "split"])
def test_interpolation_with_levels_equals_brute_force(layout: str) -> None:
    """Each particle enters the interpolation with its own smoothing length h 2^level:
    the void test's phi over all particles, the probe's Shepard sums over the liquid
    (densities varied, so that the pressures differ; a third of the particles not
    this rank's: image_of -1)."""
    ps = _with_levels(_cloud(9, 900, 0, kinds=(LIQUID, WALL)), 9, layout)
    rng = np.random.default_rng(4)
    ps.m[:] = 1e-10 * 4.0 ** ps.level
    ps.rho[:] = rng.uniform(990.0, 1030.0, ps.n_total)
    image_of = np.where(rng.uniform(size=ps.n_total) < 1 / 3, -1, np.arange(ps.n_total))
    nl = build_neighbour_list(ps, SUPPORT, SKIN, refined=True)
    g = nl.grid
    px, py = rng.uniform(-8e-5, 8e-5, 300), rng.uniform(-1.6e-4, 4e-5, 300)
    h = SUPPORT / 2.0
    rho0, b = 1000.0, 1e8
    out = np.zeros((3, len(px)))
    fluid_fraction_at_points(px, py, ps.x, ps.y, ps.m, ps.rho, image_of, g.cell_start,
                             g.cell_index, g.x0, g.y0, g.size, g.ncx, g.ncy, WENDLAND, h,
                             SUPPORT, np.full(len(px), np.inf), out[0], -np.inf, np.inf,
                             True, ps.level, g.near)
    liquid_shepard_sums(px, py, ps.x, ps.y, ps.m, ps.rho, ps.kind, image_of, g.cell_start,
                        g.cell_index, g.x0, g.y0, g.size, g.ncx, g.ncy, WENDLAND, h,
                        SUPPORT, rho0, b, out[1], out[2], ps.level)
    hj = h * 2.0 ** ps.level
    r = np.hypot(px[:, None] - ps.x[None, :], py[:, None] - ps.y[None, :])
    w = np.vectorize(lambda q, hh: kernel_w(WENDLAND, q, hh))(r, np.broadcast_to(hj, r.shape))
    vw = np.where(image_of >= 0, ps.m / ps.rho, 0.0)[None, :] * w
    liquid = (ps.kind == LIQUID)[None, :]
    pressure = b * ((ps.rho / rho0) ** 7 - 1.0)
    phi = vw.sum(axis=1)
    wsum = np.where(liquid, vw, 0.0).sum(axis=1)
    pw = np.where(liquid, vw * pressure[None, :], 0.0).sum(axis=1)
    assert np.count_nonzero(phi) > 200 and np.all(wsum < phi)
    assert np.count_nonzero(ps.level[image_of >= 0]) > 50  # coarse ones among them
    np.testing.assert_allclose(out[0], phi, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(out[1], wsum, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(out[2], pw, rtol=1e-10, atol=1e-12 * np.abs(pw).max())


def _scene(*sets: str):
    return build_particles(load_config(overrides=["scene.resolution=20", *sets]))


@pytest.mark.parametrize("standoff", ["none", "1.2"])
def test_refined_layout(standoff: str) -> None:
    """Coarse particles (mass rho (2 dL)^2) replace 2 x 2 blocks beyond fine_radius;
    the liquid's area is kept, no two particles come closer than dL (with a wall of
    particles, which the coarsening reaches too)."""
    wall = "sph.wall=dynamic"
    uniform, geo = _scene(f"scene.standoff={standoff}", "scene.fine_radius=none", wall)
    ps, geo2 = _scene(f"scene.standoff={standoff}", "scene.fine_radius=2.0", wall)
    dl, r0 = geo.dl, geo.cavity_radius
    r = np.hypot(ps.x, ps.y)
    fine, coarse = ps.level == 0, ps.level == 1
    assert geo2.refined and not geo.refined and geo2.max_support == 2 * geo.support
    np.testing.assert_allclose(ps.m[fine], ps.rho[fine] * dl**2, rtol=1e-14)
    np.testing.assert_allclose(ps.m[coarse], ps.rho[coarse] * 4 * dl**2, rtol=1e-14)
    # blocks are classified by their centre: within one block diagonal of the radius
    assert r[fine].max() < 2.0 * r0 + math.sqrt(2) * dl
    assert r[coarse].min() > 2.0 * r0 - math.sqrt(2) * dl
    assert ps.n_local < 0.5 * uniform.n_local
    liquid_area = lambda p: np.sum((p.m / p.rho)[p.kind == LIQUID])  # noqa: E731
    assert liquid_area(ps) == pytest.approx(liquid_area(uniform), rel=0.01)
    # no overlap at the interface (relaxed, scene.relax): nearest neighbours >= 0.8 dL
    from scipy.spatial import cKDTree
    d, _ = cKDTree(np.c_[ps.x, ps.y]).query(np.c_[ps.x, ps.y], k=2)
    assert d[:, 1].min() > 0.8 * dl
    if standoff != "none":  # the wall under the coarse region is coarse too, and thicker
        wall = ps.kind == 2
        assert np.any(wall & coarse) and np.any(wall & fine)
        assert ps.y[wall].min() < geo.wall_y - 2 * geo.support


@pytest.mark.parametrize("standoff", ["none", "1.2"])
def test_interface_starts_near_equilibrium(standoff: str) -> None:
    """At rest at uniform pressure the liquid at the interface feels a spurious force
    (the lattice's sum of kernel gradients does not vanish there); the set-up
    relaxation (scene.relax) cuts it from ~24% of the cavity surface's drive to a
    few per cent (measured at R0/dL 40: 1.7%), and moves no particle far."""
    from sphmpi.scene.relax import RELAX_BAND

    cfg = load_config(overrides=[f"scene.standoff={standoff}", "scene.resolution=40",
                                 "scene.liquid_radius=4.0", "scene.fine_radius=2.0"])
    sim = Simulation(cfg)
    ps, geo, n = sim.ps, sim.geo, sim.ps.n_local
    a = np.hypot(ps.ax[:n], ps.ay[:n])
    r = np.hypot(ps.x[:n], ps.y[:n])
    liquid = ps.kind[:n] == LIQUID
    drive = a[liquid & (r < geo.cavity_radius + geo.support)].max()
    band = liquid & (np.abs(r - geo.fine_radius) < RELAX_BAND * geo.support)
    assert a[band].max() < 0.03 * drive
    assert a[band].mean() < 0.005 * drive
    elsewhere = liquid & ~band & (r > geo.cavity_radius + 2 * geo.support)
    assert a[elsewhere].max() < 0.01 * drive
    bare, _ = build_particles(cfg, relax=False)
    relaxed, _ = build_particles(cfg)
    shift = np.hypot(relaxed.x - bare.x, relaxed.y - bare.y)
    assert 0.05 * geo.dl < shift.max() < geo.dl
    assert np.all(shift[np.abs(np.hypot(bare.x, bare.y) - geo.fine_radius)
                        > RELAX_BAND * geo.support] == 0.0)


def test_fine_radius_errors() -> None:
    with pytest.raises(ConfigError, match="fine_radius"):
        load_config(overrides=["scene.fine_radius=6.0", "scene.liquid_radius=5.0"])
    with pytest.raises(ConfigError, match="fine_radius"):
        load_config(overrides=["scene.fine_radius=1.0"])
    # the Adami wall takes two levels when asked (its extrapolation per pair class,
    # numerics.wall); "auto" keeps it on one (below)
    assert load_config(overrides=["scene.fine_radius=2.0", "sph.wall=adami"]
                       ).scene.fine_radius == 2.0
    with pytest.raises(ConfigError, match='"auto", "none"'):
        load_config(overrides=["scene.fine_radius=fine"])


@pytest.mark.parametrize("sets, expected", [
    ([], AUTO_FINE_RADIUS),                                   # the default scene, R_S 5 R0
    (["scene.liquid_radius=4.0", "scene.standoff=none"], AUTO_FINE_RADIUS),
    (["sph.wall=adami"], "none"),                             # two levels on request only
    (["scene.liquid_radius=2.5"], "none"),                    # below AUTO_MIN_LIQUID_RADIUS
    # a 1 R0 coarse ring is under three coarse supports (3 x 5.2 dL) at R0/dL 10, not at 20
    (["scene.liquid_radius=3.0", "scene.resolution=10"], "none"),
    (["scene.liquid_radius=3.0", "scene.resolution=20"], AUTO_FINE_RADIUS),
    (["scene.fine_radius=1.5"], 1.5),                         # explicit values stand
    (["scene.fine_radius=none"], "none"),
])
def test_auto_fine_radius_resolves_where_the_scene_admits_two_levels(sets, expected) -> None:
    cfg = load_config(overrides=sets)
    assert cfg.scene.fine_radius == expected
    assert cfg.to_dict()["scene"]["fine_radius"] == expected  # outputs hold the resolved value
    assert scene_geometry(cfg).refined == (expected != "none")


@pytest.mark.parametrize("fine", ["none", "2.0"])
def test_particle_estimate_follows_the_levels(fine: str) -> None:
    """The memory check's estimate counts coarse particles at a quarter of the density
    (measured, free scene, R_S 4 R0, R0/dL 20: 20700 / 20716 and 8485 / 8492)."""
    cfg = load_config(overrides=["scene.resolution=20", "scene.liquid_radius=4.0",
                                 "scene.standoff=none", "scene.symmetry=none",
                                 f"scene.fine_radius={fine}"])
    ps, _ = build_particles(cfg, relax=False)
    assert estimated_particles(cfg) == pytest.approx(ps.n_local, rel=0.05)


def test_paper_preset_and_direct_config_resolve_the_same() -> None:
    assert load_config(preset="paper").scene.fine_radius == "none"
    # a Config built without load_config still holds "auto"; the geometry resolves it
    assert Config().scene.fine_radius == "auto"
    assert scene_geometry(Config()).fine_radius == pytest.approx(
        AUTO_FINE_RADIUS * Config().scene.cavity_radius)


@pytest.mark.slow
def test_refined_free_collapse_matches_uniform_and_rayleigh_plesset() -> None:
    """Measured at R0/dL 20, 5 MPa, R_S 4 R0 (quarter domain): t_c 1.8028 us uniform,
    1.8019 us with fine_radius = 2 (2123 against 5179 particles); Eq 6 gives 1.8112 us."""
    out = {}
    for fr in ("none", "2.0"):
        cfg = load_config(overrides=["scene.resolution=20", "scene.standoff=none",
                                     "scene.liquid_radius=4.0", f"scene.fine_radius={fr}"])
        sim = Simulation(cfg)
        out[fr] = sim.run()
        assert out[fr]["status"] == "done"
    assert out["2.0"]["n_particles"] < 0.45 * out["none"]["n_particles"]
    t_u, t_f = out["none"]["collapse_time"], out["2.0"]["collapse_time"]
    assert t_f == pytest.approx(t_u, rel=3e-3)
    assert t_f == pytest.approx(sim.t_rp, rel=0.01)
    assert out["2.0"]["max_jet_speed"] == pytest.approx(out["none"]["max_jet_speed"], rel=0.05)


@pytest.mark.slow
@pytest.mark.mpi
def test_checkpoint_resume_with_levels_is_exact(tmp_path) -> None:
    """Killed after its first checkpoint and resumed, a two-level run (on 2 ranks) is
    bit for bit the run without the interruption: the levels travel in the checkpoint."""
    import json
    import os
    import signal
    import subprocess
    import time

    import xarray as xr

    from test_checkpoint import command, run

    # the work balance: the time balance's cuts follow timings, so no two runs repeat
    scene = ["--set", "scene.resolution=16", "--set", "scene.fine_radius=2.0",
             "--set", "output.checkpoint_every=200", "--set", "time.t_end=1.2e-6",
             "--set", "parallel.balance=work"]
    ref, out = tmp_path / "ref", tmp_path / "killed"
    r = run(2, *scene, "--out", str(ref))
    assert r.returncode == 0, r.stderr
    proc = subprocess.Popen(command(2, *scene, "--out", str(out)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 300
    while not list((out / "checkpoints").glob("ckpt_*.h5")):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=120)
    r = run(2, "--resume", str(out))
    assert r.returncode == 0, r.stderr
    assert "resumed from" in r.stderr
    s, s_ref = (json.loads((d / "summary.json").read_text()) for d in (out, ref))
    assert s["n_steps"] == s_ref["n_steps"]
    ts, ts_ref = (xr.open_dataset(d / "timeseries.nc") for d in (out, ref))
    for name in ts_ref.data_vars:
        np.testing.assert_array_equal(ts[name].values, ts_ref[name].values, err_msg=name)


def test_relaxation_leaves_the_cavity_surface_alone() -> None:
    """At low resolution the relaxed band reaches the cavity (R0/dL 10, fine_radius
    1.5: the band starts at 0.72 R0); the particles within two supports of it keep
    their lattice positions, since their free-surface force is the collapse's drive
    (relaxing them too stopped this collapse from happening within 1.6 t_RP)."""
    cfg = load_config(overrides=["scene.resolution=10", "scene.standoff=none",
                                 "scene.liquid_radius=2.5", "scene.fine_radius=1.5"])
    bare, geo = build_particles(cfg, relax=False)
    relaxed, _ = build_particles(cfg)
    shift = np.hypot(relaxed.x - bare.x, relaxed.y - bare.y)
    r = np.hypot(bare.x, bare.y)
    assert shift.max() > 0.05 * geo.dl
    assert np.all(shift[r < geo.cavity_radius + 2 * geo.support] == 0.0)


def test_snapshots_carry_the_smoothing_length(tmp_path) -> None:
    """With two levels a snapshot has each particle's h [m] (h and 2h), so that the
    levels show in ParaView or OVITO; one-level snapshots stay as they were."""
    import h5py

    from conftest import run_cli_process

    out = tmp_path / "run"
    r = run_cli_process("run", "--set", "scene.resolution=10", "--set", "scene.fine_radius=2.0",
                        "--set", "output.snapshot_every=20", "--set", "time.t_end=3e-8",
                        "--out", out)
    assert r.returncode == 0, r.stderr
    snaps = sorted((out / "snapshots").glob("*.h5"))
    assert snaps
    with h5py.File(snaps[-1]) as f:
        h = f["h"][:]
        assert f["h"].attrs["units"] == "m"
    cfg = load_config(overrides=["scene.resolution=10"])
    np.testing.assert_allclose(np.unique(h), [cfg.h, 2 * cfg.h], rtol=1e-14)


@pytest.mark.parametrize(("levels", "gap_in_skins", "move_in_skins", "cell_side"), [
    # a pair of fine particles in cells two apart on a grid of side support + 2 skins:
    # one of support + 2 max_motion must hold them in adjacent cells
    (0, 2.5, 1.5, SUPPORT + 2 * SKIN),
    # the same for two coarse particles (supports 2 SUPPORT), on cells of side
    # 2 SUPPORT + 2 skins
    (1, 2.5, 1.5, 2 * SUPPORT + 2 * SKIN),
    # two coarse particles just outside their list radius, in one coarse cell: the
    # fine cells leave coarse particles out, only the coarse boxes see them approach
    (1, 1.2, 0.65, 2 * SUPPORT + 2 * SKIN),
])
def test_stale_test_sees_two_particles_approach(levels: int, gap_in_skins: float,
                                                move_in_skins: float,
                                                cell_side: float) -> None:
    """Two particles of one level, gap_in_skins skins beyond their pair's support
    (outside the list), move towards each other by move_in_skins skins each (less than
    max_motion): they end within the support, so the list must be stale. The first
    one sits just left of a boundary of cells of side ``cell_side`` (boundaries at
    whole multiples of it, make_grid), so that a test on those cells would not
    compare them. Fine particles at rest lie far away (and give the scene two
    levels)."""
    s = SUPPORT * (2.0 if levels else 1.0)
    xa = 10 * cell_side - 0.01 * SKIN
    xb_ = xa + s + gap_in_skins * SKIN
    far = np.linspace(-3e-4, -2e-4, 6)
    x = np.concatenate([[xa, xb_], far])
    y = np.concatenate([[0.5 * cell_side, 0.5 * cell_side], np.full(6, 0.5 * cell_side)])
    ps = make_particles(x, y, kind=np.full(8, LIQUID, dtype=np.int8), n_local=8)
    ps.level[:] = 0
    ps.level[:2] = levels
    nl = build_neighbour_list(ps, SUPPORT, SKIN, refined=True)
    pids = {(min(int(ps.pid[i]), int(ps.pid[j])), max(int(ps.pid[i]), int(ps.pid[j])))
            for i, j in _list_pairs(ps, nl)}
    assert (0, 1) not in pids  # pid = index at the build (make_particles)
    a, b = np.nonzero(ps.pid == 0)[0][0], np.nonzero(ps.pid == 1)[0][0]
    ps.x[a] += move_in_skins * SKIN
    ps.x[b] -= move_in_skins * SKIN
    assert abs(ps.x[b] - ps.x[a]) < s  # they interact now
    assert max_displacement2(ps.x, ps.y, ps.xb, ps.yb, ps.n_total) < nl.max_motion**2
    assert list_is_stale(ps, nl, SKIN)
