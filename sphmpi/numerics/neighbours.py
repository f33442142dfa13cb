"""Neighbour search: a cell-linked list and a Verlet half list with a skin.

Cells are squares of side >= support + skin. At each rebuild the owned
particles are physically sorted into row-major cell order (locality: random
storage order is 4-5x slower at large N), a counting sort indexes all
particles (owned and ghost) by cell, and the half list stores each pair
(i, j) once, under the lower index, as CSR (pair_start, pair_j). The list is
reused until some particle has moved more than skin/2 since the build.
Boundary-boundary pairs and ghost-ghost pairs are left out: they never
contribute to an owned particle's rates.

With the owned particles sorted, the owned members of cell c are the index
range [ostart[c], ostart[c+1]), and the owned neighbours j > i of an owned
particle i in cell c = (cx, cy) lie in two contiguous index ranges: the rest
of its own cell plus cell (cx+1, cy), i.e. [i+1, ostart[c+2]), and the three
cells of the row above, [ostart[c+ncx-1], ostart[c+ncx+2]). Ghosts (indices
>= n_local, stored after the owned particles) are looked up in all nine cells
of a per-cell ghost list. So the sorted build visits about half the
candidates of a nine-cell search, with no j > i test and no index
indirection for owned neighbours; each candidate is written unconditionally
and kept by advancing the write position by (accepted), with no branch.
For an owned particle with no ghosts around, the pairs come out in the same
order as a nine-cell search in cell order (so rates sum in the same order).
``sort=False`` keeps the storage order; if the owned particles are already in
cell order (the solver sorts them itself before adding the halo) the same fast
build is used, otherwise a general nine-cell search. The grid corner is a
whole number of cells and a particle's column is floor(x / size) minus it, so
a sort on the owned particles alone stays a sort on the grid of owned + ghosts
(with int((x - x0) / size) instead, a lattice particle on a cell boundary
could round to the other side once the mirror ghosts moved the corner, and
one-rank runs fell back to the general search, 8x slower). Measured (docs/design-notes.md,
'Neighbour lists and skin'): about 3x faster than the two-pass
(count, then fill) nine-cell build it replaced.

Index arrays: pair_start is int64 (n_total + 1,), pair_j uint32 (n_pairs,)
(unsigned: the pair loop then needs no negative-index wrap-around code, and
half the bytes of int64; a view of the first n_pairs entries of a buffer sized
by the candidate count); cell_start and cell_index are int64.

When to rebuild (``list_is_stale``): two particles whose distance at the build
was at least the list radius r_l = support + skin can have come within the
support only if their displacements since the build differ by more than the
skin. The usual test, 2 max_i |d_i| > skin, bounds |d_i - d_j| by
|d_i| + |d_j|; but the collapse moves whole neighbourhoods together, so the
difference is much smaller than either. The test used is exact for that bound
and sharper. The held particles (owned, ghosts, mirrors) are binned at the build
into "motion cells", each cell keeps the box [min, max] of its particles'
displacement components, and the list is stale if two boxes that hold a pair the
list must keep apart differ, component-wise, by more than the skin in length, or
if any particle moved more than D = ``max_motion`` (2 skins, where the support
allows). Which boxes: with one level, cells of side L = support + 2 D, each
against itself and its eight neighbours; particles two or more cells apart were
at least L apart, and a relative motion of at most 2 D cannot bring them within
the support. With two levels the fine particles alone on those cells, and every
pair with a coarse member (supports up to 2 support) on cells of side 2 support +
2 D, the coarse particles' boxes against everyone's: the strained liquid at the
cavity is judged over half the distances of a single grid of the coarse side
(on the TTS scene 290 rebuilds instead of 364 with boxes over cells of side
2 r_l and D = skin; docs/design-notes.md, 'Neighbour lists and skin').
Why D <= skin + min(skin, s_max / 2):
pairs that no rank holds together were at least twice the halo width s_max + skin
apart, and 2 D cannot close that; and the list's cell grid, of side >= r_l, holds
every particle within the support of a point in the 3 x 3 cells around it while
particles are within the skin of their build positions, and in the 5 x 5 cells up
to 2 skins (the field probes of ``diagnostics.probes`` scan the cells within a
support plus the largest displacement of each point; a first version bounded only
2 max |d| by r_l + skin and broke the probes). On the default collapse the relative
test rebuilt 35% less often than the usual test, with the same interacting pairs
(docs/design-notes.md, 'Neighbour lists and skin').
After a full test that passed with largest box difference E, a particle that moves
by at most D' widens every box by at most D' on each side, so every difference by
at most 2 sqrt(2) D': while E + 2 sqrt(2) D' <= skin (D' measured from the
positions of that test) the full test is skipped, with the same decision (measured:
78 instead of 186-216 us on 52 k particles where it runs every step, as at the
paper's settings).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sphmpi.physics.kernels import PAIR_CLASS_SCALE
from sphmpi.scene import particles as _particles
from sphmpi.scene.particles import LIQUID, ParticleSet

#: dtype of NeighbourList.pair_j (uint64 instead if a rank holds >= 2^32 particles)
PAIR_INDEX_DTYPE = np.uint32


def _pair_dtype(n_total: int):
    return PAIR_INDEX_DTYPE if n_total < 2**32 else np.uint64


@dataclass
class CellGrid:
    """Cells covering the particles at the last build.

    x0, y0 [m] lower-left corner; size [m] cell side; ncx, ncy cell counts;
    cell_start (ncx*ncy+1,) and cell_index (n_total,) from a counting sort:
    particles in cell c are cell_index[cell_start[c]:cell_start[c+1]].
    """

    x0: float
    y0: float
    size: float
    ncx: int
    ncy: int
    cell_start: np.ndarray
    cell_index: np.ndarray
    #: with two resolution levels, 1 for the cells within two of a coarse particle
    #: (uint8, (ncx*ncy,); near_coarse_cells), whose stencils reach two cells; else None
    near: np.ndarray | None = None


@njit(cache=True)
def cell_of(x: np.ndarray, y: np.ndarray, n: int, x0: float, y0: float, size: float,
            ncx: int, ncy: int, out: np.ndarray) -> None:
    """Row-major cell number of particles 0..n-1 (clamped into the grid).

    The grid corner (x0, y0) is a whole number of cells (make_grid), and the column
    is floor(x / size) minus that number: the rounding then does not depend on the
    corner, so grids with different corners (owned particles only, owned + ghosts)
    put a particle on a cell boundary on the same side (int((x - x0) / size) did not:
    lattice particles lie on the boundaries when the side is a whole number of dL).
    """
    ix0 = round(x0 / size)
    iy0 = round(y0 / size)
    for i in range(n):
        cx = min(max(math.floor(x[i] / size) - ix0, 0), ncx - 1)
        cy = min(max(math.floor(y[i] / size) - iy0, 0), ncy - 1)
        out[i] = cy * ncx + cx


@njit(cache=True)
def counting_sort(cells: np.ndarray, n: int, ncell: int) -> tuple[np.ndarray, np.ndarray]:
    """cell_start (ncell+1,) and cell_index (n,) grouping particles by cell."""
    start = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(n):
        start[cells[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    index = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cells[i]
        index[fill[c]] = i
        fill[c] += 1
    return start, index


@njit(cache=True)
def _stable_cell_order(cells: np.ndarray, n: int, ncell: int) -> np.ndarray:
    """Permutation sorting particles 0..n-1 by cell, stable (a counting sort).

    The same permutation as ``np.argsort(cells[:n], kind="stable")``.
    """
    start = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(n):
        start[cells[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cells[i]
        order[start[c]] = i
        start[c] += 1
    return order


@njit(cache=True)
def _gather_inplace(a: np.ndarray, order: np.ndarray, n: int, tmp: np.ndarray) -> None:
    """a[:n] = a[:n][order] through the scratch array tmp (n,)."""
    for k in range(n):
        tmp[k] = a[order[k]]
    for k in range(n):
        a[k] = tmp[k]


@njit(cache=True)
def _index_sorted(cells: np.ndarray, n_total: int, n_local: int, ncell: int):
    """Cell index of all particles when the owned ones are sorted by cell.

    Returns cell_start, cell_index (as ``counting_sort``: in each cell the owned
    particles in index order, then the ghosts in index order), ostart (owned
    particles of cell c are the index range [ostart[c], ostart[c+1])), and the
    ghost-only lists gstart, gindex.
    """
    ostart = np.zeros(ncell + 1, dtype=np.int64)
    gstart = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(n_local):
        ostart[cells[i] + 1] += 1
    for i in range(n_local, n_total):
        gstart[cells[i] + 1] += 1
    for c in range(ncell):
        ostart[c + 1] += ostart[c]
        gstart[c + 1] += gstart[c]
    n_ghost = n_total - n_local
    gindex = np.empty(n_ghost, dtype=np.int64)
    gfill = gstart[:-1].copy()
    for i in range(n_local, n_total):
        c = cells[i]
        gindex[gfill[c]] = i
        gfill[c] += 1
    cell_start = ostart + gstart
    cell_index = np.empty(n_total, dtype=np.int64)
    for c in range(ncell):
        s = cell_start[c]
        for i in range(ostart[c], ostart[c + 1]):
            cell_index[s] = i
            s += 1
        for g in range(gstart[c], gstart[c + 1]):
            cell_index[s] = gindex[g]
            s += 1
    return cell_start, cell_index, ostart, gstart, gindex


@njit(cache=True, inline="always")
def _reach_of(near, c):
    """Stencil half-width in cells of a particle or point in cell c: 1, or 2 where
    ``near`` (see ``near_coarse_cells``; None with one level) flags the cell."""
    if near is None:
        return 1
    return 2 if near[c] else 1


@njit(cache=True)
def near_coarse_cells(cells, level, n, ncx, ncy, out) -> None:
    """out[c] = 1 if a coarse (level 1) particle among 0..n-1 lies in a cell within
    two cells of c (in x and in y), else 0. With cells of side >= the fine list
    radius, every pair or kernel sum that involves a coarse particle lies within
    two cells (list_radii: the coarse radius is below twice the fine one), and the
    others within one: only cells flagged here need the wider stencil.

    The cells holding a coarse particle are marked first, then the marks widened
    by two cells along x and then along y (a 5 x 5 box is the product of the two):
    one write per particle instead of 25 (4x faster on the TTS scene)."""
    has_coarse = np.zeros(ncx * ncy, dtype=np.uint8)
    for i in range(n):
        if level[i] != 0:
            has_coarse[cells[i]] = 1
    along_x = np.zeros(ncx * ncy, dtype=np.uint8)
    for cy in range(ncy):
        row = cy * ncx
        for cx in range(ncx):
            if has_coarse[row + cx]:
                for bx in range(max(cx - 2, 0), min(cx + 3, ncx)):
                    along_x[row + bx] = 1
    out[:] = 0
    for cy in range(ncy):
        for cx in range(ncx):
            if along_x[cy * ncx + cx]:
                for by in range(max(cy - 2, 0), min(cy + 3, ncy)):
                    out[by * ncx + cx] = 1


@njit(cache=True)
def _candidate_bound(cells, n_local, ostart, gstart, ncx, ncy, near=None) -> int:
    """Upper bound on the half-list length of ``_half_list_sorted`` (its candidates),
    cell by cell: the owned particles of a cell, in index order [ostart[c],
    ostart[c+1]), share their stencil, and the k-th of them has the candidates of
    the rest of its row after it, so the cell's count of those is a sum of an
    arithmetic series (the same total as particle by particle, 3x faster)."""
    total = 0
    for c in range(ncx * ncy):
        first = ostart[c]
        count = ostart[c + 1] - first
        if count == 0:
            continue
        cy = c // ncx
        w = _reach_of(near, c)
        # sum over i in [first, first + count) of ostart[c + w + 1] - (i + 1)
        total += count * (ostart[c + w + 1] - first) - count * (count + 1) // 2
        per_particle = 0
        for dy in range(1, w + 1):
            per_particle += ostart[c + dy * ncx + w + 1] - ostart[c + dy * ncx - w]
        for dy in range(-w, w + 1):
            ny = cy + dy
            if ny < 0 or ny >= ncy:
                continue
            c0 = c + dy * ncx
            per_particle += gstart[c0 + w + 1] - gstart[max(c0 - w, 0)]
        total += count * per_particle
    return total


@njit(cache=True, inline="always")
def _keep(xi, yi, ri, j, x, y, half_radius):
    """Candidate j goes in the list: its distance to (xi, yi) [m] is below the pair's
    list radius ri + half_radius[j], where ri is particle i's half list radius and
    ``half_radius`` one of the arrays of ``pair_half_radii`` (that of i's kind: a
    boundary i gets -inf for boundary j, a radius clamped to 0, no pair)."""
    ddx = xi - x[j]
    ddy = yi - y[j]
    r = max(ri + half_radius[j], 0.0)
    return ddx * ddx + ddy * ddy < r * r


def list_radii(support: float, skin: float) -> tuple[float, float, float]:
    """List radius [m] of the pair classes t = 0, 1, 2 (physics.kernels): the pair's
    support plus the skin."""
    return tuple(support * c + skin for c in PAIR_CLASS_SCALE)  # type: ignore[return-value]


@njit(cache=True)
def _fill_half_radii(kind, level, n, radius_t, half_liquid, half_boundary) -> None:
    for j in range(n):
        lv = 0 if level is None else level[j]
        half_liquid[j] = 0.5 * radius_t[2 * lv]
        half_boundary[j] = half_liquid[j] if kind[j] == LIQUID else -np.inf


def pair_half_radii(ps: ParticleSet, support: float, skin: float,
                    refined: bool) -> tuple[np.ndarray, np.ndarray]:
    """Half list radii [m] (n_total,) of the held particles, for a liquid and for a
    boundary partner: a pair (i, j) is listed within half_liquid[i] + half[j], with
    half = half_liquid if i is liquid, else half_boundary (-inf on boundary
    particles: boundary-boundary pairs never act on the liquid).

    half_liquid[j] is half the list radius of the pair of two particles of j's level
    (``list_radii``, classes 0 and 2), and the class-1 radius 1.5 support + skin is
    the mean of those two, so the sum gives every pair class's radius (classes 0 and
    2 bit for bit; class 1 to an ulp). Two loads and an add per candidate, instead of
    the level's and kind's loads and a class table's look-up: the list build
    1.3-1.6x faster on the TTS scene (docs/design-notes.md, 'Neighbour lists and skin')."""
    n = ps.n_total
    half_liquid, half_boundary = np.empty(n), np.empty(n)
    _fill_half_radii(ps.kind, ps.level if refined else None, n,
                     list_radii(support, skin), half_liquid, half_boundary)
    return half_liquid, half_boundary


@njit(cache=True, error_model="numpy")
def _half_list_sorted(x, y, kind, n_total, n_local, cells, ostart, gstart, gindex, ncx, ncy,
                      half_liquid, half_boundary, pair_start, pair_j, near=None) -> int:
    """Fill the half list when the owned particles are sorted by cell; returns its length.

    Owned i in cell c, with the stencil half-width w = 1 (2 in cells flagged by
    ``near``): owned j in [i+1, ostart[c+w+1]) and, in each of the w rows above,
    [ostart[c+dy ncx-w], ostart[c+dy ncx+w+1]), then the ghosts of the
    (2w+1)^2 cells around c; pair kept iff |x_i - x_j| is below its list radius
    (``_keep``, ``pair_half_radii``: none between two boundary particles). The grid
    has w_max empty margin columns on the right (make_grid), so the cells to the
    right and the rows above exist; a particle rounded into a left margin column
    reads empty margin cells of the row below as its left neighbours. pair_j must
    hold ``_candidate_bound`` entries (every candidate is written, and kept by
    advancing k by 1 if accepted: no branch). With two levels ``near`` must flag
    the cells within two of a coarse particle.
    """
    k = 0
    for i in range(n_local):
        pair_start[i] = k
        c = cells[i]
        xi = x[i]
        yi = y[i]
        ri = half_liquid[i]
        half = half_liquid if kind[i] == LIQUID else half_boundary
        w = _reach_of(near, c)
        # owned, same row (rest of own cell and the w cells to the right), then the
        # w rows above
        for j in range(i + 1, ostart[c + w + 1]):
            pair_j[k] = j
            k += np.int64(_keep(xi, yi, ri, j, x, y, half))
        for dy in range(1, w + 1):
            c0 = c + dy * ncx
            for j in range(ostart[c0 - w], ostart[c0 + w + 1]):
                pair_j[k] = j
                k += np.int64(_keep(xi, yi, ri, j, x, y, half))
        # ghosts of the (2w+1)^2 cells
        if n_total > n_local:
            cy = c // ncx
            for dy in range(-w, w + 1):
                ny = cy + dy
                if ny < 0 or ny >= ncy:
                    continue
                c0 = c + dy * ncx
                for s in range(gstart[max(c0 - w, 0)], gstart[c0 + w + 1]):
                    j = gindex[s]
                    pair_j[k] = j
                    k += np.int64(_keep(xi, yi, ri, j, x, y, half))
    for i in range(n_local, n_total + 1):
        pair_start[i] = k
    return k


@njit(cache=True)
def _half_list(x, y, kind, n_total, n_local, cells, start, index, ncx, ncy, half_liquid,
               half_boundary, pair_start, pair_j, fill, near=None):
    """Count (fill=False) or fill (fill=True) the half pair list (any storage order);
    the radii and ``near`` as in ``_half_list_sorted``."""
    k = 0
    for i in range(n_total):
        if fill:
            pair_start[i] = k
        c = cells[i]
        cx = c % ncx
        cy = c // ncx
        xi = x[i]
        yi = y[i]
        ghost_i = i >= n_local
        ri = half_liquid[i]
        half = half_liquid if kind[i] == LIQUID else half_boundary
        w = _reach_of(near, c)
        for dy in range(-w, w + 1):
            ny = cy + dy
            if ny < 0 or ny >= ncy:
                continue
            for dx in range(-w, w + 1):
                nx = cx + dx
                if nx < 0 or nx >= ncx:
                    continue
                c2 = ny * ncx + nx
                for s in range(start[c2], start[c2 + 1]):
                    j = index[s]
                    if j <= i:
                        continue
                    if ghost_i and j >= n_local:
                        continue
                    if _keep(xi, yi, ri, j, x, y, half):
                        if fill:
                            pair_j[k] = j
                        k += 1
    if fill:
        pair_start[n_total] = k
    return k


@dataclass
class MotionGrid:
    """Cells of the relative-motion test: ``cell`` (int64, (n_total,)) of each held
    particle at the build, -1 for those the grid leaves out, on ncx x ncy cells;
    ``box`` a scratch (rows, ncx * ncy) for the cells' boxes of
    displacement components [m] (4 rows, 8 on the coarse grid: all its particles,
    then the coarse ones alone)."""

    cell: np.ndarray
    ncx: int
    ncy: int
    box: np.ndarray


@dataclass
class NeighbourList:
    """Verlet half list and the cell grid it was built on."""

    pair_start: np.ndarray
    pair_j: np.ndarray
    grid: CellGrid
    radius: float
    #: the relative-motion test's cells (see list_is_stale): ``motion`` bins the fine
    #: (level 0) particles, all with one level; with two levels ``coarse_motion`` bins
    #: every particle on cells twice as wide, for the pairs with a coarse member
    motion: MotionGrid
    coarse_motion: MotionGrid | None
    #: the largest displacement [m] of a particle since the build that the list
    #: allows (``max_motion``)
    max_motion: float
    #: positions [m] (2, n_total) of the held particles at the last full relative-motion
    #: test, and that test's largest box difference [m] (inf: none since the build);
    #: see list_is_stale
    checked_xy: np.ndarray | None = None
    checked_extent: float = math.inf

    @property
    def n_pairs(self) -> int:
        return int(self.pair_start[-1])


def make_grid(ps: ParticleSet, size: float, margin: int = 1) -> tuple[CellGrid, np.ndarray]:
    """Cell grid over all particles of ``ps`` and the cell of each particle.

    ``margin`` empty cells on every side. The corner (x0, y0) is a whole number
    of cells and ``cell_of`` rounds independently of it, so grids built on
    different particle sets (owned only, owned + ghosts) have the same cell
    boundaries, the same row-major order of cells and the same cell for every
    particle: owned particles sorted on one are sorted on the other.
    """
    n = ps.n_total
    ix0 = math.floor(float(ps.x[:n].min()) / size) - margin
    iy0 = math.floor(float(ps.y[:n].min()) / size) - margin
    x0, y0 = ix0 * size, iy0 * size
    ncx = math.floor(float(ps.x[:n].max()) / size) - ix0 + 1 + margin
    ncy = math.floor(float(ps.y[:n].max()) / size) - iy0 + 1 + margin
    cells = np.empty(n, dtype=np.int64)
    cell_of(ps.x, ps.y, n, x0, y0, size, ncx, ncy, cells)
    return CellGrid(x0, y0, size, ncx, ncy, np.empty(0, np.int64), np.empty(0, np.int64)), cells


def _permute_owned(ps: ParticleSet, order: np.ndarray) -> None:
    """ps.permute_local(order), in place through one scratch array per dtype.

    xb, yb are skipped: the build overwrites them.
    """
    nl = ps.n_local
    scratch: dict = {}
    for name in _particles.STATE_FIELDS + _particles.WORK_FIELDS:
        if name in ("xb", "yb"):
            continue
        a = getattr(ps, name)
        tmp = scratch.get(a.dtype)
        if tmp is None:
            tmp = scratch[a.dtype] = np.empty(nl, dtype=a.dtype)
        _gather_inplace(a, order, nl, tmp)


@njit(cache=True)
def _is_sorted(cells: np.ndarray, n: int) -> bool:
    """True if cells[0..n-1] is non-decreasing."""
    for i in range(1, n):
        if cells[i] < cells[i - 1]:
            return False
    return True


def _margin(refined: bool) -> int:
    """Empty margin cells of a list's grid: the stencils reach 2 cells with levels."""
    return 2 if refined else 1


