"""The symplectic step judges its Verlet list at the step's end positions already at
its half step (``Stepper._maybe_rebuild(lookahead_dt)``) and then skips the check
at the end. That must take exactly the decisions of checking at the end: the same
rebuilds at the same steps, the same digits. Serial here; under ``mpiexec -n 2``
(ghosts from the neighbour rank, mirror images of them) in test_two_ranks.

The check itself judges the owned particles' motion bounds, maxima over ranks,
while the ghosts' rows travel, and tests the held particles only where those
cannot tell: it must decide as every rank's own test of its held particles
(``list_is_stale`` after the refresh, combined over ranks) does.

Run as a script (``python tests/test_lookahead.py``, under mpiexec or not) it prints
the comparison of one scene as JSON, rank 0 only.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from conftest import run_script_on_two_ranks

#: the wall scene (half domain: x-mirrors) and the free collapse (quarter: x and y
#: mirrors), small (one level: at R0/dL 12 a ring of 1 R0 is too thin for the coarse
#: level): both rebuild every few steps once the collapse is on. The work balance: the
#: runs compared bit for bit must cut the slabs alike (the time balance cuts by timings)
SCENES = {
    "wall": ["scene.resolution=12", "scene.standoff=1.2", "scene.liquid_radius=3.0",
             "parallel.balance=work"],
    "free": ["scene.resolution=12", "scene.standoff=none", "scene.liquid_radius=3.0",
             "parallel.balance=work"],
}
STEPS = 500


def held_particles_check(sim, lookahead_dt: float | None = None) -> bool:
    """Stepper._maybe_rebuild as each rank's list_is_stale over its held particles
    (ghosts refreshed first), the flags combined over ranks: the reference."""
    from sphmpi.numerics.neighbours import list_is_stale

    sim._refresh_ghosts()
    ps, skin = sim.ps, sim.geo.skin
    stale = list_is_stale(ps, sim.nlist, skin)
    at_end = True
    if lookahead_dt is not None and not stale:
        at_end = list_is_stale(ps, sim.nlist, skin,
                               *sim._end_of_step_positions(lookahead_dt))
    stale, at_end = sim._agree(stale), sim._agree(at_end)
    if stale:
        sim.nlist = sim._rebuild()
        sim.state.n_rebuilds += 1
    return not (stale or at_end)


def compare(scene: str, tmp: str) -> dict:
    """Advance the scene STEPS steps with the look-ahead, without it (every step
    checked at its end) and with the reference check of
    the held particles; the differences, over all ranks."""
    from mpi4py import MPI

    from sphmpi.config import load_config
    from sphmpi.run.stepping import Stepper
    from sphmpi.solver import Simulation

    cfg = load_config(overrides=[*SCENES[scene], f"output.dir={tmp}"])
    with_lookahead, checked_at_end, held = Simulation(cfg), Simulation(cfg), Simulation(cfg)
    held.stepper._maybe_rebuild = lambda lookahead_dt=None: held_particles_check(
        held.stepper, lookahead_dt)
    # without it: the end of every step runs its own check and reduction
    checked_at_end.stepper._maybe_rebuild = lambda lookahead_dt=None: Stepper._maybe_rebuild(
        checked_at_end.stepper)
    end_checks = {id(with_lookahead): 0, id(checked_at_end): 0}
    for sim in (with_lookahead, checked_at_end):
        inner = sim.stepper._maybe_rebuild

        def counted(lookahead_dt=None, sim=sim, inner=inner):
            if lookahead_dt is None:
                end_checks[id(sim)] += 1
            return inner(lookahead_dt=lookahead_dt)
        sim.stepper._maybe_rebuild = counted
        for _ in range(STEPS):
            sim.advance()
    for _ in range(STEPS):
        held.advance()
    a, b = with_lookahead, checked_at_end

    def same(b) -> bool:
        n = a.ps.n_local
        return bool(n == b.ps.n_local and all(
            np.array_equal(getattr(a.ps, f)[:n], getattr(b.ps, f)[:n])
            for f in ("x", "y", "vx", "vy", "rho")))
    comm = MPI.COMM_WORLD
    return {"same_state": all(comm.allgather(same(b))),
            "same_as_held_check": all(comm.allgather(same(held))),
            "rebuilds": [a.state.n_rebuilds, b.state.n_rebuilds, held.state.n_rebuilds],
            "end_checks": [end_checks[id(a)], end_checks[id(b)]], "steps": STEPS}


def _check(r: dict) -> None:
    assert r["same_state"], r
    assert r["same_as_held_check"], r
    assert r["rebuilds"][0] == r["rebuilds"][1] == r["rebuilds"][2], r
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
    _check(run_script_on_two_ranks(__file__, scene, tmp_path))


def mixed_end_verdicts(tmp: str, fail_on_rank_1: bool) -> dict:
    """One list check of the wall scene with the look-ahead, its quick verdicts forced
    undecided so that every rank runs the full tests; with ``fail_on_rank_1`` rank 1's
    test at the step's end says the list may miss a pair while rank 0's passes. Per
    rank: whether the check says the list holds at the step's end, and which positions
    it remembers as fully tested ("now", "end" or neither)."""
    from mpi4py import MPI

    import sphmpi.run.stepping as solver_module
    from sphmpi.config import load_config
    from sphmpi.solver import Simulation

    comm = MPI.COMM_WORLD
    cfg = load_config(overrides=[*SCENES["wall"], f"output.dir={tmp}"])
    sim = Simulation(cfg)
    for _ in range(20):
        sim.advance()
    verdict, extent = solver_module.quick_list_verdict, solver_module.relative_motion_extent

    def extent_failing_on_rank_1(ps, nlist, skin, x, y):  # the end test (solver's call)
        return 2.0 * skin if fail_on_rank_1 and comm.rank == 1 else extent(ps, nlist, skin,
                                                                            x, y)
    solver_module.quick_list_verdict = lambda *args: None
    solver_module.relative_motion_extent = extent_failing_on_rank_1
    try:
        rebuilds = sim.state.n_rebuilds
        n = sim.ps.n_total
        x_end, y_end = (a[:n].copy() for a in sim.stepper._end_of_step_positions(sim.state.dt))
        holds = sim.stepper._maybe_rebuild(lookahead_dt=sim.state.dt)
    finally:
        solver_module.quick_list_verdict, solver_module.relative_motion_extent = verdict, extent
    checked = sim.nlist.checked_xy[:, :n]
    remembered = ("now" if np.array_equal(checked, np.stack([sim.ps.x[:n], sim.ps.y[:n]]))
                  else "end" if np.array_equal(checked, np.stack([x_end, y_end])) else "")
    return {"holds": comm.allgather(holds), "remembered": comm.allgather(remembered),
            "rebuilt": sim.state.n_rebuilds - rebuilds,
            "end_differs": bool(comm.allreduce(int(not np.array_equal(x_end, sim.ps.x[:n]))))}


@pytest.mark.mpi
@pytest.mark.slow
def test_end_verdict_is_remembered_only_if_every_rank_passed(tmp_path):
    """The mixed case of the look-ahead's full test: a rank whose test at the step's
    end passed must not remember it while another's failed (the ranks judge by maxima
    over each other's remembered tests, so all must remember the same), and no rank
    may skip the end-of-step check."""
    both_pass = run_script_on_two_ranks(__file__, "mixed-pass", tmp_path)
    assert both_pass["end_differs"] and both_pass["rebuilt"] == 0, both_pass
    assert both_pass["holds"] == [True, True], both_pass
    assert both_pass["remembered"] == ["end", "end"], both_pass
    mixed = run_script_on_two_ranks(__file__, "mixed-fail", tmp_path)
    assert mixed["rebuilt"] == 0, mixed  # the list holds now: no rebuild this call
    assert mixed["holds"] == [False, False], mixed
    assert mixed["remembered"] == ["now", "now"], mixed  # the test of the current positions


if __name__ == "__main__":
    from mpi4py import MPI

    if sys.argv[1].startswith("mixed-"):
        result = mixed_end_verdicts(sys.argv[2], fail_on_rank_1=sys.argv[1] == "mixed-fail")
    else:
        result = compare(sys.argv[1], sys.argv[2])
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps(result))
