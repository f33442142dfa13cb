"""The symplectic step judges its Verlet list at the step's end positions already at
its half step (``Simulation._maybe_rebuild(lookahead_dt)``) and then skips the check
at the end. That must take exactly the decisions of checking at the end: the same
rebuilds at the same steps, the same digits. Serial here; under ``mpiexec -n 2``
(ghosts from the neighbour rank, mirror images of them) in test_two_ranks.

Run as a script (``python tests/test_lookahead.py``, under mpiexec or not) it prints
the comparison of one scene as JSON, rank 0 only.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

#: the wall scene (half domain: x-mirrors) and the free collapse (quarter: x and y
#: mirrors), small (one level: at R0/dL 12 a ring of 1 R0 is too thin for the coarse
#: level): both rebuild every few steps once the collapse is on
SCENES = {
    "wall": ["scene.resolution=12", "scene.standoff=1.2", "scene.liquid_radius=3.0"],
    "free": ["scene.resolution=12", "scene.standoff=none", "scene.liquid_radius=3.0"],
}
STEPS = 500


def compare(scene: str, tmp: str) -> dict:
    """Advance the scene STEPS steps with the look-ahead and without it (every step
    checked at its end, as before the look-ahead); the differences, over all ranks."""
    from mpi4py import MPI

    from sphmpi.config import load_config
    from sphmpi.solver import Simulation

    cfg = load_config(overrides=[*SCENES[scene], f"output.dir={tmp}"])
    with_lookahead, checked_at_end = Simulation(cfg), Simulation(cfg)
    # without it: the end of every step runs its own check and reduction
    checked_at_end._maybe_rebuild = lambda lookahead_dt=None: Simulation._maybe_rebuild(
        checked_at_end)
    end_checks = {id(with_lookahead): 0, id(checked_at_end): 0}
    for sim in (with_lookahead, checked_at_end):
        inner = sim._maybe_rebuild

        def counted(lookahead_dt=None, sim=sim, inner=inner):
            if lookahead_dt is None:
                end_checks[id(sim)] += 1
            return inner(lookahead_dt=lookahead_dt)
        sim._maybe_rebuild = counted
        for _ in range(STEPS):
            sim.advance()
    a, b = with_lookahead, checked_at_end
    n = a.ps.n_local
    same = bool(n == b.ps.n_local and all(
        np.array_equal(getattr(a.ps, f)[:n], getattr(b.ps, f)[:n])
        for f in ("x", "y", "vx", "vy", "rho")))
    comm = MPI.COMM_WORLD
    return {"same_state": all(comm.allgather(same)),
            "rebuilds": [a.state.n_rebuilds, b.state.n_rebuilds],
            "end_checks": [end_checks[id(a)], end_checks[id(b)]], "steps": STEPS}


def _check(r: dict) -> None:
    assert r["same_state"], r
    assert r["rebuilds"][0] == r["rebuilds"][1], r
    assert r["rebuilds"][0] >= 10, r  # the scene must exercise rebuilds
    # with the look-ahead the end of a step is checked only where a rebuild was due
    # then (at most one check per rebuild), against every step without it
    assert r["end_checks"][0] <= r["rebuilds"][0] < r["end_checks"][1], r


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_lookahead_takes_the_same_decisions(scene, tmp_path):
    _check(compare(scene, str(tmp_path)))


@pytest.mark.mpi
@pytest.mark.slow
@pytest.mark.parametrize("scene", sorted(SCENES))
def test_two_ranks(scene, tmp_path):
    bin_dir = Path(sys.executable).parent
    r = subprocess.run([str(bin_dir / "mpiexec"), "-n", "2", sys.executable, __file__, scene,
                        str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    _check(json.loads(r.stdout.strip().splitlines()[-1]))


if __name__ == "__main__":
    from mpi4py import MPI

    result = compare(sys.argv[1], sys.argv[2])
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps(result))
