"""Slab decomposition with ghost (halo) particles, as LAMMPS's ``comm`` layer.

The domain is cut along ``parallel.axis`` into one slab per rank; rank r owns
the particles with cuts[r] <= coordinate < cuts[r+1] (cuts[0] = -inf,
cuts[-1] = +inf). Cuts are weighted quantiles of the particle coordinate, so
each rank gets the same work: at the start the same number of particles, later
the same number of listed pairs plus PARTICLE_WORK_IN_PAIRS per particle
(the liquid near the cavity, the wall and the slab faces have different pair
counts, so equal particle counts are not equal work).

At every neighbour-list rebuild (all ranks together):

1. re-balancing: if the work of the busiest rank, by the pair counts of the
   list about to be replaced, exceeds its share of the total by more than
   ``rebalance_threshold``, new cuts from the weighted quantiles of all
   coordinates. With ``parallel.balance = "work"`` every rank's share is the
   same; with ``"time"`` (LAMMPS's ``fix balance ... weight time``) each rank's
   share follows its estimated speed, work done per second outside the MPI waits
   (an exponential average over windows of TIME_BALANCE_STEPS steps), so that a
   core that runs slower (a host's other tenants) is given less. The ranks then
   re-cut once, by those estimates, the busiest has passed the mean by the
   threshold for consecutive windows whose summed excess passes the last
   re-cut's cost (``recut_pays``). The quantiles come from histograms, with only
   the particles near each cut gathered (``distributed_cuts``);
2. migration: each owned particle that left its rank's slab goes to the rank
   whose slab holds it (an ``Alltoall`` of the counts, then point-to-point
   messages between the ranks that have something to send; any distance, so
   re-balancing is the same operation with new cuts);
3. halo: each rank sends to its left and right neighbour its owned particles
   within ``halo_width`` = support + skin of the shared face. With the Verlet
   skin this is enough until the next rebuild: two particles that come within
   the support had been closer than support + skin at the rebuild.

Between rebuilds, ``exchange_ghosts`` sends only what changes on a ghost
(position, predicted velocity and density) along the same lists: one message
to and one from each neighbour, both faces at once, sizes fixed at the rebuild,
each sent as chunks of at most EAGER_MESSAGE_BYTES.
Slabs must be at least ``halo_width`` wide, so ghosts only come from the two
neighbours.

Symmetry planes (``scene.symmetry``) and the mirror wall (``sph.wall =
"mirror"``, the plane y = -d) are mirror ghosts in the same lists: after the
neighbour ghosts, every particle (owned or ghost) within ``halo_width`` of
the plane x = 0 (and then of y = 0 for the quarter domain, or of the wall)
gets a mirror image with the normal coordinate and velocity reflected. Ghost
order in the arrays: owned | neighbour ghosts | x-mirrors | y-mirrors.
"""

from __future__ import annotations

import os
import weakref
from collections.abc import Callable

import numpy as np
from mpi4py import MPI
from numba import njit

from sphmpi.config import ConfigError
from sphmpi.scene.particles import (GHOST_FLOATS, GHOST_STEP_FLOATS, INT_FIELDS,
                                    MIGRATE_FLOATS, ParticleSet)


#: the largest message of the per-step ghost refresh [bytes]. MPICH's shared-memory
#: transport sends a message of up to ~8 kB at once (eager: 8100 B measured here, 8192 B
#: not) and a larger one only once the receiver is inside MPI too (rendezvous): then
#: the rank that arrives first at the wait still has to hand the data over when the
#: other comes. In chunks, the later rank finds its ghosts delivered (the refresh phase
#: 46/33 -> 36/26 and 49/34 -> 28/27 us a step, max/min over ranks, at R0/dL 40;
#: docs/design-notes.md, 'Ghost exchange')
EAGER_MESSAGE_BYTES = 8000

#: steps over which ``parallel.balance = "time"`` measures each rank's speed before
#: it compares them (docs/design-notes.md, 'Parallel decomposition and load balance')
TIME_BALANCE_STEPS = 100
#: weight of the newest window in each rank's running estimate of its seconds per
#: unit of work (an exponential average over the windows: a core that runs slower for
#: one window moves the estimate half way, one that stays slower nears it in a few)
TIME_BALANCE_WEIGHT = 0.5
#: with ``parallel.balance = "time"``, no rank's share of the work goes below half or
#: above twice the equal share (one slow window must not empty a slab)
TIME_BALANCE_SHARE_LIMITS = (0.5, 2.0)


