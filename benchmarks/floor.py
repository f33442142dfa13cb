#!/usr/bin/env python
"""The floor: floating-point operations and memory traffic per particle-step, and
the fraction of this machine's rates that the sphmpi step reaches.

    python benchmarks/floor.py [--resolution 40] [--steps 200] [--repeats 3]
        [--out benchmarks/results/floor.md]

Operation count (read off ``numerics/rates.py``, ``physics/kernels.py``,
``physics/viscosity.py``; an FMA counts 2, sqrt and division 1 each):

per pair inside the support (``compute_rates``)::

    dx, dy 2 | r^2 3 | sqrt 1 | kernel K | v_ij . x_ij 5 | continuity i and j 5
    Monaghan Pi_ij 7 | (P_i/rho_i^2 + P_j/rho_j^2 + Pi) F 3 | F x_ij 2 | a_i, a_j 8
    = 36 + K,   K = 4 (Lucy), 6 (Wendland C2), 6 (cubic spline, outer branch)

per listed pair outside the support (inside the skin): 5 (dx, dy, r^2).
per particle: Tait EOS 11, kick-drift 14, final kick 6, CFL and far field ~9 = 40.

Memory traffic, lower bound (every array streamed once per phase, 8-byte
floats; the j-side gathers of the pair loop are assumed to hit cache, which the
cell-ordered storage makes nearly true)::

    pair loop   reads x y vx vy rho p/rho^2 c m (64 B) + a_x a_y drho read-modify-write
                (48 B) + pair_start (8 B) + pair_j (4 B per listed pair)
    EOS 32 B | kick-drift 129 B | final kick 73 B | displacement check 32 B | CFL 41 B
    = 427 B + 4 B x listed pairs

Machine rates, measured here in the same run on one core: a scalar FMA
throughput loop (8 independent chains, numba, no vectorisation) and a STREAM
triad a = b + s c (numba) over arrays as large as the scene's working set,
and over 3 GiB (DRAM: beyond the caches), then the same over 3 GiB on every core
at once (one process per core), the bandwidth that the ranks of a run on every core
share. The vector peak (AVX-512, 2 FMA units: 32 flop/cycle) is quoted from the
clock, not measured.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import throughput as tp  # noqa: E402  (the spin-up and timing of make bench)

DEFAULT_OUT = HERE / "results" / "floor.md"
KERNEL_FLOPS = {"lucy": 4, "wendland_c2": 6, "cubic_spline": 6}
PAIR_FLOPS = 36
SKIN_PAIR_FLOPS = 5
PARTICLE_FLOPS = 40
PARTICLE_BYTES = 427
LISTED_PAIR_BYTES = 4
#: bytes stored per particle (the ParticleSet arrays, Verlet list, cell index)
STORED_BYTES = 270


@njit(cache=True)
def _fma_chains(n: int, a: float, b: float) -> float:
    """8 independent multiply-add chains: 16 flops per iteration."""
    x0 = x1 = x2 = x3 = x4 = x5 = x6 = x7 = 1.0
    for _ in range(n):
        x0 = x0 * a + b
        x1 = x1 * a + b
        x2 = x2 * a + b
        x3 = x3 * a + b
        x4 = x4 * a + b
        x5 = x5 * a + b
        x6 = x6 * a + b
        x7 = x7 * a + b
    return x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7


@njit(cache=True)
def _triad(a: np.ndarray, b: np.ndarray, c: np.ndarray, s: float) -> None:
    for i in range(a.shape[0]):
        a[i] = b[i] + s * c[i]


def scalar_flops(repeats: int) -> float:
    """Scalar multiply-add throughput [GFLOP/s] of one core, best of ``repeats``."""
    n = 50_000_000
    _fma_chains(10, 0.999999, 1e-7)
    rates = []
    for _ in range(repeats):
        t = time.thread_time()
        _fma_chains(n, 0.999999, 1e-7)
        rates.append(16 * n / (time.thread_time() - t) / 1e9)
    return max(rates)


def triad_bandwidth(total_bytes: float, repeats: int, ready=None) -> float:
    """STREAM triad bandwidth [GB/s] of one core over 3 arrays of ``total_bytes`` in all
    (``ready()``, if given, is called once the arrays are set up, before the timing)."""
    m = max(int(total_bytes / 24), 1024)
    a, b, c = np.zeros(m), np.ones(m), np.ones(m)
    _triad(a, b, c, 2.0)
    if ready is not None:
        ready()
    sweeps = max(1, int(2e9 / (24 * m)))
    rates = []
    for _ in range(repeats):
        t = time.thread_time()
        for _ in range(sweeps):
            _triad(a, b, c, 2.0)
        rates.append(sweeps * 24 * m / (time.thread_time() - t) / 1e9)  # 2 reads + 1 write
    return max(rates)


def _triad_on_core(core: int, total_bytes: float, repeats: int, start, results) -> None:
    """triad_bandwidth on ``core``, timed once every worker is set up (``start``, a
    barrier), put on ``results`` as (core, GB/s): a worker of triad_on_all_cores."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {core})
    results.put((core, triad_bandwidth(total_bytes, repeats, start.wait)))


