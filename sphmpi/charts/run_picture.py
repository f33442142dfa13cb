"""``sphmpi plot DIR [-o PNG]``: the picture of one run, or of every case of a campaign.

A run directory (``summary.json``, ``timeseries.nc``, snapshots if
``output.snapshot_every > 0``) gets ``run.png`` with four panels:

(a) the equivalent cavity radius R_eq(t)/R0 against the Rayleigh-Plesset
    solution (:func:`~sphmpi.diagnostics.rayleigh_plesset.solve_rayleigh_plesset`:
    paper Eq 6, or the spherical equation of the axisymmetric scene) of the same R0,
    P_inf, rho0 and r_inf (``Config.rayleigh_plesset_r_inf``: liquid_radius R0, or
    infinity beyond the unbounded outer flow), a free collapse: the equation has no
    wall, so with a wall the curve shows how much the wall delays it;
(b) the probe pressure p(t) [MPa]: the wall probe, or without a wall the
    centre probe (:mod:`sphmpi.diagnostics.probes`);
(c) the jet speed [m/s];
(d) a strip of particle frames from the snapshots, spread over the run:
    liquid particles as dots coloured by pressure, boundary particles grey,
    in units of R0; a half- or quarter-domain snapshot written without its
    mirror images (``output.snapshot_mirror = false``) is mirrored for the
    picture. Without snapshots the panel says how to get them.

Times are in microseconds. The title names the scene and method, the sphmpi
commit that ran it (the stamp in the corner names the one that drew the picture) and
the run's status; an unstable run is drawn up to where it stopped, with the
instability time marked on (a)-(c).

A campaign directory (``cases/<name>-<id>/``, see :mod:`sphmpi.campaign`)
gets one ``run.png`` in every case directory that has a ``summary.json``.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sphmpi.config import OPTIONS, SECTIONS, Config, ConfigError, build_config
from sphmpi.scene.particles import LIQUID

from ._cube import load_netcdf, pyplot, save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["FRAMES", "PICTURE", "draw_run", "pick_frames", "plot_directory", "run_figure"]

#: the picture's file name in a run directory
PICTURE = "run.png"
#: the most particle frames drawn in panel (d)
FRAMES = 6
#: half-width of a particle frame [R0]
FRAME_HALF_WIDTH = 1.5
#: the margin [R0] kept below the wall surface in a frame, to show the wall
WALL_MARGIN = 0.3
#: the longest title line [characters]: a long status message wraps
TITLE_WIDTH = 150


def run_config(summary: dict[str, Any]) -> Config:
    """The run's Config, from the resolved configuration in its summary.json."""
    layers = {section: {k: v for k, v in keys.items() if k in OPTIONS[section]}
              for section, keys in summary["config"].items() if section in SECTIONS}
    return build_config(layers)


def _finite(value: Any) -> float:
    """A summary number as float; None (NaN in JSON) as NaN."""
    return math.nan if value is None else float(value)


def pick_frames(times: list[float], count: int = FRAMES,
                focus: float = math.nan) -> list[int]:
    """Indices of at most ``count`` snapshots spread evenly in time over the run, with
    the one nearest ``focus`` among them.

    Parameters
    ----------
    times : list of float
        Snapshot times [s], ascending.
    count : int
        The most frames to pick.
    focus : float, optional
        A time [s] to show (the collapse time): the snapshot nearest it takes the
        place of the inner frame nearest it; NaN (default) keeps the even spread.

    Returns
    -------
    list of int
        Ascending, distinct indices into ``times``: for each of ``count`` times
        evenly spaced from the first snapshot to the last, the nearest one, with
        the first and the last kept when ``focus`` takes a place.
    """
    if not times:
        return []
    at = np.asarray(times)
    picked = sorted({int(np.argmin(np.abs(at - t)))
                     for t in np.linspace(times[0], times[-1], count)})
    if not math.isnan(focus):
        shown = int(np.argmin(np.abs(at - focus)))
        if shown not in picked:
            inner = picked[1:-1] or picked
            replaced = min(inner, key=lambda i: abs(at[i] - focus))
            picked = sorted((set(picked) - {replaced}) | {shown})
    return picked


