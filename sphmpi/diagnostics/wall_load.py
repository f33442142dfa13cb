"""Wall-load measures from the per-step samples of the wall probe and the wall line.

The solver samples, after every step, the mean liquid pressure p_probe of the
0.01 mm wall probe disc and the liquid pressure p(x) at the points of the wall
line (``diagnostics.probes``). :class:`WallLoad` folds them, in time order, into:

- ``peak_wall_pressure`` [Pa]: the largest p_probe, and its time. It is the
  paper's measure (its Figs 4b and 6), and it is resolution-dependent: the
  collapse focuses the liquid onto a spot a few smoothing lengths wide, so the
  peak grows with R0/h (in 2D roughly as (R0/h)^2; Trummler, Schmidt & Adams
  2021 find the same for empty-cavity collapses on grids);
- ``wall_impulse`` [Pa s]: the time integral of the excess (p_probe - P_inf)^+,
  by the trapezoidal rule over the samples. It weighs a pulse by its height
  times its duration, which the resolution trades against each other, so it
  converges where the peak does not;
- ``wall_force`` [N/m]: F(t) = integral of (p(x, t) - P_inf) dx over the wall
  line (the midpoint rule on its cells, the whole line with the mirror half),
  its peak ``peak_wall_force`` and time;
- along the line, per point: ``peak_wall_pressure_profile`` [Pa], the largest
  p(x, t), and ``wall_impulse_profile`` [Pa s], the integral of (p - P_inf)^+;
- ``last_loud_time`` [s]: the last sample whose probe excess was at least
  ``decay_fraction`` of the peak's (time.t_end = "auto" waits for quiet after it).

Without a wall the probe sits at the cavity centre and the line on the plane
y = 0 through it: by symmetry the loads a wall at gamma = 0 feels.

In the axisymmetric scene (scene.geometry) the line runs from the axis outward, each
point standing for the annulus of its cell, and the force is the wall's [N]:
F(t) = integral of (p(r, t) - P_inf) 2 pi r dr.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit


@njit(cache=True)
def fold_line_samples(lines, p_inf, half_dts, peak_profile, impulse_profile, last_line):
    """Fold the wall line's samples ``lines`` (k, n_line) [Pa], in time order, into the
    per-point peak ``peak_profile`` [Pa] and impulse ``impulse_profile`` [Pa s], and
    leave the last sample in ``last_line`` (its previous one, the trapezoid's left end).

    Per point and sample i: peak = max(peak, p_i) and, where the half step
    half_dts[i] = (t_i - t_(i-1))/2 [s] is finite (not the first sample of the run),
    impulse += half_dts[i] ((p_i - P_inf)^+ + (p_(i-1) - P_inf)^+); a NaN pressure
    propagates, as numpy's maximum does.
    """
    k, n = lines.shape
    for i in range(k):
        half_dt = half_dts[i]
        for j in range(n):
            p = lines[i, j]
            if p > peak_profile[j] or p != p:
                peak_profile[j] = p
            if half_dt == half_dt:
                now = p - p_inf
                before = last_line[j] - p_inf
                if now < 0.0:  # a NaN stays
                    now = 0.0
                if before < 0.0:
                    before = 0.0
                impulse_profile[j] += half_dt * (now + before)
            last_line[j] = p


class WallLoad:
    """Running wall-load measures of one run (see the module docstring).

    p_inf [Pa]: the driving pressure; decay_fraction [1]: time.decay_fraction;
    line_cell [m]: the wall line's point spacing; line_mirrored: the line holds the
    x > 0 half of a symmetric scene (the force counts it twice); n_line: its points;
    ``annulus_radii`` [m] (axisymmetric scene): the points' distances from the axis,
    whose annuli weigh the force (None: the planar line).
    """

    def __init__(self, p_inf: float, decay_fraction: float, line_cell: float,
                 line_mirrored: bool, n_line: int,
                 annulus_radii: np.ndarray | None = None) -> None:
        self.p_inf, self.decay_fraction = p_inf, decay_fraction
        #: [m] the length of line each point stands for in the force integral (planar)
        self.force_weight = line_cell * (2.0 if line_mirrored else 1.0)
        #: [m^2] the annulus area 2 pi r dr each point stands for (axisymmetric; else None)
        self.annulus_areas = (None if annulus_radii is None
                              else 2.0 * np.pi * np.abs(annulus_radii) * line_cell)
        self.peak_pressure, self.peak_pressure_time = -math.inf, math.nan
        self.last_loud_time = math.nan
        self.impulse = 0.0
        self.peak_force, self.peak_force_time = -math.inf, math.nan
        self.peak_profile = np.full(n_line, -math.inf)
        self.impulse_profile = np.zeros(n_line)
        #: the latest sample: time [s], probe pressure [Pa], line pressures [Pa], force
        #: [N/m] (the trapezoidal rule's left end; NaN time before the first sample)
        self.last_time, self.last_probe, self.last_force = math.nan, math.nan, math.nan
        self.last_line = np.full(n_line, math.nan)

    def add(self, times: list[float], probes: list[float], lines: np.ndarray) -> None:
        """Fold in the samples at ``times`` [s], in time order: the probe pressures
        [Pa] and the line's pressures (len(times), n_line) [Pa]. The samples of a
        batch (the steps between two output steps) are folded together, so a step
        costs no Python; each measure adds them in time order, sample by sample."""
        if not times:
            return
        p_inf = self.p_inf
        lines = np.ascontiguousarray(lines, dtype=np.float64)
        if self.annulus_areas is None:
            # the row sums are numpy's pairwise sums, as a sum of each row alone
            forces = (self.force_weight * np.sum(lines - p_inf, axis=1)).tolist()
        else:
            forces = [float(np.dot(self.annulus_areas, row - p_inf)) for row in lines]
        half_dts = np.empty(len(times))
        last_time, last_probe = self.last_time, self.last_probe
        for i, (time, probe, force) in enumerate(zip(times, probes, forces)):
            if probe > self.peak_pressure:
                self.peak_pressure, self.peak_pressure_time = probe, time
            if probe - p_inf >= self.decay_fraction * (self.peak_pressure - p_inf):
                self.last_loud_time = time
            if force > self.peak_force:
                self.peak_force, self.peak_force_time = force, time
            half_dt = half_dts[i] = 0.5 * (time - last_time)  # NaN before the first sample
            if math.isfinite(last_time):
                self.impulse += half_dt * (max(probe - p_inf, 0.0)
                                           + max(last_probe - p_inf, 0.0))
            last_time, last_probe = time, probe
        fold_line_samples(lines, p_inf, half_dts, self.peak_profile, self.impulse_profile,
                          self.last_line)
        self.last_time, self.last_probe, self.last_force = last_time, last_probe, forces[-1]

    def summary(self) -> dict[str, float]:
        """The scalar measures for summary.json (SI units; NaN before any sample)."""
        def finite(v: float) -> float:
            return v if math.isfinite(v) else math.nan
        return {"peak_wall_pressure": finite(self.peak_pressure),
                "peak_wall_pressure_time": self.peak_pressure_time,
                "wall_impulse": self.impulse if math.isfinite(self.last_time) else math.nan,
                "peak_wall_force": finite(self.peak_force),
                "peak_wall_force_time": self.peak_force_time,
                "last_loud_time": self.last_loud_time}

    def profiles(self) -> dict[str, np.ndarray]:
        """peak_wall_pressure_profile [Pa] and wall_impulse_profile [Pa s] at the line's
        points (NaN before any sample)."""
        sampled = math.isfinite(self.last_time)
        return {"peak_wall_pressure_profile": np.where(sampled, self.peak_profile, math.nan),
                "wall_impulse_profile": np.where(sampled, self.impulse_profile, math.nan)}

    #: the arrays that a checkpoint holds as datasets (:meth:`arrays`)
    ARRAYS = ("peak_profile", "impulse_profile", "last_line")
    #: the scalars that a checkpoint's state holds (:meth:`state`)
    SCALARS = ("peak_pressure", "peak_pressure_time", "last_loud_time", "impulse",
               "peak_force", "peak_force_time", "last_time", "last_probe", "last_force")

    def state(self) -> dict[str, Any]:
        """The scalars a checkpoint needs to continue the integrals bit for bit (JSON);
        :meth:`arrays` the arrays."""
        return {"wall_load": {key: getattr(self, key) for key in self.SCALARS}}

    def arrays(self) -> dict[str, np.ndarray]:
        """The profiles a checkpoint needs, keyed ``wall_load_<name>``."""
        return {f"wall_load_{key}": getattr(self, key) for key in self.ARRAYS}

    def restore(self, state: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        """Continue from the records of :meth:`state` and :meth:`arrays`."""
        for key in self.SCALARS:
            setattr(self, key, float(state["wall_load"][key]))
        for key in self.ARRAYS:
            setattr(self, key, np.array(arrays[f"wall_load_{key}"], dtype=np.float64))
