"""What the scene's geometry (scene.geometry) adds to the planar SPH step and records.

The planar step is the method; the axisymmetric scene changes three things
(sphmpi.physics.axisymmetric): the pair sums take each particle's mass per radian
instead of its ring mass, the continuity equation gains the term -rho v_r / r, and the
integrals over the scene (void volume, liquid mass, kinetic energy) weigh by the ring
each particle stands for. :class:`PlanarTerms` does nothing of this, so that the planar
step runs the same code with or without the axisymmetric scene.
"""

from __future__ import annotations

import math

import numpy as np

from sphmpi.config import Config
from sphmpi.physics.axisymmetric import (AXIS_BLEND, AXIS_MIN_RADIUS, DILUTED_AREA,
                                         apply_hoop_divergence, count_diluted,
                                         masses_per_radian, promote_diluted)
from sphmpi.scene.geometry import SceneGeometry
from sphmpi.scene.particles import ParticleSet


class PlanarTerms:
    """scene.geometry = "planar": the masses [kg/m] are the pair sums' masses."""

    axisymmetric = False

    def __init__(self, cfg: Config) -> None:
        #: the full scene's liquid mass and kinetic energy over what the domain holds:
        #: one factor 2 per mirror plane
        self.integral_factor = 2 ** len(cfg.mirror_planes)

    def pair_masses(self, ps: ParticleSet) -> np.ndarray:
        """The masses of the planar pair sums (n_total,): ps.m."""
        return ps.m

    def continuity_sums(self, ps: ParticleSet) -> tuple[None, None]:
        """(None, None): the planar continuity pass sums nothing besides drho."""
        return None, None

    def add_continuity_terms(self, ps: ParticleSet, geo: SceneGeometry) -> None:
        """None: the planar continuity equation is the pair sums'."""

    def levels_due(self, ps: ParticleSet) -> bool:
        """False: a planar particle's level is the lattice's."""
        return False

    def update_levels(self, ps: ParticleSet) -> int:
        """0: a planar particle's level is the lattice's."""
        return 0

    def summary_units(self, units: dict[str, str]) -> dict[str, str]:
        """summary.json's units (io.summary.SUMMARY_UNITS, the planar scene's)."""
        return units

    def void_volume(self, void: np.ndarray) -> float:
        """NaN: a planar scene has a void area, not a volume."""
        return math.nan


class AxisymmetricTerms(PlanarTerms):
    """scene.geometry = "axisymmetric": x is the distance r [m] from the axis, ps.m the
    ring masses [kg]."""

    axisymmetric = True

    def __init__(self, cfg: Config, void_x: np.ndarray, void_cell_area: float) -> None:
        super().__init__(cfg)
        # the rings already go round the axis, the mirror plane x = 0; only the plane
        # y = 0 of the quarter domain halves the scene
        self.integral_factor = 2 if "y" in cfg.mirror_planes else 1
        self._mu = np.empty(0)
        self._hoop = np.empty(0)
        self._dvr = np.empty(0)
        self._dl = cfg.dl
        #: volume [m^3] of the ring each void point's cell sweeps, with the plane y = 0's
        #: half of the scene when it is a mirror
        self._void_ring_volume = (2.0 * math.pi * np.abs(void_x) * void_cell_area
                                  * self.integral_factor)

    def pair_masses(self, ps: ParticleSet) -> np.ndarray:
        """Masses per radian m / (2 pi |x|) [kg/m] of the held particles (a scratch array,
        valid until the next call)."""
        n = ps.n_total
        if len(self._mu) < n:
            self._mu = np.empty(n + n // 4)
        masses_per_radian(ps.m, ps.x, n, self._mu, AXIS_MIN_RADIUS * self._dl)
        return self._mu[:n]

    def summary_units(self, units: dict[str, str]) -> dict[str, str]:
        """summary.json's units: the force on the wall is the whole wall's [N]."""
        return {**units, "peak_wall_force": "N"}

    def levels_due(self, ps: ParticleSet) -> bool:
        """Whether an owned liquid particle's area has grown past DILUTED_AREA dL^2 at
        level 0 (checked at every step's list check: the step that finds one, on any
        rank, rebuilds the list, and :meth:`update_levels` promotes it there)."""
        return count_diluted(ps.m, ps.x, ps.rho, ps.kind, ps.level, ps.n_local,
                             DILUTED_AREA * self._dl * self._dl, AXIS_MIN_RADIUS * self._dl) > 0

    def update_levels(self, ps: ParticleSet) -> int:
        """Give the coarse level's h to the owned liquid particles whose area has grown
        past DILUTED_AREA dL^2 (physics.axisymmetric.promote_diluted), at a list build
        before the halo; returns how many."""
        return promote_diluted(ps.m, ps.x, ps.rho, ps.kind, ps.level, ps.n_local,
                               DILUTED_AREA * self._dl * self._dl, AXIS_MIN_RADIUS * self._dl)

    def continuity_sums(self, ps: ParticleSet) -> tuple[np.ndarray, np.ndarray]:
        """The arrays (n_total,), zeroed, into which the continuity pair pass sums the
        hoop terms (numerics.rates.compute_rates' ``hoop`` and ``dvr``), valid until
        :meth:`add_continuity_terms`."""
        n = ps.n_total
        if len(self._hoop) < n:
            self._hoop = np.empty(n + n // 4)
            self._dvr = np.empty(n + n // 4)
        self._hoop[:n] = 0.0
        self._dvr[:n] = 0.0
        return self._hoop[:n], self._dvr[:n]

    def add_continuity_terms(self, ps: ParticleSet, geo: SceneGeometry) -> None:
        """-rho <v_r / r> into the owned particles' density rate, from the hoop sums of
        the continuity pass just made (:meth:`continuity_sums`) at its state (x, vxe,
        rhoe)."""
        apply_hoop_divergence(ps.drho, ps.x, ps.rhoe, self._hoop, self._dvr, ps.n_local,
                              AXIS_BLEND * geo.h)

    def void_volume(self, void: np.ndarray) -> float:
        """Void volume [m^3] of the whole scene: the rings of the void points' cells
        (``void``: which points are void)."""
        return float(self._void_ring_volume[void].sum())


def geometry_terms(cfg: Config, void_x: np.ndarray, void_cell_area: float) -> PlanarTerms:
    """The terms of cfg's scene.geometry (``void_x`` [m], ``void_cell_area`` [m^2]: the
    void test's points, probes.ProbeGrids)."""
    if cfg.axisymmetric:
        return AxisymmetricTerms(cfg, void_x, void_cell_area)
    return PlanarTerms(cfg)
