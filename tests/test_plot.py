"""``sphmpi plot``: the picture of a run (sphmpi.charts.run_picture) drawn from real small runs.

The figure's axes are checked against the run's own files: the R_eq(t) line holds the
time series, the Rayleigh-Plesset curve ends at the summary's t_RP, the frames show the
whole (mirrored) cavity, and an unstable run has its instability time marked.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from conftest import run_cli_process
from sphmpi.charts.run_picture import PICTURE, pick_frames, run_figure

SMALL = ["scene.resolution=10", "scene.liquid_radius=3"]
WALL_RUN = [*SMALL, "scene.standoff=1.2", "output.snapshot_every=50"]
FREE_RUN = [*SMALL, "scene.standoff=none", "scene.p_inf=5e7"]
UNSTABLE_RUN = [*SMALL, "time.integrator=predictor", "time.cfl=2.0"]


def _run(out: Path, settings: list[str], expected_exit: int = 0) -> dict:
    args = ["run", "--out", str(out)]
    for s in settings:
        args += ["--set", s]
    proc = run_cli_process(*args)
    assert proc.returncode == expected_exit, proc.stderr
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Three real runs at R0/dL 10: a wall run with snapshots, a free collapse without,
    and one that goes unstable (predictor integrator at CFL 2)."""
    base = tmp_path_factory.mktemp("runs")
    _run(base / "wall", WALL_RUN)
    _run(base / "free", FREE_RUN)
    _run(base / "unstable", UNSTABLE_RUN, expected_exit=3)
    return {name: base / name for name in ("wall", "free", "unstable")}


def _line(ax, gid: str):
    [line] = [ln for ln in ax.get_lines() if ln.get_gid() == gid]
    return line


def test_radius_panel_holds_the_series_and_the_rayleigh_plesset_curve(runs) -> None:
    run_dir = runs["wall"]
    summary = json.loads((run_dir / "summary.json").read_text())
    r0 = summary["config"]["scene"]["cavity_radius"]
    fig, panels = run_figure(run_dir)
    with xr.open_dataset(run_dir / "timeseries.nc") as ds:
        t_us = ds["time"].values * 1e6
        radius = ds["equivalent_radius"].values / r0
        probe = ds["wall_probe_pressure"].values / 1e6
        jet = ds["jet_speed"].values
    sph = _line(panels["radius"], "sph_radius")
    np.testing.assert_array_equal(sph.get_xdata(), t_us)
    np.testing.assert_array_equal(sph.get_ydata(), radius)
    rp = _line(panels["radius"], "rayleigh_plesset")
    assert rp.get_ydata()[0] == 1.0 and rp.get_ydata()[-1] == pytest.approx(0.1)
    assert np.all(np.diff(rp.get_ydata()) <= 0)  # the free collapse only shrinks
    # the curve ends at the t_RP the run computed (another integrator of the same Eq 6)
    assert rp.get_xdata()[-1] == pytest.approx(summary["rayleigh_plesset_collapse_time"] * 1e6,
                                               rel=1e-9)
    # the wall delays the collapse beyond Rayleigh-Plesset's
    assert summary["collapse_time"] > summary["rayleigh_plesset_collapse_time"]
    np.testing.assert_array_equal(_line(panels["pressure"], "probe_pressure").get_ydata(), probe)
    assert "wall probe" in _line(panels["pressure"], "probe_pressure").get_label()
    np.testing.assert_array_equal(_line(panels["jet"], "jet_speed").get_ydata(), jet)
    assert "R0/dL = 10" in fig.texts[0].get_text() and "done: t_c" in fig.texts[0].get_text()


def test_frames_show_the_whole_cavity_spread_over_the_run(runs) -> None:
    run_dir = runs["wall"]
    n_snapshots = len(list((run_dir / "snapshots").glob("snap_*.h5")))
    _, panels = run_figure(run_dir)
    frames = panels["frames"]
    assert 2 <= len(frames) == min(6, n_snapshots)
    times = [float(ax.get_title().split("t = ")[1].split(" us")[0]) for ax in frames]
    assert times[0] == 0.0 and np.all(np.diff(times) > 0)
    for ax in frames:
        liquid = ax.collections[1].get_offsets()  # [0]: the boundary particles, grey
        x = np.sort(np.asarray(liquid)[:, 0])
        assert x[0] < -0.5 and x[-1] > 0.5
        np.testing.assert_allclose(x, -x[::-1], atol=1e-12)  # mirrored: symmetric in x
        assert np.max(np.abs(liquid)) <= 1.5 + 1e-12  # inside the frame, in R0