def read_frame(path: Path, cfg: Config) -> dict[str, Any]:
    """One HDF5 snapshot as the whole scene: time [s], x, y [m], pressure [Pa], kind.

    A frame without the ``mirrored`` field of a half- or quarter-domain run
    holds the simulated particles only; it is mirrored here."""
    import h5py

    from sphmpi.io import mirror_fields

    with h5py.File(path, "r") as h:
        pos = np.asarray(h["Position"][...], dtype=float)
        fields = {"x": pos[:, 0], "y": pos[:, 1],
                  "pressure": np.asarray(h["pressure"][...], dtype=float),
                  "kind": np.asarray(h["kind"][...])}
        time = float(h.attrs["time"])
        whole_scene = "mirrored" in h
    if not whole_scene:
        fields = mirror_fields(fields, cfg.mirror_planes)
    return {"time": time, **fields}


def _mark_events(ax: "Axes", summary: dict[str, Any]) -> None:
    """The collapse time (and the instability time of an unstable run) as vertical lines."""
    tc = _finite(summary.get("collapse_time"))
    if math.isfinite(tc):
        ax.axvline(tc * 1e6, color="k", lw=0.8, ls=":", label=f"t_c = {tc * 1e6:.3f} us")
    inst = summary.get("instability")
    if inst and inst.get("time") is not None:
        ax.axvline(inst["time"] * 1e6, color="red", lw=1.2, ls="--",
                   label=f"unstable ({inst['reason']}) at {inst['time'] * 1e6:.3f} us")


def _title(cfg: Config, summary: dict[str, Any]) -> str:
    s, sph = cfg.scene, cfg.sph
    wall = (f"wall at gamma = d/R0 = {s.standoff:g}, sph.wall = {sph.wall}" if cfg.has_wall
            else "no wall (free collapse)")
    scene = (f"{wall}; P_inf = {s.p_inf / 1e6:g} MPa, R0 = {s.cavity_radius * 1e6:g} um, "
             f"R0/dL = {s.resolution}, {cfg.symmetry} domain")
    method = (f"{sph.kernel}, h = {sph.h_over_dl:g} dL, alpha = {sph.alpha:g}, "
              f"{cfg.time.integrator}, boundary {s.boundary}; "
              f"run by sphmpi commit {str(summary.get('git_commit', '?'))[:10]}")
    status = summary["status"]
    tc = _finite(summary.get("collapse_time"))
    t_rp = _finite(summary.get("rayleigh_plesset_collapse_time"))
    if math.isfinite(tc):
        result = (f"{status}: t_c = {tc * 1e6:.3f} us (Rayleigh-Plesset {t_rp * 1e6:.3f} us, "
                  f"t_c/t_RP = {tc / t_rp:.3f})")
    else:
        result = f"{status}: no collapse detected"
    if summary.get("instability"):
        result += f"; {summary['instability']['message']}"
    return "\n".join((scene, method, textwrap.fill(result, TITLE_WIDTH)))