def triad_on_all_cores(total_bytes: float, repeats: int) -> list[float]:
    """The triad bandwidth [GB/s] of each core (one process per core, timed at the same
    time, each over 3 arrays of ``total_bytes``): what the ranks of a run on every core
    share."""
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else \
        list(range(os.cpu_count() or 1))
    ctx = multiprocessing.get_context("spawn")
    start, results = ctx.Barrier(len(cores)), ctx.Queue()
    workers = [ctx.Process(target=_triad_on_core, args=(c, total_bytes, repeats, start,
                                                        results)) for c in cores]
    for w in workers:
        w.start()
    rates = dict(results.get() for _ in workers)
    for w in workers:
        w.join()
    return [rates[c] for c in cores]


def clock_ghz() -> float:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("cpu MHz"):
                    return float(line.split(":")[1]) / 1000.0
    except OSError:
        pass
    return math.nan


def verdict(fractions: list[tuple[float, float]]) -> str:
    """What bounds the step, from the (of scalar flops, of triad) fractions."""
    f_max = max(f for f, _ in fractions)
    b_max = max(b for _, b in fractions)
    if f_max < 0.6 and b_max < 0.5:
        return (f"Reading: at most {f_max:.0%} of the scalar multiply-add rate and {b_max:.0%} "
                "of the triad bandwidth, so the step is bound by neither: it is bound by "
                "latency (the j-side gathers and scatters of the half list, one sqrt and one "
                "division per pair) and by the data-dependent skip of skin pairs. The AVX-512 "
                "peak would need the pair loop vectorised over pairs (gathers and scatters "
                "with conflict handling), which numba does not do for this loop.")
    if b_max >= 0.5:
        return f"Reading: {b_max:.0%} of the triad bandwidth: the step is near memory-bound."
    return f"Reading: {f_max:.0%} of the scalar multiply-add rate: the step is near compute-bound."


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--resolution", type=int, default=40)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = p.parse_args(argv)
    cases = tp.make_cases([args.resolution], ["wendland_c2", "lucy"], ["paper"])
    for c in cases:
        tp.spin_up(c, 0.5)
    for _ in range(args.repeats):
        for c in cases:
            tp.time_case(c, args.steps)
    gflops_peak = scalar_flops(args.repeats)
    # the bandwidth available to a working set of the scene's size, and from DRAM
    working_set = max(STORED_BYTES * c.sim.n_particles for c in cases)
    triad = triad_bandwidth(working_set, args.repeats)
    triad_dram = triad_bandwidth(3 * 2**30, args.repeats)
    triad_dram_all = triad_on_all_cores(3 * 2**30, args.repeats)
    ghz = clock_ghz()
    lines = [
        "# The floor: operations and memory traffic per particle-step", "",
        f"Written by `python benchmarks/floor.py` on {time.strftime('%Y-%m-%d %H:%M')}, load "
        f"average {os.getloadavg()[0]:.2f}, R0/dL = {args.resolution}, default scene, one "
        f"core, {args.steps} steps after spin-up to 0.5 t_RP, median of {args.repeats} "
        "(CPU time of the thread, so time taken by other processes does not count). "
        "Operation and byte model in the script's docstring.", "",
        f"Machine, one core: clock {ghz:.2f} GHz; measured scalar multiply-add throughput "
        f"**{gflops_peak:.2f} GFLOP/s** (theoretical scalar 2 FMA/cycle = "
        f"{4 * ghz:.1f}); AVX-512 vector peak {32 * ghz:.0f} GFLOP/s (clock x 32, not "
        f"measured); measured STREAM triad **{triad:.1f} GB/s** over a working set of the "
        f"scene's size ({working_set / 1e6:.0f} MB, {STORED_BYTES} B per particle), "
        f"{triad_dram:.1f} GB/s over 3 GiB (beyond any cache). All {len(triad_dram_all)} "
        f"cores at once, each over 3 GiB: "
        f"{' + '.join(f'{b:.1f}' for b in triad_dram_all)} = {sum(triad_dram_all):.1f} GB/s, "
        f"{sum(triad_dram_all) / triad_dram:.2f}x one core: a run on every core shares "
        "that.", "",
        "| method | pairs/particle in support (half) | listed pairs/particle (half) | flop per "
        "particle-step | bytes per particle-step (floor) | particle-steps per CPU-s | "
        "GFLOP/s | of scalar | of AVX-512 peak | GB/s (floor) | of triad |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    fractions: list[tuple[float, float]] = []
    for c in cases:
        listed, inside = tp.neighbour_counts(c.sim)
        listed, inside = listed / 2, inside / 2    # half-list pairs per particle
        kernel = c.cfg.sph.kernel
        flops = (inside * (PAIR_FLOPS + KERNEL_FLOPS[kernel])
                 + (listed - inside) * SKIN_PAIR_FLOPS + PARTICLE_FLOPS)
        nbytes = PARTICLE_BYTES + LISTED_PAIR_BYTES * listed
        n = c.sim.n_particles
        rate = n * args.steps / statistics.median(c.cpus)
        gf, gb = flops * rate / 1e9, nbytes * rate / 1e9
        label = "paper preset (Lucy 1.3 dL)" if c.preset else f"{kernel}"
        fractions.append((gf / gflops_peak, gb / triad))
        lines.append(f"| {label} | {inside:.2f} | {listed:.2f} | {flops:.0f} | {nbytes:.0f} | "
                     f"{rate:.3g} | {gf:.2f} | {gf / gflops_peak:.0%} | "
                     f"{gf / (32 * ghz):.1%} | {gb:.1f} | {gb / triad:.0%} |")
    lines += ["", verdict(fractions)]
    text = "\n".join(lines) + "\n"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