def sort_owned_by_cell(ps: ParticleSet, radius: float, refined: bool = False) -> np.ndarray:
    """Physically sort the owned particles into row-major order of cells of side
    ``radius`` [m] (the grid of ``make_grid``, with the margin of
    ``build_neighbour_list(..., refined)``, so that the build finds them sorted even
    where a particle lies on a cell boundary); ghosts stay. Returns the permutation.

    Equivalent to ``ps.permute_local(np.argsort(cells[:n_local], kind="stable"))``
    with ``cells`` from ``make_grid(ps, radius)``, but a counting sort and an
    in-place jitted gather (about 1.5x faster on 80 k particles).
    """
    grid, cells = make_grid(ps, radius, _margin(refined))
    order = _stable_cell_order(cells, ps.n_local, grid.ncx * grid.ncy)
    _permute_owned(ps, order)
    return order


def build_neighbour_list(ps: ParticleSet, support: float, skin: float,
                         sort: bool = True, refined: bool = False) -> NeighbourList:
    """Sort owned particles by cell (if ``sort``), index cells, build the half list.

    ``support`` [m] is the kernel support kappa*h, ``skin`` [m] the Verlet skin.
    ``refined``: two resolution levels (ps.level): each pair's radius is that of
    its class (list_radii); the cells keep the fine radius as side, and the
    stencils of the cells near a coarse particle (grid.near) reach two cells.
    The list's ``radius`` is then the largest, the coarse pairs'.
    Records the build positions in ps.xb, ps.yb. With ``sort=False`` the storage
    order is kept; if the owned particles are already in cell order (as after
    ``sort_owned_by_cell`` with the same radius) the fast sorted build is used.
    """
    radius_t = list_radii(support, skin)
    radius = radius_t[0]
    grid, cells = make_grid(ps, radius, _margin(refined))
    nl = ps.n_local
    n = ps.n_total
    ncell = grid.ncx * grid.ncy
    if refined:
        grid.near = np.empty(ncell, dtype=np.uint8)
        near_coarse_cells(cells, ps.level, n, grid.ncx, grid.ncy, grid.near)
    pair_start = np.empty(n + 1, dtype=np.int64)
    if sort:
        order = _stable_cell_order(cells, nl, ncell)
        _permute_owned(ps, order)
        cells[:nl] = cells[:nl][order]
    half_liquid, half_boundary = pair_half_radii(ps, support, skin, refined)
    if sort or _is_sorted(cells, nl):
        grid.cell_start, grid.cell_index, ostart, gstart, gindex = _index_sorted(
            cells, n, nl, ncell)
        cap = _candidate_bound(cells, nl, ostart, gstart, grid.ncx, grid.ncy, grid.near)
        buf = np.empty(cap + 1, dtype=_pair_dtype(n))
        count = _half_list_sorted(ps.x, ps.y, ps.kind, n, nl, cells, ostart, gstart, gindex,
                                  grid.ncx, grid.ncy, half_liquid, half_boundary, pair_start,
                                  buf, grid.near)
        pair_j = buf[:count]
    else:
        grid.cell_start, grid.cell_index = counting_sort(cells, n, ncell)
        dummy = np.empty(0, dtype=_pair_dtype(n))
        count = _half_list(ps.x, ps.y, ps.kind, n, nl, cells, grid.cell_start,
                           grid.cell_index, grid.ncx, grid.ncy, half_liquid, half_boundary,
                           pair_start, dummy, False, grid.near)
        pair_j = np.empty(count, dtype=_pair_dtype(n))
        _half_list(ps.x, ps.y, ps.kind, n, nl, cells, grid.cell_start, grid.cell_index,
                   grid.ncx, grid.ncy, half_liquid, half_boundary, pair_start, pair_j, True,
                   grid.near)
    ps.xb[:n] = ps.x[:n]
    ps.yb[:n] = ps.y[:n]
    motion_allowed = max_motion(support, skin, refined)
    fine = _motion_grid(ps, support + 2.0 * motion_allowed, 4)
    coarse = None
    if refined:
        fine.cell[:n][ps.level[:n] != 0] = -1
        coarse = _motion_grid(ps, 2.0 * support + 2.0 * motion_allowed, 8)
    return NeighbourList(pair_start, pair_j, grid, radius_t[2] if refined else radius,
                         fine, coarse, motion_allowed)


