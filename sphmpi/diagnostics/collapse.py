"""Collapse detection and the scalar results of a run.

- Collapse time t_c: the first time the void area falls to <= 1% of its
  initial value (R_eq = 0.1 R0), linearly interpolated between samples; in the
  axisymmetric scene the void volume to <= 0.1% (the sphere's R_eq = 0.1 R0).
- Peak wall pressure: the maximum probe pressure over the run, with its time
  (tracked every step by the solver).
- Max jet speed: the maximum jet speed for t <= t_c.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

COLLAPSE_AREA_FRACTION = 0.01
#: the axisymmetric scene's void volume at R_eq = 0.1 R0
COLLAPSE_VOLUME_FRACTION = 1e-3


def collapse_time(time: np.ndarray, void_area: np.ndarray,
                  fraction: float = COLLAPSE_AREA_FRACTION) -> float:
    """First time [s] at which void_area <= fraction * void_area[0]; NaN if never."""
    time = np.asarray(time, dtype=float)
    area = np.asarray(void_area, dtype=float)
    if len(area) == 0 or not area[0] > 0:
        return math.nan
    target = fraction * area[0]
    below = np.nonzero(area <= target)[0]
    if len(below) == 0:
        return math.nan
    k = int(below[0])
    if k == 0:
        return float(time[0])
    a0, a1 = area[k - 1], area[k]
    w = (a0 - target) / (a0 - a1) if a0 != a1 else 1.0
    return float(time[k - 1] + w * (time[k] - time[k - 1]))


def series_collapse_time(series: Mapping[str, Sequence[float]], axisymmetric: bool) -> float:
    """t_c [s] of a run's recorded ``series`` (run.state.SERIES): the void area's
    :func:`collapse_time` in the planar scene; in the axisymmetric one that of the void
    volume, as R_eq^3 (R_eq = R0 (V / V0)^(1/3)), to COLLAPSE_VOLUME_FRACTION."""
    if not axisymmetric:
        return collapse_time(series["time"], series["void_area"])
    volume = np.asarray(series["equivalent_radius"], dtype=float) ** 3
    return collapse_time(series["time"], volume, COLLAPSE_VOLUME_FRACTION)


def run_results(series: Mapping[str, Sequence[float]], axisymmetric: bool) -> dict[str, float]:
    """collapse_time [s] (:func:`series_collapse_time`) and max_jet_speed [m/s] (the
    largest jet speed for t <= t_c) from the recorded series.

    (The peak wall pressure is tracked every step by the solver, not from
    these samples: its pulses last only a few steps.)
    """
    time = np.asarray(series["time"], dtype=float)
    tc = series_collapse_time(series, axisymmetric)
    jet = np.asarray(series["jet_speed"], dtype=float)
    before = time <= tc if math.isfinite(tc) else np.ones(len(time), bool)
    max_jet = float(np.nanmax(jet[before])) if before.any() else math.nan
    return {"collapse_time": tc, "max_jet_speed": max_jet}
