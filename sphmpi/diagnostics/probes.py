"""Field probes: void area, wall probe pressure, jet speed and liquid statistics.

- Void area: the area where the kernel-interpolated fluid fraction
  phi(x) = sum_j (m_j / rho_j) W(x - x_j) (all particles, liquid and boundary)
  is below 0.5, counted on an auxiliary grid of spacing dL/2 over the initial
  cavity (r < 1.05 R0, above the wall).
- Wall probe pressure: the mean, over sample points of the probe disc
  (diameter 0.01 mm, centred on the wall surface under the cavity centre),
  of the Shepard-interpolated liquid pressure
  P(x) = sum_liquid (m_j/rho_j) P_j W / sum_liquid (m_j/rho_j) W.
  Only the liquid half of the disc (y >= -d) holds liquid; the samples are a
  grid of spacing min(dL/4, radius/4) on that half disc. With the mirror wall
  (sph.wall = "mirror") the sums include the liquid's mirror images, so the
  kernel sum is complete on the wall and, at gamma = 0, the probe is exactly
  the free collapse's centre probe (the symmetry identity). With wall
  particles the Shepard normalisation makes up for the liquid kernel cut at
  the wall, and the same formula reads what the liquid next to the wall holds;
  it reads lower there because that liquid holds less: at the focus of the
  collapse the wall particles push back with their own pressure (the
  dynamic wall's continuity equation sees the wall at rest, the Adami wall
  takes the liquid's pressure averaged over a kernel support), not with the
  converging mirror liquid's, so the liquid is stopped more softly. A sample where the
  liquid kernel weight sum (m/rho) W is below 0.2 lies in the cavity and
  counts as the cavity pressure P_b = 0 (for gamma < 1 the probe starts inside
  the cavity). When dL is larger
  than the probe radius (R0/dL < 20 at R0 = 100 um), the probe is narrower
  than the kernel and reports the kernel-smoothed pressure at the wall point,
  averaged over about one support (~2.6 dL with Wendland C2). Without a wall
  the probe is the full disc at the cavity centre, where the collapse ends.
- Wall line: the Shepard liquid pressure, as for the probe, at points dL/2
  apart on the wall surface over |x| < 3 R0 (the plane y = 0 without a
  wall): the wall pressure profile p(t, x) and the force on the wall
  (diagnostics.wall_load).
- Jet speed: the largest downward speed of the liquid on the axis inside the
  initial cavity: the Shepard-interpolated -v_y (as the probe's pressure) at points
  dL/2 apart on x = 0, |y| < R0, taken where the liquid weight sum (m/rho) W is at
  least 0.5 (the point lies in the liquid, up to its free surface). The jet of
  Plesset & Chapman is the speed of the cavity's surface on the axis; the
  interpolated field gives it as the liquid's kernel-averaged velocity there, where
  the largest single particle's speed would report the noise of the few free-surface
  particles at the jet's tip, which grows with resolution. In the axisymmetric
  scene the sums take the pair sums' masses per radian, as the void test does: the
  average over the (r, z) plane about the point.

Each quantity is returned as partial sums/extrema so that the parallel layer
can reduce them over ranks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sphmpi.physics.eos import liquid_pressure
from sphmpi.physics.kernels import kernel_value_constants, kernel_w_pre
from sphmpi.scene.geometry import SceneGeometry
from sphmpi.scene.particles import LIQUID

PROBE_DIAMETER = 0.01e-3  # m, paper section 3.2
#: half-width of the wall line [R0]: the wall load is sampled over |x| < 3 R0, past the
#: +-2 R0 that the cavity's imprint on the wall spans at the stand-offs of the paper
WALL_LINE_HALF_WIDTH = 3.0
#: a void-grid point with fluid fraction phi below this is cavity
VOID_PHI = 0.5
#: an axis point with a liquid weight sum (m/rho) W below this is cavity: its
#: interpolated velocity is not the liquid's (the free surface has about 0.5)
JET_MIN_LIQUID_WEIGHT = 0.5


@dataclass(frozen=True)
class ProbeGrids:
    """Sample points [m]: the void-area grid (with its cell area [m^2]) and the wall probe."""

    void_x: np.ndarray
    void_y: np.ndarray
    void_cell_area: float
    probe_x: np.ndarray
    probe_y: np.ndarray
    #: the probe's points as rows: row r is probe_x[probe_rows[r]:probe_rows[r + 1]], all
    #: at one y, x ascending in steps of probe_spacing [m], the rows' y ascending in the
    #: same steps (n_rows + 1,)
    probe_rows: np.ndarray
    probe_spacing: float
    #: the wall line: points [m] on the wall surface y = -d (the plane y = 0 through the
    #: cavity centre without a wall), |x| < WALL_LINE_HALF_WIDTH R0 (x > 0 with the
    #: plane x = 0 a mirror), spaced line_spacing [m] and staggered about x = 0; one
    #: row in probe_rows' sense (line_rows = [0, n])
    line_x: np.ndarray
    line_y: np.ndarray
    line_rows: np.ndarray
    line_spacing: float
    #: the jet's axis: points [m] on x = 0 inside the initial cavity (|y| < R0, above the
    #: wall; y > 0 with the plane y = 0 a mirror), spaced axis_spacing [m] and staggered
    #: about y = 0, ascending; each point its own row in probe_rows' sense
    axis_x: np.ndarray
    axis_y: np.ndarray
    axis_rows: np.ndarray
    axis_spacing: float

    @property
    def sample_sets(self) -> tuple:
        """The probe disc and the wall line as one tuple for :func:`wall_sample_sums`."""
        return (self.probe_x, self.probe_y, self.probe_rows, self.probe_spacing,
                self.line_x, self.line_y, self.line_rows, self.line_spacing)

    @property
    def n_samples(self) -> int:
        """Points of the probe disc and the wall line together."""
        return len(self.probe_x) + len(self.line_x)


def make_probe_grids(geo: SceneGeometry, mirrors: tuple[str, ...] = ()) -> ProbeGrids:
    """Auxiliary grids over the initial cavity and over the wall probe disc.

    Both grids are staggered (no point on x = 0 or y = 0), so that with
    symmetry planes (``mirrors``) the points kept, x > 0 (and y > 0), are
    exactly one half (quarter) of the full set.
    """
    r0 = geo.cavity_radius
    s = 0.5 * geo.dl
    n = int(math.ceil(1.05 * r0 / s))
    ax = (np.arange(-n, n) + 0.5) * s
    gx, gy = np.meshgrid(ax, ax)
    inside = (np.hypot(gx, gy) < 1.05 * r0) & (gy > geo.wall_y)
    rad = 0.5 * PROBE_DIAMETER
    sp = min(0.25 * geo.dl, 0.25 * rad)
    m = int(math.ceil(rad / sp))
    pa = (np.arange(-m, m) + 0.5) * sp
    px, py = np.meshgrid(pa, pa)
    disc = px**2 + py**2 <= rad * rad
    if geo.has_wall:
        disc &= py >= 0.0
        py = py + geo.wall_y
    if "x" in mirrors:
        inside &= gx > 0
        disc &= px > 0
    if "y" in mirrors:
        inside &= gy > 0
        disc &= py > 0
    # row-major: the disc's points on one grid row are a run of consecutive columns
    probe_y = np.ascontiguousarray(py[disc])
    rows = np.concatenate([[0], np.flatnonzero(np.diff(probe_y)) + 1, [len(probe_y)]])
    n_line = int(math.ceil(WALL_LINE_HALF_WIDTH * r0 / s))
    line_x = (np.arange(-n_line, n_line) + 0.5) * s
    if "x" in mirrors:
        line_x = line_x[line_x > 0]
    line_y = np.full(len(line_x), geo.wall_y if geo.has_wall else 0.0)
    n_axis = int(math.ceil(r0 / s))
    axis_y = (np.arange(-n_axis, n_axis) + 0.5) * s
    axis_y = axis_y[(axis_y > geo.wall_y) & (axis_y > 0 if "y" in mirrors else True)]
    return ProbeGrids(
        void_x=np.ascontiguousarray(gx[inside]), void_y=np.ascontiguousarray(gy[inside]),
        void_cell_area=s * s,
        probe_x=np.ascontiguousarray(px[disc]), probe_y=probe_y,
        probe_rows=rows.astype(np.int64), probe_spacing=sp,
        line_x=np.ascontiguousarray(line_x), line_y=line_y,
        line_rows=np.array([0, len(line_x)], dtype=np.int64), line_spacing=s,
        axis_x=np.zeros(len(axis_y)), axis_y=np.ascontiguousarray(axis_y),
        axis_rows=np.arange(len(axis_y) + 1, dtype=np.int64), axis_spacing=s,
    )


@njit(cache=True, inline="always")
def _level_kernel_constants(kernel_code, h, support):
    """Per resolution level (0: h, 1: 2 h): squared support [m^2] and the kernel's
    value constants (physics.kernels.kernel_value_constants), as tuples."""
    inv_h, cw = kernel_value_constants(kernel_code, h)
    inv_h1, cw1 = kernel_value_constants(kernel_code, 2.0 * h)
    s2 = support * support
    return (s2, 4.0 * s2), (inv_h, inv_h1), (cw, cw1)


@njit(cache=True, inline="always")
def _point_stencil(fx, fy, cells, ncx, ncy, cell_start):
    """The cells within ``cells`` cell sides of a point, and whether they are all empty.

    (fx, fy) is the point in cell units from the grid's origin; the stencil is
    the cells [x_first, x_last] x [y_first, y_last] (clipped to the ncx x ncy
    grid) that overlap the square of half side ``cells`` around it. Most of
    the void grid lies in the empty cavity: a stencil row's cells are
    consecutive in the cell order, so one difference of ``cell_start`` per row
    tells an empty stencil (the point adds 0) before any scan.
    """
    x_first = max(int(math.floor(fx - cells)), 0)
    x_last = min(int(math.floor(fx + cells)), ncx - 1)
    y_first = max(int(math.floor(fy - cells)), 0)
    y_last = min(int(math.floor(fy + cells)), ncy - 1)
    empty = True
    if x_first <= x_last:
        for ny in range(y_first, y_last + 1):
            if cell_start[ny * ncx + x_last + 1] > cell_start[ny * ncx + x_first]:
                empty = False
                break
    return x_first, x_last, y_first, y_last, empty


@njit(cache=True)
def fluid_fraction_at_points(gx, gy, x, y, m, rho, image_of, cell_start, cell_index, x0, y0,
                             size, ncx, ncy, kernel_code, h, support, phi_cap, phi,
                             lo=-np.inf, hi=np.inf, along_x=True, level=None, near=None,
                             moved=0.0):
    """Per sample point (gx, gy) [m]: phi = sum (m/rho) W over all particles (the
    fluid fraction of the void test), added into ``phi``.

    Only particles j with image_of[j] >= 0 count (this rank's owned particles and
    their mirror images, see ``SlabDomain.image_of``), with the density of
    rho[image_of[j]]: the sums are this rank's share, and their sum over ranks is
    the whole interpolant, with no density exchange to the ghosts. The cell grid
    must have side >= support (the Verlet grid does).

    A point stops adding once its phi reaches ``phi_cap[g]`` (np.inf: never): every
    term is >= 0, so a share at the cap means a total at or above it, and a total
    below it is summed in full, bit for bit. The void test phi < 0.5 needs no more,
    and skips about half the work in the liquid.

    Only the points whose x (``along_x``) or y coordinate [m] lies in [lo, hi) are
    summed, those that a rank's particles reach; the others are left as they are.

    With ``level`` (the particles' resolution levels; None: one level) particle j
    enters with its own smoothing length h 2^level[j] and support (``h``,
    ``support``: level 0's); ``near`` (the grid's flags, neighbours.near_coarse_cells)
    widens the scan to the coarse support around the points near a coarse particle.
    ``moved`` [m]: the largest displacement of a particle since the grid's build (at
    most neighbours.max_motion, 2 skins): each point scans the cells within its
    support plus ``moved`` of it, those that can hold a particle within its support.
    """
    s2_l, inv_h_l, cw_l = _level_kernel_constants(kernel_code, h, support)
    s2 = s2_l[0]
    inv_h = inv_h_l[0]
    cw = cw_l[0]
    for g in range(len(gx)):
        px = gx[g]
        py = gy[g]
        c_axis = px if along_x else py
        if c_axis < lo or c_axis >= hi:
            continue
        fx = (px - x0) / size
        fy = (py - y0) / size
        cx = int(fx)
        cy = int(fy)
        a_phi = 0.0
        cap = phi_cap[g]
        reach = support  # [m]: a particle's support, plus how far it may have moved
        if near is not None and near[min(max(cy, 0), ncy - 1) * ncx + min(max(cx, 0),
                                                                       ncx - 1)]:
            reach = 2.0 * support
        x_first, x_last, y_first, y_last, empty = _point_stencil(
            fx, fy, (reach + moved) / size, ncx, ncy, cell_start)
        if empty:
            continue
        # The point's own cell first, then the rest of the stencil row by row: the
        # nearest particles weigh most, so a capped point in the liquid reaches its cap
        # after a few of them (4x less work late in the collapse). Capped or not, the
        # order is the same, so a point below its cap gets the full sum bit for bit.
        own = cy * ncx + cx if 0 <= cx < ncx and 0 <= cy < ncy else -1
        for sweep in range(2):
            for ny in range(y_first, y_last + 1):
                if a_phi >= cap:
                    break
                for nx in range(x_first, x_last + 1):
                    if a_phi >= cap:
                        break
                    c = ny * ncx + nx
                    if (c == own) != (sweep == 0):
                        continue
                    for s in range(cell_start[c], cell_start[c + 1]):
                        j = cell_index[s]
                        src = image_of[j]
                        if src < 0:
                            continue
                        dx = px - x[j]
                        dy = py - y[j]
                        r2 = dx * dx + dy * dy
                        if level is None:
                            if r2 >= s2:
                                continue
                            wk = kernel_w_pre(kernel_code, math.sqrt(r2), inv_h, cw)
                        else:
                            lj = level[j]
                            if r2 >= s2_l[lj]:
                                continue
                            wk = kernel_w_pre(kernel_code, math.sqrt(r2), inv_h_l[lj], cw_l[lj])
                        a_phi += m[j] / rho[src] * wk
                        if a_phi >= cap:
                            break
        phi[g] += a_phi


@njit(cache=True)
def liquid_shepard_sums(gx, gy, x, y, m, rho, kind, image_of, cell_start, cell_index, x0, y0,
                        size, ncx, ncy, kernel_code, h, support, rho0, b, wsum_liquid,
                        pw_liquid, level=None, moved=0.0, rows=None, spacing=0.0,
                        p_min=-math.inf, vy=None):
    """Per sample point (gx, gy) [m] of a small patch (the wall probe disc), over the
    liquid: wsum = sum (m/rho) W [-] and pw = sum (m/rho) P W [Pa], added into
    ``wsum_liquid`` and ``pw_liquid``; P is the liquid pressure of rho (``rho0``
    [kg/m^3], ``b`` [Pa], floor ``p_min`` [Pa]: physics.eos.liquid_pressure, the
    solver's EOS). Which particles count (image_of), their densities, the
    grid and ``level`` are as in :func:`fluid_fraction_at_points`.

    With ``vy`` (the particles' v_y [m/s]) the second sum is sum (m/rho) (-v_y) W
    [m/s] instead, for the jet's axis: a mirror image takes its source's v_y,
    reversed if the image lies across a plane y = const (its y differs from the
    source's; an image across x = const has the source's y and v_y).

    Particle by particle: each liquid particle in the cells that reach the patch's
    bounding box is visited once, its volume m/rho and pressure computed once, and
    added at every point within its support. The wall probe has ~100 points within
    a few supports of each other: a scan of 3 x 3 cells per point tests each
    particle ~100 times and takes its power 7 ~50 times; here each once, and only
    this rank's liquid particles are visited, so the ranks that meet under the
    cavity share the work (docs/design-notes.md, 'Probes and void area').

    With ``rows`` and ``spacing`` [m] (ProbeGrids.probe_rows, probe_spacing: the
    points as rows of one y, evenly spaced in y and x) a particle visits only the points
    of the rows within its support, and of those the run of columns that can be:
    at R0/dL 133 (full domain) the probe has 1110 points in 27 rows, of which a
    support holds at most ~85 (Lucy, 1.3 dL) or ~340 (Wendland C2, 2.6 dL). The
    same sums bit for bit (each point still adds its particles in their order).
    """
    n_points = len(gx)
    if n_points == 0:
        return
    s2_l, inv_h_l, cw_l = _level_kernel_constants(kernel_code, h, support)
    # a coarse particle's support is 2 h_0-supports; ``moved`` [m] as in
    # fluid_fraction_at_points
    reach = (support if level is None else 2.0 * support) + moved
    x_lo, x_hi, y_lo, y_hi = gx[0], gx[0], gy[0], gy[0]
    for g in range(1, n_points):
        x_lo = min(x_lo, gx[g])
        x_hi = max(x_hi, gx[g])
        y_lo = min(y_lo, gy[g])
        y_hi = max(y_hi, gy[g])
    cx_lo = max(int(math.floor((x_lo - reach - x0) / size)), 0)
    cx_hi = min(int(math.floor((x_hi + reach - x0) / size)), ncx - 1)
    cy_lo = max(int(math.floor((y_lo - reach - y0) / size)), 0)
    cy_hi = min(int(math.floor((y_hi + reach - y0) / size)), ncy - 1)
    if rows is not None:
        # each row's first point as a column of the grid from x_lo
        n_rows = len(rows) - 1
        col0 = np.empty(n_rows, dtype=np.int64)
        for r in range(n_rows):
            col0[r] = int(round((gx[rows[r]] - x_lo) / spacing))
    for cy in range(cy_lo, cy_hi + 1):
        for cx in range(cx_lo, cx_hi + 1):
            c = cy * ncx + cx
            for s in range(cell_start[c], cell_start[c + 1]):
                j = cell_index[s]
                src = image_of[j]
                if src < 0 or kind[j] != LIQUID:
                    continue
                lj = 0 if level is None else level[j]
                s2_j = s2_l[lj]
                inv_h_j = inv_h_l[lj]
                cw_j = cw_l[lj]
                rho_j = rho[src]
                vol = m[j] / rho_j
                if vy is None:
                    vol_p = vol * liquid_pressure(rho_j, rho0, b, p_min)
                elif y[j] == y[src]:
                    vol_p = -vol * vy[src]
                else:
                    vol_p = vol * vy[src]
                xj = x[j]
                yj = y[j]
                if rows is None:
                    _add_at_points(gx, gy, 0, n_points, xj, yj, s2_j, kernel_code, inv_h_j,
                                   cw_j, vol, vol_p, wsum_liquid, pw_liquid)
                    continue
                # the rows and columns of the support's square, one more each side for
                # rounding: the test r2 < s2_j in _add_at_points decides
                reach_j = math.sqrt(s2_j)
                r_lo = max(int(math.floor((yj - reach_j - y_lo) / spacing)) - 1, 0)
                r_hi = min(int(math.ceil((yj + reach_j - y_lo) / spacing)) + 1, n_rows - 1)
                c_lo = int(math.floor((xj - reach_j - x_lo) / spacing)) - 1
                c_hi = int(math.ceil((xj + reach_j - x_lo) / spacing)) + 1
                for r in range(r_lo, r_hi + 1):
                    first = rows[r]
                    dy = gy[first] - yj
                    if dy * dy >= s2_j:  # then r2 >= s2_j at every point of the row
                        continue
                    k_lo = max(c_lo - col0[r], 0)
                    k_hi = min(c_hi - col0[r], rows[r + 1] - first - 1)
                    if k_lo <= k_hi:
                        _add_at_points(gx, gy, first + k_lo, first + k_hi + 1, xj, yj, s2_j,
                                       kernel_code, inv_h_j, cw_j, vol, vol_p, wsum_liquid,
                                       pw_liquid)


@njit(cache=True, inline="always")
def _add_at_points(gx, gy, first, end, xj, yj, s2_j, kernel_code, inv_h_j, cw_j, vol, vol_p,
                   wsum_liquid, pw_liquid):
    """Add one particle's (m/rho) W and (m/rho) P W at the points first..end-1 within
    its support (squared radius s2_j [m^2])."""
    for g in range(first, end):
        dx = gx[g] - xj
        dy = gy[g] - yj
        r2 = dx * dx + dy * dy
        if r2 < s2_j:
            wk = kernel_w_pre(kernel_code, math.sqrt(r2), inv_h_j, cw_j)
            wsum_liquid[g] += vol * wk
            pw_liquid[g] += vol_p * wk


#: below this liquid kernel weight a probe point counts as void (P_b = 0); a point
#: on the wall under liquid has about 0.5, one in the cavity 0
PROBE_MIN_LIQUID_WEIGHT = 0.2


def shepard_pressure(wsum_liquid: np.ndarray, pw_liquid: np.ndarray) -> np.ndarray:
    """The Shepard liquid pressure pw / wsum [Pa] at each point, the cavity pressure
    P_b = 0 where the liquid weight is below PROBE_MIN_LIQUID_WEIGHT (shape of the
    inputs)."""
    wet = wsum_liquid >= PROBE_MIN_LIQUID_WEIGHT
    return np.where(wet, pw_liquid / np.where(wet, wsum_liquid, 1.0), 0.0)


def mean_probe_pressure(wsum_liquid: np.ndarray, pw_liquid: np.ndarray,
                        weights: np.ndarray | None = None) -> np.ndarray:
    """Mean over the probe points (the last axis) of the Shepard liquid pressure
    [Pa], 0 where void: shape (...) of the inputs' (..., n_points), e.g. one value
    per buffered sample (NaN without probe points). ``weights`` (n_points,): the
    points' shares of the probe's volume (the axisymmetric scene: their distances from
    the axis, as the rings they stand for); None: equal shares."""
    if wsum_liquid.shape[-1] == 0:
        return np.full(wsum_liquid.shape[:-1], np.nan)
    p = shepard_pressure(wsum_liquid, pw_liquid)
    if weights is None:
        return p.mean(axis=-1)
    return p @ weights / weights.sum()


def jet_speed(wsum: np.ndarray, vw: np.ndarray) -> float:
    """The jet speed [m/s] from the axis points' liquid sums (the module's 'Jet
    speed'): the largest Shepard -v_y = vw / wsum where the liquid weight ``wsum``
    reaches JET_MIN_LIQUID_WEIGHT, and 0 where none does or none moves down."""
    wet = wsum >= JET_MIN_LIQUID_WEIGHT
    if not wet.any():
        return 0.0
    return max(float((vw[wet] / wsum[wet]).max()), 0.0)


@njit(cache=True)
def wall_sample_sums(sets, x, y, m, rho, kind, image_of, cell_start, cell_index, x0, y0,
                     size, ncx, ncy, kernel_code, h, support, rho0, b, wsum, pw, level=None,
                     moved=0.0, p_min=-math.inf):
    """The liquid Shepard sums (:func:`liquid_shepard_sums`) of the probe disc, then of
    the wall line, into ``wsum`` and ``pw`` (n_probe + n_line,): ``sets`` is
    ProbeGrids.sample_sets; the other arguments as liquid_shepard_sums'."""
    probe_x, probe_y, probe_rows, probe_spacing, line_x, line_y, line_rows, line_spacing = sets
    npr = len(probe_x)
    liquid_shepard_sums(probe_x, probe_y, x, y, m, rho, kind, image_of, cell_start,
                        cell_index, x0, y0, size, ncx, ncy, kernel_code, h, support, rho0, b,
                        wsum[:npr], pw[:npr], level, moved, probe_rows, probe_spacing, p_min)
    liquid_shepard_sums(line_x, line_y, x, y, m, rho, kind, image_of, cell_start,
                        cell_index, x0, y0, size, ncx, ncy, kernel_code, h, support, rho0, b,
                        wsum[npr:], pw[npr:], level, moved, line_rows, line_spacing, p_min)


@njit(cache=True)
def liquid_statistics(vx, vy, rho, m, kind, n):
    """Over liquid particles 0..n-1: (count, mass [kg/m], kinetic energy [J/m],
    max speed [m/s], min and max density [kg/m^3])."""
    count = 0
    mass = 0.0
    ke = 0.0
    vmax2 = 0.0
    rmin = np.inf
    rmax = -np.inf
    for i in range(n):
        if kind[i] != LIQUID:
            continue
        count += 1
        v2 = vx[i] * vx[i] + vy[i] * vy[i]
        mass += m[i]
        ke += 0.5 * m[i] * v2
        if v2 > vmax2:
            vmax2 = v2
        if rho[i] < rmin:
            rmin = rho[i]
        if rho[i] > rmax:
            rmax = rho[i]
    return count, mass, ke, math.sqrt(vmax2), rmin, rmax