def max_motion(support: float, skin: float, refined: bool) -> float:
    """The largest displacement D [m] of any particle since the build for which the
    list, with the relative-motion test, still holds: skin + min(skin, s_max / 2),
    s_max the largest pair support (twice ``support`` with two levels). Why each bound
    (module docstring): pairs that no rank holds together were at least 2 (s_max +
    skin) apart (the halo width s_max + skin), and 2 D <= s_max + 2 skin keeps them out
    of the support; the motion cells are sized for D; and the near flags of the list's
    grid (two cells of side >= support + skin) still cover every coarse particle
    within 2 support of a point (the probes scan support + D around each point).
    Twice the skin, not more: wider motion cells bound the relative motion more
    loosely (on the TTS scene 2 skins rebuild 290 times; in a prototype of the same
    test 3 skins rebuilt 308 times and 1 skin 329; docs/design-notes.md, 'Neighbour
    lists and skin')."""
    s_max = support * (PAIR_CLASS_SCALE[2] if refined else PAIR_CLASS_SCALE[0])
    return skin + min(skin, 0.5 * s_max)


def _motion_grid(ps: ParticleSet, size: float, rows: int) -> MotionGrid:
    """Cells of side ``size`` [m] over the held particles, every one in its cell."""
    g, cell = make_grid(ps, size)
    return MotionGrid(cell, g.ncx, g.ncy, np.empty((rows, g.ncx * g.ncy)))


