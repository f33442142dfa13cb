"""The pressure far-field ring follows the collapse all the way (scene.boundary)."""

from __future__ import annotations

import pytest

from sphmpi.config import load_config
from sphmpi.solver import Simulation


@pytest.mark.slow
def test_ring_moves_in_by_the_area_the_cavity_gives_up():
    # R_S = 2 R0 at R0/dL = 16: the ring must move in by about (A0 - A)/(2 pi R_S)
    # = R0^2/(2 R_S) = 4 dL, more than one kernel support (2.6 dL). A ring whose
    # speed came from a band fixed at R_S stalled here once the band emptied.
    cfg = load_config(overrides=["scene.resolution=16", "scene.standoff=none",
                                 "scene.liquid_radius=2", "scene.p_inf=5e7", "time.auto_margin=0"])
    sim = Simulation(cfg)
    r_start = sim.ring_inner_radius
    summary = sim.run()
    assert summary["status"] == "done"
    r0, rs = cfg.scene.cavity_radius, sim.geo.liquid_radius
    expected = r0 * r0 / (2.0 * rs)  # incompressible, cavity fully closed
    moved = r_start - sim.ring_inner_radius
    assert moved == pytest.approx(expected, rel=0.3)
    assert summary["collapse_time"] == pytest.approx(summary["rayleigh_plesset_collapse_time"],
                                                     rel=0.05)
