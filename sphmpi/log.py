"""Logging with the MPI rank on every line; only rank 0 is chatty (as Dedalus).

Rank 0 logs at INFO, the others at WARNING, so errors from any rank show.
"""

from __future__ import annotations

import logging
import sys


def ensure_mpi() -> None:
    """Initialise MPI if nobody has yet (sphmpi defers it; see sphmpi/__init__.py)."""
    from mpi4py import MPI

    if not MPI.Is_initialized():
        MPI.Init()


def rank_and_size() -> tuple[int, int]:
    """(rank, size) of MPI.COMM_WORLD, or (0, 1) while MPI is not initialised."""
    from mpi4py import MPI

    if not MPI.Is_initialized():
        return 0, 1
    return MPI.COMM_WORLD.Get_rank(), MPI.COMM_WORLD.Get_size()


def get_logger(name: str = "sphmpi") -> logging.Logger:
    """The package logger, configured once: ``<time> rank <r>/<n> <level>: msg``."""
    logger = logging.getLogger(name)
    if not logger.handlers:
        rank, size = rank_and_size()
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter(
            f"%(asctime)s rank {rank}/{size} %(levelname)s: %(message)s", "%H:%M:%S"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO if rank == 0 else logging.WARNING)
        logger.propagate = False
    return logger


def process_age() -> float:
    """Seconds [s] since this process started (from Linux /proc; NaN elsewhere).
    Used to report how long a run takes to reach its first step."""
    import os

    try:
        with open("/proc/self/stat") as f:
            start_ticks = float(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return uptime - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")
