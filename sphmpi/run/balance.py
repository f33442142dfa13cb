"""Load balance over the run: the work each owned particle costs, and the windows of
steps over which ``parallel.balance = "time"`` measures the ranks' speeds.

The cuts themselves are made by parallel.slabs (``SlabDomain.rebalance_if_needed``)
at a neighbour-list build; :class:`BalanceWindow` supplies the work it divides and,
every TIME_BALANCE_STEPS steps, the verdict whether new cuts by the measured speeds
pay. Its values travel in the list check's reduction, so a window costs no
collective of its own.
"""

from __future__ import annotations

import math

import numpy as np

from sphmpi.numerics.neighbours import NeighbourList
from sphmpi.parallel.slabs import (PARTICLE_WORK_IN_PAIRS, TIME_BALANCE_STEPS, SlabDomain,
                                   particle_work, recut_pays)
from sphmpi.scene.particles import ParticleSet

#: the void test's work (diagnostics(), every output.every steps) per owned particle
#: within reach of a void point, in listed pairs (at the symplectic step's cost of
#: a pair) per output step: 30-38 over the whole default collapse at R0/dL 40
#: (docs/design-notes.md, 'Probes and void area'). Without it the rank that holds the
#: cavity does all of
#: the void test, 1.5 ms an output step against 0.1 ms on the other.
VOID_WORK_IN_PAIRS = 35.0


class BalanceWindow:
    """The work of the owned particles, and the time-balance window, of one run.

    ``void_reach2`` [m^2]: squared distance from the cavity centre within which a
    particle enters the void test; ``output_every``: steps between output steps.
    """

    def __init__(self, domain: SlabDomain, void_reach2: float, output_every: int) -> None:
        self.domain = domain
        self.void_reach2 = void_reach2
        self.output_every = output_every
        #: with parallel.balance = "time": the step at which the balance window began,
        #: the work [pair-steps] done in it up to step work_step, whether the next
        #: rebuild re-balances by the ranks' speeds, and the wall seconds [s] of the
        #: last rebuild that made new cuts (0 before one), and the excess [s] of the
        #: busiest rank that the windows since have predicted (recut_pays)
        self.window_step = 0
        self.window_work, self.work_step = 0.0, 0
        self.rebalance_by_speed = False
        self.recut_seconds = self.excess_paid = 0.0

    def particle_work(self, ps: ParticleSet, pair_start: np.ndarray) -> np.ndarray:
        """Each owned particle's work per step in listed pairs, for the load balance
        (shape (n_local,)): its row of the list (``pair_start``) plus
        PARTICLE_WORK_IN_PAIRS, plus VOID_WORK_IN_PAIRS / output.every if it lies
        within a support of the disc of void points (it enters the void test of
        diagnostics(); where the wall cuts the disc, a few particles below it are
        counted too)."""
        nl = ps.n_local
        work = particle_work(pair_start, nl, PARTICLE_WORK_IN_PAIRS)
        x, y = ps.x[:nl], ps.y[:nl]
        work[x * x + y * y < self.void_reach2] += VOID_WORK_IN_PAIRS / self.output_every
        return work

    def start(self, step: int) -> None:
        """Measure the ranks' busy seconds and work afresh from ``step``
        (parallel.balance = "time")."""
        self.domain.start_balance_window()
        self.window_step = self.work_step = step
        self.window_work = 0.0

    def accrue(self, work_per_step: float, step: int) -> float:
        """Add the work of the steps since work_step, each ``work_per_step`` [pairs]
        (the current list's), to the window's up to ``step``; returns the window's
        [pair-steps]."""
        self.window_work += work_per_step * (step - self.work_step)
        self.work_step = step
        return self.window_work

    def rebalance(self, ps: ParticleSet, old: NeighbourList | None, step: int) -> bool:
        """New cuts if due (SlabDomain.rebalance_if_needed), by the work of the list
        ``old`` (None at the first build: by particle counts), or by the ranks' speeds
        if the last window's verdict asked for them; True if the cuts changed."""
        work = None if old is None else self.particle_work(ps, old.pair_start)
        if work is not None:
            self.accrue(float(work.sum()), step)
        measured, self.rebalance_by_speed = self.rebalance_by_speed, False
        recut = self.domain.rebalance_if_needed(ps, work, measured)
        if recut or measured:
            self.start(step)
            self.excess_paid = 0.0  # the waits that the previous cuts made
        return recut

    def steps_left(self, step: int) -> int | None:
        """Steps from ``step`` to the end of the window (None: no windows)."""
        dom = self.domain
        if dom.balance == "time" and dom.size > 1:
            return self.window_step + TIME_BALANCE_STEPS - step
        return None

    def close_if_due(self, ps: ParticleSet, nlist: NeighbourList, step: int
                     ) -> tuple[bool, float]:
        """Whether the window ends at ``step``, and then the busy seconds [s] this
        rank's speed estimate gives for the window's work (0 otherwise); a new window
        starts here."""
        left = self.steps_left(step)
        if left is None or left > 0:
            return False, 0.0
        # the window's work, were the estimate of this rank's speed right: what
        # the ranks compare (one slow window moves the estimate only half way)
        work = self.accrue(float(self.particle_work(ps, nlist.pair_start).sum()), step)
        predicted = self.domain.fold_balance_window(work)
        self.start(step)
        return True, predicted if math.isfinite(predicted) else 0.0

    def recut_pays(self, busiest: float, least: float, recut_seconds: float) -> bool:
        """From the reduced estimates of the busiest and the least busy rank [s] and
        the slowest last re-cut [s]: whether the next rebuild re-balances by the
        estimated speeds (the same verdict on every rank: reduced values only)."""
        pays, self.excess_paid = recut_pays(busiest, least, self.domain.rebalance_threshold,
                                            recut_seconds, self.excess_paid)
        if pays:
            self.rebalance_by_speed = True
        return pays