@njit(cache=True, inline="always")
def _d2(x, y, xb, yb, i):
    dx = x[i] - xb[i]
    dy = y[i] - yb[i]
    return dx * dx + dy * dy


@njit(cache=True, error_model="numpy")
def max_displacement2(x: np.ndarray, y: np.ndarray, xb: np.ndarray, yb: np.ndarray,
                      n: int) -> float:
    """Largest squared displacement [m^2] from (xb, yb) (the build's positions, or
    those of the last full relative-motion test), particles 0..n-1:

        max_i (x_i - xb_i)^2 + (y_i - yb_i)^2

    Four independent running maxima (particles i = 0, 1, 2, 3 mod 4) merged at the
    end: a single running maximum is a compare-select chain, one element per ~4
    cycles; four chains run 2x faster. The maximum is exact in any order, so the
    result is identical (NaNs are skipped).
    """
    b0 = 0.0
    b1 = 0.0
    b2 = 0.0
    b3 = 0.0
    m = n - n % 4
    for i in range(0, m, 4):
        d = _d2(x, y, xb, yb, i)
        b0 = d if d > b0 else b0
        d = _d2(x, y, xb, yb, i + 1)
        b1 = d if d > b1 else b1
        d = _d2(x, y, xb, yb, i + 2)
        b2 = d if d > b2 else b2
        d = _d2(x, y, xb, yb, i + 3)
        b3 = d if d > b3 else b3
    for i in range(m, n):
        d = _d2(x, y, xb, yb, i)
        b0 = d if d > b0 else b0
    b0 = b1 if b1 > b0 else b0
    b2 = b3 if b3 > b2 else b2
    return b2 if b2 > b0 else b0


