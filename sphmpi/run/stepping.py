"""The time step: one step of the particles, the same for every method and scene.

Every phase is a small, testable jitted kernel, and :class:`Stepper` calls them in
order. The order of one step with the default ``time.integrator = "symplectic"``
(numerics.integrator):

1. ``kick_half_drift``  half kick, half drift to the midpoint (run.integrators), and
   the mirror planes' and the particle wall's reflections (run.boundaries)
2. if the list may miss a pair (numerics.neighbours.list_is_stale): migrate,
   re-balance, new halo and Verlet list (parallel.slabs); otherwise refresh the
   ghosts
3. ``compute_rates(momentum=False)`` the density rate at the midpoint (paper
   Eq 3); ``density_half_drift``: new density, second half drift
4. as 2
5. ``update_eos``   Tait pressure and sound speed of the new density;
   with sph.wall = "adami" the wall pressure extrapolated from the liquid
   (numerics.wall, one more ghost exchange)
6. ``compute_rates`` momentum over the half list (paper Eqs 3-4)
7. ``velocity_kick``
8. next dt, and the far-field ring's inner radius, in one reduction
9. far-field ring velocity from the fitted sink strength (run.boundaries)

With ``"predictor"`` (LAMMPS's fix sph) steps 1-4 are one ``kick_drift`` and
a ghost refresh, step 6 computes the continuity rate too and step 7 is
``final_kick``. One :meth:`Stepper.advance` serves every integrator and boundary
fix: the integrator's units (``initial``, ``midpoint``, ``final``) and the fixes
(``reflect``, ``apply_wall``, ``update_farfield``) are called at fixed points of it.

The stepper reads nothing of the simulation that drives it: each call gets the
values it needs (how many steps at most, the end time), and it works with its
collaborators only: the slab domain, the run state (step, time, dt, list builds),
the phase timers, the recorder (the wall probe after each step), the balance window
and the instability detector (at each list build). Every rank runs the step on its
slab; the only collective operations are the halo exchange and the reductions
(rebuild decision, far-field sink strength, dt), so 1 and N ranks do the same
arithmetic up to summation order.
"""

from __future__ import annotations

import math
import time as wallclock

import numpy as np
from mpi4py import MPI

from sphmpi.config import Config
from sphmpi.numerics.integrator import cfl_limits, cfl_time_step, half_drift_positions
from sphmpi.numerics.neighbours import (NeighbourList, build_neighbour_list, motion_bounds,
                                        quick_list_verdict, relative_motion_extent,
                                        relative_motion_test, remember_full_test,
                                        sort_owned_by_cell)
from sphmpi.numerics.rates import (SkinPairTuner, compute_rates, pair_class_constants,
                                   update_eos)
from sphmpi.parallel.slabs import SlabDomain
from sphmpi.run.balance import BalanceWindow
from sphmpi.run.boundaries import BoundaryFixes
from sphmpi.run.integrators import INTEGRATORS
from sphmpi.run.recorder import Recorder
from sphmpi.run.stability import InstabilityDetector
from sphmpi.run.state import RunState
from sphmpi.scene.geometry import SceneGeometry
from sphmpi.scene.particles import ParticleSet
from sphmpi.timers import PhaseTimers


