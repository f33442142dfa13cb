"""What a run records: the wall probe every step, the time series every output step,
and the summary at the end.

The wall probe and the wall line are sampled after every step (the pressure pulses
of the collapse last only a few steps) into a buffer of this rank's shares, summed
over ranks once per output step (:meth:`Recorder.flush_probe`). The void area,
liquid statistics and particle counts are taken at each output step
(:meth:`Recorder.diagnostics`); each is one share per rank and one sum or maximum
over ranks, with no density exchange to the ghosts.
"""

from __future__ import annotations

import math

import numpy as np

from sphmpi import __version__
from sphmpi.config import Config
from sphmpi.diagnostics.collapse import run_results, series_collapse_time
from sphmpi.diagnostics.probes import (VOID_PHI, fluid_fraction_at_points, jet_speed,
                                       liquid_shepard_sums, liquid_statistics,
                                       make_probe_grids,
                                       mean_probe_pressure, shepard_pressure,
                                       wall_sample_sums)
from sphmpi.diagnostics.wall_load import WallLoad
from sphmpi.io.provenance import git_commit
from sphmpi.io.summary import SUMMARY_UNITS
from sphmpi.numerics.neighbours import NeighbourList, max_motion
from sphmpi.parallel.slabs import SlabDomain
from sphmpi.physics.eos import liquid_pressure
from sphmpi.run.geometry_terms import geometry_terms
from sphmpi.run.state import SERIES, RunState
from sphmpi.run.stability import ParticleCountError
from sphmpi.scene.geometry import SceneGeometry
from sphmpi.scene.particles import ParticleSet
from sphmpi.timers import PhaseTimers

#: phases of the time loop, timed on every rank for summary.json "timing" (as LAMMPS's
#: "MPI task timing breakdown"): integrate (kick, drift, mirror reflection), neighbour
#: (displacement check and, when due, migration, re-balancing, sort, halo and list
#: build), ghosts (the per-step halo refresh), rates (EOS, wall, pair forces), boundary
#: (far-field ring velocities), time_step (CFL step and the ring's position, one
#: reduction), probe (wall probe, every step), diagnostics
#: (the recorded series), output (snapshots, checkpoints). A rank that waits for a
#: slower one does so in the first collective after the imbalance: compare min and max.
PHASES = ("integrate", "neighbour", "ghosts", "rates", "boundary", "time_step", "probe",
          "diagnostics", "output")


def probe_reach_moved(moved2: float, nlist: NeighbourList) -> float:
    """How far [m] a particle may have moved from its place in the list's grid: the
    largest displacement since the build (``moved2`` [m^2], over all ranks; at most the
    list's max_motion)."""
    return min(math.sqrt(moved2), nlist.max_motion)