@njit(cache=True, error_model="numpy")
def _fill_boxes(x, y, xb, yb, n, cell, level, box) -> None:
    """Per cell, the box [min, max] of the displacement components (x - xb, y - yb) [m]
    of particles 0..n-1 with cell >= 0: box rows 0-3 (min dx, max dx, min dy, max dy);
    with ``level`` (not None) rows 4-7 the same over the coarse (level 1) ones only."""
    box[:, :] = np.inf
    box[1::2, :] = -np.inf
    for i in range(n):
        c = cell[i]
        if c < 0:
            continue
        dx = x[i] - xb[i]
        dy = y[i] - yb[i]
        for r in range(0, 8 if level is not None and level[i] != 0 else 4, 4):
            box[r, c] = min(box[r, c], dx)
            box[r + 1, c] = max(box[r + 1, c], dx)
            box[r + 2, c] = min(box[r + 2, c], dy)
            box[r + 3, c] = max(box[r + 3, c], dy)


@njit(cache=True, error_model="numpy")
def _box_extent(box, a, b, ncx, ncy, symmetric, skin) -> float:
    """The largest bound [m] on |d_i - d_j| for i in the box set of rows a..a+3 at a
    cell and j in the set b..b+3 at the same or an adjacent cell: the length of the
    largest component-wise difference of the two boxes. ``symmetric`` (a == b): the
    cell and the four neighbours after it, else all nine. Stops at the first bound
    above ``skin`` [m] and returns that one."""
    s2 = skin * skin
    worst = 0.0
    for cy in range(ncy):
        for cx in range(ncx):
            p = cy * ncx + cx
            if box[a, p] > box[a + 1, p]:  # empty
                continue
            for k in range(5 if symmetric else 9):
                if symmetric:
                    ox = (0, 1, -1, 0, 1)[k]
                    oy = (0, 0, 1, 1, 1)[k]
                else:
                    ox = k % 3 - 1
                    oy = k // 3 - 1
                qx = cx + ox
                qy = cy + oy
                if qx < 0 or qx >= ncx or qy < 0 or qy >= ncy:
                    continue
                q = qy * ncx + qx
                if box[b, q] > box[b + 1, q]:
                    continue
                ex = max(box[a + 1, p] - box[b, q], box[b + 1, q] - box[a, p])
                ey = max(box[a + 3, p] - box[b + 2, q], box[b + 3, q] - box[a + 2, p])
                e2 = ex * ex + ey * ey
                if e2 > s2:
                    return math.sqrt(e2)
                worst = max(worst, e2)
    return math.sqrt(worst)


