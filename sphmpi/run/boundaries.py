"""The boundary fixes of a run, in one place: the far-field pressure ring, the wall
models and the mirror planes. The stepper calls them at fixed points of its step
(sphmpi.run.stepping.Stepper.advance):

- after each drift, :meth:`BoundaryFixes.reflect`: particles a drift took across a
  mirror plane (a symmetry plane or the mirror wall) are mirrored back, and liquid
  across the surface of a particle wall (the backstop);
- after the EOS, :meth:`BoundaryFixes.apply_wall`: with sph.wall = "adami" the wall
  pressure extrapolated from the liquid (numerics.wall), and the free-slip pairs of
  the momentum pass (:meth:`BoundaryFixes.free_slip_kinds`);
- at the end of the step, :meth:`BoundaryFixes.update_farfield`: the far-field ring's
  velocities from the fitted sink strength (scene.boundary), at the ring's inner
  radius that the step's last reduction gives (``ring_inner_radius``).
"""

from __future__ import annotations

import math

import numpy as np
from mpi4py import MPI

from sphmpi.config import Config
from sphmpi.numerics.integrator import reflect_at_plane
from sphmpi.numerics.neighbours import NeighbourList
from sphmpi.numerics.wall import AdamiWall
from sphmpi.parallel.slabs import SlabDomain
from sphmpi.scene.boundary import (outer_flow_fit_sums, ring_inner_radius,
                                   set_farfield_velocity, set_outer_flow, sink_fit_sums)
from sphmpi.scene.geometry import SceneGeometry
from sphmpi.scene.particles import ParticleSet


class BoundaryFixes:
    """The boundary fixes of one run of ``cfg``. ``b`` [Pa] and ``p_min`` [Pa]: the
    Tait EOS's B and the liquid pressure's floor (for the Adami wall's pressure)."""

    def __init__(self, cfg: Config, geo: SceneGeometry, domain: SlabDomain, b: float,
                 p_min: float) -> None:
        self.geo, self.domain = geo, domain
        self.wall: AdamiWall | None = (
            AdamiWall(geo.kernel_code, geo.h, geo.support, cfg.sph.rho0, cfg.sph.c0, b,
                      geo.rho_init, geo.refined, p_min)
            if cfg.sph.wall == "adami" else None)
        #: a particle wall: liquid that crosses its surface y = -d is reflected back
        #: (numerics.integrator.reflect_at_plane), in every integrator
        self.wall_backstop = geo.has_wall and geo.wall_particles
        #: whether the wall's density follows the continuity equation, and its floor
        #: [kg/m^3]: none with sph.wall_tension (the default)
        self.wall_density = (cfg.sph.wall == "dynamic",
                             -math.inf if cfg.sph.wall_tension else cfg.sph.rho0)
        #: the far-field ring (scene.boundary = "pressure" or "unbounded"), moving with
        #: the flow of a line sink, or of a point sink on the axis in the axisymmetric scene
        self.ring = cfg.scene.boundary in ("pressure", "unbounded")
        #: the ring as the boundary of the unbounded outer flow (scene.boundary)
        self.unbounded = cfg.scene.boundary == "unbounded"
        self.spherical_sink = cfg.axisymmetric
        self.p_inf, self.rho0, self.b = cfg.scene.p_inf, cfg.sph.rho0, b
        #: inner radius [m] of the far-field ring (pressure boundary), set with the
        #: next step at the end of each step (Stepper._reduce_step_end)
        self.ring_inner_radius = math.inf
        #: the far-field fit's sums (num, den), reduced in place
        self._sums = np.zeros(2)

    def reflect(self, ps: ParticleSet) -> None:
        """Mirror back particles that a drift took across a mirror plane (a symmetry
        plane or the mirror wall), and liquid across the surface of a particle wall."""
        if self.wall_backstop:
            reflect_at_plane(ps.y, ps.vy, ps.vye, ps.n_local, self.geo.wall_y, ps.kind)
        for axis, at in self.domain.mirrors:
            if axis == "x":
                reflect_at_plane(ps.x, ps.vx, ps.vxe, ps.n_local, at)
            else:
                reflect_at_plane(ps.y, ps.vy, ps.vye, ps.n_local, at)

    def apply_wall(self, ps: ParticleSet, nlist: NeighbourList) -> None:
        """The Adami wall's pressure and velocity from the liquid (one more ghost
        exchange); nothing for the other wall models."""
        if self.wall is not None:
            self.wall.apply(ps, nlist, self.domain)

    def free_slip_kinds(self, ps: ParticleSet) -> np.ndarray | None:
        """The kinds that make the momentum pass free-slip at the Adami wall, else None."""
        return ps.kind if self.wall is not None else None

    def local_ring_radius(self, ps: ParticleSet) -> float:
        """This rank's smallest radius [m] of a far-field particle (inf without a ring);
        the step's last reduction takes the minimum over ranks."""
        return ring_inner_radius(ps.x, ps.y, ps.kind, ps.n_local) if self.ring else math.inf

    def update_farfield(self, ps: ParticleSet, dt: float, q: float) -> float:
        """The far-field ring's velocities (and with the unbounded outer flow its
        densities) at the end of a step of dt [s]; returns the sink strength Q [m^2/s
        planar, m^3/s axisymmetric] for the next step. With "pressure" Q is the one
        fitted to the band of liquid just inside the ring, with "unbounded" the
        ``q`` of this step advanced by dt dQ/dt, dQ/dt fitted to the band's
        pressures (scene.boundary). One reduction (SUM)."""
        if not self.ring:
            return q
        geo = self.geo
        r_out = min(self.ring_inner_radius, geo.liquid_radius)  # from _reduce_step_end
        r_in = r_out - geo.max_support
        spherical = self.spherical_sink
        if self.unbounded:
            num, den = outer_flow_fit_sums(ps.x, ps.y, ps.p, ps.kind, ps.n_local, r_in, r_out,
                                           geo.image_y, geo.has_wall, q, self.p_inf,
                                           self.rho0)
        else:
            num, den = sink_fit_sums(ps.x, ps.y, ps.vx, ps.vy, ps.kind, ps.n_local, r_in,
                                     r_out, geo.image_y, geo.has_wall, spherical)
        sums = self._sums
        sums[0], sums[1] = num, den
        num, den = self.domain.reduce_in_place(sums, MPI.SUM)
        fitted = num / den if den > 0 else 0.0
        if not self.unbounded:
            set_farfield_velocity(ps.x, ps.y, ps.vx, ps.vy, ps.kind, ps.n_local, fitted,
                                  geo.image_y, geo.has_wall, spherical)
            return fitted
        q += dt * fitted
        set_outer_flow(ps.x, ps.y, ps.vx, ps.vy, ps.rho, ps.kind, ps.n_local, q, fitted,
                       geo.image_y, geo.has_wall, self.p_inf, self.rho0, self.b)
        return q
