"""The time-stepping loop's clock (summary ``wall_seconds``) starts when every rank
has finished its set-up, as LAMMPS's 'Loop time' does: on two ranks, with rank 1's
set-up made 0.6 s longer, rank 0's loop must not contain that wait (under ``mpiexec
-n 2`` in test_two_ranks). The set-up includes, as LAMMPS's does, the step-0 record
(test_setup_outside_the_clock).

Run as a script (``python tests/test_loop_clock.py DIR``, under mpiexec) it prints
every rank's loop seconds and steps as JSON, rank 0 only.
"""

from __future__ import annotations

import json
import sys
import time

import pytest
from conftest import run_script_on_two_ranks

from sphmpi.config import load_config

#: a small scene, a few steps: a loop of ~0.1 s
SETS = ["scene.resolution=12", "scene.standoff=1.2", "scene.symmetry=none",
        "time.t_end=2e-9", "output.every=10"]
#: how much longer rank 1's set-up takes [s]
LATE_SECONDS = 0.6


def run_late(out: str) -> dict:
    from mpi4py import MPI

    from sphmpi.solver import Simulation

    comm = MPI.COMM_WORLD
    sim = Simulation(load_config(overrides=[*SETS, f"output.dir={out}"], preset="paper"),
                     comm)
    if comm.rank == 1:
        time.sleep(LATE_SECONDS)
    t0 = time.perf_counter()
    s = sim.run()
    whole = time.perf_counter() - t0
    sim.domain.close()
    return {"wall_seconds": comm.allgather(s["wall_seconds"]),
            "run_seconds": comm.allgather(whole), "steps": s["n_steps"]}


def test_setup_outside_the_clock(tmp_path):
    """The step-0 record (made 0.6 s slower here) comes before the clock starts; the
    steps and the records after it are in the loop."""
    from mpi4py import MPI

    from sphmpi.solver import Simulation

    def simulation(out: str) -> Simulation:
        return Simulation(load_config(overrides=[*SETS, f"output.dir={out}"],
                                      preset="paper"), MPI.COMM_SELF)

    simulation(str(tmp_path / "warm")).run()  # a cold numba cache compiles in the loop
    sim = simulation(str(tmp_path / "run"))
    diagnostics, step, calls = sim.recorder.diagnostics, sim.stepper.step, []

    def slow_first_record(*args) -> dict:
        if not sim.state.series["time"]:
            time.sleep(LATE_SECONDS)
        return diagnostics(*args)

    def logged_step() -> None:
        calls.append(getattr(sim, "_loop_started", None))
        step()

    sim.recorder.diagnostics, sim.stepper.step = slow_first_record, logged_step
    t0 = time.perf_counter()
    s = sim.run()
    assert time.perf_counter() - t0 > LATE_SECONDS
    assert s["wall_seconds"] < 0.5 * LATE_SECONDS, s["wall_seconds"]
    assert s["n_steps"] == 20 and len(sim.state.series["time"]) == 3
    timing = s["timing"]
    assert 0 < timing["diagnostics"]["max"] < 0.5 * LATE_SECONDS, timing
    assert timing["other"]["min"] >= 0.0, timing  # the phases lie inside the loop
    # every step inside the loop, its clock started before the first
    assert len(calls) == 20 and all(started is not None for started in calls), calls


@pytest.mark.mpi
def test_two_ranks(tmp_path):
    r = run_script_on_two_ranks(__file__, tmp_path)
    assert r["steps"] >= 10, r
    # rank 0 entered run() LATE_SECONDS before rank 1 and waited there, before its
    # clock started (whatever the loop itself took: a cold numba cache compiles in it)
    assert r["run_seconds"][0] > LATE_SECONDS, r
    assert r["wall_seconds"][0] < r["run_seconds"][0] - 0.8 * LATE_SECONDS, r
    # rank 1's loop is as long as rank 0's: they started and ended together
    assert abs(r["wall_seconds"][1] - r["wall_seconds"][0]) < 0.2 * LATE_SECONDS, r


if __name__ == "__main__":
    from mpi4py import MPI

    result = run_late(sys.argv[1])
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps(result))
