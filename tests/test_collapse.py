"""Small full cavity collapses: against the 2D Rayleigh-Plesset equation (paper Eq 6),
conservation through a run, the effect of the wall (paper Fig 4a), and the CLI files.

Scenes are small (R0/dL = 12, liquid radius 3-4 R0, ~5-8k particles) and driven
hard (P_inf = 50 MPa) so that each takes about a second; each runs once per module.

Measured on the reference machine (Wendland C2, h = 1.3 dL, alpha = 0.1, pressure
far-field ring, quarter domain; LAMMPS's predictor integrator: the tests run the
symplectic one at CFL 0.5 within the same bounds), relative
error of t_c against Eq 6 with r_inf = R_S, over R0/dL = 11-14 and CFL 0.25 / 0.2:

    R_S/R0 = 3: -0.52% .. +1.16% (res 12: -0.52%)   RMS (R_eq - R_RP)/R0 0.013-0.018
    R_S/R0 = 4: -0.15% .. +0.63% (res 12: -0.00%)   RMS 0.022-0.024
    (R_S/R0 = 5, res 10-16, earlier code: +2.1% .. +2.9%)

The liquid's compressibility alone puts the collapse ~2.6% after Eq 6 at 50 MPa for
R_S = 5 R0 (1D compressible reference, shared/notes/measured-here.md), so the
tolerance on t_c is 3%. For contrast, at res 12 R_S = 3 R0 Lucy at h = 1.3 dL (the
paper's settings) gives +36%, the cubic spline -1.7%, alpha = 1 +2.8%.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from conftest import run_cli_process
from sphmpi.config import Config, load_config
from sphmpi.diagnostics.collapse import collapse_time
from sphmpi.diagnostics.rayleigh_plesset import (rayleigh_collapse_time, rms_radius_error,
                                                 solve_rayleigh_plesset)
from sphmpi.io import VARIABLES, read_config_from_attrs
from sphmpi.io.timeseries import WALL_LINE_VARIABLES
from sphmpi.scene.geometry import build_particles
from sphmpi.scene.particles import FARFIELD, LIQUID, WALL
from sphmpi.run.state import SERIES
from sphmpi.solver import Simulation

pytestmark = pytest.mark.slow

P_INF = 50e6  # Pa
R0 = 100e-6  # m (default cavity radius)
TC_TOL = 0.03  # relative, see the module docstring
# R_eq/R0. Measured 0.028 at R_S 3 R0 (one level) and, at R_S 4 R0 (two
# levels), 0.035-0.041 over CFL 0.1-0.5 with the step per particle's own h, 0.035-0.037
# judged with the fine h for all, 0.034 on one level: at R0/dL 12 and 50 MPa, where the
# liquid's compressibility delays the collapse itself, the scatter of the method
RMS_TOL = 0.05


@dataclass
class Run:
    cfg: Config
    summary: dict
    series: dict[str, np.ndarray]
    sim: Simulation
    initial_kinds: dict[int, int]
    initial_n: int
    # per-step tracking (wall run only): time [s], lowest liquid y minus wall y [m],
    # the same for the liquid under the cavity (|x| < 0.3 R0)
    track_t: list[float] = field(default_factory=list)
    track_gap: list[float] = field(default_factory=list)
    track_gap_under: list[float] = field(default_factory=list)


def _run(overrides: list[str], track_wall: bool = False) -> Run:
    cfg = load_config(overrides=overrides + (["output.snapshot_every=1"] if track_wall else []))
    sim = Simulation(cfg)
    ps = sim.ps
    kinds = {k: ps.count(k) for k in (LIQUID, FARFIELD, WALL)}
    run = Run(cfg, {}, {}, sim, kinds, ps.n_local)

    def track(s: Simulation) -> None:
        p = s.ps
        liq = p.kind[:p.n_local] == LIQUID
        x, y = p.x[:p.n_local][liq], p.y[:p.n_local][liq]
        run.track_t.append(s.state.time)
        run.track_gap.append(float(y.min()) - s.geo.wall_y)
        run.track_gap_under.append(float(y[np.abs(x) < 0.3 * s.geo.cavity_radius].min())
                                   - s.geo.wall_y)

    run.summary = sim.run(snapshot=track if track_wall else None)
    run.series = sim.series_arrays()
    return run


def _scene(standoff: str, liquid_radius: float) -> list[str]:
    # a record every 5 steps: the series checks below want > 20 samples of a run
    # this small (~200 steps at the default CFL)
    return [f"scene.standoff={standoff}", "scene.resolution=12",
            f"scene.liquid_radius={liquid_radius}", f"scene.p_inf={P_INF}", "output.every=5"]


@pytest.fixture(scope="module")
def sym3() -> Run:
    return _run(_scene("none", 3))


@pytest.fixture(scope="module")
def sym4() -> Run:
    return _run(_scene("none", 4))


@pytest.fixture(scope="module")
def wall4() -> Run:
    return _run(_scene("1.2", 4), track_wall=True)


@pytest.fixture(params=["sym3", "sym4"])
def symmetric(request) -> Run:
    return request.getfixturevalue(request.param)


@pytest.fixture(params=["sym3", "sym4", "wall4"])
def any_run(request) -> Run:
    return request.getfixturevalue(request.param)


# ============================================================================ symmetric


def test_symmetric_collapse_time_matches_rayleigh_plesset(symmetric: Run) -> None:
    s, cfg = symmetric.summary, symmetric.cfg
    assert s["status"] == "done", s["message"]
    r_inf = cfg.scene.liquid_radius * cfg.scene.cavity_radius
    t_rp = rayleigh_collapse_time(cfg.scene.cavity_radius, P_INF, cfg.sph.rho0, r_inf)
    assert s["rayleigh_plesset_collapse_time"] == pytest.approx(t_rp, rel=1e-12)
    err = (s["collapse_time"] - t_rp) / t_rp
    assert abs(err) < TC_TOL, f"t_c = {s['collapse_time']:.4e} s vs RP {t_rp:.4e} s: {err:+.2%}"
    # the end condition: auto t_end = a quiet interval of margin t_c after the collapse
    # and the centre probe's last loud sample, as for the wall cases
    t_stop = (max(s["collapse_time"], s["last_loud_time"])
              + cfg.time.auto_margin * s["collapse_time"])
    mean_dt = s["final_time"] / s["n_steps"]
    assert t_stop <= s["final_time"] < t_stop + 5 * mean_dt  # stops within a step or so


def test_symmetric_radius_tracks_rayleigh_plesset(symmetric: Run) -> None:
    cfg, ser = symmetric.cfg, symmetric.series
    r_inf = cfg.scene.liquid_radius * cfg.scene.cavity_radius
    rp = solve_rayleigh_plesset(cfg.scene.cavity_radius, P_INF, cfg.sph.rho0, r_inf)
    assert ser["equivalent_radius"][0] == pytest.approx(R0, rel=1e-12)
    rms = rms_radius_error(rp, ser["time"], ser["equivalent_radius"])
    assert rms < RMS_TOL, f"RMS (R_eq - R_RP)/R0 = {rms:.4f}"
    # and pointwise over the first 90% of the collapse (measured max 0.028 and 0.039 R0)
    t = ser["time"]
    early = t < 0.9 * rp.collapse_time
    dev = np.abs(ser["equivalent_radius"][early] - rp.radius_at(t[early])) / R0
    assert dev.max() < 0.08
    # R_eq reaches 0.1 R0 only at the collapse time
    tc = symmetric.summary["collapse_time"]
    assert np.all(ser["equivalent_radius"][t < 0.95 * tc] > 0.1 * R0)


def test_symmetric_kinetic_energy_of_the_liquid(symmetric: Run) -> None:
    """At t = t_RP/2 the liquid's kinetic energy is that of the RP flow u = R Rdot / r
    between R and R_S: pi rho (R Rdot)^2 ln(R_S / R) per unit depth (measured SPH/RP
    0.88 at R_S = 3 R0 and 0.93 at 4 R0: compressibility and viscosity take some)."""
    cfg, ser = symmetric.cfg, symmetric.series
    r_inf = cfg.scene.liquid_radius * cfg.scene.cavity_radius
    rp = solve_rayleigh_plesset(cfg.scene.cavity_radius, P_INF, cfg.sph.rho0, r_inf)
    tt = 0.5 * rp.collapse_time
    r = float(rp.radius_at(tt))
    rdot = float(np.interp(tt, rp.time, rp.velocity))
    ke_rp = math.pi * cfg.sph.rho0 * (r * rdot) ** 2 * math.log(r_inf / r)
    ke = float(np.interp(tt, ser["time"], ser["kinetic_energy"]))
    assert 0.75 < ke / ke_rp < 1.15, f"KE SPH/RP = {ke / ke_rp:.3f}"


def test_mass_and_particles_conserved(any_run: Run) -> None:
    ser, ps, s = any_run.series, any_run.sim.ps, any_run.summary
    mass = ser["liquid_mass"]
    assert len(mass) > 20
    # fixed masses: constant to round-off (sym4 and wall4 have two resolution levels,
    # masses m and 4m, whose sum's order moves its last bits as particles re-sort)
    np.testing.assert_allclose(mass, mass[0], rtol=1e-14, atol=0.0)
    # the reported mass is that of the whole scene, also when only a half or a
    # quarter of it is simulated (mirror planes): compare with the full build
    full = dataclasses.replace(any_run.cfg, scene=dataclasses.replace(any_run.cfg.scene,
                                                                      symmetry="none"))
    fps, _ = build_particles(full)
    full_liquid = fps.kind[:fps.n_local] == LIQUID
    assert mass[0] == pytest.approx(fps.m[:fps.n_local][full_liquid].sum(), rel=1e-12)
    assert s["n_particles"] == any_run.initial_n == ps.n_local
    assert s["n_liquid"] == any_run.initial_kinds[LIQUID]
    assert {k: ps.count(k) for k in any_run.initial_kinds} == any_run.initial_kinds
    np.testing.assert_array_equal(np.sort(ps.pid[:ps.n_local]), np.arange(ps.n_local))
    assert np.all(np.isfinite(ps.x[:ps.n_local])) and np.all(np.isfinite(ps.vx[:ps.n_local]))


def test_quarter_domain_matches_full_domain(sym3: Run) -> None:
    """The default symmetric run simulates one quarter (mirror planes x = 0, y = 0);
    the full domain gives the same collapse (measured: t_c equal to 4 digits at
    res 11-14) with four times the particles."""
    assert sym3.cfg.mirror_planes == ("x", "y")
    full = _run(_scene("none", 3) + ["scene.symmetry=none"])
    assert full.summary["status"] == "done"
    assert full.summary["n_particles"] == 4 * sym3.summary["n_particles"]
    assert full.series["liquid_mass"][0] == pytest.approx(sym3.series["liquid_mass"][0],
                                                          rel=1e-12)
    assert full.summary["collapse_time"] == pytest.approx(sym3.summary["collapse_time"],
                                                          rel=5e-3)
    assert full.summary["max_jet_speed"] == pytest.approx(sym3.summary["max_jet_speed"],
                                                          rel=0.05)


# ============================================================================ wall (gamma = 1.2)
#
# Measured at R_S = 4 R0, 50 MPa, R0/dL = 11-14, CFL 0.25 and 0.2 with the predictor
# integrator (in brackets res 12 CFL 0.25, the predictor's run at this scene):
#   max jet speed    at res 12 (default method, CFL 0.2, predictor): wall 855-1010 m/s,
#                    symmetric 355-461 m/s: ratio 1.85-2.84 (default method 1.85)
#   peak wall probe  20-30 P_inf (23.5, tracked every step), at 1.07-1.16 t_c (1.074)
#   t_c wall / t_c symmetric 1.20-1.26 (1.256)
#   lowest liquid above the wall surface for t <= t_c: 0.41-0.45 dL (0.41)


def test_wall_run_completes(wall4: Run) -> None:
    assert wall4.summary["status"] == "done", wall4.summary["message"]


def test_wall_jet_much_faster_than_symmetric(wall4: Run, sym4: Run) -> None:
    jw, js = wall4.summary["max_jet_speed"], sym4.summary["max_jet_speed"]
    assert jw > 1.5 * js, f"jet {jw:.0f} m/s near the wall vs {js:.0f} m/s without"


def test_wall_probe_pressure_peak(wall4: Run) -> None:
    s, ser = wall4.summary, wall4.series
    # the peak is tracked every step, the series only every output.every steps
    assert s["peak_wall_pressure"] >= np.nanmax(ser["wall_probe_pressure"]) * (1 - 1e-12)
    assert ser["wall_probe_pressure"][0] == pytest.approx(P_INF, rel=1e-9)  # at rest
    assert s["peak_wall_pressure"] > 10 * P_INF
    # for gamma > 1 the load comes after the cavity has closed (jet through the cavity)
    assert s["collapse_time"] < s["peak_wall_pressure_time"] <= s["final_time"]


def test_wall_run_stops_once_the_wall_pressure_has_decayed(wall4: Run) -> None:
    """t_end = auto: after the collapse and the last loud wall pressure,
    a quiet interval of auto_margin t_c, then stop at once."""
    s, ser, t = wall4.summary, wall4.series, wall4.cfg.time
    tc, end = s["collapse_time"], s["final_time"]
    quiet_from = end - t.auto_margin * tc
    time, excess = ser["time"], ser["wall_probe_pressure"] - P_INF
    loud = excess >= t.decay_fraction * (s["peak_wall_pressure"] - P_INF)
    assert s["peak_wall_pressure_time"] < quiet_from
    in_window = time > quiet_from + 2 * np.max(ser["dt"])
    assert in_window.sum() >= 3 and not loud[in_window].any()
    # it did not run on after the window: the last loud step (or t_c) opens it. The
    # probe is checked every step, the series sampled every output.every steps, so
    # the last loud step is at or after the last loud sample (a loud step can fall
    # between two quiet samples)
    last_loud_step = wall4.sim.wall_load.last_loud_time
    assert last_loud_step >= float(time[loud].max())
    last_loud = max(tc, last_loud_step)
    assert 0.0 <= quiet_from - last_loud <= np.max(ser["dt"])


def test_wall_delays_collapse(wall4: Run, sym4: Run) -> None:
    """Paper Fig 4a: t_gamma / t_inf > 1 at gamma = 1.2."""
    ratio = wall4.summary["collapse_time"] / sym4.summary["collapse_time"]
    assert 1.05 < ratio < 1.6, f"t_gamma/t_inf = {ratio:.3f}"


def test_no_liquid_crosses_the_wall_before_collapse(wall4: Run) -> None:
    t = np.array(wall4.track_t)
    gap = np.array(wall4.track_gap)
    tc = wall4.summary["collapse_time"]
    assert len(t) == wall4.summary["n_steps"] + 1
    # the first row starts half a spacing up; under the cavity exactly, where the set-up
    # relaxation of the level interface (at 2 R0) does not reach. Next to the wall at the
    # interface it moved one particle 0.3 dL down at this R0/dL of 12 (0.001 dL at 40).
    assert wall4.track_gap_under[0] == pytest.approx(0.5 * wall4.cfg.dl, rel=1e-9)
    assert gap[0] > 0.15 * wall4.cfg.dl  # measured 0.20 dL
    assert gap[t <= tc].min() > 0.0  # measured min 0.41 dL


def test_no_liquid_enters_the_wall(wall4: Run) -> None:
    """Over the whole run no liquid particle reaches the first row of wall particles
    (half a spacing below the wall surface). With the wall density integrated by the
    continuity equation (as LAMMPS's fix sph/stationary does) the lowest liquid
    particle stayed 0.16 dL below the surface, i.e. this passes."""
    assert min(wall4.track_gap) > -0.5 * wall4.cfg.dl


def test_liquid_stays_on_the_wall_under_the_cavity(wall4: Run) -> None:
    """A rigid wall does not let go of the liquid: before the collapse the lowest liquid
    under the cavity stays within about a spacing of the wall (it starts at 0.5 dL; with
    the wall density integrated by continuity it stayed below 0.67 dL at res 11-14) and
    the wall probe always sees liquid."""
    t = np.array(wall4.track_t)
    tc = wall4.summary["collapse_time"]
    gap = np.array(wall4.track_gap_under)[t <= tc] / wall4.cfg.dl
    ser = wall4.series
    before = ser["time"] <= tc
    assert gap.max() < 1.5, f"liquid film {gap.max():.2f} dL above the wall"
    assert np.all(np.isfinite(ser["wall_probe_pressure"][before]))


# ============================================================================ CLI files

SUMMARY_KEYS = {"collapse_time", "peak_wall_pressure", "peak_wall_pressure_time",
                "max_jet_speed", "n_particles", "n_steps", "wall_seconds",
                "particle_steps_per_second", "ranks", "status"}

CLI_SCENE = ["scene.standoff=none", "scene.resolution=10", "scene.liquid_radius=3",
             f"scene.p_inf={P_INF}"]


def test_cli_run_writes_timeseries_and_summary(tmp_path: Path) -> None:
    out = tmp_path / "result"
    args = ["run", "--out", str(out)]
    for o in CLI_SCENE:
        args += ["--set", o]
    proc = run_cli_process(*args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["status"] == "done"
    assert summary["ranks"] == 1
    for key in SUMMARY_KEYS - {"status"}:
        assert isinstance(summary[key], (int, float)) and math.isfinite(summary[key]), key
    assert summary["particle_steps_per_second"] > 0 and summary["wall_seconds"] > 0
    cfg = load_config(overrides=CLI_SCENE + [f"output.dir={out}"])
    assert summary["config"] == json.loads(json.dumps(cfg.to_dict()))
    assert summary["n_particles"] == Simulation(cfg).n_particles
    # every number in summary.json has its unit in the file
    numbers = {k for k, v in summary.items()
               if k != "units" and not isinstance(v, (str, bool)) and
               (isinstance(v, (int, float, list, dict)) or v is None)}
    numbers -= {"config"}
    assert numbers == set(summary["units"]), numbers ^ set(summary["units"])
    assert summary["units"]["wall_impulse"] == "Pa s"
    assert summary["units"]["peak_wall_force"] == "N m-1"

    with xr.open_dataset(out / "timeseries.nc") as ds:
        names = set(ds.variables)
        assert set(SERIES) <= names
        assert set(WALL_LINE_VARIABLES) <= names
        for name in names:
            attrs = ds[name].attrs
            assert attrs.get("units"), f"{name} has no units"
            assert attrs.get("long_name"), f"{name} has no long_name"
            units = VARIABLES[name][0] if name in VARIABLES else WALL_LINE_VARIABLES[name][1]
            assert attrs["units"] == units
        t = ds["time"].values
        assert np.all(np.diff(t) > 0) and t[0] == 0.0
        assert ds["step"].values[-1] == summary["n_steps"]
        assert collapse_time(t, ds["void_area"].values) == pytest.approx(
            summary["collapse_time"], rel=1e-12)
        # tracked every step, so at least the largest recorded sample
        assert summary["peak_wall_pressure"] >= np.nanmax(ds["wall_probe_pressure"].values) * (
            1 - 1e-12)
        assert 0 < summary["peak_wall_pressure_time"] <= summary["final_time"]
        assert read_config_from_attrs(ds) == json.loads(json.dumps(cfg.to_dict()))
        assert np.all(ds["liquid_mass"].values == ds["liquid_mass"].values[0])


def test_cli_validate(tmp_path: Path) -> None:
    proc = run_cli_process("validate", "--resolution", "10", "--p-inf", "5e7",
                           "--set", "scene.liquid_radius=3", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "validate"  # the default output directory of validate
    val = json.loads((out / "validation.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["scene"]["standoff"] == "none"  # validate is the symmetric case
    assert val["resolution"] == 10 and val["p_inf"] == 5e7 and val["liquid_radius"] == 3.0
    t_rp = rayleigh_collapse_time(R0, 5e7, 1000.0, 3 * R0)
    assert val["rayleigh_plesset_collapse_time"] == pytest.approx(t_rp, rel=1e-10)
    assert val["collapse_time"] == summary["collapse_time"]
    err = (val["collapse_time"] - t_rp) / t_rp
    # validate scores against the DOP853 solution, t_rp here is the RK4 time of a run:
    # they agree to ~5e-12 (test_rayleigh_plesset), so the error to ~1e-11
    assert val["collapse_time_relative_error"] == pytest.approx(err, abs=2e-11)
    assert abs(err) < TC_TOL  # measured +0.83%
    assert 0 < val["radius_rms_error"] < RMS_TOL  # measured 0.013
    assert "relative error" in proc.stderr


def test_timing_breakdown_accounts_for_the_loop(sym4: Run, wall4: Run) -> None:
    from sphmpi.run.recorder import PHASES

    for run in (sym4, wall4):
        t = run.summary["timing"]
        assert set(t) == {*PHASES, "other"}
        for v in t.values():
            assert v["min"] <= v["mean"] <= v["max"]
        # the phases and the remainder add up to the loop's wall time, on one rank exactly
        total = sum(v["mean"] for v in t.values())
        assert total == pytest.approx(run.summary["wall_seconds"], rel=1e-9)
        for phase in ("integrate", "neighbour", "rates", "probe", "diagnostics"):
            assert t[phase]["max"] > 0, phase
    assert sym4.summary["timing"]["output"]["max"] == 0.0   # no snapshots, no checkpoints
    assert wall4.summary["timing"]["output"]["max"] > 0.0   # a snapshot callback every step
