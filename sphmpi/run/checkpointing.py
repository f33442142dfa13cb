"""Checkpoints of a run: what they hold, when they are written, and the state a
resume starts from.

A checkpoint holds every rank's particles in their storage order, the slab cuts,
the recorded series and the run's counters, so that a resume on the same number of
ranks continues bit for bit (:func:`restore_checkpoint`; the simulation then builds
its neighbour list at the positions of the last build). Every decision to write or
to stop is taken on values agreed over the ranks (:class:`Checkpointer`).
"""

from __future__ import annotations

import math
import time as wallclock
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphmpi import __version__
from sphmpi.config import Config
from sphmpi.io.checkpoint import Checkpoint, write_checkpoint
from sphmpi.io.timeseries import config_to_toml
from sphmpi.parallel.slabs import SlabDomain, distributed_cuts
from sphmpi.run.recorder import Recorder
from sphmpi.run.state import SERIES, RunState
from sphmpi.scene.particles import ParticleSet

#: per-particle arrays a checkpoint holds: the state, plus the positions at the
#: last neighbour build (so a resume rebuilds exactly the same list and halo)
CHECKPOINT_FIELDS = ("x", "y", "vx", "vy", "rho", "m", "ax", "ay", "drho", "kind", "pid",
                     "level", "xb", "yb")
#: a file of this name in output.dir stops the run with a checkpoint
STOP_FILE = "STOP"


def checkpoint_interval(value: int | str) -> tuple[int, float]:
    """(every N steps, every S wall seconds) from output.checkpoint_every (0 = off)."""
    if isinstance(value, str):
        return 0, float(value[:-1])
    return int(value), 0.0


def gather_checkpoint(cfg: Config, ps: ParticleSet, domain: SlabDomain, recorder: Recorder,
                      counts: tuple[int, int], loop_seconds: float) -> Checkpoint | None:
    """The complete state (collective); returned on rank 0, None elsewhere.
    ``counts``: the numbers of particles and of liquid particles; ``loop_seconds`` [s]:
    this process's loop so far."""
    dom, st = domain, recorder.state
    nl = ps.n_local
    mine = {f: getattr(ps, f)[:nl] for f in CHECKPOINT_FIELDS}
    parts = dom.comm.gather(mine, root=0) if dom.size > 1 else [mine]
    if dom.rank != 0:
        return None
    particles = {f: np.concatenate([p[f] for p in parts]) for f in CHECKPOINT_FIELDS}
    state = {"step": st.step, "time": st.time, "dt": st.dt,
             "initial_void_area": st.initial_void_area,
             "initial_void_volume": st.initial_void_volume, **recorder.wall_load.state(),
             "earlier_wall_seconds": st.earlier_wall_seconds + loop_seconds,
             "n_rebuilds": st.n_rebuilds, "n_rebalances": dom.n_rebalances,
             "sink_strength": st.sink_strength,
             "work_shares": dom.shares.tolist(),
             "n_particles": counts[0], "n_liquid": counts[1],
             "version": __version__}
    return Checkpoint(particles=particles,
                      rank_counts=np.array([len(p["x"]) for p in parts]),
                      cuts=dom.cuts.copy(),
                      series={**recorder.series_arrays(), **recorder.wall_load.arrays(),
                              "wall_pressure_profile": recorder.profile_array()},
                      state=state,
                      config_toml=config_to_toml(cfg.to_dict()))


@dataclass
class Restored:
    """What a run continues from: this rank's particles, the particle counts of the
    whole scene, the run's progress, and whether the ranks are those that wrote the
    checkpoint (then each holds its particles as they were, and its list is to be built
    at their positions of the last build, ``xb``, ``yb``)."""

    ps: ParticleSet
    counts: tuple[int, int]
    state: RunState
    same_layout: bool