def test_the_collapse_has_a_snapshot_and_a_frame(runs) -> None:
    """The output step that first finds the collapse writes a snapshot whatever
    output.snapshot_every, and the picture shows the snapshot nearest t_c."""
    from sphmpi.charts.outlines import snapshot_frames

    run_dir = runs["wall"]
    summary = json.loads((run_dir / "summary.json").read_text())
    tc, every = summary["collapse_time"], summary["config"]["output"]["snapshot_every"]
    with xr.open_dataset(run_dir / "timeseries.nc") as ds:
        t_rec = ds["time"].values
    after = t_rec[t_rec >= tc][0]  # the first record at or after t_c
    frames = snapshot_frames(run_dir)
    steps = [int(path.stem.split("_")[1]) for _, path in frames]
    at_collapse = [k for k, (t, _) in enumerate(frames) if t == after]
    assert len(at_collapse) == 1
    assert steps[at_collapse[0]] % every != 0  # not one of the regular snapshots
    nearest = min((t for t, _ in frames), key=lambda t: abs(t - tc))
    assert abs(nearest - tc) <= after - tc  # the collapse's snapshot, or a nearer one
    _, panels = run_figure(run_dir)
    titles = [ax.get_title() for ax in panels["frames"]]
    assert any(f"t = {nearest * 1e6:.3f} us" in title for title in titles)


def test_pick_frames_spreads_distinct_frames() -> None:
    assert pick_frames([]) == []
    assert pick_frames([0.0, 1.0, 2.0]) == [0, 1, 2]
    assert pick_frames([float(t) for t in range(11)], 6) == [0, 2, 4, 6, 8, 10]


def test_pick_frames_shows_the_collapse_in_place_of_the_nearest_inner_frame() -> None:
    times = [float(t) for t in range(21)]
    assert pick_frames(times, 6) == [0, 4, 8, 12, 16, 20]
    assert pick_frames(times, 6, focus=13.6) == [0, 4, 8, 14, 16, 20]
    assert pick_frames(times, 6, focus=12.2) == [0, 4, 8, 12, 16, 20]  # already shown
    assert pick_frames(times, 6, focus=0.4) == [0, 4, 8, 12, 16, 20]
    assert pick_frames(times, 6, focus=19.4) == [0, 4, 8, 12, 19, 20]  # the last stays


def test_free_collapse_without_snapshots(runs) -> None:
    fig, panels = run_figure(runs["free"])
    assert "centre probe" in _line(panels["pressure"], "probe_pressure").get_label()
    [note] = panels["frames"]
    assert "output.snapshot_every" in note.texts[0].get_text()
    # the note is a strip under the panels, not a row of the frames' height
    note_height = note.get_position().height
    assert note_height < 0.2 * panels["radius"].get_position().height
    with_frames, _ = run_figure(runs["wall"])
    assert fig.get_figheight() < with_frames.get_figheight()


def test_title_names_the_commit_that_ran_the_run(runs) -> None:
    summary = json.loads((runs["free"] / "summary.json").read_text())
    fig, _ = run_figure(runs["free"])
    assert f"run by sphmpi commit {summary['git_commit'][:10]}" in fig.texts[0].get_text()


def test_unstable_run_is_drawn_with_its_instability_time(runs) -> None:
    summary = json.loads((runs["unstable"] / "summary.json").read_text())
    t_unstable = summary["instability"]["time"] * 1e6
    fig, panels = run_figure(runs["unstable"])
    for key in ("radius", "pressure", "jet"):
        marks = [ln for ln in panels[key].get_lines() if ln.get_label().startswith("unstable")]
        assert len(marks) == 1 and marks[0].get_xdata()[0] == pytest.approx(t_unstable)
    assert "unstable" in fig.texts[0].get_text()


def test_cli_plot_run_directory_and_output_option(runs, tmp_path: Path) -> None:
    proc = run_cli_process("plot", runs["wall"])
    assert proc.returncode == 0, proc.stderr
    png = runs["wall"] / PICTURE
    assert proc.stdout.split() == [str(png)]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    other = tmp_path / "pictures" / "wall.png"
    proc = run_cli_process("plot", runs["wall"], "-o", other)
    assert proc.returncode == 0 and other.is_file() and proc.stdout.split() == [str(other)]


def test_cli_plot_campaign_draws_every_finished_case(runs, tmp_path: Path) -> None:
    camp = tmp_path / "campaign"
    for name in ("wall", "free"):
        shutil.copytree(runs[name], camp / "cases" / f"{name}-0123456789",
                        ignore=shutil.ignore_patterns(PICTURE))
    (camp / "cases" / "running-9876543210").mkdir()  # no summary.json yet: skipped
    proc = run_cli_process("plot", camp)
    assert proc.returncode == 0, proc.stderr
    expected = [camp / "cases" / f"{n}-0123456789" / PICTURE for n in ("free", "wall")]
    assert proc.stdout.split() == [str(p) for p in expected]
    assert all(p.is_file() for p in expected)
    assert not (camp / "cases" / "running-9876543210" / PICTURE).exists()
    # -o names one picture: not for a campaign
    proc = run_cli_process("plot", camp, "-o", tmp_path / "x.png")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1


def test_cli_plot_rejects_a_directory_that_is_neither(tmp_path: Path) -> None:
    proc = run_cli_process("plot", tmp_path)
    assert proc.returncode == 2 and proc.stdout == ""
    [line] = proc.stderr.strip().splitlines()
    assert line.startswith("sphmpi: error:") and str(tmp_path) in line