class Stepper:
    """The steps of one run of ``cfg``: the particles ``ps`` (set by :meth:`start` or
    :meth:`resume`), their Verlet list ``nlist``, and the step's constants and buffers.

    :meth:`advance` is the one step, with every integrator and boundary fix (design
    notes, "Time loop").

    ``b`` [Pa] and ``p_min`` [Pa]: the Tait EOS's B and the liquid pressure's floor.
    """

    def __init__(self, cfg: Config, geo: SceneGeometry, domain: SlabDomain, state: RunState,
                 timers: PhaseTimers, recorder: Recorder, balance: BalanceWindow,
                 detector: InstabilityDetector, b: float, p_min: float) -> None:
        self.cfg, self.geo, self.domain, self.state, self.timers = cfg, geo, domain, state, timers
        self.recorder, self.balance, self.detector = recorder, balance, detector
        self.b, self.p_min = b, p_min
        self.ps: ParticleSet
        self.nlist: NeighbourList
        #: delta h c0 [m^2/s] of the density diffusion (numerics.rates; 0: off)
        self._delta_hc = cfg.sph.delta * geo.h * cfg.sph.c0
        #: the pair classes' constants with two resolution levels (else None)
        self._class_constants = (
            pair_class_constants(geo.kernel_code, geo.h, geo.support, cfg.sph.alpha,
                                 cfg.sph.viscosity_eps, geo.grad_scale, self._delta_hc)
            if geo.refined else None)
        #: the largest squared displacement [m^2] of a particle since the list's build,
        #: over all ranks, at the current positions (from the list check's reduction):
        #: the probes scan that much farther around each point (recorder.probe_reach_moved)
        self.moved2 = 0.0
        #: the pair loop's treatment of the listed pairs in the skin, one tuner per kind
        #: of pass, keyed (continuity, momentum): timed choices, the same results
        self._skin_tuners = {(c, m): SkinPairTuner() for c in (False, True)
                             for m in (False, True)}
        #: the far field, the wall models and the mirror planes (boundaries)
        self.fixes = BoundaryFixes(cfg, geo, domain, b, p_min)
        #: the time integrator (integrators: time.integrator)
        self.integrator = INTEGRATORS[cfg.time.integrator](self.fixes.wall_density)
        #: scratch [m] for the end-of-step positions (_end_of_step_positions)
        self._end_x, self._end_y = np.empty(0), np.empty(0)
        #: the per-step reductions' own buffers (SlabDomain.reduce_in_place): the list's
        #: motion bounds (d2, moved2, extent; now, then at the step's end) and, at the
        #: end of a time-balance window, the busy seconds this rank's speed estimate
        #: gives for the window's work, minus them and its last re-cut's seconds, and
        #: whether a particle is due to change level (run.geometry_terms); the CFL limits
        #: and ring radius (vmax, amax, -r)
        self._step_bounds, self._step_limits = np.zeros(10), np.zeros(3)

    # -- the start ----------------------------------------------------------------
    def start(self, ps: ParticleSet) -> None:
        """Begin with the scattered particles ``ps``: their list, rates and first dt."""
        self.ps = ps
        self.nlist = self._rebuild()
        self._evaluate_rates()
        self.state.dt = self._reduce_step_end()

    def resume(self, ps: ParticleSet, same_layout: bool) -> None:
        """Continue with the checkpointed particles ``ps``: on the ranks that wrote the
        checkpoint (``same_layout``), the Verlet list rebuilt at the positions of the
        last build, so the run continues bit for bit; else a new decomposition's list."""
        self.ps = ps
        if not same_layout:
            self.nlist = self._rebuild()
            return
        dom, nl = self.domain, ps.n_local
        x_now, y_now = ps.x[:nl].copy(), ps.y[:nl].copy()
        ps.x[:nl], ps.y[:nl] = ps.xb[:nl], ps.yb[:nl]  # the halo and list as built
        dom.build_halo(ps)
        self.nlist = build_neighbour_list(ps, self.geo.support, self.geo.skin, sort=False,
                                          refined=self.geo.refined)
        ps.x[:nl], ps.y[:nl] = x_now, y_now
        self.moved2 = math.inf  # until the next check: the probes' widest stencils
        dom.exchange_ghosts(ps)

    # -- steps --------------------------------------------------------------------
    def step(self) -> None:
        """One step (:meth:`advance`), then its wall probe sample."""
        self.advance()
        self.recorder.track_peak(self.ps, self.nlist, self.moved2)

    def _agree(self, flag: bool) -> bool:
        """True on every rank if ``flag`` is true on any."""
        return bool(self.domain.max(float(flag)))

    def _pair_pass(self, continuity: bool, momentum: bool) -> None:
        """compute_rates over the Verlet list with the ghost-refreshed positions, vxe
        and rhoe: drho if ``continuity``, ax, ay if ``momentum`` (the other is left
        as it was)."""
        ps, geo, sph = self.ps, self.geo, self.cfg.sph
        tuner = self._skin_tuners[(continuity, momentum)]
        skip_skin = tuner.choose()
        terms = self.recorder.terms
        hoop, dvr = terms.continuity_sums(ps) if continuity else (None, None)
        t0 = wallclock.perf_counter()
        compute_rates(ps.x, ps.y, ps.vxe, ps.vye, ps.rhoe, ps.pob2, ps.cs,
                      terms.pair_masses(ps),
                      self.nlist.pair_start, self.nlist.pair_j, ps.n_total, geo.kernel_code,
                      geo.h, geo.support, sph.alpha, sph.viscosity_eps, ps.ax, ps.ay, ps.drho,
                      geo.grad_scale, self._delta_hc,
                      self.fixes.free_slip_kinds(ps),
                      continuity, momentum, ps.level if geo.refined else None,
                      self._class_constants, skip_skin, hoop, dvr)
        tuner.record((wallclock.perf_counter() - t0) / max(self.nlist.n_pairs, 1))
        if continuity:
            terms.add_continuity_terms(ps, geo)

    def _evaluate_rates(self) -> None:
        """EOS (and the Adami wall), then the momentum equation, and with the predictor
        integrator the continuity equation in the same pass."""
        ps, sph = self.ps, self.cfg.sph
        update_eos(ps.rhoe, ps.p, ps.pob2, ps.cs, ps.n_total, sph.rho0, sph.c0, self.b,
                   self.p_min)
        self.fixes.apply_wall(ps, self.nlist)
        self._pair_pass(continuity=self.integrator.continuity_with_momentum, momentum=True)

    def _evaluate_continuity(self) -> None:
        """drho alone at the midpoint (symplectic integrator); ax, ay keep a^n."""
        self._pair_pass(continuity=True, momentum=False)

    def _reduce_step_end(self) -> float:
        """The next time step [s], and with the pressure boundary the far-field ring's
        inner radius [m] (``fixes.ring_inner_radius``, which moves inward with the
        collapse; the band of liquid that sets the ring's speed lies just inside it:
        a band fixed at R_S empties once the liquid has moved one support).

        One Allreduce (MAX) serves both, the ring's minimum as the maximum of minus
        its radius: every collective is a point where a rank waits for the slowest
        (call after the velocity kick: the CFL limits are those of the liquid, which
        the far-field update does not touch)."""
        t, ps = self.cfg.time, self.ps
        adaptive, ring = t.dt == "cfl", self.fixes.ring
        vmax, amax = (cfl_limits(ps.vx, ps.vy, ps.cs, ps.ax, ps.ay, ps.kind, ps.n_local,
                                 ps.level if self.geo.refined else None)
                      if adaptive else (0.0, 0.0))
        if adaptive or ring:
            limits = self._step_limits
            limits[0], limits[1], limits[2] = vmax, amax, -self.fixes.local_ring_radius(ps)
            vmax, amax, minus_r = self.domain.reduce_in_place(limits, MPI.MAX)
            self.fixes.ring_inner_radius = -minus_r
        if not adaptive:
            return float(t.dt)
        return cfl_time_step(t.cfl, self.geo.h, vmax, amax, self.cfg.sph.alpha)

    def _rebuild(self) -> NeighbourList:
        """Migrate, re-balance, sort owned particles by cell, new halo and Verlet list."""
        ps, geo, dom = self.ps, self.geo, self.domain
        t0 = wallclock.perf_counter()
        self.detector.check_positions(ps)
        old = getattr(self, "nlist", None)  # None at the first build: count particles
        recut = self.balance.rebalance(ps, old, self.state.step)
        self.recorder.terms.update_levels(ps)
        dom.migrate(ps)
        sort_owned_by_cell(ps, geo.support + geo.skin, geo.refined)  # the list's cells
        dom.build_halo(ps)
        self.moved2 = 0.0
        nlist = build_neighbour_list(ps, geo.support, geo.skin, sort=False, refined=geo.refined)
        if recut and old is not None:  # the first build's cost includes loading the code
            self.balance.recut_seconds = wallclock.perf_counter() - t0
        return nlist

    def _refresh_ghosts(self) -> None:
        """The per-step ghost refresh (SlabDomain.exchange_ghosts), timed as "ghosts"."""
        self.domain.exchange_ghosts(self.ps)
        self.timers.lap("ghosts")

    def _maybe_rebuild(self, lookahead_dt: float | None = None) -> bool:
        """Refresh the ghosts, then rebuild if the list may miss a pair (on any rank).

        The ghosts' rows travel while the owned particles' motion bounds are taken
        (``motion_bounds``); their maxima over ranks give ``quick_list_verdict`` for
        every rank's held particles, and that reduction is the step's one point where
        the ranks wait for each other. Only where it cannot tell do the held
        particles, ghosts refreshed, get the full ``relative_motion_test`` (on every
        rank, so that all remember the same test) and a second reduction.

        With ``lookahead_dt`` (the symplectic half step: its dt [s]) the same reduction
        also judges the list at the positions the step will end at, which are known
        then (``half_drift_positions``, bit for bit). Returns True if the list holds
        there too, so that the end of the step needs no check: one collective per
        step fewer wherever no rebuild is due."""
        ps, nlist, dom, timers = self.ps, self.nlist, self.domain, self.timers
        skin, nl = self.geo.skin, self.ps.n_local
        bounds = self._step_bounds  # (d2, moved2, extent) now, then at the step's end
        dom.start_ghost_refresh(ps)
        timers.lap("ghosts")
        bounds[0], bounds[1] = motion_bounds(ps, nlist, nl)
        bounds[2] = bounds[5] = nlist.checked_extent
        bounds[3] = bounds[4] = math.inf
        if lookahead_dt is not None:
            owned_end = self._end_of_step_positions(lookahead_dt, nl)
            bounds[3], bounds[4] = motion_bounds(ps, nlist, nl, *owned_end)
        window_ends, predicted = self.balance.close_if_due(ps, nlist, self.state.step)
        bounds[6], bounds[7], bounds[8] = predicted, -predicted, self.balance.recut_seconds
        bounds[9] = float(self.recorder.terms.levels_due(ps))
        dom.reduce_in_place(bounds, MPI.MAX)
        stale = quick_list_verdict(bounds[0], bounds[1], bounds[2], skin, nlist.max_motion)
        if bounds[9] > 0.0:  # a level changes at this step whatever the ranks, in a rebuild
            stale = True
        if window_ends and self.balance.recut_pays(bounds[6], -bounds[7], bounds[8]):
            stale = True  # a rebuild that re-balances by the estimated speeds
        stale_at_end = quick_list_verdict(bounds[3], bounds[4], bounds[5], skin,
                                          nlist.max_motion)
        self.moved2 = bounds[0]
        timers.lap("neighbour")
        dom.finish_ghost_refresh(ps)
        timers.lap("ghosts")
        if stale is None:
            # the full test, and the look-ahead again from the positions it remembers
            # (a rank whose test passed while another's failed remembers it, but the
            # list is then rebuilt, which forgets every test)
            bounds[0] = relative_motion_test(ps, nlist, skin)
            if lookahead_dt is not None:
                bounds[3], bounds[4] = motion_bounds(ps, nlist, nl, *owned_end)
                bounds[5] = nlist.checked_extent
            dom.reduce_in_place(bounds, MPI.MAX)
            stale = bool(bounds[0])
            stale_at_end = quick_list_verdict(bounds[3], bounds[4], bounds[5], skin,
                                              nlist.max_motion)
        if lookahead_dt is None or stale:
            stale_at_end = True
        elif stale_at_end is None:
            # remembered only if every rank's passed: no rebuild follows a failure here
            x_end, y_end = self._end_of_step_positions(lookahead_dt)
            extent = relative_motion_extent(ps, nlist, skin, x_end, y_end)
            stale_at_end = self._agree(extent > skin)
            if not stale_at_end:
                remember_full_test(ps, nlist, x_end, y_end, extent)
        if stale:
            self.nlist = self._rebuild()
            self.state.n_rebuilds += 1
        timers.lap("neighbour")
        return not (stale or stale_at_end)

    def _end_of_step_positions(self, dt: float, n: int | None = None
                               ) -> tuple[np.ndarray, np.ndarray]:
        """Where the held particles 0..n-1 (default: all, owned and ghosts; n_local:
        the owned ones) will be at the end of the symplectic step of size dt [s],
        called at its half step: views of scratch arrays (n,) [m], reused from step
        to step."""
        ps, dom = self.ps, self.domain
        n = ps.n_total if n is None else n
        if len(self._end_x) < n:
            self._end_x, self._end_y = np.empty(n + n // 4), np.empty(n + n // 4)
        x, y = self._end_x[:n], self._end_y[:n]
        first = dom.first_mirror
        planes = dict(dom.mirrors)  # axis -> position [m]; one plane per axis at most
        n_reflect = n if first is None else min(first, n)
        backstop = self.fixes.wall_backstop
        half_drift_positions(ps.x, ps.y, ps.vxe, ps.vye, n, dt, n_reflect, "x" in planes,
                             "y" in planes or backstop,
                             self.geo.wall_y if backstop else planes.get("y", 0.0), x, y,
                             ps.kind if backstop else None)
        if n == ps.n_total:
            dom.mirror_positions(ps, x, y)
        return x, y

    def advance(self) -> None:
        """One time step of size state.dt (run.integrators: time.integrator)."""
        ps, st, timers, integrator, fixes = (self.ps, self.state, self.timers,
                                             self.integrator, self.fixes)
        dt = st.dt
        list_holds_at_end = False
        timers.mark()
        integrator.initial(ps, dt)
        fixes.reflect(ps)
        if integrator.has_midpoint:
            timers.lap("integrate")
            list_holds_at_end = self._maybe_rebuild(lookahead_dt=dt)
            self._evaluate_continuity()
            timers.lap("rates")
            integrator.midpoint(ps, dt)
            fixes.reflect(ps)
        timers.lap("integrate")
        if list_holds_at_end:
            self._refresh_ghosts()
            self.moved2 = self._step_bounds[3]  # judged at these positions already
        else:
            self._maybe_rebuild()
        self._evaluate_rates()
        timers.lap("rates")
        integrator.final(ps, dt)
        timers.lap("integrate")
        next_dt = self._reduce_step_end()
        timers.lap("time_step")
        st.sink_strength = fixes.update_farfield(ps, dt, st.sink_strength)
        st.step += 1
        st.time += dt
        st.dt = next_dt
        timers.lap("boundary")
