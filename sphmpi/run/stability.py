"""The instability detector: the run stops, on every rank together, when the liquid
shows values no stable run has.

Two checks, both collective: :meth:`InstabilityDetector.check_positions` at each
neighbour-list build (a blow-up triggers a build at once) and
:meth:`InstabilityDetector.check_diagnostics` on the recorded diagnostics of each
output step. Either raises :class:`UnstableRun`, located at the liquid particle
that shows the failure worst.
"""

from __future__ import annotations

import math

import numpy as np

from sphmpi.config import Config
from sphmpi.numerics.integrator import liquid_out_of_bounds
from sphmpi.parallel.slabs import SlabDomain
from sphmpi.run.state import RunState
from sphmpi.scene.geometry import SceneGeometry
from sphmpi.scene.particles import LIQUID, ParticleSet

#: reason codes of :class:`UnstableRun` (``summary.json`` ``instability.reason``)
INSTABILITY_REASONS = ("non_finite", "density_bounds", "left_domain", "through_wall",
                       "kinetic_energy")


class UnstableRun(RuntimeError):
    """The run went numerically unstable.

    ``reason`` is one of :data:`INSTABILITY_REASONS`; ``step`` and ``time`` [s]
    say when it was detected, ``x``, ``y`` [m] where (the liquid particle that
    shows it worst; NaN if its position is not finite); the message says what.
    """

    def __init__(self, reason: str, message: str, step: int, time: float, x: float,
                 y: float) -> None:
        super().__init__(message)
        assert reason in INSTABILITY_REASONS, reason
        self.reason, self.step, self.time, self.x, self.y = reason, step, time, x, y

    def record(self) -> dict[str, float | int | str]:
        """The ``instability`` table of summary.json (SI units)."""
        return {"reason": self.reason, "step": self.step, "time": self.time, "x": self.x,
                "y": self.y, "message": str(self)}


class ParticleCountError(RuntimeError):
    """Particles were lost or duplicated across ranks (a bug, never physics)."""


def cavity_work(cfg: Config) -> tuple[float, str, str]:
    """The work the far field does on the empty cavity as it closes, P_inf times its
    volume, with the energy's unit and the formula's name: P_inf pi R0^2 [J/m] per
    unit depth (planar), P_inf 4/3 pi R0^3 [J] (axisymmetric: the sphere)."""
    s = cfg.scene
    if cfg.axisymmetric:
        return s.p_inf * 4.0 / 3.0 * math.pi * s.cavity_radius**3, "J", "P_inf 4/3 pi R0^3"
    return s.p_inf * math.pi * s.cavity_radius**2, "J/m", "P_inf pi R0^2"


def _not_finite(ps: ParticleSet) -> np.ndarray:
    """1.0 for each owned particle with a non-finite position, velocity or density."""
    nl = ps.n_local
    finite = np.isfinite(ps.x[:nl]) & np.isfinite(ps.y[:nl]) & np.isfinite(ps.vx[:nl]) \
        & np.isfinite(ps.vy[:nl]) & np.isfinite(ps.rho[:nl])
    return (~finite).astype(float)