class Recorder:
    """The probes, the series and the summary of one run of ``cfg``, into ``state``.

    ``b`` [Pa] and ``p_min`` [Pa]: the Tait EOS's B and the liquid pressure's floor.
    """

    def __init__(self, cfg: Config, geo: SceneGeometry, domain: SlabDomain, state: RunState,
                 timers: PhaseTimers, b: float, p_min: float) -> None:
        self.cfg, self.geo, self.domain, self.state, self.timers = cfg, geo, domain, state, timers
        self.b, self.p_min = b, p_min
        self.grids = g = make_probe_grids(geo, cfg.mirror_planes)
        nv, na = len(g.void_x), len(g.axis_y)
        self._void_cap = np.full(nv, VOID_PHI)
        #: this rank's share of diagnostics(): phi at the void points, then the liquid
        #: weight sums and the downward-velocity sums at the axis points (nv + 2 na,)
        self._diag_share = np.zeros(nv + 2 * na)
        #: how far [m] beyond its slab a rank's owned particles reach: between rebuilds
        #: they stray up to max_motion out of it (numerics.neighbours.list_is_stale)
        self._reach = geo.max_support + max_motion(geo.support, geo.skin, geo.refined)
        #: squared distance [m^2] from the cavity centre within which a particle enters
        #: the void test (the void points' farthest, plus a support)
        self.void_reach2 = (float(np.hypot(g.void_x, g.void_y).max(initial=0.0))
                            + geo.max_support) ** 2
        #: wall probe and wall line samples not yet summed over ranks (track_peak,
        #: flush_probe): their times [s] and this rank's (wsum, pw) rows, shape
        #: (>= k, 2, n_probe + n_line)
        self.probe_times: list[float] = []
        self.probe_buffer = np.zeros((cfg.output.every, 2, g.n_samples))
        self._n_probe = len(g.probe_x)
        axisymmetric = cfg.axisymmetric
        self.wall_load = WallLoad(cfg.scene.p_inf, cfg.time.decay_fraction, g.line_spacing,
                                  "x" in cfg.mirror_planes, len(g.line_x),
                                  g.line_x if axisymmetric else None)
        #: the probe points' shares of the probe (None: equal; axisymmetric: their radii)
        self._probe_weights = np.abs(g.probe_x) if axisymmetric else None
        # reported quantities are those of the full scene
        self.symmetry_factor = 2 ** len(cfg.mirror_planes)
        #: what scene.geometry adds: the pair sums' masses, the void volume, the factor
        #: of the liquid's mass and kinetic energy (run.geometry_terms)
        self.terms = geometry_terms(cfg, g.void_x, g.void_cell_area)

    # -- the wall probe, every step ----------------------------------------------
    def free_probe_rows(self) -> int:
        """Steps the probe buffer holds before the next flush."""
        return len(self.probe_buffer) - len(self.probe_times)

    def track_peak(self, ps: ParticleSet, nlist: NeighbourList, moved2: float) -> None:
        """Sample the wall probe and the wall line; called every step, since the
        pressure pulses of the collapse last only a few steps. Each step adds this rank's
        share into a row of a buffer (one jitted call, no arrays allocated);
        :meth:`flush_probe` sums the rows over ranks and updates the peak at the next
        output step: one collective per output step instead of one per step."""
        if not self.free_probe_rows():
            self.flush_probe()  # guard: record() flushes at least every output.every steps
        self.timers.mark()
        row = self.probe_buffer[len(self.probe_times)]
        row.fill(0.0)
        self.probe_share(ps, nlist, moved2, row[0], row[1])
        self.probe_times.append(self.state.time)
        self.timers.lap("probe")

    def probe_share(self, ps: ParticleSet, nlist: NeighbourList, moved2: float,
                    wsum: np.ndarray, pw: np.ndarray) -> None:
        """Add this rank's share of the liquid Shepard sums of the wall probe and the
        wall line into ``wsum`` [-] and ``pw`` [Pa] (n_probe + n_line,), as the void
        test does for phi (``moved2`` [m^2]: see probe_reach_moved)."""
        geo, grid, g = self.geo, nlist.grid, self.grids
        wall_sample_sums(g.sample_sets, ps.x, ps.y, self.terms.pair_masses(ps), ps.rho, ps.kind,
                         self.domain.image_of, grid.cell_start, grid.cell_index, grid.x0,
                         grid.y0, grid.size, grid.ncx, grid.ncy, geo.kernel_code, geo.h,
                         geo.support, self.cfg.sph.rho0, self.b, wsum, pw,
                         ps.level if geo.refined else None, probe_reach_moved(moved2, nlist),
                         self.p_min)

    def flush_probe(self) -> None:
        """Complete the buffered probe samples (collective) and fold them, in time
        order, into the wall-load measures (diagnostics.wall_load)."""
        k = len(self.probe_times)
        if k == 0:
            return
        self.timers.mark()
        samples = self.domain.sum(self.probe_buffer[:k])  # (k, 2, n_probe + n_line)
        npr = self._n_probe
        probe = mean_probe_pressure(samples[:, 0, :npr], samples[:, 1, :npr],
                                    self._probe_weights).tolist()
        line = shepard_pressure(samples[:, 0, npr:], samples[:, 1, npr:])
        self.wall_load.add(self.probe_times, probe, line)
        self.probe_times = []
        self.timers.lap("probe")

    # -- the series, every output step -------------------------------------------
    def diagnostics(self, ps: ParticleSet, nlist: NeighbourList, moved2: float,
                    counts: tuple[int, int]) -> dict[str, float]:
        """Current values of the SERIES quantities (SI units); the wall probe and
        force are those of the latest wall-load sample (record() takes one here).
        ``counts``: the expected numbers of particles and of liquid particles."""
        g, dom, st = self.grids, self.domain, self.state
        share = self._diag_share
        share.fill(0.0)
        nv, na = len(g.void_x), len(g.axis_y)
        self._void_share(ps, nlist, moved2, share[:nv])
        self._axis_share(ps, nlist, moved2, share[nv:nv + na], share[nv + na:])
        sums = dom.sum(share)
        void = sums[:nv] < VOID_PHI
        void_area = float(np.count_nonzero(void)) * g.void_cell_area * self.symmetry_factor
        jet = jet_speed(sums[nv:nv + na], sums[nv + na:])
        count, mass, ke, vmax, rmin, rmax = liquid_statistics(
            ps.vx, ps.vy, ps.rho, ps.m, ps.kind, ps.n_local)
        count, mass, ke, n_owned = dom.sum(np.array([count, mass, ke, ps.n_local], float))
        mass *= self.terms.integral_factor
        ke *= self.terms.integral_factor
        vmax, rmax, neg_rmin = dom.max(np.array([vmax, rmax, -rmin]))
        rmin = -neg_rmin
        n_particles, n_liquid = counts
        if int(n_owned) != n_particles or int(count) != n_liquid:
            raise ParticleCountError(
                f"particle count changed at step {st.step}: {int(n_owned)} particles "
                f"({int(count)} liquid) on {dom.size} ranks, expected {n_particles} "
                f"({n_liquid} liquid)")
        if not math.isfinite(st.initial_void_area):
            st.initial_void_area = void_area
        return {
            "time": st.time, "step": float(st.step), "dt": st.dt, "void_area": void_area,
            "equivalent_radius": self._equivalent_radius(void_area, void),
            "max_speed": vmax, "jet_speed": jet,
            "wall_probe_pressure": self.wall_load.last_probe,
            "wall_force": self.wall_load.last_force, "min_density": rmin, "max_density": rmax,
            "liquid_mass": mass,
            "kinetic_energy": ke,
            # the EOS is monotone in rho: the pressure of the smallest density is the lowest
            "min_liquid_pressure": float(liquid_pressure(rmin, self.cfg.sph.rho0, self.b,
                                                         self.p_min)),
        }

    def _equivalent_radius(self, void_area: float, void: np.ndarray) -> float:
        """R_eq [m]: R0 sqrt(A / A0) of the void area A (planar), R0 (V / V0)^(1/3) of
        the void volume V (axisymmetric: the sphere of the same volume); 0 once the
        first record found no void."""
        st, r0 = self.state, self.geo.cavity_radius
        if not self.terms.axisymmetric:
            a0 = st.initial_void_area
            return r0 * math.sqrt(void_area / a0) if a0 > 0 else 0.0
        volume = self.terms.void_volume(void)
        if not math.isfinite(st.initial_void_volume):
            st.initial_void_volume = volume
        v0 = st.initial_void_volume
        return r0 * (volume / v0) ** (1.0 / 3.0) if v0 > 0 else 0.0

    def _void_share(self, ps: ParticleSet, nlist: NeighbourList, moved2: float,
                    phi: np.ndarray) -> None:
        """Add this rank's share of the fluid fraction at the void points into ``phi``
        (n_void,): its owned particles and their mirror images, at the points they
        reach; the sum over ranks completes it (no density exchange to the ghosts)."""
        geo, grid, dom, g = self.geo, nlist.grid, self.domain, self.grids
        lo, hi = dom.reach(self._reach)
        fluid_fraction_at_points(g.void_x, g.void_y, ps.x, ps.y, self.terms.pair_masses(ps),
                                 ps.rho, dom.image_of,
                                 grid.cell_start, grid.cell_index, grid.x0, grid.y0,
                                 grid.size, grid.ncx, grid.ncy, geo.kernel_code, geo.h,
                                 geo.support, self._void_cap, phi, lo, hi, dom.axis == "x",
                                 ps.level if geo.refined else None, grid.near,
                                 probe_reach_moved(moved2, nlist))

    def _axis_share(self, ps: ParticleSet, nlist: NeighbourList, moved2: float,
                    wsum: np.ndarray, vw: np.ndarray) -> None:
        """Add this rank's share of the liquid's Shepard sums of -v_y at the jet's axis
        points into ``wsum`` [-] and ``vw`` [m/s] (n_axis,), as :meth:`_void_share`."""
        geo, grid, g = self.geo, nlist.grid, self.grids
        liquid_shepard_sums(g.axis_x, g.axis_y, ps.x, ps.y, self.terms.pair_masses(ps),
                            ps.rho, ps.kind, self.domain.image_of, grid.cell_start,
                            grid.cell_index, grid.x0, grid.y0, grid.size, grid.ncx,
                            grid.ncy, geo.kernel_code, geo.h, geo.support, self.cfg.sph.rho0,
                            self.b, wsum, vw, ps.level if geo.refined else None,
                            probe_reach_moved(moved2, nlist), g.axis_rows, g.axis_spacing,
                            self.p_min, ps.vy)

    def record(self, ps: ParticleSet, nlist: NeighbourList, moved2: float,
               counts: tuple[int, int]) -> dict[str, float]:
        """Record the SERIES at this step (collective); the wall probe and line are
        those of this step's sample (taken here if the step has none: the first). The
        wall probe's sums are charged to "probe"; the caller charges the rest."""
        st = self.state
        if self.wall_load.last_time != st.time and (
                not self.probe_times or self.probe_times[-1] != st.time):
            self.track_peak(ps, nlist, moved2)
        self.flush_probe()
        d = self.diagnostics(ps, nlist, moved2, counts)
        for k in SERIES:
            st.series[k].append(d[k])
        st.wall_profile.append(self.wall_load.last_line.copy())
        st.collapse_time = series_collapse_time(st.series, self.terms.axisymmetric)
        return d

    def series_arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=float) for k, v in self.state.series.items()}

    def profile_array(self) -> np.ndarray:
        """The wall line's recorded pressures [Pa], (n_records, n_line)."""
        return np.array(self.state.wall_profile, dtype=float).reshape(-1,
                                                                      len(self.grids.line_x))

    def wall_line_arrays(self) -> dict[str, np.ndarray]:
        """The wall line's positions ``x`` [m] over the whole wall (the mirror half
        added for a half domain), its recorded pressures ``wall_pressure_profile``
        (n_records, n_x) [Pa] and the profiles of diagnostics.wall_load, for
        timeseries.nc."""
        x = self.grids.line_x
        arrays = {"wall_pressure_profile": self.profile_array(), **self.wall_load.profiles()}
        if "x" in self.cfg.mirror_planes:  # x > 0 ascending: prepend the mirror half
            x = np.concatenate([-x[::-1], x])
            arrays = {k: np.concatenate([a[..., ::-1], a], axis=-1) for k, a in arrays.items()}
        return {"x": x, **arrays}

    # -- the summary, at the end -------------------------------------------------
    def timing(self, wall_seconds: float) -> dict[str, dict[str, float]]:
        """Seconds per phase (PHASES, and "other": the loop's remainder) over the
        ranks, as {phase: {"min", "mean", "max"}} (collective)."""
        dom = self.domain
        seconds = self.timers.seconds
        own = np.array([*(seconds[k] for k in PHASES), wall_seconds - sum(seconds.values())])
        lo, hi, total = dom.min(own), dom.max(own), dom.sum(own)
        return {k: {"min": float(lo[i]), "mean": float(total[i]) / dom.size,
                    "max": float(hi[i])} for i, k in enumerate((*PHASES, "other"))}

    def summary(self, wall_seconds: float, steps_run: int, counts: tuple[int, int],
                t_rp: float, first_step_done_after: float) -> dict:
        """summary.json's tables (collective): the results, the wall loads, the cost of
        ``steps_run`` steps in ``wall_seconds`` [s] of loop, and the status. ``counts``:
        the numbers of particles and of liquid particles; ``t_rp`` [s]: the
        Rayleigh-Plesset collapse time; ``first_step_done_after`` [s]: the start-up."""
        st, dom = self.state, self.domain
        n_particles, n_liquid = counts
        res = run_results(st.series, self.terms.axisymmetric)
        p_low = np.array(st.series["min_liquid_pressure"])
        low = int(np.nanargmin(p_low)) if np.isfinite(p_low).any() else -1
        return {
            **res,
            # the lowest liquid pressure [Pa] of the recorded steps, and when [s]
            "min_liquid_pressure": float(p_low[low]) if low >= 0 else math.nan,
            "min_liquid_pressure_time": st.series["time"][low] if low >= 0 else math.nan,
            # peak_wall_pressure, wall_impulse, peak_wall_force and last_loud_time, the
            # last time the probe was loud (time.decay_fraction): a run that goes
            # unstable later had its collapse's loads behind it (campaign.results)
            **self.wall_load.summary(),
            "rayleigh_plesset_collapse_time": t_rp,
            "n_particles": n_particles,
            "n_liquid": n_liquid,
            "n_steps": st.step,
            "n_neighbour_builds": st.n_rebuilds,
            "wall_seconds": wall_seconds,
            # a resumed run's cost: every process's loop (wall_seconds is this one's)
            "total_wall_seconds": st.earlier_wall_seconds + wall_seconds,
            "particle_steps_per_second": (n_particles * steps_run / wall_seconds
                                          if wall_seconds > 0 else math.nan),
            "ranks": dom.size,
            "n_rebalances": dom.n_rebalances,
            "work_shares": dom.shares.tolist(),
            # per rank: seconds in blocking MPI calls, waiting for the other ranks
            "wait_seconds": (dom.comm.allgather(dom.wait_seconds)
                             if dom.size > 1 else [dom.wait_seconds]),
            "comm_seconds": dom.max(dom.comm_seconds),
            "timing": self.timing(wall_seconds),
            "status": st.status,
            "message": st.message,
            "version": __version__,
            "git_commit": git_commit(),
            "final_time": st.time,
            "first_step_done_after": first_step_done_after,
            **({"instability": st.instability} if st.instability else {}),
            "units": self.terms.summary_units(SUMMARY_UNITS),
        }
