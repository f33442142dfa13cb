"""Scene geometry and particle set-up (paper section 2.2, Fig 1).

Cavity centre at the origin. Regions, with r = |x|:

- cavity   r < R0 (and y > -d): empty, P_b = 0;
- liquid   R0 < r < R_S (and y > -d): water at P_inf;
- ring     R_S < r < R_S + shell (and y > -d): the far-field boundary;
- wall     -d - shell < y < -d, r < R_S + shell: fixed solid, d = gamma R0
  (no particles with the mirror wall, sph.wall = "mirror": the plane y = -d
  mirrors the liquid, parallel.slabs).

``standoff = "none"`` leaves the wall out (the gamma -> infinity reference).
With ``symmetry = "half"`` only x > 0 is built (the plane x = 0 becomes a
mirror, see ``parallel.slabs``), with ``"quarter"`` only x > 0, y > 0.
Particles sit on a square lattice of spacing dL = R0 / resolution at
((i + 1/2) dL, -d + (k + 1/2) dL), so that x = 0 is a mirror line of the
lattice and the wall surface y = -d lies half a spacing from the first rows
on either side. The shell (ring and wall) is one kernel support plus one
spacing thick. Every particle starts at rest with the density of P_inf,
rho = rho0 (1 + P_inf/B)^(1/7), and mass rho dL^2 (per unit depth). In the
axisymmetric scene (``scene.geometry``) x is the distance r from the axis, y the
axial coordinate z, and a particle is the ring its lattice cell sweeps about the
axis: mass 2 pi x rho dL^2 [kg] (sphmpi.physics.axisymmetric).

Two resolution levels (``scene.fine_radius``): the lattice is cut into
blocks of 2 x 2 points, aligned with x = 0 and y = -d. A block whose centre
lies at r >= fine_radius becomes one coarse particle (level 1) at its centre,
with spacing 2 dL, smoothing length 2h and mass rho (2 dL)^2; the others keep
their four fine particles (level 0). The far field barely moves (liquid from
2 R0 ends near 1.7 R0 at the collapse), so it does not need the cavity's dL.
A pair of levels takes the mean smoothing length (physics.kernels). The shell
is then one coarse support plus one coarse spacing thick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sphmpi.config import Config, resolve_fine_radius
from sphmpi.physics.axisymmetric import ring_masses
from sphmpi.physics.eos import tait_density
from sphmpi.physics.kernels import KERNEL_CODES, lattice_gradient_factor, support_radius
from sphmpi.scene.particles import FARFIELD, LIQUID, WALL, ParticleSet
from sphmpi.scene.relax import relax_interface


@dataclass(frozen=True)
class SceneGeometry:
    """Derived lengths of a scene [m] and the method's constants."""

    cavity_radius: float
    liquid_radius: float
    standoff_distance: float | None  # d [m], None without a wall
    dl: float
    h: float
    support: float
    shell: float
    skin: float
    rho_init: float
    kernel_code: int
    #: factor on every kernel gradient: 1 / the lattice sum with sph.gradient_correction
    #: = "lattice" (physics.kernels.lattice_gradient_factor), else 1
    grad_scale: float = 1.0
    #: radius [m] of the fully resolved region (inf: one level, dL everywhere)
    fine_radius: float = math.inf
    #: the wall is made of particles (False: the mirror wall, sph.wall = "mirror", is
    #: the liquid's mirror image in the plane y = -d and has no particles of its own)
    wall_particles: bool = True

    #: levels given to particles as the run goes (the axisymmetric scene's diluted
    #: rings, physics.axisymmetric.promote_diluted), on a lattice of one spacing
    adaptive_levels: bool = False

    @property
    def refined(self) -> bool:
        """True with two resolution levels (scene.fine_radius, or adaptive levels)."""
        return math.isfinite(self.fine_radius) or self.adaptive_levels

    @property
    def max_support(self) -> float:
        """Largest kernel support [m] of any pair: 2 supports with two levels."""
        return 2.0 * self.support if self.refined else self.support

    @property
    def has_wall(self) -> bool:
        return self.standoff_distance is not None

    @property
    def wall_y(self) -> float:
        """y of the wall surface [m] (-d); -inf without a wall."""
        return -self.standoff_distance if self.has_wall else -math.inf

    @property
    def image_y(self) -> float:
        """y of the mirror image of the cavity centre in the wall [m] (-2d)."""
        return -2.0 * self.standoff_distance if self.has_wall else 0.0


def scene_geometry(cfg: Config) -> SceneGeometry:
    """Lengths and constants of the scene described by ``cfg``."""
    s = cfg.scene
    dl = cfg.dl
    support = support_radius(cfg.sph.kernel, cfg.h)
    d = None if s.standoff == "none" else float(s.standoff) * s.cavity_radius
    fine_r0 = resolve_fine_radius(cfg)  # as stored, unless cfg was built without load_config
    fine = math.inf if fine_r0 == "none" else float(fine_r0) * s.cavity_radius
    # spacing and support of the outer level; the shell is as thick as the widest support
    # that can meet it
    coarse = 2.0 if math.isfinite(fine) or cfg.axisymmetric else 1.0
    return SceneGeometry(
        cavity_radius=s.cavity_radius,
        liquid_radius=s.liquid_radius * s.cavity_radius,
        standoff_distance=d,
        dl=dl,
        h=cfg.h,
        support=support,
        shell=coarse * (support + dl),
        skin=cfg.sph.skin * dl,
        rho_init=float(tait_density(s.p_inf, cfg.sph.rho0, cfg.sph.c0)),
        kernel_code=KERNEL_CODES[cfg.sph.kernel],
        grad_scale=(1.0 / lattice_gradient_factor(cfg.sph.kernel, cfg.sph.h_over_dl)
                    if cfg.sph.gradient_correction == "lattice" else 1.0),
        fine_radius=fine,
        wall_particles=cfg.sph.wall != "mirror",
        adaptive_levels=cfg.axisymmetric,
    )