@njit(cache=True, error_model="numpy")
def _relative_motion_extent(x, y, xb, yb, n, cell, ncx, ncy, box, level, skin):
    """One motion grid's bound [m] on how much the displacements of two held
    particles that the list must keep apart can differ (``relative_motion_extent``):
    with ``level`` None the boxes of the particles on ``cell`` against each other
    (the fine grid), else the coarse particles' boxes against everyone's (the coarse
    grid); stops at the first bound above ``skin`` [m]."""
    _fill_boxes(x, y, xb, yb, n, cell, level, box)
    if level is None:
        return _box_extent(box, 0, 0, ncx, ncy, True, skin)
    return _box_extent(box, 4, 0, ncx, ncy, False, skin)


def motion_bounds(ps: ParticleSet, nlist: NeighbourList, n: int,
                  x: np.ndarray | None = None, y: np.ndarray | None = None
                  ) -> tuple[float, float]:
    """(d2, moved2) [m^2]: the largest squared displacement of particles 0..n-1 since
    the build, and since the last full relative-motion test (inf if none since the
    build), at ps.x, ps.y or at the positions ``x``, ``y`` [m]."""
    x = ps.x if x is None else x
    y = ps.y if y is None else y
    d2 = max_displacement2(x, y, ps.xb, ps.yb, n)
    checked = nlist.checked_xy
    moved2 = math.inf if checked is None else max_displacement2(x, y, checked[0],
                                                                checked[1], n)
    return d2, moved2


