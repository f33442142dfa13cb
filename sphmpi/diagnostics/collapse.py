"""Collapse detection and the scalar results of a run.

- Collapse time t_c: the first time the void area falls to <= 1% of its
  initial value (R_eq = 0.1 R0), linearly interpolated between samples; in the
  axisymmetric scene the void volume to <= 0.1% (the sphere's R_eq = 0.1 R0), or,
  if the cavity rebounds before that, the time of the void volume's first minimum
  (a bubble near a wall is pierced by its jet and may not shrink that far; its
  collapse time is then the minimum's, as in Rattray's and the experiments').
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
#: a minimum of R_eq is the cavity's first once R_eq has risen this far above it [R0]
REBOUND_RISE = 0.05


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


def first_minimum_time(time: Sequence[float], r_eq: Sequence[float]) -> tuple[float, float]:
    """(time [s], R_eq [m]) of the first minimum of the equivalent radius ``r_eq`` [m]:
    its lowest sample before it has risen REBOUND_RISE R0 above it (R0 = r_eq[0]);
    (NaN, NaN) while it has not risen so."""
    r = np.asarray(r_eq, dtype=float)
    if len(r) == 0:
        return math.nan, math.nan
    rise = REBOUND_RISE * r[0]
    low = 0
    for k in range(1, len(r)):
        if r[k] < r[low]:
            low = k
        elif r[k] > r[low] + rise:
            return float(time[low]), float(r[low])
    return math.nan, math.nan


def series_collapse_time(series: Mapping[str, Sequence[float]], axisymmetric: bool) -> float:
    """t_c [s] of a run's recorded ``series`` (run.state.SERIES): the void area's
    :func:`collapse_time` in the planar scene; in the axisymmetric one that of the void
    volume, as R_eq^3 (R_eq = R0 (V / V0)^(1/3)), to COLLAPSE_VOLUME_FRACTION, or the
    :func:`first_minimum_time` if that comes first."""
    if not axisymmetric:
        return collapse_time(series["time"], series["void_area"])
    volume = np.asarray(series["equivalent_radius"], dtype=float) ** 3
    tc = collapse_time(series["time"], volume, COLLAPSE_VOLUME_FRACTION)
    t_min = first_minimum_time(series["time"], series["equivalent_radius"])[0]
    return t_min if t_min < tc or (math.isnan(tc) and not math.isnan(t_min)) else tc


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