def _frame_strip(fig: "Figure", spec: Any, frames: list[tuple[float, Path]], cfg: Config,
                 summary: dict[str, Any]) -> list["Axes"]:
    """Panel (d): the particle ``frames`` ((time [s], file) of the run's snapshots)
    side by side and their pressure colour bar, or a one-line note without them."""
    if not frames:
        ax = fig.add_subplot(spec)
        ax.set_axis_off()
        ax.text(0.5, 0.5, "(d) no snapshots in this run: set output.snapshot_every "
                "(steps between frames, e.g. --set output.snapshot_every=200) to draw "
                "particle frames here", ha="center", va="center", fontsize=10,
                transform=ax.transAxes, wrap=True)
        return [ax]
    from matplotlib.colors import SymLogNorm

    picked = [read_frame(frames[i][1], cfg)
              for i in pick_frames([t for t, _ in frames],
                                   focus=_finite(summary.get("collapse_time")))]
    s = cfg.scene
    r0 = s.cavity_radius
    half = FRAME_HALF_WIDTH
    y_low = -half if not cfg.has_wall else -max(half, float(s.standoff) + WALL_MARGIN)
    liquid_p = np.concatenate([f["pressure"][(f["kind"] == LIQUID) & _inside(f, r0, half, y_low)]
                               for f in picked])
    liquid_p = liquid_p[np.isfinite(liquid_p)]  # an unstable run's last frame may hold NaN
    # linear up to P_inf, logarithmic beyond: the driving field before the collapse and
    # the collapse's pressure pulse, which is 10-100 times larger, both show
    p_inf = s.p_inf / 1e6
    vmin = min(-p_inf, float(np.percentile(liquid_p, 1)) / 1e6) if liquid_p.size else -p_inf
    vmax = max(2.0 * p_inf, float(np.percentile(liquid_p, 99.5)) / 1e6) if liquid_p.size \
        else 2.0 * p_inf
    norm = SymLogNorm(linthresh=p_inf, vmin=vmin, vmax=vmax, base=10)
    # FRAMES slots whatever the number of snapshots: frames of one size, dots to match
    sub = spec.subgridspec(1, FRAMES, wspace=0.08)
    # a dot about as wide as the particle spacing, at the frame's drawn width
    width_pt = 72.0 * 0.9 * fig.get_figwidth() / FRAMES
    dot = (0.9 * width_pt / (2 * half * s.resolution)) ** 2
    tc = _finite(summary.get("collapse_time"))
    axes = []
    for k, f in enumerate(picked):
        ax = fig.add_subplot(sub[0, k])
        keep = _inside(f, r0, half, y_low)
        liquid = keep & (f["kind"] == LIQUID)
        solid = keep & (f["kind"] != LIQUID)
        ax.scatter(f["x"][solid] / r0, f["y"][solid] / r0, s=dot, c="0.6", lw=0,
                   rasterized=True)
        points = ax.scatter(f["x"][liquid] / r0, f["y"][liquid] / r0, s=dot,
                            c=f["pressure"][liquid] / 1e6, cmap="viridis", norm=norm,
                            lw=0, rasterized=True)
        ax.set_xlim(-half, half)
        ax.set_ylim(y_low, half)
        ax.set_aspect("equal")
        when = f"t = {f['time'] * 1e6:.3f} us"
        if math.isfinite(tc):
            when += f"\nt/t_c = {f['time'] / tc:.2f}"
        ax.set_title(("(d) " if k == 0 else "") + when, fontsize=9)
        ax.set_xlabel("x/R0")
        if k == 0:
            ax.set_ylabel("y/R0")
        else:
            ax.tick_params(labelleft=False)
        axes.append(ax)
    ticks = [k * p_inf for k in (-100, -10, -1, 0, 1, 10, 100, 1000) if vmin <= k * p_inf <= vmax]
    bar = fig.colorbar(points, cax=axes[-1].inset_axes([1.06, 0.0, 0.06, 1.0]), ticks=ticks,
                       label="liquid p [MPa] (log beyond +-P_inf)")
    bar.ax.set_yticklabels([f"{t:g}" for t in ticks])
    return axes


def _inside(frame: dict[str, Any], r0: float, half: float, y_low: float) -> np.ndarray:
    """Particles inside the frame's window [R0]."""
    x, y = frame["x"] / r0, frame["y"] / r0
    return (np.abs(x) <= half) & (y >= y_low) & (y <= half)


