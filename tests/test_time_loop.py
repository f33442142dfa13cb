"""The time loop's parts (sphmpi.run): the stepper holds nothing of the simulation, and a
checkpoint restores to a state from which a simulation continues the same bits."""

from __future__ import annotations

import numpy as np

from sphmpi.config import load_config

SETS = ["scene.resolution=10", "scene.liquid_radius=3.0", "scene.symmetry=none",
        "parallel.balance=work"]


def test_the_stepper_holds_nothing_of_the_simulation(tmp_path):
    """No part the stepper works with is the simulation or holds it."""
    from sphmpi.solver import Simulation

    sim = Simulation(load_config(overrides=[*SETS, f"output.dir={tmp_path}"]))
    parts = [sim.stepper, *vars(sim.stepper).values()]
    for part in parts:
        assert part is not sim
        assert all(v is not sim for v in getattr(part, "__dict__", {}).values())


def test_restored_state_continues_the_same_bits(tmp_path):
    """restore_checkpoint gives the checkpoint's particles and progress; a simulation
    built from it takes the next steps as the one that wrote it."""
    from sphmpi.run.checkpointing import restore_checkpoint
    from sphmpi.solver import Simulation

    cfg = load_config(overrides=[*SETS, f"output.dir={tmp_path}"])
    first = Simulation(cfg)
    first.record()
    for _ in range(15):
        first.advance()
        first.track_peak()
    ck = first.checkpoint()
    restored = restore_checkpoint(ck, first.domain)
    assert (restored.state.step, restored.state.time) == (first.state.step, first.state.time)
    assert restored.same_layout and restored.counts == (first.n_particles, first.n_liquid)
    n = first.ps.n_local
    assert np.array_equal(restored.ps.x[:n], first.ps.x[:n])
    second = Simulation(cfg, checkpoint=ck)
    for _ in range(15):
        first.advance()
        second.advance()
    for f in ("x", "y", "vx", "vy", "rho"):
        assert np.array_equal(getattr(first.ps, f)[:n], getattr(second.ps, f)[:n]), f
    assert second.state.step == first.state.step == 30
