"""Neighbour search: the Verlet half list against brute force, the sort, the skin.

The contract (sphmpi.numerics.neighbours): the half list holds every unordered
pair closer than support + skin exactly once, stored under the lower index,
except boundary-boundary pairs (neither particle liquid) and ghost-ghost pairs
(both indices >= n_local). Owned particles are physically sorted into
row-major cell order; ghosts stay where they are.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import make_particles
from sphmpi.numerics.neighbours import (build_neighbour_list, list_is_stale, make_grid,
                                        max_displacement2, sort_owned_by_cell)
from sphmpi.scene.particles import FARFIELD, LIQUID, STATE_FIELDS, WALL, WORK_FIELDS

SUPPORT = 2.6e-5  # m (Wendland C2 at h = 1.3 dL, dL = 10 um)
SKIN = 0.3e-5  # m


def _cloud(seed: int, n: int, n_ghost: int, box: float = 2e-4, kinds=(LIQUID,)):
    """Random positions in a box; random kinds; the last n_ghost are ghosts."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-box / 2, box / 2, n)
    y = rng.uniform(-box, 0.3 * box, n)  # not a square, not centred
    kind = rng.choice(np.array(kinds, dtype=np.int8), n)
    ps = make_particles(x, y, kind=kind, n_local=n - n_ghost)
    # distinct, recognisable values in every per-particle array, a function of pid
    for k, name in enumerate(STATE_FIELDS + WORK_FIELDS):
        if name in ("x", "y", "kind", "pid"):
            continue
        getattr(ps, name)[:] = 1000.0 * (k + 1) + ps.pid
    return ps


def _brute_force_pairs(x, y, kind, pid, n_local, radius) -> set[tuple[int, int]]:
    """Unordered pid pairs within radius, minus boundary-boundary and ghost-ghost."""
    n = len(x)
    idx = np.arange(n)
    out = set()
    for i in range(n):
        d2 = (x[i] - x) ** 2 + (y[i] - y) ** 2
        sel = (idx > i) & (d2 < radius * radius)
        sel &= ~((kind[i] != LIQUID) & (kind != LIQUID))
        if i >= n_local:
            sel &= idx < n_local
        for j in idx[sel]:
            a, b = int(pid[i]), int(pid[j])
            out.add((min(a, b), max(a, b)))
    return out


def _list_pairs(ps, nl) -> list[tuple[int, int]]:
    """(i, j) index pairs of the CSR half list."""
    return [(i, int(j)) for i in range(ps.n_total)
            for j in nl.pair_j[nl.pair_start[i]:nl.pair_start[i + 1]]]


CASES = [
    # seed, particles, ghosts, kinds
    (1, 600, 0, (LIQUID,)),
    (2, 600, 150, (LIQUID,)),
    (3, 700, 200, (LIQUID, FARFIELD, WALL)),
    (4, 500, 499, (LIQUID, WALL)),  # a single owned particle
    (5, 400, 100, (FARFIELD, WALL)),  # no liquid: nothing interacts
]


@pytest.mark.parametrize(("seed", "n", "n_ghost", "kinds"), CASES)
@pytest.mark.parametrize("sort", [True, False])
def test_half_list_equals_brute_force(seed, n, n_ghost, kinds, sort) -> None:
    ps = _cloud(seed, n, n_ghost, kinds=kinds)
    x0, y0, kind0, pid0 = ps.x.copy(), ps.y.copy(), ps.kind.copy(), ps.pid.copy()
    expected = _brute_force_pairs(x0, y0, kind0, pid0, ps.n_local, SUPPORT + SKIN)
    nl = build_neighbour_list(ps, SUPPORT, SKIN, sort=sort)
    assert nl.radius == SUPPORT + SKIN
    ps_pairs = _list_pairs(ps, nl)
    # CSR well formed, each pair under its lower index, no pair twice
    assert nl.pair_start[0] == 0 and np.all(np.diff(nl.pair_start) >= 0)
    assert nl.n_pairs == len(nl.pair_j) == len(ps_pairs)
    assert all(j > i for i, j in ps_pairs)
    assert len(set(ps_pairs)) == len(ps_pairs)
    got = [(min(int(ps.pid[i]), int(ps.pid[j])), max(int(ps.pid[i]), int(ps.pid[j])))
           for i, j in ps_pairs]
    assert len(set(got)) == len(got)
    assert set(got) == expected
    if kinds == (FARFIELD, WALL):
        assert nl.n_pairs == 0
    else:
        assert nl.n_pairs >= 10  # dense enough to be meaningful (~30 neighbours each)