def run_figure(run_dir: str | Path) -> tuple["Figure", dict[str, Any]]:
    """Build the picture of one run.

    Parameters
    ----------
    run_dir : str or pathlib.Path
        A run directory with summary.json and timeseries.nc.

    Returns
    -------
    (figure, panels)
        ``panels`` holds the axes: ``radius`` (a), ``pressure`` (b), ``jet``
        (c) and ``frames`` (d, a list: one per particle frame, or the one
        axes of the note when there are no snapshots).

    Raises
    ------
    ConfigError
        The directory has no summary.json or timeseries.nc.
    """
    from sphmpi.diagnostics.rayleigh_plesset import solve_rayleigh_plesset
    from sphmpi.io import read_summary

    from .outlines import snapshot_frames

    run_dir = Path(run_dir)
    if not (run_dir / "summary.json").is_file():
        raise ConfigError(f"'{run_dir}' has no summary.json: not a finished sphmpi run")
    summary = read_summary(run_dir / "summary.json")
    cfg = run_config(summary)
    series = load_netcdf(run_dir / "timeseries.nc", f"'{run_dir / 'timeseries.nc'}'",
                         "sphmpi run writes it with summary.json")
    s = cfg.scene
    t_us = series["time"].values * 1e6
    plt = pyplot()
    frames = snapshot_frames(run_dir)
    # without frames panel (d) is a one-line note: a short strip, not an empty row
    fig = plt.figure(figsize=(15, 8.5) if frames else (15, 5.6))
    rows = fig.add_gridspec(2, 1, height_ratios=[1.0, 0.8] if frames else [1.0, 0.12],
                            hspace=0.25)
    top = rows[0].subgridspec(1, 3, wspace=0.28)
    ax_r, ax_p, ax_j = (fig.add_subplot(top[0, k]) for k in range(3))

    ax_r.plot(t_us, series["equivalent_radius"].values / s.cavity_radius, color="C0",
              label="SPH R_eq/R0", gid="sph_radius")
    r_inf = cfg.rayleigh_plesset_r_inf
    rp = solve_rayleigh_plesset(s.cavity_radius, s.p_inf, cfg.sph.rho0, r_inf,
                                geometry="spherical" if cfg.axisymmetric else "planar")
    equation = "spherical Rayleigh-Plesset" if cfg.axisymmetric else "2D Rayleigh-Plesset (Eq 6"
    r_inf_text = "inf" if math.isinf(r_inf) else f"{s.liquid_radius:g} R0"
    ax_r.plot(rp.time * 1e6, rp.radius / s.cavity_radius, color="0.3", ls="--",
              label=f"{equation}{' (' if cfg.axisymmetric else ', '}r_inf = {r_inf_text}"
                    f"{', no wall' if cfg.has_wall else ''})", gid="rayleigh_plesset")
    ax_r.set_ylim(0.0, 1.1)
    ax_r.set_ylabel("equivalent radius R_eq/R0 [-]")
    ax_r.set_title("(a) cavity radius")

    probe = "wall probe (0.01 mm disc under the cavity)" if cfg.has_wall else \
        "centre probe (no wall: the disc at the cavity centre)"
    ax_p.plot(t_us, series["wall_probe_pressure"].values / 1e6, color="C1", label=probe,
              gid="probe_pressure")
    ax_p.axhline(s.p_inf / 1e6, color="0.5", lw=0.8, ls="-.", label="P_inf")
    peak = _finite(summary.get("peak_wall_pressure"))
    if math.isfinite(peak):
        ax_p.plot(_finite(summary.get("peak_wall_pressure_time")) * 1e6, peak / 1e6, "v",
                  color="C3", label=f"peak {peak / 1e6:.1f} MPa (every step)")
    ax_p.set_ylabel("probe pressure p [MPa]")
    ax_p.set_title("(b) " + ("wall" if cfg.has_wall else "centre") + " probe pressure")

    ax_j.plot(t_us, series["jet_speed"].values, color="C2",
              label="largest interpolated downward liquid speed on the axis", gid="jet_speed")
    jet = _finite(summary.get("max_jet_speed"))
    if math.isfinite(jet):
        ax_j.axhline(jet, color="C2", lw=0.8, ls=":", label=f"max before t_c {jet:.1f} m/s")
    ax_j.set_ylabel("jet speed [m/s]")
    ax_j.set_title("(c) jet speed")

    # legends where the curves are not: R falls from the top left, p and the jet rise late
    for ax, where in ((ax_r, "lower left"), (ax_p, "upper left"), (ax_j, "upper left")):
        _mark_events(ax, summary)
        ax.set_xlabel("t [us]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc=where)
    frame_axes = _frame_strip(fig, rows[1], frames, cfg, summary)
    # anchored at its bottom, above the panel titles: a wrapped status line grows upwards
    fig.suptitle(_title(cfg, summary), fontsize=10, y=0.925, va="bottom")
    return fig, {"radius": ax_r, "pressure": ax_p, "jet": ax_j, "frames": frame_axes}


def draw_run(run_dir: str | Path, png: str | Path | None = None) -> Path:
    """Write the picture of one run to ``png`` (default RUN_DIR/run.png); its path."""
    fig, _ = run_figure(run_dir)
    return save_figure(fig, Path(run_dir) / PICTURE if png is None else png)


def plot_directory(directory: str | Path, png: str | Path | None = None) -> list[Path]:
    """Draw the picture of a run directory, or of every finished case of a campaign.

    Raises
    ------
    ConfigError
        ``directory`` is neither a run (summary.json) nor a campaign (cases/
        with at least one finished case), or ``png`` is given for a campaign.
    """
    d = Path(directory)
    if (d / "summary.json").is_file():
        return [draw_run(d, png)]
    cases = sorted(p.parent for p in d.glob("cases/*/summary.json"))
    if not cases:
        raise ConfigError(f"'{d}' is neither a run directory (summary.json) nor a campaign "
                          "directory with a finished case (cases/*/summary.json)")
    if png is not None:
        raise ConfigError(f"-o {png}: a campaign gets one {PICTURE} per case directory; "
                          "give -o with one run directory only")
    return [draw_run(c) for c in cases]