class InstabilityDetector:
    """The checks of one run of ``cfg`` on the slabs of ``domain``, at the step and
    time of ``state``."""

    def __init__(self, cfg: Config, geo: SceneGeometry, domain: SlabDomain,
                 state: RunState) -> None:
        self.cfg, self.geo, self.domain, self.state = cfg, geo, domain, state

    def worst_liquid(self, ps: ParticleSet, score: np.ndarray
                     ) -> tuple[float, float, float, int]:
        """(score, x [m], y [m], pid) of the owned liquid particle with the largest
        ``score`` (shape (n_local,)) over all ranks (collective: call on every rank)."""
        nl = ps.n_local
        s = np.where(ps.kind[:nl] == LIQUID, score, -np.inf)
        local = (-math.inf, math.nan, math.nan, -1)
        if nl and np.isfinite(s).any():
            i = int(np.nanargmax(np.where(np.isfinite(s), s, -np.inf)))
            local = (float(s[i]), float(ps.x[i]), float(ps.y[i]), int(ps.pid[i]))
        if self.domain.size == 1:
            return local
        return max(self.domain.comm.allgather(local), key=lambda t: t[0])

    def unstable(self, ps: ParticleSet, reason: str, what: str, score: np.ndarray
                 ) -> UnstableRun:
        """UnstableRun at this step, located at the worst particle by ``score``
        (collective)."""
        _, x, y, pid = self.worst_liquid(ps, score)
        step, time = self.state.step, self.state.time
        return UnstableRun(reason, f"{what} at step {step}, t = {time:.4e} s; worst "
                           f"liquid particle {pid} at x = {x:.3e} m, y = {y:.3e} m",
                           step, time, x, y)

    def check_positions(self, ps: ParticleSet) -> None:
        """Unstable if a liquid particle is not finite, outside the shell or through
        the wall (checked at each rebuild, which a blow-up triggers at once)."""
        geo = self.geo
        nl = ps.n_local
        r_max, y_min = geo.liquid_radius + geo.shell, geo.wall_y - geo.shell
        flags = np.array(liquid_out_of_bounds(ps.x, ps.y, ps.vx, ps.vy, ps.rho, ps.kind, nl,
                                              r_max, y_min), float)
        if self.domain.size > 1:
            flags = self.domain.max(flags)
        if not flags.any():
            return
        # rare: the scores that locate the worst particle (collective, every rank)
        x, y = ps.x[:nl], ps.y[:nl]
        finite = _not_finite(ps) == 0.0
        with np.errstate(invalid="ignore"):
            outside = np.sqrt(x * x + y * y) - r_max
            below = y_min - y  # >= 0: through the wall
        if flags[0]:
            raise self.unstable(ps, "non_finite", "non-finite liquid particle values",
                                _not_finite(ps))
        if flags[1]:
            raise self.unstable(ps, "through_wall", "liquid went through the wall",
                                np.where(finite, below, -np.inf))
        raise self.unstable(ps, "left_domain", "liquid left the liquid domain (outside "
                            "the far-field shell)", np.where(finite, outside, -np.inf))

    def kinetic_energy_bound(self) -> float:
        """Largest physical liquid kinetic energy [J/m planar, J axisymmetric]:
        sph.max_kinetic_energy times the work the far field can do on the empty cavity
        (:func:`cavity_work`, full scene), plus the initial kinetic energy."""
        recorded = self.state.series["kinetic_energy"]
        ke0 = recorded[0] if recorded else 0.0
        return (self.cfg.sph.max_kinetic_energy * cavity_work(self.cfg)[0]
                + (ke0 if math.isfinite(ke0) else 0.0))

    def check_diagnostics(self, d: dict[str, float], ps: ParticleSet) -> None:
        """Unstable if the diagnostics ``d`` (recorder.Recorder.diagnostics, global
        values) show non-finite values, a liquid density outside [sph.min_density,
        sph.max_density] rho0 or a kinetic energy above :meth:`kinetic_energy_bound`
        (collective)."""
        sph = self.cfg.sph
        nl = ps.n_local
        rho0 = sph.rho0
        if not all(math.isfinite(d[k]) for k in ("max_speed", "min_density", "max_density",
                                                  "kinetic_energy")):
            raise self.unstable(ps, "non_finite", "non-finite liquid particle values",
                                _not_finite(ps))
        lo, hi = sph.min_density * rho0, sph.max_density * rho0
        if d["min_density"] < lo or d["max_density"] > hi:
            rho = ps.rho[:nl]
            worst = d["min_density"] if lo - d["min_density"] > d["max_density"] - hi \
                else d["max_density"]
            raise self.unstable(
                ps, "density_bounds", f"liquid density {worst:.4g} kg/m^3 "
                f"({worst / rho0:.3g} rho0) outside [{sph.min_density:g}, "
                f"{sph.max_density:g}] rho0 (sph.min_density, sph.max_density)",
                np.maximum(lo - rho, rho - hi))
        bound = self.kinetic_energy_bound()
        if d["kinetic_energy"] > bound:
            work, unit, name = cavity_work(self.cfg)
            raise self.unstable(
                ps, "kinetic_energy", f"liquid kinetic energy {d['kinetic_energy']:.4g} {unit} "
                f"= {d['kinetic_energy'] / work:.3g} {name} exceeds "
                f"sph.max_kinetic_energy = {sph.max_kinetic_energy:g} {name} (more than "
                f"the far field can supply; max speed {d['max_speed']:.4g} m/s)",
                ps.vx[:nl] ** 2 + ps.vy[:nl] ** 2)
