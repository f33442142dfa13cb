"""The progress of a run: step, time, time step and the recorded series."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: time-series variables recorded at each output step (units in io.timeseries)
SERIES = ("time", "step", "dt", "void_area", "equivalent_radius", "max_speed", "jet_speed",
          "wall_probe_pressure", "wall_force", "min_density", "max_density", "liquid_mass",
          "kinetic_energy", "min_liquid_pressure")


@dataclass
class RunState:
    """Progress of the run: step, time [s], dt [s] and the recorded time series."""

    step: int = 0
    time: float = 0.0
    dt: float = 0.0
    series: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in SERIES})
    #: the wall line's pressures [Pa] at each recorded step (probes.ProbeGrids.line_x)
    wall_profile: list[np.ndarray] = field(default_factory=list)
    initial_void_area: float = math.nan
    #: the first record's void volume [m^3] (axisymmetric scene; NaN planar)
    initial_void_volume: float = math.nan
    n_rebuilds: int = 0
    #: the far-field sink's strength Q [m^2/s planar, m^3/s axisymmetric]: a state of
    #: the run with scene.boundary = "unbounded" (run.boundaries), else the last fit
    sink_strength: float = 0.0
    collapse_time: float = math.nan
    #: loop wall time [s] of the earlier processes of a resumed run (checkpointed)
    earlier_wall_seconds: float = 0.0
    status: str = "running"
    message: str = ""
    instability: dict | None = None
