"""The time loop of one cavity-collapse run, as LAMMPS's ``Verlet::run``: a loop that
only delegates.

Per pass, :meth:`Simulation.run` calls, in order, each phase once, and charges it to
the phase timers (sphmpi.timers, the names of sphmpi.run.recorder.PHASES):

1. step: one step and its wall probe sample (sphmpi.run.stepping.Stepper.step; the
   stepper charges its own phases: integrate, neighbour, ghosts, rates, time_step,
   boundary, probe);
   the load balance and the position check ride on the step's list check and list
   builds (sphmpi.run.balance, sphmpi.run.stability);
2. record, every output.every steps: the time series and the instability check of
   the recorded values (sphmpi.run.recorder, sphmpi.run.stability), "diagnostics";
3. checkpoint: written when due, or when a stop is agreed (sphmpi.run.checkpointing),
   "output";
4. snapshot, every output.snapshot_every steps and at the collapse, "output";
5. progress, every output.progress_seconds of wall time.

The loop ends at the end time (:meth:`Simulation.end_time`), at an agreed stop or at
an instability; every decision to end is taken on values that are the same on every
rank.
"""

from __future__ import annotations

import math
import os
import time as wallclock
from typing import Callable

import numpy as np
from mpi4py import MPI

from sphmpi.config import Config
from sphmpi.diagnostics.collapse import series_collapse_time
from sphmpi.diagnostics.probes import ProbeGrids
from sphmpi.diagnostics.rayleigh_plesset import rayleigh_collapse_time
from sphmpi.diagnostics.wall_load import WallLoad
from sphmpi.io.checkpoint import Checkpoint
from sphmpi.log import ensure_mpi, process_age
from sphmpi.numerics.neighbours import NeighbourList
from sphmpi.numerics.wall import AdamiWall
from sphmpi.parallel.slabs import SlabDomain
from sphmpi.physics.eos import pressure_floor, tait_b
from sphmpi.run.balance import BalanceWindow
from sphmpi.run.checkpointing import (Checkpointer, Restored, gather_checkpoint,
                                      restore_checkpoint)
from sphmpi.run.recorder import PHASES, Recorder
from sphmpi.run.stability import InstabilityDetector, UnstableRun
from sphmpi.run.state import RunState
from sphmpi.run.stepping import Stepper
from sphmpi.scene.geometry import build_particles, scene_geometry
from sphmpi.scene.particles import LIQUID, ParticleSet
from sphmpi.timers import PhaseTimers


