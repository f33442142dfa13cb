"""Shared helpers for the sphmpi tests: building particle sets and running the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from sphmpi.scene.particles import ParticleSet

REPO = Path(__file__).resolve().parents[1]

#: the sphmpi command, run with the interpreter that runs the tests (the venv's)
SPHMPI = [sys.executable, "-m", "sphmpi.cli"]


def make_particles(x: np.ndarray, y: np.ndarray, *, vx: np.ndarray | None = None,
                   vy: np.ndarray | None = None, rho: np.ndarray | float = 1000.0,
                   m: np.ndarray | float | None = None, kind: np.ndarray | int = 0,
                   n_local: int | None = None, dl: float = 1.0) -> ParticleSet:
    """A ParticleSet from positions; by default liquid at rest, rho = 1000, m = rho dl^2."""
    n = len(x)
    rho_a = np.broadcast_to(np.asarray(rho, dtype=float), (n,)).copy()
    m_a = (rho_a * dl * dl if m is None
           else np.broadcast_to(np.asarray(m, dtype=float), (n,)).copy())
    return ParticleSet(
        x=np.ascontiguousarray(x, dtype=float), y=np.ascontiguousarray(y, dtype=float),
        vx=np.zeros(n) if vx is None else np.ascontiguousarray(vx, dtype=float),
        vy=np.zeros(n) if vy is None else np.ascontiguousarray(vy, dtype=float),
        rho=rho_a, m=m_a,
        kind=np.broadcast_to(np.asarray(kind, dtype=np.int8), (n,)).copy(),
        pid=np.arange(n, dtype=np.int64), n_local=n if n_local is None else n_local)


def run_script_on_two_ranks(script: str, *args: str, timeout: float = 600) -> dict:
    """Run the test file ``script`` (its ``__main__`` part) under ``mpiexec -n 2`` with
    ``args``; the JSON it prints last on rank 0."""
    mpiexec = Path(sys.executable).parent / "mpiexec"
    r = subprocess.run([str(mpiexec), "-n", "2", sys.executable, script, *map(str, args)],
                       capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def run_cli_process(*args: str, cwd: Path | None = None,
                    timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``python -m sphmpi.cli ARGS`` and capture its output (text)."""
    return subprocess.run([*SPHMPI, *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)