def quick_list_verdict(d2: float, moved2: float, checked_extent: float,
                       skin: float, max_motion: float) -> bool | None:
    """The tests of ``list_is_stale`` that need no relative-motion binning, from
    ``motion_bounds`` (d2, moved2 [m^2]), the last full test's extent [m], the skin
    [m] and the list's ``max_motion`` [m]: False if the usual test 2 max |d| <= skin
    passes (nothing can have come in) or if the last full test's bound still holds
    (module docstring); True if some particle moved more than max_motion (far pairs);
    None if only ``relative_motion_test`` can tell.

    Ghosts are copies or mirror images of owned particles, held since the same build
    and checked at the same full tests, so they move as far: the maxima of d2, moved2
    and the extent over every rank's owned particles give a verdict that holds for
    every rank's held ones (the solver's reduction, made while the ghosts' rows are
    on their way)."""
    if 4.0 * d2 <= skin * skin:
        return False
    if d2 > max_motion * max_motion:
        return True
    if checked_extent + 2.0 * math.sqrt(2.0 * moved2) <= skin:
        return False
    return None


def relative_motion_extent(ps: ParticleSet, nlist: NeighbourList, skin: float,
                           x: np.ndarray | None = None, y: np.ndarray | None = None
                           ) -> float:
    """The full test's bound [m] (the displacement boxes of the motion cells) over the
    held particles at ps.x, ps.y or ``x``, ``y`` [m] (n_total,): the list may miss a
    pair if it exceeds ``skin`` [m]. Remembers nothing (``remember_full_test``)."""
    x = ps.x if x is None else x
    y = ps.y if y is None else y
    n, fine, coarse = ps.n_total, nlist.motion, nlist.coarse_motion
    extent = _relative_motion_extent(x, y, ps.xb, ps.yb, n, fine.cell, fine.ncx, fine.ncy,
                                     fine.box, None, skin)
    if coarse is None or extent > skin:
        return extent
    return max(extent, _relative_motion_extent(x, y, ps.xb, ps.yb, n, coarse.cell,
                                               coarse.ncx, coarse.ncy, coarse.box,
                                               ps.level, skin))