class Simulation:
    """One cavity-collapse run of ``cfg`` on the ranks of ``comm``.

    ``run()`` advances to the end condition and returns the summary dict
    (the same on every rank). The simulation holds the run's state and its parts:
    ``stepper`` (the particles, their list and the step), ``recorder`` (probes,
    series, summary), ``checkpoints``, ``detector`` (instabilities) and ``balance``
    (the load balance's work and windows), each in sphmpi.run.
    """

    def __init__(self, cfg: Config, comm: MPI.Comm | None = None,
                 checkpoint: Checkpoint | None = None) -> None:
        self.cfg = cfg
        self.geo = scene_geometry(cfg)
        ensure_mpi()
        self.domain = SlabDomain(comm if comm is not None else MPI.COMM_WORLD,
                                 cfg.parallel.axis, self.geo.max_support + self.geo.skin,
                                 cfg.parallel.rebalance_threshold,
                                 cfg.mirror_planes + ((cfg.wall_mirror,) if cfg.wall_mirror
                                                      else ()),
                                 cfg.parallel.balance)
        self.b = tait_b(cfg.sph.rho0, cfg.sph.c0)
        #: the liquid pressure's floor [Pa] (sph.tension; physics.eos.liquid_pressure)
        self.p_min = pressure_floor(cfg.sph.tension, cfg.sph.vapour_pressure)
        restored = None if checkpoint is None else restore_checkpoint(checkpoint, self.domain)
        self.state = RunState() if restored is None else restored.state
        #: seconds per phase (PHASES) of this process's time loop, this rank
        self.timers = PhaseTimers(PHASES)
        self.recorder = Recorder(cfg, self.geo, self.domain, self.state, self.timers, self.b,
                                 self.p_min)
        self.grids: ProbeGrids = self.recorder.grids
        self.wall_load: WallLoad = self.recorder.wall_load
        self.checkpoints = Checkpointer(cfg, self.domain)
        self.detector = InstabilityDetector(cfg, self.geo, self.domain, self.state)
        self.balance = BalanceWindow(self.domain, self.recorder.void_reach2, cfg.output.every)
        self.stepper = Stepper(cfg, self.geo, self.domain, self.state, self.timers,
                               self.recorder, self.balance, self.detector, self.b, self.p_min)
        self.t_rp = rayleigh_collapse_time(
            cfg.scene.cavity_radius, cfg.scene.p_inf, cfg.sph.rho0, cfg.rayleigh_plesset_r_inf,
            geometry="spherical" if cfg.axisymmetric else "planar")
        # Fault injection for the tests of error propagation across ranks:
        # SPHMPI_FAULT="rank:step" raises on that rank at that step.
        fault = os.environ.get("SPHMPI_FAULT", "")
        self._fault = tuple(int(v) for v in fault.split(":")) if fault else (-1, -1)
        #: set (e.g. by a SIGTERM handler) to stop at the next output step with a checkpoint
        self.stop_requested = False
        #: seconds [s] from the process start to the end of this run's first step
        self.first_step_done_after = math.nan
        if restored is None:
            self._start_fresh()
        else:
            self._resume(checkpoint, restored)
        self.balance.start(self.state.step)

    def _start_fresh(self) -> None:
        ps, _ = build_particles(self.cfg)
        ps.vxe[:] = ps.vx
        ps.vye[:] = ps.vy
        ps.rhoe[:] = ps.rho
        self.n_particles = ps.n_local
        self.n_liquid = ps.count(LIQUID)
        self.domain.scatter_initial(ps)
        self.stepper.start(ps)

    def _resume(self, ck: Checkpoint, restored: Restored) -> None:
        """Continue from the checkpoint ``ck`` (checkpointing.restore_checkpoint gave
        ``restored``): the wall-load measures, and the particles' list (Stepper.resume)."""
        self.n_particles, self.n_liquid = restored.counts
        self.state.collapse_time = series_collapse_time(self.state.series, self.cfg.axisymmetric)
        self.wall_load.restore(ck.state, ck.series)
        self.stepper.resume(restored.ps, restored.same_layout)

    # -- the stepper's state, by its names ----------------------------------------
    @property
    def ps(self) -> ParticleSet:
        """The particles this rank holds (owned, then ghosts)."""
        return self.stepper.ps

    @property
    def nlist(self) -> NeighbourList:
        """The Verlet list of the held particles."""
        return self.stepper.nlist

    @property
    def wall(self) -> AdamiWall | None:
        """The Adami wall (sph.wall = "adami"), else None."""
        return self.stepper.fixes.wall

    @property
    def ring_inner_radius(self) -> float:
        """Inner radius [m] of the far-field ring (pressure boundary)."""
        return self.stepper.fixes.ring_inner_radius

    def advance(self) -> None:
        """One time step of size state.dt (Stepper.advance)."""
        self.stepper.advance()

    # -- records ------------------------------------------------------------------
    def track_peak(self) -> None:
        """Sample the wall probe and the wall line (recorder.Recorder.track_peak)."""
        self.recorder.track_peak(self.ps, self.nlist, self.stepper.moved2)

    def diagnostics(self) -> dict[str, float]:
        """Current values of the SERIES quantities (recorder.Recorder.diagnostics)."""
        return self.recorder.diagnostics(self.ps, self.nlist, self.stepper.moved2,
                                         (self.n_particles, self.n_liquid))

    def record(self) -> dict[str, float]:
        """Record the SERIES at this step (collective) and check them for an
        instability (stability.InstabilityDetector.check_diagnostics)."""
        d = self.recorder.record(self.ps, self.nlist, self.stepper.moved2,
                                 (self.n_particles, self.n_liquid))
        self.detector.check_diagnostics(d, self.ps)
        return d

    def kinetic_energy_bound(self) -> float:
        """Largest physical liquid kinetic energy [J/m] (InstabilityDetector)."""
        return self.detector.kinetic_energy_bound()

    def series_arrays(self) -> dict[str, np.ndarray]:
        return self.recorder.series_arrays()

    def wall_line_arrays(self) -> dict[str, np.ndarray]:
        return self.recorder.wall_line_arrays()

    def summary(self, wall_seconds: float, steps_run: int) -> dict:
        return self.recorder.summary(wall_seconds, steps_run, (self.n_particles, self.n_liquid),
                                     self.t_rp, self.first_step_done_after)

    # -- checkpoints --------------------------------------------------------------
    def checkpoint(self) -> Checkpoint | None:
        """The complete state (collective); returned on rank 0, None elsewhere."""
        return gather_checkpoint(self.cfg, self.ps, self.domain, self.recorder,
                                 (self.n_particles, self.n_liquid), self._loop_seconds())

    def _loop_seconds(self) -> float:
        """Wall time [s] of this process's run() loop so far (0 before it starts)."""
        started = getattr(self, "_loop_started", None)
        return 0.0 if started is None else wallclock.perf_counter() - started

    # -- the loop -----------------------------------------------------------------
    def end_time(self) -> float:
        """Current end time [s]: t_end if fixed; with "auto", before the collapse the
        bound max_time_factor t_RP, after it the end of a quiet interval of
        auto_margin t_c after the collapse and (with a wall) after the last loud
        wall pressure (see TimeConfig), never beyond the bound."""
        t = self.cfg.time
        if t.t_end != "auto":
            return float(t.t_end)
        bound = t.max_time_factor * self.t_rp
        tc = self.state.collapse_time  # updated by record()
        if not math.isfinite(tc):
            return bound
        last = max(tc, self.wall_load.last_loud_time)
        return min(last + t.auto_margin * tc, bound)

    def run(self, progress: Callable[[RunState, float, float], None] | None = None,
            snapshot: Callable[["Simulation"], None] | None = None) -> dict:
        """Advance to the end condition; returns the summary dict.

        ``progress(state, end_time, wall_seconds)`` is called every
        output.progress_seconds of wall time; ``snapshot(sim)`` every
        output.snapshot_every steps (if > 0) and at the output step that first finds
        the collapse.
        """
        st, out, timers = self.state, self.cfg.output, self.timers
        self._set_up_loop(snapshot)
        steps_at_start = st.step
        collapse_known = not math.isnan(st.collapse_time)
        try:
            while not self._end_reached():
                self._step(steps_at_start)
                output_step = st.step % out.every == 0
                if output_step:
                    timers.mark()
                    self.record()
                    timers.lap("diagnostics")
                # the record that first finds the collapse also gets a snapshot: the
                # moment the picture and the viewers most need, which a fixed
                # snapshot interval of the whole run steps over
                just_collapsed = not collapse_known and not math.isnan(st.collapse_time)
                collapse_known = collapse_known or just_collapsed
                if self._checkpoint(output_step):
                    break  # agreed by the ranks, with a checkpoint written
                if snapshot and out.snapshot_every and (st.step % out.snapshot_every == 0
                                                        or just_collapsed):
                    timers.mark()
                    snapshot(self)
                    timers.lap("output")
                self._progress(progress)
            else:
                self._finish()
        except UnstableRun as exc:  # raised on every rank together
            self.recorder.flush_probe()
            st.status = "unstable"
            st.message = str(exc)
            st.instability = exc.record()
        return self.summary(self._loop_seconds(), st.step - steps_at_start)

    def _set_up_loop(self, snapshot: Callable[["Simulation"], None] | None) -> None:
        """The step-0 record and snapshot of a fresh run, and the loop's clock started."""
        st = self.state
        # The loop's clock times the steps, as LAMMPS's 'Loop time' does: its set-up
        # (Verlet::setup) writes the step-0 output before the clock starts, and so do
        # we (~30 ms whatever the ranks at R0/dL 40; docs/design-notes.md, 'Start-up
        # cost').
        if not st.series["time"]:  # a fresh run (a resumed one has its records)
            self.record()
            if snapshot and self.cfg.output.snapshot_every:
                snapshot(self)
        self.timers.reset()  # the loop's phases only
        # the ranks start the clock together, as LAMMPS times its loop from a barrier:
        # a rank whose set-up ends later makes the others wait in the set-up, not in
        # the loop (8-41 ms of rank 0's loop at R0/dL 40; docs/design-notes.md, 'Start-up cost')
        self.domain.barrier()
        self._loop_started = self._progress_at = wallclock.perf_counter()
        self.balance.start(st.step)  # the set-up and the first record are not steps
        self.checkpoints.start_clock()

    def _end_reached(self) -> bool:
        """Whether the run has reached its end time (collective when it may have)."""
        if self.state.time < self.end_time():
            return False
        self.recorder.flush_probe()  # samples not yet summed may move the end time
        return self.state.time >= self.end_time()

    def _step(self, steps_at_start: int) -> None:
        """One step (Stepper.step); after the run's first, first_step_done_after."""
        st = self.state
        first = st.step == steps_at_start
        self.stepper.step()
        if first:
            # start-up cost (imports, set-up, numba cache loads), reported as
            # first_step_done_after
            self.first_step_done_after = process_age()
        if (self.domain.rank, st.step) == self._fault:
            raise RuntimeError(f"injected fault (SPHMPI_FAULT) on rank "
                               f"{self.domain.rank} at step {st.step}")

    def _checkpoint(self, output_step: bool) -> bool:
        """Write a checkpoint if one is due (charged to "output"); True if the ranks
        agreed to stop (then with a checkpoint, and the run's status "interrupted")."""
        st = self.state
        stop, write = self.checkpoints.due(st.step, output_step, self.stop_requested)
        if write:
            self.recorder.flush_probe()  # the checkpoint holds the peak of every step so far
            self.timers.mark()
            self.checkpoints.write(self.checkpoint())
            self.timers.lap("output")
        if stop:
            st.status = "interrupted"
            st.message = (f"interrupted at step {st.step}, t = {st.time:.4e} s; "
                          f"checkpoint written, continue with --resume")
        return stop

    def _progress(self, progress: Callable[[RunState, float, float], None] | None) -> None:
        """Call ``progress`` if output.progress_seconds have passed since its last call."""
        now = wallclock.perf_counter()
        if progress and now - self._progress_at >= self.cfg.output.progress_seconds:
            progress(self.state, self.end_time(), now - self._loop_started)
            self._progress_at = now

    def _finish(self) -> None:
        """At the end time: the last record, and the status of the collapse."""
        st = self.state
        if st.step % self.cfg.output.every != 0:
            self.timers.mark()
            self.record()
            self.timers.lap("diagnostics")
        tc = series_collapse_time(st.series, self.cfg.axisymmetric)
        st.status = "done"
        if not math.isfinite(tc) and self.cfg.time.t_end == "auto":
            st.status = "no_collapse"
            void = ("volume neither fell to 0.1% of its initial value nor passed a minimum"
                    if self.cfg.axisymmetric else "area did not fall to 1% of its initial value")
            st.message = (f"no collapse: the void {void} within t = {st.time:.3e} s ("
                          f"{self.cfg.time.max_time_factor} x the Rayleigh-Plesset time)")
        elif not math.isfinite(tc):
            st.message = f"no collapse before t_end = {st.time:.3e} s"
