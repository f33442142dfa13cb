"""The wall load: the mirror wall, the symmetry identity, the wall-load measures.

- At gamma = 0 the half cavity on a flat free-slip wall is the free cavity cut in
  half, so the wall probe, the wall line and every wall-load measure must read what
  the free collapse's centre probe and its plane y = 0 read.
- The wall-load measures (diagnostics.wall_load) are checked against a pulse with a
  known integral, and the written force series against the written profile.
- The mirror wall (sph.wall = "mirror") reflects the liquid: no liquid crosses it,
  whatever its speed, and liquid driven onto it is stopped by the water-hammer
  pressure rho0 c0 v.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from mpi4py import MPI

from conftest import make_particles, run_cli_process
from sphmpi.config import load_config
from sphmpi.diagnostics.wall_load import WallLoad
from sphmpi.log import ensure_mpi
from sphmpi.parallel.slabs import SlabDomain
from sphmpi.scene.particles import LIQUID, WALL
from sphmpi.solver import Simulation

P_INF = 50e6  # Pa: driven hard, so that a small scene collapses in about a second
SMALL = ["scene.resolution=10", "scene.liquid_radius=3", f"scene.p_inf={P_INF}"]


def _run(*overrides: str) -> Simulation:
    sim = Simulation(load_config(overrides=[*SMALL, *overrides]))
    sim.summary_ = sim.run()
    return sim


# ============================================================================ measures


def test_wall_load_integrates_a_known_pulse() -> None:
    """A triangular probe pulse of height 2 MPa over 4 samples dt apart: impulse
    4 MPa dt (trapezoids), peak at its apex; a line at a uniform excess q over 10
    points of spacing s on a half domain: force 2 x 10 s q. The samples come in two
    batches, as two output steps flush them: the trapezoid across them counts too."""
    p_inf, dt, s, q = 5e6, 1e-9, 1e-6, 3e5
    load = WallLoad(p_inf, 0.1, s, True, 10)
    excesses = [0.0, 1e6, 2e6, 1e6, 0.0, -4e6]
    lines = np.array([np.full(10, p_inf + (q if k == 2 else -q)) for k in range(6)])
    load.add([k * dt for k in range(3)], [p_inf + e for e in excesses[:3]], lines[:3])
    load.add([k * dt for k in range(3, 6)], [p_inf + e for e in excesses[3:]], lines[3:])
    out = load.summary()
    assert out["wall_impulse"] == pytest.approx(4e6 * dt, rel=1e-12)  # suction adds nothing
    assert out["peak_wall_pressure"] == p_inf + 2e6 and out["peak_wall_pressure_time"] == 2 * dt
    assert out["peak_wall_force"] == pytest.approx(2 * 10 * s * q, rel=1e-12)
    assert out["peak_wall_force_time"] == 2 * dt
    assert out["last_loud_time"] == 3 * dt  # excess >= 0.1 of the peak's
    prof = load.profiles()
    np.testing.assert_allclose(prof["wall_impulse_profile"], q * dt, rtol=1e-12)
    np.testing.assert_array_equal(prof["peak_wall_pressure_profile"], p_inf + q)
    again = WallLoad(p_inf, 0.1, s, True, 10)
    again.restore(json.loads(json.dumps(load.state())), load.arrays())
    assert again.summary() == out


# ============================================================================ mirror plane


def test_mirror_plane_off_the_origin_reflects_about_its_position() -> None:
    """The mirror wall's images: y -> 2 y_w - y, v_y -> -v_y, for the particles within
    the halo width above the plane, and only those."""
    ensure_mpi()
    y_w, dl = -1.2e-4, 1e-5
    x = np.repeat(np.arange(4) * dl, 6)
    y = y_w + (np.tile(np.arange(6), 4) + 0.5) * dl
    ps = make_particles(x, y, vy=np.full(24, -3.0), dl=dl)
    ps.vye[:] = ps.vy
    dom = SlabDomain(MPI.COMM_SELF, "x", 2.5 * dl, 0.1, mirrors=(("y", y_w),))
    dom.build_halo(ps)
    n = ps.n_local
    img = slice(n, ps.n_total)
    src = np.nonzero(y - y_w < 2.5 * dl)[0]
    assert ps.n_total - n == len(src) == 12
    np.testing.assert_allclose(ps.y[img], 2 * y_w - y[src], rtol=0, atol=1e-18)
    np.testing.assert_array_equal(ps.x[img], x[src])
    np.testing.assert_array_equal(ps.vye[img], 3.0)
    assert np.all(ps.y[img] < y_w)


# ============================================================================ symmetry


@pytest.mark.slow
def test_gamma_zero_on_the_default_wall_is_the_free_collapse_cut_in_half() -> None:
    """Symmetry identity: the default (mirror) wall at gamma = 0 against the free
    collapse: collapse time, peak probe pressure, wall impulse, peak force and the
    whole wall-line profile agree (to rounding: the far-field sink of the wall scene
    carries its image, which doubles the fitted strength's geometry factor)."""
    free = _run("scene.standoff=none")
    wall = _run("scene.standoff=0")
    assert wall.cfg.sph.wall == "mirror" and wall.cfg.symmetry == "half"
    assert free.cfg.symmetry == "quarter"
    a, b = wall.summary_, free.summary_
    assert a["status"] == b["status"] == "done"
    for key in ("collapse_time", "peak_wall_pressure", "wall_impulse", "peak_wall_force"):
        assert a[key] == pytest.approx(b[key], rel=1e-9), key
    assert a["peak_wall_pressure"] > 10 * P_INF and a["wall_impulse"] > 0
    pa, pb = wall.wall_line_arrays(), free.wall_line_arrays()
    np.testing.assert_allclose(pa["peak_wall_pressure_profile"],
                               pb["peak_wall_pressure_profile"], rtol=1e-9)
    # the line runs over the whole wall, symmetric about the axis
    x = pa["x"]
    assert x.min() < -2 * 100e-6 and x.max() > 2 * 100e-6
    np.testing.assert_array_equal(x, -x[::-1])


@pytest.mark.slow
def test_written_force_is_the_integral_of_the_written_profile(tmp_path: Path) -> None:
    """timeseries.nc: wall_force(t) = sum over x of (p(t, x) - P_inf) dx, and the
    summary's impulse and force peaks bound the recorded samples."""
    out = tmp_path / "run"
    args = ["run", "--out", str(out), "--set", "scene.standoff=0.6"]
    for o in SMALL:
        args += ["--set", o]
    proc = run_cli_process(*args)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    with xr.open_dataset(out / "timeseries.nc") as ds:
        dx = float(ds.x[1] - ds.x[0])
        assert ds.x.attrs["units"] == "m" and ds.wall_force.attrs["units"] == "N m-1"
        force = ((ds.wall_pressure_profile - P_INF) * dx).sum("x").values
        np.testing.assert_allclose(ds.wall_force.values, force, rtol=1e-9, atol=1e-9)
        assert summary["peak_wall_force"] >= float(ds.wall_force.max()) * (1 - 1e-12)
        peak_prof = ds.peak_wall_pressure_profile.values
        assert np.all(peak_prof >= ds.wall_pressure_profile.max("time").values * (1 - 1e-12))
        i0 = int(np.argmin(np.abs(ds.x.values)))
        assert float(ds.wall_impulse_profile[i0]) > 0
    assert summary["wall_impulse"] > 0 and math.isfinite(summary["peak_wall_force"])


# ============================================================================ the wall holds


@pytest.mark.slow
@pytest.mark.parametrize("wall", ["mirror", "dynamic", "fixed_density", "adami"])
def test_a_300_m_s_liquid_jet_does_not_get_through_the_wall(wall: str) -> None:
    """A column of liquid 1 R0 wide between the cavity and the wall (gamma = 2) thrown
    at the wall at 300 m/s, a jet speed the collapses reach: over 100 ns (unstopped,
    it would travel 3 dL into the wall) no liquid gets below the wall surface by half
    a spacing, and the liquid on the wall under it reaches at least the order of the
    water hammer rho0 c0 v (445 MPa)."""
    r0 = 100e-6
    cfg = load_config(overrides=["scene.resolution=10", "scene.liquid_radius=4",
                                 "scene.p_inf=5e6", "scene.standoff=2", f"sph.wall={wall}",
                                 "time.dt=1e-9", "scene.fine_radius=none"])
    sim = Simulation(cfg)
    ps, geo = sim.ps, sim.geo
    nl = ps.n_local
    jet = (ps.kind[:nl] == LIQUID) & (ps.y[:nl] < -r0) & (np.abs(ps.x[:nl]) < 0.5 * r0)
    ps.vy[:nl][jet] = -300.0
    ps.vye[:nl][jet] = -300.0
    y_lowest, p_wall = math.inf, -math.inf
    for _ in range(100):
        sim.advance()
        n = ps.n_local
        liquid = ps.kind[:n] == LIQUID
        y_lowest = min(y_lowest, float(ps.y[:n][liquid].min()))
        under = liquid & (ps.y[:n] < geo.wall_y + 2 * geo.dl) & (np.abs(ps.x[:n]) < 0.25 * r0)
        p_wall = max(p_wall, float(ps.p[:n][under].max()))
    assert y_lowest > geo.wall_y - 0.5 * geo.dl, (
        f"liquid {(geo.wall_y - y_lowest) / geo.dl:.2f} dL into the {wall} wall")
    hammer = cfg.sph.rho0 * cfg.sph.c0 * 300.0
    assert p_wall > 0.5 * hammer, f"{p_wall / 1e6:.0f} MPa on the {wall} wall"
    if wall == "mirror":
        assert not np.any(ps.kind[:ps.n_local] == WALL)