def remember_full_test(ps: ParticleSet, nlist: NeighbourList, x: np.ndarray,
                       y: np.ndarray, extent: float) -> None:
    """Keep the held particles' positions ``x``, ``y`` [m] and the ``extent`` [m] of a
    full test that passed, for ``quick_list_verdict``. With several ranks only once
    every rank's test passed: the maxima over ranks that the solver judges by need
    every rank to remember the same tests."""
    n = ps.n_total
    checked = nlist.checked_xy
    if checked is None:
        checked = nlist.checked_xy = np.empty((2, len(nlist.motion.cell)))
    checked[0, :n] = x[:n]
    checked[1, :n] = y[:n]
    nlist.checked_extent = extent


def relative_motion_test(ps: ParticleSet, nlist: NeighbourList, skin: float,
                         x: np.ndarray | None = None, y: np.ndarray | None = None) -> bool:
    """``relative_motion_extent`` > ``skin``: True if the list may miss a pair; if not,
    remembers the test (``remember_full_test``)."""
    x = ps.x if x is None else x
    y = ps.y if y is None else y
    extent = relative_motion_extent(ps, nlist, skin, x, y)
    if extent > skin:
        return True
    remember_full_test(ps, nlist, x, y, extent)
    return False


def list_is_stale(ps: ParticleSet, nlist: NeighbourList, skin: float,
                  x: np.ndarray | None = None, y: np.ndarray | None = None) -> bool:
    """True if the Verlet list may miss a pair within the support, judged from the
    particles this rank holds (owned and ghosts, whose positions must be current:
    call after the ghost refresh). ``skin`` [m]; ``x``, ``y`` [m] (n_total,): judge
    these positions of the held particles instead of ps.x, ps.y (the solver's
    look-ahead to the end of a step). Every rank must take the same decision:
    combine the results with a maximum over ranks. See the module docstring for the
    test and why it is exact: ``quick_list_verdict``, then if need be
    ``relative_motion_test``."""
    d2, moved2 = motion_bounds(ps, nlist, ps.n_total, x, y)
    verdict = quick_list_verdict(d2, moved2, nlist.checked_extent, skin, nlist.max_motion)
    return relative_motion_test(ps, nlist, skin, x, y) if verdict is None else verdict