def classify(x: np.ndarray, y: np.ndarray, geo: SceneGeometry) -> np.ndarray:
    """Kind of each lattice point: LIQUID, FARFIELD, WALL, or -1 (empty)."""
    r = np.hypot(x, y)
    outer = geo.liquid_radius + geo.shell
    kind = np.full(x.shape, -1, dtype=np.int8)
    above = y > geo.wall_y
    kind[above & (r > geo.cavity_radius) & (r < geo.liquid_radius)] = LIQUID
    kind[above & (r >= geo.liquid_radius) & (r < outer)] = FARFIELD
    if geo.has_wall and geo.wall_particles:
        kind[~above & (y > geo.wall_y - geo.shell) & (r < outer)] = WALL
    return kind


def build_particles(cfg: Config, relax: bool = True) -> tuple[ParticleSet, SceneGeometry]:
    """All particles of the scene on one rank, in lattice order, at rest; with two
    levels the liquid at their interface relaxed (scene.relax; ``relax=False``: not)."""
    geo = scene_geometry(cfg)
    dl = geo.dl
    outer = geo.liquid_radius + geo.shell
    n_half = int(math.ceil(outer / dl)) + 1
    xs = (np.arange(-n_half, n_half) + 0.5) * dl
    y_base = geo.wall_y if geo.has_wall else 0.0
    ks = np.arange(-2 * n_half - 2, 2 * n_half + 2)
    ys = y_base + (ks + 0.5) * dl
    ys = ys[np.abs(ys) < outer + dl]
    # the half (quarter) that a symmetry plane keeps, before the lattice is made: the
    # same points in the same order (a 2 x 2 block lies on one side of a plane), at
    # half (a quarter of) the set-up's peak memory
    mirrors = cfg.mirror_planes
    if "x" in mirrors:
        xs = xs[xs > 0]
    if "y" in mirrors:
        ys = ys[ys > 0]
    X, Y = np.meshgrid(xs, ys)
    X = X.ravel()
    Y = Y.ravel()
    level = np.zeros(X.shape, dtype=np.int8)
    if math.isfinite(geo.fine_radius):
        X, Y, level = coarsen_outside(X, Y, geo.fine_radius, dl, y_base)
    kind = classify(X, Y, geo)
    keep = kind >= 0
    X, Y, kind, level = X[keep], Y[keep], kind[keep], level[keep]
    n = len(X)
    rho = np.full(n, geo.rho_init)
    spacing = dl * 2.0 ** level
    mass = rho * spacing * spacing
    if cfg.axisymmetric:
        mass = ring_masses(mass, X)
    ps = ParticleSet(
        x=np.ascontiguousarray(X), y=np.ascontiguousarray(Y),
        vx=np.zeros(n), vy=np.zeros(n), rho=rho, m=mass,
        kind=kind.astype(np.int8), pid=np.arange(n, dtype=np.int64), n_local=n,
        level=level,
    )
    if math.isfinite(geo.fine_radius) and relax:
        relax_interface(ps, geo.fine_radius, geo.cavity_radius, dl, geo.support,
                        geo.kernel_code, geo.h, geo.grad_scale,
                        cfg.scene.p_inf / geo.rho_init**2,
                        mirrors + ((cfg.wall_mirror,) if cfg.wall_mirror else ()))
    return ps, geo


def coarsen_outside(x: np.ndarray, y: np.ndarray, fine_radius: float, dl: float,
                    y_base: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Replace each 2 x 2 block of lattice points (x, y) [m] whose centre lies at
    r >= ``fine_radius`` [m] by one point at the centre; blocks have edges at
    x = 2 dL i and y = y_base + 2 dL k. Returns (x, y, level): the kept fine points
    (level 0), then the block centres (level 1), each coarse point once."""
    i = np.rint(x / dl - 0.5).astype(np.int64)  # lattice indices: x = (i + 1/2) dL
    k = np.rint((y - y_base) / dl - 0.5).astype(np.int64)
    bx, by = i // 2, k // 2
    cx = (bx + 0.5) * 2.0 * dl
    cy = y_base + (by + 0.5) * 2.0 * dl
    coarse = np.hypot(cx, cy) >= fine_radius
    # one point per coarse block: its lower-left one, in (bx, by) order
    first = coarse & (i % 2 == 0) & (k % 2 == 0)
    fbx, fby = bx[first], by[first]
    order = np.argsort((fbx - fbx.min()) * (fby.max() - fby.min() + 1) + (fby - fby.min()),
                       kind="stable") if len(fbx) else np.empty(0, np.int64)
    xc = (fbx[order] + 0.5) * 2.0 * dl
    yc = y_base + (fby[order] + 0.5) * 2.0 * dl
    level = np.concatenate([np.zeros(np.count_nonzero(~coarse), np.int8),
                            np.ones(len(xc), np.int8)])
    return np.concatenate([x[~coarse], xc]), np.concatenate([y[~coarse], yc]), level