def _row_chunks(buf: np.ndarray, max_bytes: int | None) -> list[np.ndarray]:
    """``buf`` (rows first, C-contiguous) as views of whole rows of at most
    ``max_bytes`` each: one view at least, empty for an empty buffer, so that both
    ends of a message count the same chunks; None: [buf]."""
    if max_bytes is None:
        return [buf]
    rows = max(1, max_bytes // (buf.itemsize * int(np.prod(buf.shape[1:]))))
    return [buf[s:s + rows] for s in range(0, max(len(buf), 1), rows)]


def _free_requests(requests: list[MPI.Prequest]) -> None:
    """Free persistent requests and empty the list (MPI must still be running: MPICH
    warns at MPI_Finalize of every one left)."""
    if not MPI.Is_finalized():
        for request in requests:
            request.Free()
    requests.clear()


def ranks_and_cores_on_node(comm: MPI.Comm) -> tuple[int, int]:
    """(ranks of ``comm`` on this node, CPU cores they may run on together): the
    union of the ranks' affinity masks, so that ranks bound one to a core count
    their own cores (collective over ``comm``)."""
    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    try:
        mine = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else \
            set(range(os.cpu_count() or 1))
        cores = set().union(*node.allgather(sorted(mine)))
        return node.Get_size(), len(cores)
    finally:
        node.Free()


def speed_shares(seconds_per_work: np.ndarray) -> np.ndarray:
    """Each rank's share (size,) of the total work by its measured speed, the inverse
    of its ``seconds_per_work`` (size,) [s per pair-step] outside the MPI waits; each
    share kept within TIME_BALANCE_SHARE_LIMITS of the equal share, the shares summing
    to 1 (equal shares while a rank has no estimate)."""
    size = len(seconds_per_work)
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = 1.0 / seconds_per_work
    if not np.all(np.isfinite(speed)) or speed.sum() <= 0:
        return np.full(size, 1.0 / size)
    lo, hi = TIME_BALANCE_SHARE_LIMITS
    shares = np.clip(speed / speed.sum(), lo / size, hi / size)
    return shares / shares.sum()


def recut_pays(busiest: float, least: float, threshold: float, recut_seconds: float,
               paid: float = 0.0) -> tuple[bool, float]:
    """Whether new cuts by the estimated speeds pay (``parallel.balance = "time"``), and
    the waits the imbalance has cost so far.

    ``busiest`` and ``least`` are the largest and smallest busy seconds [s] that the
    ranks' estimates (:meth:`SlabDomain.fold_balance_window`) predict for a window's
    work as it is cut now; the busiest rank's excess over their mean (the mean of all
    ranks for two) is what the others wait for it in each window that the cuts stay.
    A re-cut costs a rebuild with a migration, about ``recut_seconds`` [s] (what the
    last one took; 0 before the first). As in renting skis before buying them, the
    excess is summed over consecutive windows in which it passes ``threshold`` of the
    mean, ``paid`` [s] being the sum before this window, and the ranks re-cut once
    that sum passes the cost: never more than twice the waits of the best choice made
    in hindsight, while an imbalance of one window that outweighs the re-cut still
    re-cuts at once (docs/design-notes.md, 'Parallel decomposition and load balance').

    Returns (pays, paid): paid [s] with this window's excess, 0 if it is under the
    threshold (the imbalance is gone) or if a re-cut pays (the caller re-cuts)."""
    mean = 0.5 * (busiest + least)
    excess = busiest - mean
    if not excess > threshold * mean:
        return False, 0.0
    paid += excess
    return (True, 0.0) if paid > recut_seconds else (False, paid)


class DecompositionError(ConfigError):
    """The decomposition cannot work (more ranks than the domain allows): bad usage."""


@njit(cache=True)
def refresh_mirrors(src: np.ndarray, start: int, flip_x: bool, at: float, x, y, vxe, vye,
                    rhoe) -> None:
    """Mirror ghosts start.. of the particles ``src``: reflect x (flip_x) or y in the
    plane x = ``at`` or y = ``at`` [m] (q -> 2 at - q, which is -q bit for bit at 0)."""
    two_at = 2.0 * at
    for k in range(len(src)):
        i = src[k]
        g = start + k
        if flip_x:
            x[g] = two_at - x[i]
            y[g] = y[i]
            vxe[g] = -vxe[i]
            vye[g] = vye[i]
        else:
            x[g] = x[i]
            y[g] = two_at - y[i]
            vxe[g] = vxe[i]
            vye[g] = -vye[i]
        rhoe[g] = rhoe[i]


@njit(cache=True)
def pack_rows(index: np.ndarray, out: np.ndarray, a0, a1, a2, a3, a4) -> None:
    """out[k, :] = (a0, ..., a4)[index[k]]: the per-step ghost payload, no allocation."""
    for k in range(len(index)):
        i = index[k]
        out[k, 0] = a0[i]
        out[k, 1] = a1[i]
        out[k, 2] = a2[i]
        out[k, 3] = a3[i]
        out[k, 4] = a4[i]


@njit(cache=True)
def unpack_rows(start: int, rows: np.ndarray, a0, a1, a2, a3, a4) -> None:
    """(a0, ..., a4)[start + k] = rows[k, :]: the inverse of ``pack_rows`` into a
    contiguous block of ghosts."""
    for k in range(rows.shape[0]):
        g = start + k
        a0[g] = rows[k, 0]
        a1[g] = rows[k, 1]
        a2[g] = rows[k, 2]
        a3[g] = rows[k, 3]
        a4[g] = rows[k, 4]


def balanced_cuts(coord: np.ndarray, size: int, work: np.ndarray | None = None,
                  shares: np.ndarray | None = None) -> np.ndarray:
    """Cuts (size+1,) putting the fraction shares[r] of the total ``work`` (one value
    >= 0 per ``coord``; None: unit work, the same number of particles) in slab r
    (``shares`` (size,), summing to 1; None: the same in each): cut r lies half-way
    between the last particle whose cumulative work is <= shares[:r].sum() of the
    total and the next one."""
    cuts = np.empty(size + 1)
    cuts[0], cuts[-1] = -np.inf, np.inf
    n = len(coord)
    if size > 1 and n > 1:
        order = np.argsort(coord, kind="stable")
        srt = coord[order]
        cum = np.cumsum(work[order]) if work is not None else np.arange(1.0, n + 1.0)
        starts = None if shares is None else np.cumsum(shares) - shares
        for r in range(1, size):
            target = r * cum[-1] / size if starts is None else starts[r] * cum[-1]
            k = int(np.searchsorted(cum, target, side="right"))
            k = min(max(k, 1), n - 1)
            cuts[r] = 0.5 * (srt[k - 1] + srt[k])
    return cuts


def gathered_cuts(comm: MPI.Comm, coord: np.ndarray, size: int,
                  work: np.ndarray | None = None,
                  shares: np.ndarray | None = None) -> np.ndarray:
    """:func:`balanced_cuts` of every rank's ``coord`` (and ``work``) gathered on every
    rank in rank order (collective over ``comm``)."""
    return balanced_cuts(np.concatenate(comm.allgather(coord)), size,
                         None if work is None else np.concatenate(comm.allgather(work)),
                         shares)


#: particles per bin, on average, of the histogram that finds the cuts without gathering
#: every coordinate (distributed_cuts); only the bins around each cut are gathered
CUT_BIN_PARTICLES = 64


def distributed_cuts(comm: MPI.Comm, coord: np.ndarray, size: int,
                     work: np.ndarray | None = None,
                     shares: np.ndarray | None = None) -> np.ndarray:
    """:func:`balanced_cuts` of every rank's ``coord`` (and ``work``), concatenated in
    rank order, without gathering them (collective over ``comm``).

    Each rank bins its coordinates over the common range into one bin per
    CUT_BIN_PARTICLES particles of the whole; the ranks' histograms of work and counts
    (Allgather, summed in the same order on every rank, so every rank finds the same
    cuts) tell in which bin each cut's cumulative work falls, and only the particles
    of the bins from the last non-empty one before it to the first non-empty one after
    it are gathered, in rank order, and sorted as balanced_cuts sorts them. The cuts
    are those of balanced_cuts of the concatenation, up to the order of the sums of
    work (the same bits for unit work, ``work`` None). At R0/dL 133 (563 k particles
    on two ranks) it takes 3-6 ms where gathering and sorting every coordinate took
    32-62 ms (docs/design-notes.md, 'Parallel decomposition and load balance')."""
    w = np.ones(len(coord)) if work is None else np.asarray(work, dtype=np.float64)
    # buffer reductions (a pickled allgather of one float took ~50 us a rebuild)
    bounds = np.array([-coord.min(), coord.max()] if len(coord) else [-np.inf, -np.inf])
    comm.Allreduce(MPI.IN_PLACE, bounds, MPI.MAX)
    count = np.array([len(coord)], dtype=np.int64)
    comm.Allreduce(MPI.IN_PLACE, count, MPI.SUM)
    lo, hi, n_all = -bounds[0], bounds[1], int(count[0])
    nbins = n_all // CUT_BIN_PARTICLES
    if size == 1 or nbins < 2 or not hi > lo:  # small, or every coordinate the same
        return gathered_cuts(comm, coord, size, work, shares)
    # monotone in the coordinate: bin order is sorted order
    b = np.minimum(((coord - lo) * (nbins / (hi - lo))).astype(np.int64), nbins - 1)
    local = np.stack([np.bincount(b, weights=w, minlength=nbins),
                      np.bincount(b, minlength=nbins).astype(np.float64)])
    hist = np.empty((comm.Get_size(), 2, nbins))
    comm.Allgather(local, hist)
    totals = hist.sum(axis=0)
    cum_work, cum_count = np.cumsum(totals[0]), np.cumsum(totals[1])
    filled = np.nonzero(totals[1])[0]
    starts = None if shares is None else np.cumsum(shares) - shares
    ranges = []
    for r in range(1, size):
        target = r * cum_work[-1] / size if starts is None else starts[r] * cum_work[-1]
        hit = min(int(np.searchsorted(cum_work, target, side="right")), int(filled[-1]))
        i = int(np.searchsorted(filled, hit))  # filled[i] >= hit
        ranges.append((int(filled[max(i - 1, 0)]), int(filled[min(i + 1, len(filled) - 1)]),
                       target))
    wanted = np.zeros(nbins, dtype=bool)
    for first, last, _ in ranges:
        wanted[first:last + 1] = True
    mine = wanted[b]
    rows = np.concatenate(comm.allgather(np.stack([coord[mine], w[mine], b[mine]], axis=1)))
    cuts = np.empty(size + 1)
    cuts[0], cuts[-1] = -np.inf, np.inf
    for r, (first, last, target) in enumerate(ranges, start=1):
        sel = rows[(rows[:, 2] >= first) & (rows[:, 2] <= last)]
        order = np.argsort(sel[:, 0], kind="stable")
        srt = sel[order, 0]
        before = (cum_work[first - 1], int(cum_count[first - 1])) if first > 0 else (0.0, 0)
        cum = before[0] + np.cumsum(sel[order, 1])
        k = before[1] + int(np.searchsorted(cum, target, side="right"))
        k = min(max(k, 1), n_all - 1) - before[1]
        if not 1 <= k < len(srt):  # round-off put the cut outside the bins gathered
            return gathered_cuts(comm, coord, size, work, shares)
        cuts[r] = 0.5 * (srt[k - 1] + srt[k])
    return cuts


#: work of one particle (EOS, integration, halo) in units of one listed pair, for the
#: load balance: ~40 flop and ~430 B per particle against ~46 flop per pair
#: (benchmarks/floor.py); a rough figure is enough, the balance is re-checked
#: at every rebuild
PARTICLE_WORK_IN_PAIRS = 2.0


def particle_work(pair_start: np.ndarray, n_local: int, per_particle: float) -> np.ndarray:
    """Work (n_local,) of each owned particle in units of one pair: the length of
    its row of the half list (pair_start, shape (n_total+1,)) plus ``per_particle``."""
    return np.diff(pair_start[: n_local + 1]).astype(np.float64) + per_particle


class NeighbourGhosts:
    """The ghost lists between a slab and its two neighbours, and their exchanges.

    Face 0 sends to the right neighbour and receives from the left one, face 1
    the reverse (``faces``: (dest, src) each; PROC_NULL where a slab has no
    neighbour). :meth:`build`, at each rebuild, sends the owned particles
    within the halo width of each face to the neighbour beyond it and makes the
    lists and persistent requests of the per-step refresh (:meth:`start`,
    :meth:`finish`); :meth:`copy_scalar` sends one field along
    the same lists. The methods that block take ``wait``, the domain's
    ``SlabDomain._wait``, which counts the time as waiting.
    """

    def __init__(self, comm: MPI.Comm, left: int, right: int) -> None:
        self.comm = comm
        self.size = comm.Get_size()
        self.faces = ((right, left), (left, right))
        #: per face: the owned rows sent, their per-step send buffer, the per-step
        #: receive buffer and the ghost rows it fills
        self.send_idx: list[np.ndarray] = []
        self.send_buf: list[np.ndarray] = []
        self.recv_buf: list[np.ndarray] = []
        self.recv_slices: list[slice] = []
        #: persistent requests of the per-step refresh over recv_buf, send_buf (made
        #: at each rebuild, freed at the next and when the lists go)
        self.step_requests: list[MPI.Prequest] = []
        self._free_at_exit = weakref.finalize(self, _free_requests, self.step_requests)

    def build(self, ps: ParticleSet, coord: np.ndarray, lo: float, hi: float,
              halo_width: float, wait: Callable[..., None]) -> tuple[np.ndarray, np.ndarray]:
        """Send the owned particles within ``halo_width`` [m] of each face of the slab
        [lo, hi) of ``coord`` (the owned particles' cut coordinate [m]) to the
        neighbour beyond it; returns the rows received, (n, GHOST_FLOATS) and (n,
        INT_FIELDS), the left neighbour's first, and sets up the per-step lists."""
        self.send_idx, self.send_buf, self.recv_buf, self.recv_slices = [], [], [], []
        _free_requests(self.step_requests)
        if self.size == 1:
            return (np.empty((0, len(GHOST_FLOATS))),
                    np.empty((0, len(INT_FIELDS)), dtype=np.int64))
        nl = ps.n_local
        # direction 0: to the right neighbour (receive from the left); 1: to the left
        none = np.empty(0, np.int64)
        to_right = np.nonzero(coord >= hi - halo_width)[0] if np.isfinite(hi) else none
        to_left = np.nonzero(coord < lo + halo_width)[0] if np.isfinite(lo) else none
        self.send_idx = [to_right, to_left]
        # both faces at once, in two rounds (the counts, then the rows): two points
        # where a rank waits for its neighbours instead of six (docs/design-notes.md,
        # 'Ghost exchange')
        n_send = np.array([len(to_right), len(to_left)], dtype=np.int64)
        n_recv = np.zeros(2, dtype=np.int64)
        self._wait_both_faces([n_recv[d:d + 1] for d in range(2)],
                              [n_send[d:d + 1] for d in range(2)], wait)
        blocks_f = [np.empty((n, len(GHOST_FLOATS))) for n in n_recv]
        blocks_i = [np.empty((n, len(INT_FIELDS)), dtype=np.int64) for n in n_recv]
        sends_f = [np.ascontiguousarray(np.stack([getattr(ps, f)[idx] for f in GHOST_FLOATS], 1))
                   for idx in self.send_idx]
        sends_i = [np.ascontiguousarray(np.stack([getattr(ps, f)[idx].astype(np.int64)
                                                  for f in INT_FIELDS], 1))
                   for idx in self.send_idx]
        self._wait_both_faces(blocks_f + blocks_i, sends_f + sends_i, wait)
        offset = nl
        for idx, n_in in zip(self.send_idx, n_recv):
            self.recv_slices.append(slice(offset, offset + int(n_in)))
            offset += int(n_in)
            self.send_buf.append(np.empty((len(idx), len(GHOST_STEP_FLOATS))))
            self.recv_buf.append(np.empty((int(n_in), len(GHOST_STEP_FLOATS))))
        self.step_requests.extend(self._requests(self.recv_buf, self.send_buf,
                                                 persistent=True))
        return np.concatenate(blocks_f), np.concatenate(blocks_i)

    def close(self) -> None:
        """Free the persistent requests of the per-step refresh."""
        self._free_at_exit()

    def _requests(self, recv: list[np.ndarray], send: list[np.ndarray], persistent: bool
                  ) -> list[MPI.Request]:
        """Requests to receive recv[k] from, and send send[k] to, the neighbours of face
        k % 2 (``faces``); none for a face without a neighbour (PROC_NULL). Started
        (Irecv, Isend; message k has tag k) or, if ``persistent`` (the per-step ghost
        refresh), to be started (Recv_init, Send_init), each buffer as chunks of
        whole rows of at most EAGER_MESSAGE_BYTES (chunk c of message k has tag
        k + len(recv) c)."""
        comm, faces = self.comm, self.faces
        receive, send_to = (comm.Recv_init, comm.Send_init) if persistent else \
            (comm.Irecv, comm.Isend)
        max_bytes = EAGER_MESSAGE_BYTES if persistent else None
        requests = []
        for k, (rbuf, sbuf) in enumerate(zip(recv, send)):
            dest, src = faces[k % 2]
            if src != MPI.PROC_NULL:
                for c, part in enumerate(_row_chunks(rbuf, max_bytes)):
                    requests.append(receive(part, source=src, tag=k + len(recv) * c))
            if dest != MPI.PROC_NULL:
                for c, part in enumerate(_row_chunks(sbuf, max_bytes)):
                    requests.append(send_to(part, dest=dest, tag=k + len(recv) * c))
        return requests

    def _wait_both_faces(self, recv: list[np.ndarray], send: list[np.ndarray],
                         wait: Callable[..., None]) -> None:
        """Exchange recv[k], send[k] with the neighbours of face k % 2 (``_requests``),
        all at once."""
        wait(MPI.Request.Waitall, self._requests(recv, send, persistent=False))

    def start(self, arrays: list[np.ndarray]) -> None:
        """Pack the rows of the neighbours' ghosts from ``arrays`` (the GHOST_STEP_FLOATS
        fields) and start the persistent sends and receives."""
        for idx, sbuf, (dest, _) in zip(self.send_idx, self.send_buf, self.faces):
            if dest != MPI.PROC_NULL:
                pack_rows(idx, sbuf, *arrays)
        MPI.Prequest.Startall(self.step_requests)

    def finish(self, arrays: list[np.ndarray], wait: Callable[..., None]) -> None:
        """Wait for the neighbours' rows and write them into the ghosts of ``arrays``."""
        if self.step_requests:
            wait(MPI.Request.Waitall, self.step_requests)
        for rbuf, sl, (_, src) in zip(self.recv_buf, self.recv_slices, self.faces):
            if src != MPI.PROC_NULL:
                unpack_rows(sl.start, rbuf, *arrays)

    def copy_scalar(self, a: np.ndarray, wait: Callable[..., None]) -> None:
        """Write the sources' entries of the field ``a`` (n_total,) into its neighbour
        ghosts' entries."""
        recv = [np.empty(sl.stop - sl.start) for sl in self.recv_slices]
        self._wait_both_faces(recv, [np.ascontiguousarray(a[idx]) for idx in self.send_idx],
                              wait)
        for sl, r in zip(self.recv_slices, recv):
            a[sl] = r


class SlabDomain:
    """This rank's slab, its neighbours and the ghost lists.

    Parameters
    ----------
    comm : the MPI communicator (``MPI.COMM_WORLD``; size 1 runs serially).
    axis : "x" or "y", the coordinate that is cut.
    halo_width : support + skin [m].
    rebalance_threshold : relative imbalance that triggers new cuts.
    mirrors : mirror planes, each "x" or "y" (the symmetry plane x = 0 / y = 0) or
        (axis, position [m]) for a plane elsewhere (the mirror wall y = -d).
    balance : "work" (every rank the same share of the work) or "time" (shares by
        measured speed: :meth:`rebalance_if_needed`).
    """

    def __init__(self, comm: MPI.Comm, axis: str, halo_width: float,
                 rebalance_threshold: float,
                 mirrors: tuple[str | tuple[str, float], ...] = (),
                 balance: str = "work") -> None:
        self.comm = comm
        self.rank = comm.Get_rank()  # needs MPI initialised: see sphmpi.log.ensure_mpi
        self.size = comm.Get_size()
        self.axis = axis
        self.halo_width = halo_width
        self.rebalance_threshold = rebalance_threshold
        self.left = self.rank - 1 if self.rank > 0 else MPI.PROC_NULL
        self.right = self.rank + 1 if self.rank < self.size - 1 else MPI.PROC_NULL
        self.cuts = np.array([-np.inf, np.inf])
        self.n_rebalances = 0
        self.comm_seconds = 0.0
        self.balance = balance
        #: each rank's share of the total work (size,), summing to 1: equal, or with
        #: balance = "time" the share of its measured speed (rebalance_if_needed)
        self.shares = np.full(self.size, 1.0 / self.size)
        #: seconds [s] this rank spent in blocking MPI calls, waiting for the others
        self.wait_seconds = 0.0
        #: (MPI.Wtime(), wait_seconds) when the current balance window began
        self._window_started = (MPI.Wtime(), 0.0)
        #: this rank's running estimate of its busy seconds per unit of work [s per
        #: pair-step] (fold_balance_window; nan before the first window)
        self.seconds_per_work = float("nan")
        #: the ghost lists with the two neighbours and their exchanges
        self.neighbour_ghosts = NeighbourGhosts(comm, self.left, self.right)
        #: the mirror planes as (axis, position [m]), in the order their images are made
        self.mirrors = tuple((m, 0.0) if isinstance(m, str) else (m[0], float(m[1]))
                             for m in mirrors)
        #: per plane: (sources, first image row, flip_x, position [m])
        self._mirror_lists: list[tuple[np.ndarray, int, bool, float]] = []
        #: for every particle held (owned | ghosts | mirrors), the owned particle it
        #: is or mirrors, -1 for a neighbour ghost (or its mirror): a sum over the
        #: particles with image_of >= 0 on every rank counts each particle of the
        #: (mirror-completed) scene exactly once. Set by build_halo.
        self.image_of = np.empty(0, dtype=np.int64)

    # -- reductions -----------------------------------------------------------
    def _reduce(self, values: np.ndarray | float, op: MPI.Op) -> np.ndarray | float:
        """Element-wise reduction over ranks of a copy of ``values``."""
        if self.size == 1:
            return values
        buf = self.reduce_in_place(np.array(values, dtype=np.float64, ndmin=1), op)
        return float(buf[0]) if np.ndim(values) == 0 else buf

    def reduce_in_place(self, buf: np.ndarray, op: MPI.Op) -> np.ndarray:
        """Element-wise reduction (MPI.MAX, MPI.SUM, ...) over ranks of the contiguous
        float64 array ``buf``, written into it and returned. Allocates nothing: the
        per-step reductions use it on buffers of their own, where a cold call took
        3-14 us against 15-22 us with two new arrays (docs/design-notes.md, 'Ghost
        exchange')."""
        if self.size > 1:
            self._wait(self.comm.Allreduce, MPI.IN_PLACE, buf, op)
        return buf

    def _wait(self, call: Callable[..., object], *args: object) -> None:
        """``call(*args)``, a blocking MPI call: its time counts as waiting
        (``wait_seconds``), not as this rank's work."""
        t0 = MPI.Wtime()
        call(*args)
        self.wait_seconds += MPI.Wtime() - t0

    def barrier(self) -> None:
        """Wait until every rank has come here (not counted in ``wait_seconds``: for
        the start of the time-stepping loop)."""
        if self.size > 1:
            self.comm.Barrier()

    def busy_seconds(self) -> float:
        """This rank's wall seconds [s] since :meth:`start_balance_window`, less its
        time in blocking MPI calls: what its own work took, on its core."""
        t0, waited = self._window_started
        return (MPI.Wtime() - t0) - (self.wait_seconds - waited)

    def start_balance_window(self) -> None:
        """Start measuring :meth:`busy_seconds` afresh (after new cuts)."""
        self._window_started = (MPI.Wtime(), self.wait_seconds)

    def fold_balance_window(self, work: float) -> float:
        """Fold the window's :meth:`busy_seconds` for ``work`` [pair-steps] done in it
        into ``seconds_per_work`` (TIME_BALANCE_WEIGHT to the window); returns the
        busy seconds [s] the estimate gives for that work."""
        if work > 0:
            per_work = self.busy_seconds() / work
            old = self.seconds_per_work
            self.seconds_per_work = per_work if np.isnan(old) else \
                old + TIME_BALANCE_WEIGHT * (per_work - old)
        return self.seconds_per_work * work

    def sum(self, values: np.ndarray | float) -> np.ndarray | float:
        """Sum over ranks (scalars or arrays, element-wise)."""
        return self._reduce(values, MPI.SUM)

    def max(self, values: np.ndarray | float) -> np.ndarray | float:
        """Maximum over ranks (scalars or arrays, element-wise)."""
        return self._reduce(values, MPI.MAX)

    def min(self, values: np.ndarray | float) -> np.ndarray | float:
        """Minimum over ranks (scalars or arrays, element-wise)."""
        return self._reduce(values, MPI.MIN)

    # -- decomposition --------------------------------------------------------
    def _coord(self, ps: ParticleSet) -> np.ndarray:
        return ps.x if self.axis == "x" else ps.y

    def scatter_initial(self, ps: ParticleSet) -> None:
        """Keep this rank's slab of a particle set that every rank built whole."""
        self.cuts = balanced_cuts(self._coord(ps)[: ps.n_local], self.size)
        self._check_slab_widths()
        mine = self._owner(self._coord(ps)[: ps.n_local]) == self.rank
        idx = np.nonzero(mine)[0]
        floats = {f: getattr(ps, f)[idx] for f in MIGRATE_FLOATS}
        ints = {f: getattr(ps, f)[idx] for f in INT_FIELDS}
        ps.set_arrays(floats, ints, len(idx))

    def reach(self, width: float) -> tuple[float, float]:
        """[lo, hi) [m] of the cut coordinate within ``width`` [m] of this rank's slab:
        the points an owned particle, or its mirror image, can reach with a kernel of
        support ``width``."""
        return float(self.cuts[self.rank] - width), float(self.cuts[self.rank + 1] + width)

    def _owner(self, coord: np.ndarray) -> np.ndarray:
        return np.searchsorted(self.cuts, coord, side="right") - 1

    def _slabs_fit(self, cuts: np.ndarray) -> bool:
        """Whether every inner slab of ``cuts`` is at least halo_width wide."""
        inner = np.diff(cuts[1:-1])
        return not len(inner) or bool(inner.min() >= self.halo_width)

    def _check_slab_widths(self) -> None:
        if not self._slabs_fit(self.cuts):
            raise DecompositionError(
                f"{self.size} ranks make slabs {np.diff(self.cuts[1:-1]).min():.3e} m wide, "
                f"narrower than the halo ({self.halo_width:.3e} m): use fewer ranks or a "
                f"higher resolution")

    def migrate(self, ps: ParticleSet) -> None:
        """Send every owned particle that left this rank's slab to the rank whose slab
        holds it (drops ghosts). Only the leavers travel, as in LAMMPS's
        ``Comm::exchange``: the particles that stay keep their order, the arrivals
        are appended in rank order, so storage order stays deterministic."""
        nl = ps.n_local
        if self.size == 1:
            ps.drop_ghosts()
            return
        t0 = MPI.Wtime()
        dest = self._owner(self._coord(ps)[:nl])
        stays = dest == self.rank
        leave = np.nonzero(~stays)[0]
        order = leave[np.argsort(dest[leave], kind="stable")]
        counts = np.bincount(dest[leave], minlength=self.size).astype(np.int64)
        recv_counts = np.empty(self.size, dtype=np.int64)
        self._wait(self.comm.Alltoall, counts, recv_counts)
        n_in = int(recv_counts.sum())
        if len(leave) == 0 and n_in == 0:  # the common case between re-balances
            ps.drop_ghosts()
            self.comm_seconds += MPI.Wtime() - t0
            return
        frecv, irecv = self._exchange_leavers(ps, order, counts, recv_counts)
        # in place: the stayers close up in their order, the arrivals follow (the
        # work arrays p, pob2, cs, xb, yb are not moved: the EOS and the list build
        # that follow every rebuild write them before they are read)
        n_stay = nl - len(leave)
        if len(leave):
            keep = np.nonzero(stays)[0]
            for f in MIGRATE_FLOATS + INT_FIELDS:
                a = getattr(ps, f)
                a[:n_stay] = a[keep]
        ps.n_local = ps.n_total = n_stay  # the ghosts dropped too
        ps.append_rows(frecv, MIGRATE_FLOATS, irecv)
        ps.n_local = ps.n_total
        self.comm_seconds += MPI.Wtime() - t0

    def _exchange_leavers(self, ps: ParticleSet, order: np.ndarray, counts: np.ndarray,
                          recv_counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Send the owned rows ``order`` (sorted by destination; ``counts`` per rank)
        and receive ``recv_counts`` rows per rank: (floats (n_in, MIGRATE_FLOATS),
        ints (n_in, INT_FIELDS)), the arrivals in rank order. Only ranks with rows
        to exchange take part: a collective (Alltoallv) would be two more points
        where every rank waits for the slowest, at every rebuild, mostly for nothing
        (docs/design-notes.md, 'Ghost exchange')."""
        fsend = np.empty((len(order), len(MIGRATE_FLOATS)))
        for k, f in enumerate(MIGRATE_FLOATS):
            fsend[:, k] = getattr(ps, f)[order]
        isend = np.empty((len(order), len(INT_FIELDS)), dtype=np.int64)
        for k, f in enumerate(INT_FIELDS):
            isend[:, k] = getattr(ps, f)[order]
        frecv = np.empty((int(recv_counts.sum()), len(MIGRATE_FLOATS)))
        irecv = np.empty((len(frecv), len(INT_FIELDS)), dtype=np.int64)
        send_at = np.concatenate([[0], np.cumsum(counts)])
        recv_at = np.concatenate([[0], np.cumsum(recv_counts)])
        requests = []
        for r in range(self.size):
            if recv_counts[r]:
                rows = slice(recv_at[r], recv_at[r + 1])
                requests += [self.comm.Irecv(frecv[rows], source=r, tag=0),
                             self.comm.Irecv(irecv[rows], source=r, tag=1)]
            if counts[r]:
                rows = slice(send_at[r], send_at[r + 1])
                requests += [self.comm.Isend(fsend[rows], dest=r, tag=0),
                             self.comm.Isend(isend[rows], dest=r, tag=1)]
        self._wait(MPI.Request.Waitall, requests)
        return frecv, irecv

    def rebalance_if_needed(self, ps: ParticleSet, work: np.ndarray | None = None,
                            measured: bool = False) -> bool:
        """New cuts if the work of the busiest rank exceeds its share of the total
        (``shares``) by more than the threshold; the next :meth:`migrate` moves the
        particles.

        ``work`` (n_local,) is each owned particle's work in units of one pair
        (see :func:`particle_work`); None counts particles. ``measured`` (balance =
        "time", when a re-cut pays by the ranks' estimates, :func:`recut_pays`): first
        the shares from the ranks' ``seconds_per_work`` (:func:`speed_shares`).
        """
        if self.size == 1:
            return False
        nl = ps.n_local
        w = np.ones(nl) if work is None else np.ascontiguousarray(work[:nl], dtype=np.float64)
        # a buffer Allgather: the pickled allgather of one float took ~50 us a rebuild
        totals = np.empty((self.size, 2))
        self._wait(self.comm.Allgather, np.array([w.sum(), self.seconds_per_work]), totals)
        if measured:
            self.shares = speed_shares(totals[:, 1])
        work_r = totals[:, 0]
        mean = float(work_r.mean())
        # each rank's work over what its share asks of it (shares * size is 1.0 exactly
        # for equal shares: the same test as max / mean then)
        if mean <= 0 or float((work_r / (self.shares * self.size)).max()) / mean - 1.0 \
                <= self.rebalance_threshold:
            return False
        coord = self._coord(ps)[:nl]
        equal = bool(np.all(self.shares == 1.0 / self.size))
        cuts = distributed_cuts(self.comm, coord, self.size, w, None if equal else self.shares)
        if not equal and not self._slabs_fit(cuts):  # a slab too thin: equal shares
            self.shares = np.full(self.size, 1.0 / self.size)
            cuts = distributed_cuts(self.comm, coord, self.size, w)
        self.cuts = cuts
        self._check_slab_widths()
        self.n_rebalances += 1
        return True

    # -- halo -----------------------------------------------------------------
    def build_halo(self, ps: ParticleSet) -> None:
        """Append ghosts from both neighbours, then mirror ghosts (ps holds owned
        only), written in place after the owned rows (ParticleSet.append_rows). A
        ghost row has the fields GHOST_FLOATS and INT_FIELDS of its source; its
        other MIGRATE_FLOATS are 0."""
        t0 = MPI.Wtime()
        floats, ints = self.neighbour_ghosts.build(
            ps, self._coord(ps)[: ps.n_local], self.cuts[self.rank], self.cuts[self.rank + 1],
            self.halo_width, self._wait)
        self._mirror_lists = []
        ps.append_rows(floats, GHOST_FLOATS, ints)
        for axis, at in self.mirrors:
            self._add_mirror_rows(ps, axis, at)
        image_of = np.full(ps.n_total, -1, dtype=np.int64)
        image_of[: ps.n_local] = np.arange(ps.n_local)
        for src, start, _, _ in self._mirror_lists:  # a y-mirror of an x-mirror resolves too
            image_of[start:start + len(src)] = image_of[src]
        self.image_of = image_of
        self.comm_seconds += MPI.Wtime() - t0

    def close(self) -> None:
        """Free the persistent requests of the ghost refresh: call when the run is over
        (no ghost refresh after it). ``sphmpi run`` does, since it finalises MPI
        itself; otherwise this happens when the domain is collected or at exit."""
        self.neighbour_ghosts.close()

    def _add_mirror_rows(self, ps: ParticleSet, axis: str, at: float) -> None:
        """Append the mirror image in the plane ``axis`` = ``at`` [m] of every held row
        within halo_width of it (normal coordinate and velocity reflected)."""
        n = ps.n_total
        src = np.nonzero((ps.x if axis == "x" else ps.y)[:n] - at < self.halo_width)[0]
        flip_x = axis == "x"
        coord, velocity = ("x", "vxe") if flip_x else ("y", "vye")
        floats = np.stack([2.0 * at - getattr(ps, f)[src] if f == coord else
                           -getattr(ps, f)[src] if f == velocity else getattr(ps, f)[src]
                           for f in GHOST_FLOATS], axis=1)
        ints = np.stack([getattr(ps, f)[src] for f in INT_FIELDS], axis=1)
        ps.append_rows(floats, GHOST_FLOATS, ints)
        self._mirror_lists.append((src, n, flip_x, at))

    def exchange_ghosts(self, ps: ParticleSet) -> None:
        """Refresh ghost positions, predicted velocities and densities (every step):
        ``start_ghost_refresh`` then ``finish_ghost_refresh``.

        Both faces at once, with the persistent requests made at the rebuild (one
        Startall, one wait). In a run the caches are cold when the refresh comes (the
        pair pass has streamed through them), and there Python and MPI cost far more
        than in a loop of their own: one Sendrecv after the other 32-38 us a call,
        Irecv/Isend and one wait 17-22 us, and persistent requests take a few us off a
        cold call (medians of 4 runs 31.6 -> 24.5 us; docs/design-notes.md, 'Ghost
        exchange')."""
        self.start_ghost_refresh(ps)
        self.finish_ghost_refresh(ps)

    def start_ghost_refresh(self, ps: ParticleSet) -> None:
        """Pack and send this rank's rows of the neighbours' ghosts, and post the
        receives of its own: work that needs no ghost (the solver's first list test)
        can run while the rows travel. ``finish_ghost_refresh`` completes it."""
        if not self.neighbour_ghosts.step_requests:
            return
        t0 = MPI.Wtime()
        self.neighbour_ghosts.start([getattr(ps, f) for f in GHOST_STEP_FLOATS])
        self.comm_seconds += MPI.Wtime() - t0

    def finish_ghost_refresh(self, ps: ParticleSet) -> None:
        """Wait for the neighbours' rows, write them into the ghosts, then refresh the
        mirror ghosts from their (owned or ghost) sources."""
        if not self.neighbour_ghosts.step_requests and not self._mirror_lists:
            return  # one rank, no symmetry plane: nothing to refresh
        t0 = MPI.Wtime()
        arrays = [getattr(ps, f) for f in GHOST_STEP_FLOATS]
        self.neighbour_ghosts.finish(arrays, self._wait)
        for src, start, flip_x, at in self._mirror_lists:
            refresh_mirrors(src, start, flip_x, at, *arrays)
        self.comm_seconds += MPI.Wtime() - t0

    @property
    def first_mirror(self) -> int | None:
        """Index of the first mirror ghost (None: no symmetry plane)."""
        return self._mirror_lists[0][1] if self._mirror_lists else None

    def mirror_positions(self, ps: ParticleSet, x: np.ndarray, y: np.ndarray) -> None:
        """Set the mirror ghosts' entries of ``x``, ``y`` (n_total,) [m] to the images
        of their sources' entries, as exchange_ghosts does to ps.x, ps.y (the
        velocities and densities it also writes are the ghosts' current ones)."""
        for src, start, flip_x, at in self._mirror_lists:
            refresh_mirrors(src, start, flip_x, at, x, y, ps.vxe, ps.vye, ps.rhoe)

    def exchange_scalar(self, ps: ParticleSet, name: str) -> None:
        """Copy the scalar field ``name`` (e.g. "rho" for diagnostics) onto the ghosts."""
        t0 = MPI.Wtime()
        a = getattr(ps, name)
        self.neighbour_ghosts.copy_scalar(a, self._wait)
        for src, start, _, _ in self._mirror_lists:
            a[start:start + len(src)] = a[src]
        self.comm_seconds += MPI.Wtime() - t0