def restore_checkpoint(ck: Checkpoint, domain: SlabDomain) -> Restored:
    """Continue from a checkpoint. On the same number of ranks every rank gets
    back its particles in their storage order and its slab (``domain``'s cuts and work
    shares), so the run continues bit for bit; on another number of ranks the
    particles are re-decomposed (new cuts, collective). The wall-load measures are
    restored by Recorder.restore."""
    dom, s = domain, ck.state
    same_layout = len(ck.rank_counts) == dom.size
    counts = (ck.rank_counts if same_layout else
              np.diff(np.linspace(0, len(ck.particles["x"]), dom.size + 1).astype(int)))
    lo = int(np.sum(counts[: dom.rank]))
    block = slice(lo, lo + int(counts[dom.rank]))
    arrays = {f: np.ascontiguousarray(a[block]) for f, a in ck.particles.items()}
    ps = ParticleSet(n_local=int(counts[dom.rank]), **arrays)
    st = RunState(step=int(s["step"]), time=float(s["time"]), dt=float(s["dt"]),
                  initial_void_area=float(s["initial_void_area"]),
                  initial_void_volume=float(s.get("initial_void_volume", math.nan)),
                  wall_profile=list(ck.series["wall_pressure_profile"]),
                  earlier_wall_seconds=float(s.get("earlier_wall_seconds", 0.0)),
                  n_rebuilds=int(s["n_rebuilds"]),
                  sink_strength=float(s.get("sink_strength", 0.0)),
                  series={k: [float(v) for v in ck.series[k]] for k in SERIES})
    dom.n_rebalances = int(s["n_rebalances"])
    if same_layout:
        dom.cuts = ck.cuts.copy()
        dom.shares = np.array(s.get("work_shares", dom.shares), dtype=np.float64)
    else:
        dom.cuts = distributed_cuts(dom.comm, (ps.x if dom.axis == "x" else ps.y)
                                    [: ps.n_local], dom.size)
    return Restored(ps, (int(s["n_particles"]), int(s["n_liquid"])), st, same_layout)


class Checkpointer:
    """When a run of ``cfg`` writes checkpoints into output.dir, and stops with one."""

    def __init__(self, cfg: Config, domain: SlabDomain) -> None:
        self.domain = domain
        self.out_dir = Path(cfg.output.dir)
        self.every_steps, self.every_seconds = checkpoint_interval(cfg.output.checkpoint_every)
        self._written_at = wallclock.perf_counter()

    def start_clock(self) -> None:
        """Count output.checkpoint_every's wall seconds from here (the loop's start)."""
        self._written_at = wallclock.perf_counter()

    def agree(self, flag: bool) -> bool:
        """True on every rank if ``flag`` is true on any."""
        return bool(self.domain.max(float(flag)))

    def stop_agreed(self, stop_requested: bool) -> bool:
        """Whether any rank was asked to stop (``stop_requested``, or STOP_FILE in
        output.dir, seen by rank 0)."""
        stop_file = self.out_dir / STOP_FILE
        return self.agree(stop_requested or (self.domain.rank == 0 and stop_file.exists()))

    def due(self, step: int, output_step: bool, stop_requested: bool) -> tuple[bool, bool]:
        """(stop, write) after ``step``: stop with a checkpoint if asked to (looked at
        on output steps); write one every output.checkpoint_every steps or, judged on
        output steps, wall seconds. The same on every rank."""
        if output_step and self.stop_agreed(stop_requested):
            return True, True
        by_seconds = bool(output_step and self.every_seconds and self.agree(
            wallclock.perf_counter() - self._written_at >= self.every_seconds))
        by_steps = bool(self.every_steps and step % self.every_steps == 0)
        return False, by_seconds or by_steps

    def write(self, ck: Checkpoint | None) -> None:
        """Write ``ck`` (rank 0 holds it; None elsewhere); the ranks go on together."""
        if ck is not None:
            write_checkpoint(self.out_dir, ck)
        self.domain.comm.Barrier()
        self._written_at = wallclock.perf_counter()