def _shaped(shape: str, seed: int):
    """Awkward geometries for the cell-range logic: one cell, one row or one column of
    cells, and a lattice whose points sit exactly on cell edges (spacing radius/2)."""
    rng = np.random.default_rng(seed)
    r = SUPPORT + SKIN
    if shape == "inside-one-cell":
        x, y = rng.uniform(0, 0.9 * r, 60), rng.uniform(0, 0.9 * r, 60)
    elif shape == "one-row":
        x, y = rng.uniform(0, 30 * r, 400), rng.uniform(0, 0.8 * r, 400)
    elif shape == "one-column":
        x, y = rng.uniform(0, 0.8 * r, 400), rng.uniform(0, 30 * r, 400)
    else:  # "on-cell-edges"
        ii, jj = np.meshgrid(np.arange(24), np.arange(17))
        x, y = ii.ravel() * 0.5 * r, jj.ravel() * 0.5 * r
    n = len(x)
    kind = rng.choice(np.array([LIQUID, LIQUID, WALL], dtype=np.int8), n)
    return make_particles(x, y, kind=kind, n_local=n - n // 5)


@pytest.mark.parametrize("shape", ["inside-one-cell", "one-row", "one-column", "on-cell-edges"])
def test_half_list_awkward_geometries(shape: str) -> None:
    ps = _shaped(shape, 12)
    expected = _brute_force_pairs(ps.x.copy(), ps.y.copy(), ps.kind.copy(), ps.pid.copy(),
                                  ps.n_local, SUPPORT + SKIN)
    nl = build_neighbour_list(ps, SUPPORT, SKIN)
    pairs = _list_pairs(ps, nl)
    assert all(j > i for i, j in pairs)
    got = [(min(int(ps.pid[i]), int(ps.pid[j])), max(int(ps.pid[i]), int(ps.pid[j])))
           for i, j in pairs]
    assert len(set(got)) == len(got)
    assert set(got) == expected
    assert len(expected) >= 50


@pytest.mark.parametrize("seed", [2, 3])
def test_sort_permutes_every_array_consistently(seed: int) -> None:
    ps = _cloud(seed, 700, 200, kinds=(LIQUID, FARFIELD, WALL))
    before = {name: getattr(ps, name).copy() for name in STATE_FIELDS + WORK_FIELDS}
    nl_ = ps.n_local
    nl = build_neighbour_list(ps, SUPPORT, SKIN)
    pid = ps.pid
    # owned particles: a permutation of the old ones, every array follows pid
    assert sorted(pid[:nl_].tolist()) == list(range(nl_))
    assert pid[:nl_].tolist() != list(range(nl_))  # it did reorder
    for name in STATE_FIELDS + WORK_FIELDS:
        if name in ("xb", "yb"):
            continue
        np.testing.assert_array_equal(getattr(ps, name)[:nl_], before[name][pid[:nl_]],
                                      err_msg=name)
    # ghosts untouched
    for name in STATE_FIELDS + WORK_FIELDS:
        if name in ("xb", "yb"):
            continue
        np.testing.assert_array_equal(getattr(ps, name)[nl_:], before[name][nl_:],
                                      err_msg=name)
    # build positions recorded for all particles
    np.testing.assert_array_equal(ps.xb, ps.x)
    np.testing.assert_array_equal(ps.yb, ps.y)
    # row-major cell order of the owned particles, and the cell index is complete
    g = nl.grid
    assert g.size >= SUPPORT + SKIN
    cx = np.clip(((ps.x - g.x0) / g.size).astype(int), 0, g.ncx - 1)
    cy = np.clip(((ps.y - g.y0) / g.size).astype(int), 0, g.ncy - 1)
    cell = cy * g.ncx + cx
    assert np.all(np.diff(cell[:nl_]) >= 0)
    assert sorted(g.cell_index.tolist()) == list(range(ps.n_total))
    for c in np.unique(cell):
        members = g.cell_index[g.cell_start[c]:g.cell_start[c + 1]]
        assert set(members.tolist()) == set(np.nonzero(cell == c)[0].tolist())


def test_sort_false_keeps_order() -> None:
    ps = _cloud(6, 300, 50)
    x = ps.x.copy()
    build_neighbour_list(ps, SUPPORT, SKIN, sort=False)
    np.testing.assert_array_equal(ps.x, x)
    np.testing.assert_array_equal(ps.pid, np.arange(300))


@pytest.mark.parametrize("dl", [2.5e-6, 1e-5, 7.5e-7])
def test_a_sort_on_the_owned_particles_holds_once_ghosts_move_the_corner(dl: float) -> None:
    """A lattice whose particles lie on cell boundaries (side 3 dL: support 2.6 dL plus
    skin 0.4 dL), sorted on the owned particles alone, is still in cell order on the
    grid of owned + mirror ghosts (x < 0), with every owned particle in the same cell:
    the solver sorts before it adds the halo and then relies on the fast sorted build."""
    i, j = np.meshgrid(np.arange(0, 60), np.arange(-50, 40), indexing="ij")
    x, y = i.ravel() * dl, j.ravel() * dl
    n = len(x)
    ps = make_particles(np.concatenate([x, -x - dl]), np.concatenate([y, y]), n_local=n)
    side = 2.6 * dl + 0.4 * dl
    owned = make_particles(x, y, n_local=n)
    sort_owned_by_cell(owned, side)
    ps.x[:n], ps.y[:n] = owned.x, owned.y
    g_owned, cells_owned = make_grid(owned, side)
    g_all, cells_all = make_grid(ps, side)
    assert g_all.x0 < g_owned.x0  # the ghosts moved the corner
    col_o, row_o = cells_owned % g_owned.ncx, cells_owned // g_owned.ncx
    shift = round((g_owned.x0 - g_all.x0) / side), round((g_owned.y0 - g_all.y0) / side)
    col_a, row_a = cells_all[:n] % g_all.ncx, cells_all[:n] // g_all.ncx
    np.testing.assert_array_equal(col_a, col_o + shift[0])
    np.testing.assert_array_equal(row_a, row_o + shift[1])
    assert np.all(np.diff(cells_all[:n]) >= 0)


def test_skin_covers_moves_up_to_half_the_skin() -> None:
    """After every particle moved less than skin/2, each interacting pair within the
    support at the new positions is still in the old list (the Verlet guarantee
    that the solver's rebuild criterion 4 d^2 > skin^2 relies on)."""
    rng = np.random.default_rng(8)
    ps = _cloud(8, 800, 100, kinds=(LIQUID, WALL))
    nl = build_neighbour_list(ps, SUPPORT, SKIN)
    old = {(min(int(ps.pid[i]), int(ps.pid[j])), max(int(ps.pid[i]), int(ps.pid[j])))
           for i, j in _list_pairs(ps, nl)}
    ang = rng.uniform(0, 2 * np.pi, ps.n_total)
    step = 0.4999 * SKIN * np.sqrt(rng.uniform(0, 1, ps.n_total))
    step[:5] = 0.4999 * SKIN  # some at the limit
    ps.x += step * np.cos(ang)
    ps.y += step * np.sin(ang)
    d2 = max_displacement2(ps.x, ps.y, ps.xb, ps.yb, ps.n_total)
    assert 4.0 * d2 <= SKIN**2  # no rebuild would be triggered
    now = _brute_force_pairs(ps.x, ps.y, ps.kind, ps.pid, ps.n_local, SUPPORT)
    assert len(now) > 100
    assert now <= old


def _pid_pairs(ps, nl) -> set[tuple[int, int]]:
    return {(min(int(ps.pid[i]), int(ps.pid[j])), max(int(ps.pid[i]), int(ps.pid[j])))
            for i, j in _list_pairs(ps, nl)}


def _collapse_like_motion(ps, rng, trial: int, strains=(0.003, 0.02, 0.06)) -> None:
    """Move ps from its build positions: a translation, a rotation and a strain about
    a random point (the collapse's coherent moves), plus noise, and in every other
    trial a local sink (particles on either side of a point move towards it by up to
    0.9 skin: pairs there approach by more than the skin, which only the relative
    test catches). The strain's scale is one of ``strains``, at random."""
    x0, y0 = rng.uniform(-1e-4, 1e-4, 2)
    shift = rng.normal(scale=0.45 * SKIN, size=2)
    grad = rng.normal(scale=rng.choice(strains), size=(2, 2))
    noise = rng.choice([0.0, 0.05, 0.3, 0.6]) * SKIN
    rx, ry = ps.xb - x0, ps.yb - y0
    ps.x[:] = ps.xb + shift[0] + grad[0, 0] * rx + grad[0, 1] * ry + rng.normal(
        scale=noise + 1e-30, size=ps.n_total)
    ps.y[:] = ps.yb + shift[1] + grad[1, 0] * rx + grad[1, 1] * ry + rng.normal(
        scale=noise + 1e-30, size=ps.n_total)
    if trial % 2:
        sx, sy = ps.xb[trial] - ps.xb, ps.yb[trial] - ps.yb  # towards particle `trial`
        dist = np.hypot(sx, sy) + 1e-30
        pull = 0.9 * SKIN * np.tanh(dist / (0.1 * SUPPORT)) * np.exp(-(dist / SUPPORT)**2)
        ps.x[:], ps.y[:] = ps.xb + pull * sx / dist, ps.yb + pull * sy / dist


def test_stale_test_never_misses_a_pair() -> None:
    """list_is_stale False => every interacting pair within the support at the moved
    positions is in the old list, for the motions of _collapse_like_motion. Many
    trials fail the usual test 2 max |d| <= skin, and some move a particle beyond
    the skin, so the sharper test is exercised, and some are stale for the relative
    test alone."""
    rng = np.random.default_rng(11)
    kept_beyond_usual = kept_beyond_skin = 0
    stale_by_relative_test = 0
    for trial in range(120):
        ps = _cloud(100 + trial, 600, 80, kinds=(LIQUID, WALL, FARFIELD))
        nl = build_neighbour_list(ps, SUPPORT, SKIN)
        old = _pid_pairs(ps, nl)
        _collapse_like_motion(ps, rng, trial)
        d2 = max_displacement2(ps.x, ps.y, ps.xb, ps.yb, ps.n_total)
        if list_is_stale(ps, nl, SKIN):
            if d2 <= nl.max_motion**2:
                stale_by_relative_test += 1
            continue
        now = _brute_force_pairs(ps.x, ps.y, ps.kind, ps.pid, ps.n_local, SUPPORT)
        assert now <= old, f"trial {trial}: {len(now - old)} pairs missed"
        kept_beyond_usual += 4.0 * d2 > SKIN**2
        kept_beyond_skin += d2 > SKIN**2
    assert kept_beyond_usual >= 4, kept_beyond_usual
    assert kept_beyond_skin >= 2, kept_beyond_skin
    assert stale_by_relative_test >= 20, stale_by_relative_test


def test_stale_test_remembers_its_last_full_check_and_decides_the_same() -> None:
    """Along a gradual motion (a translation and a local sink growing step by step, as
    in test_stale_test_never_misses_a_pair), list_is_stale with its memory of the
    last full relative-motion test (skipped while every particle moved less than the
    slack allows) decides at every step as the full test does, and runs that test on
    only some of the steps; the list goes stale by the relative test alone."""
    import dataclasses

    from sphmpi.numerics import neighbours

    ps = _cloud(21, 700, 90, kinds=(LIQUID, WALL, FARFIELD))
    nl = build_neighbour_list(ps, SUPPORT, SKIN)
    x_b, y_b = ps.x.copy(), ps.y.copy()
    sx, sy = x_b[7] - x_b, y_b[7] - y_b  # towards particle 7
    dist = np.hypot(sx, sy) + 1e-30
    pull = 0.6 * SKIN * np.tanh(dist / (0.1 * SUPPORT)) * np.exp(-(dist / SUPPORT)**2)
    calls = {"full": 0}
    full = neighbours._relative_motion_extent

    def counting(*args):
        calls["full"] += 1
        return full(*args)

    decisions, full_tests, beyond_usual = [], 0, 0
    try:
        for k in range(1, 1200):
            f = k / 400.0
            ps.x[:] = x_b + f * (0.15 * SKIN + pull * sx / dist)
            ps.y[:] = y_b + f * (0.1 * SKIN + pull * sy / dist)
            reference = list_is_stale(ps, dataclasses.replace(nl, checked_xy=None,
                                                              checked_extent=np.inf), SKIN)
            neighbours._relative_motion_extent = counting
            calls["full"] = 0
            decision = list_is_stale(ps, nl, SKIN)
            neighbours._relative_motion_extent = full
            assert decision == reference, f"step {k}"
            decisions.append(decision)
            full_tests += calls["full"]
            beyond_usual += 4.0 * max_displacement2(ps.x, ps.y, ps.xb, ps.yb,
                                                    ps.n_total) > SKIN**2
            if decision:
                break
    finally:
        neighbours._relative_motion_extent = full
    assert decisions[-1], "the motion never made the list stale: a longer motion"
    assert max_displacement2(ps.x, ps.y, ps.xb, ps.yb, ps.n_total) <= SKIN**2  # relative
    assert beyond_usual >= 20, beyond_usual  # the relative test was needed that often
    assert full_tests < beyond_usual / 2, (full_tests, beyond_usual)


def test_stale_test_on_translation_and_approach() -> None:
    """A rigid translation by 0.9 skin leaves the list valid (the usual test would
    rebuild); two particles moving 0.51 skin each towards each other make it stale."""
    ps = _cloud(3, 500, 50, kinds=(LIQUID, WALL))
    nl = build_neighbour_list(ps, SUPPORT, SKIN)
    ps.x += 0.9 * SKIN
    assert not list_is_stale(ps, nl, SKIN)
    ps.x[:] = ps.xb
    i = 0
    j = int(np.argmin(np.where(np.arange(ps.n_total) == i, np.inf,
                               np.hypot(ps.x - ps.x[i], ps.y - ps.y[i]))))
    ux, uy = ps.x[j] - ps.x[i], ps.y[j] - ps.y[i]
    norm = np.hypot(ux, uy)
    for k, sign in ((i, 0.51), (j, -0.51)):
        ps.x[k] += sign * SKIN * ux / norm
        ps.y[k] += sign * SKIN * uy / norm
    assert list_is_stale(ps, nl, SKIN)
    # a rigid move up to max_motion (2 skins here) leaves it valid; beyond it makes
    # it stale, whatever the motion
    assert nl.max_motion == pytest.approx(2.0 * SKIN)
    ps.x[:], ps.y[:] = ps.xb + 0.999 * nl.max_motion, ps.yb
    assert not list_is_stale(ps, nl, SKIN)
    ps.x[:] = ps.xb + 1.001 * nl.max_motion
    assert list_is_stale(ps, nl, SKIN)


def test_grid_still_locates_every_particle_while_the_list_is_valid() -> None:
    """While list_is_stale is False, the build's cell grid still holds every particle
    within the support of a point in the cells that the probes scan (those within the
    support plus the largest displacement): the interpolation at fixed points (void
    grid, wall probe) equals the brute-force sum. Rigid moves, each the largest that
    the test lets through (up to max_motion, 2 skins); scanning as if nothing had
    moved, those beyond the skin miss particles."""
    from sphmpi.diagnostics.probes import fluid_fraction_at_points, liquid_shepard_sums
    from sphmpi.physics.kernels import KERNEL_CODES, kernel_w

    rng = np.random.default_rng(5)
    ps = _cloud(21, 900, 0, kinds=(LIQUID,))
    ps.m[:] = 1e-10
    ps.rho[:] = 1000.0
    nl = build_neighbour_list(ps, SUPPORT, SKIN)
    g = nl.grid
    px, py = rng.uniform(-8e-5, 8e-5, 400), rng.uniform(-1.6e-4, 4e-5, 400)
    h = SUPPORT / 2.0
    code = KERNEL_CODES["wendland_c2"]

    def sums(moved: float) -> np.ndarray:
        out = np.zeros((3, len(px)))
        img = np.arange(ps.n_total)
        fluid_fraction_at_points(px, py, ps.x, ps.y, ps.m, ps.rho, img, g.cell_start,
                                 g.cell_index, g.x0, g.y0, g.size, g.ncx, g.ncy, code, h,
                                 SUPPORT, np.full(len(px), np.inf), out[0], moved=moved)
        liquid_shepard_sums(px, py, ps.x, ps.y, ps.m, ps.rho, ps.kind, img, g.cell_start,
                            g.cell_index, g.x0, g.y0, g.size, g.ncx, g.ncy, code, h, SUPPORT,
                            1000.0, 1e8, out[1], out[2], moved=moved)
        return out

    missed_unmoved = 0
    for ang in np.linspace(0.0, 2 * np.pi, 8, endpoint=False):
        for f in np.linspace(4.0, 0.5, 71):
            ps.x[:] = ps.xb + f * SKIN * np.cos(ang)
            ps.y[:] = ps.yb + f * SKIN * np.sin(ang)
            if not list_is_stale(ps, nl, SKIN):
                break
        assert f > 1.5  # beyond the skin: the wider stencil
        moved = math.sqrt(max_displacement2(ps.x, ps.y, ps.xb, ps.yb, ps.n_total))
        out = sums(moved)
        r = np.hypot(px[:, None] - ps.x[None, :], py[:, None] - ps.y[None, :])
        inside = r < SUPPORT
        assert inside.sum() > 1000
        w = np.vectorize(lambda q: kernel_w(code, q, h))(np.where(inside, r, SUPPORT))
        brute = ((ps.m / ps.rho)[None, :] * np.where(inside, w, 0.0)).sum(axis=1)
        np.testing.assert_allclose(out[0], brute, rtol=1e-12, atol=0.0)
        np.testing.assert_allclose(out[1], brute, rtol=1e-12, atol=0.0)  # all liquid
        missed_unmoved += not np.allclose(sums(0.0)[0], brute, rtol=1e-12, atol=0.0)
    assert missed_unmoved >= 4, missed_unmoved


def test_max_displacement2() -> None:
    rng = np.random.default_rng(4)
    n = 500
    x, y = rng.normal(size=n), rng.normal(size=n)
    xb = x + rng.normal(scale=1e-3, size=n)
    yb = y + rng.normal(scale=1e-3, size=n)
    expect = np.max((x - xb) ** 2 + (y - yb) ** 2)
    assert max_displacement2(x, y, xb, yb, n) == pytest.approx(expect, rel=1e-15)
    # only particles 0..n-1 count
    xb2 = np.concatenate([xb, [1e3]])
    x2, y2 = np.concatenate([x, [0.0]]), np.concatenate([y, [0.0]])
    yb2 = np.concatenate([yb, [0.0]])
    assert max_displacement2(x2, y2, xb2, yb2, n) == pytest.approx(expect, rel=1e-15)
    assert max_displacement2(x2, y2, xb2, yb2, n + 1) == pytest.approx(1e6, rel=1e-15)
    assert max_displacement2(x, y, x.copy(), y.copy(), n) == 0.0
