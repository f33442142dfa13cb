"""``sphmpi chart outlines CUBE.nc -o FILE.png``: cavity outlines over time (paper Fig 5).

Source of the outlines
----------------------
The cube holds scalars and probe histories, not shapes, so the outlines
come from the particle snapshots of the campaign's cases
(``output.snapshot_every > 0`` in the campaign file, e.g.
``campaigns/paper_fig5_outlines.toml``), found next to the cube in
``cases/<case_name>-<case_id>/snapshots/snap_*.h5`` (see
:mod:`sphmpi.io.snapshots`: ``Position`` [m] and the snapshot ``time`` [s]
attribute). This needs no new diagnostic in the solver and reads only files a
run writes anyway; the cost is disk space (~7.5 MB per frame at 40 k
particles) and the outlines are at the snapshot times, so each requested
time is drawn from the nearest snapshot (its actual t/t_gamma is in the CSV).

Outline = the 0.5 contour of a particle number density ("filled fraction"):
every particle (liquid, wall and far-field ring alike, so that the wall is
not mistaken for void) is binned on a grid of spacing dL/2, the counts are
smoothed with a Gaussian of standard deviation dL and divided by the lattice
density 1/dL^2, which gives ~1 in the liquid and in the wall, 0 in the cavity
and 0.5 on its surface. Half-domain snapshots (symmetry ``half``, x >= 0) are
mirrored at x = 0 first.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from sphmpi.config import ConfigError

from ._cube import (add_cube_arguments, case_directory, csv_path, fmt_pressure, open_cube,
                    pick_p_inf, pick_resolution, provenance, pyplot, save_figure, variants,
                    write_csv)

NAME = "outlines"
HELP = "cavity outlines at several times for several gammas, from the cases' snapshots (Fig 5)"

#: default times of the outlines, fractions of the case's collapse time t_gamma
FRACTIONS = (0.0, 0.4, 0.6, 0.8, 0.9, 0.95, 0.98)
#: half-width of the drawn window [R0]
WINDOW = 1.25

CSV_HEADER = ("variant", "p_inf_Pa", "resolution", "standoff", "target_t_over_t_gamma",
              "snapshot_time_s", "t_over_t_gamma", "segment", "x_over_R0", "y_over_R0")


def filled_fraction(x: np.ndarray, y: np.ndarray, dl: float, x_range: tuple[float, float],
                    y_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed particle number density over the lattice density, on a grid.

    Parameters
    ----------
    x, y : numpy.ndarray, shape (n,)
        Particle positions [m] (all kinds).
    dl : float
        Initial particle spacing dL [m].
    x_range, y_range : (float, float)
        Grid extent [m].

    Returns
    -------
    (xc, yc, phi)
        Cell centres [m], shapes (nx,), (ny,), and phi, shape (ny, nx):
        ~1 where particles fill the plane at the lattice density, 0 in void.
    """
    from scipy.ndimage import gaussian_filter

    cell = 0.5 * dl
    nx = max(4, int(math.ceil((x_range[1] - x_range[0]) / cell)))
    ny = max(4, int(math.ceil((y_range[1] - y_range[0]) / cell)))
    counts, ye, xe = np.histogram2d(y, x, bins=(ny, nx), range=(y_range, x_range))
    phi = gaussian_filter(counts, sigma=dl / cell, mode="nearest") * (dl * dl) / (cell * cell)
    return 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1]), phi


def cavity_outline(x: np.ndarray, y: np.ndarray, dl: float, radius: float,
                   wall_y: float | None) -> list[np.ndarray]:
    """The cavity outline(s) of one snapshot: the 0.5 contour of :func:`filled_fraction`.

    Parameters
    ----------
    x, y : numpy.ndarray, shape (n,)
        Particle positions [m]; a half domain (no particle at x < -dL/2) is
        mirrored at x = 0.
    dl : float
        Initial particle spacing [m].
    radius : float
        Initial cavity radius R0 [m] (the cavity centre is the origin).
    wall_y : float or None
        y of the wall surface [m] (-d), None without a wall.

    Returns
    -------
    list of numpy.ndarray
        Each an (m, 2) polyline of (x, y) [m]; empty if there is no cavity.
    """
    import contourpy

    if x.size and float(np.min(x)) > -0.5 * dl:
        x, y = np.concatenate((x, -x)), np.concatenate((y, y))
    half = WINDOW * radius
    pad = 4.0 * dl  # the grid's edge cells miss the particles beyond it: keep them outside
    # start inside the wall (filled) so that the wall's underside is not drawn
    y0 = -half - pad if wall_y is None else max(-half - pad, wall_y - 1.5 * dl)
    xc, yc, phi = filled_fraction(x, y, dl, (-half - pad, half + pad), (y0, half + pad))
    gen = contourpy.contour_generator(xc, yc, phi)
    lines = [np.asarray(seg, dtype=float) for seg in gen.lines(0.5)]
    return [seg for seg in lines if seg.shape[0] >= 4
            and float(np.max(np.abs(seg[:, 0]))) < half and float(np.max(seg[:, 1])) < half]


def snapshot_frames(case_dir: Path) -> list[tuple[float, Path]]:
    """(time [s], file) of the case's HDF5 snapshots, in time order."""
    import h5py

    frames = []
    for f in sorted((case_dir / "snapshots").glob("snap_*.h5")):
        with h5py.File(f, "r") as h:
            frames.append((float(h.attrs["time"]), f))
    return sorted(frames)


def read_positions(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """x, y [m] of every particle of one HDF5 snapshot."""
    import h5py

    with h5py.File(path, "r") as h:
        pos = np.asarray(h["Position"][...], dtype=float)
    return pos[:, 0].copy(), pos[:, 1].copy()


def outline_rows(cube_path: str, variant: str | None = None, p_inf: float | None = None,
                 resolution: int | None = None, standoffs: Sequence[float] | None = None,
                 fractions: Sequence[float] = FRACTIONS) -> list[tuple]:
    """The outlines as rows of :data:`CSV_HEADER` (one row per outline point).

    Raises
    ------
    ConfigError
        A selected case has no snapshots (the campaign did not set
        output.snapshot_every).
    """
    import json

    cube = open_cube(cube_path)
    p = pick_p_inf(cube, p_inf, prefer=5e6)
    r = pick_resolution(cube, resolution)
    have = [float(g) for g in cube["standoff"].values]
    gammas = list(standoffs) if standoffs else have
    out: list[tuple] = []
    for vname, c in variants(cube, variant):
        for g in gammas:
            if not any(math.isclose(g, h, abs_tol=1e-9) for h in have):
                raise ConfigError(f"--standoff {g:g} is not in the cube; it has "
                                  f"{', '.join(f'{h:g}' for h in have)}")
            at = dict(standoff=g, p_inf=p, resolution=r)
            t_g = float(c["collapse_time"].sel(**at))
            if str(c["status"].sel(**at).values) != "done" or not math.isfinite(t_g):
                continue
            case_dir = case_directory(c, **at)
            frames = snapshot_frames(case_dir)
            if not frames:
                raise ConfigError(f"case {case_dir.name} has no snapshots in {case_dir}; "
                                  "run the campaign with [output] snapshot_every > 0")
            cfg = json.loads((case_dir / "summary.json").read_text())["config"]
            r0 = float(cfg["scene"]["cavity_radius"])
            dl = r0 / float(cfg["scene"]["resolution"])
            sv = cfg["scene"]["standoff"]
            wall_y = None if sv == "none" else -float(sv) * r0
            used: set[Path] = set()
            for f in fractions:
                t_snap, path = min(frames, key=lambda fr: abs(fr[0] - f * t_g))
                if path in used:
                    continue
                used.add(path)
                x, y = read_positions(path)
                for k, seg in enumerate(cavity_outline(x, y, dl, r0, wall_y)):
                    for px, py in seg:
                        out.append((vname, p, r, g, float(f), t_snap, t_snap / t_g, k,
                                    float(px / r0), float(py / r0)))
    return out


def aspect_ratio(rows: Sequence[tuple], standoff: float, target: float,
                 variant: str | None = None) -> float:
    """Height over half-width of one outline, H / W [-], from :func:`outline_rows` rows.

    H is the top of the outline above the wall (y = -gamma R0; for gamma = 0
    the cavity is a half-cylinder on the wall, H/W = 1 while it stays one), W
    the largest |x|. NaN if the outline is not in ``rows``.
    """
    pts = [(row[8], row[9]) for row in rows if math.isclose(row[3], standoff, abs_tol=1e-9)
           and math.isclose(row[4], target) and (variant is None or row[0] == variant)]
    if not pts:
        return math.nan
    xs, ys = np.array(pts).T
    w = float(np.max(np.abs(xs)))
    return float((np.max(ys) + standoff) / w) if w > 0 else math.nan


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CUBE, -o, --variant, --p-inf, --resolution, --standoff, --fractions."""
    add_cube_arguments(parser)
    parser.add_argument("--p-inf", type=float, default=None,
                        help="P_inf [Pa] (default 5e6 if in the cube, else the highest)")
    parser.add_argument("--resolution", type=int, default=None,
                        help="R0/dL (default: the cube's highest)")
    parser.add_argument("--standoff", type=float, nargs="+", default=None,
                        help="stand-offs gamma to draw (default: all of the cube's)")
    parser.add_argument("--fractions", type=float, nargs="+", default=list(FRACTIONS),
                        help="outline times as fractions of each case's collapse time "
                             f"t_gamma (default {' '.join(map(str, FRACTIONS))})")


def run(args: argparse.Namespace, log: logging.Logger) -> int:
    """Draw the chart; exit code 0."""
    rows = outline_rows(args.cube, args.variant, args.p_inf, args.resolution, args.standoff,
                        args.fractions)
    cube = open_cube(args.cube)
    panels = list(dict.fromkeys((row[0], row[3]) for row in rows))
    if not panels:
        raise ConfigError(f"no outline to draw: no selected case of '{args.cube}' is done")
    n_var = len({v for v, _ in panels})
    plt = pyplot()
    ncol = min(4, len(panels))
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.4 * ncol, 3.6 * nrow + 0.6), squeeze=False)
    cmap = plt.get_cmap("viridis")
    fracs = sorted(set(float(f) for f in args.fractions))
    for ax, (vname, g) in zip(axes.flat, panels):
        sel = [row for row in rows if row[0] == vname and row[3] == g]
        for f in fracs:
            pts = [row for row in sel if math.isclose(row[4], f)]
            if not pts:
                continue
            colour = cmap(fracs.index(f) / max(1, len(fracs) - 1))
            for k in sorted({row[7] for row in pts}):
                seg = np.array([(row[8], row[9]) for row in pts if row[7] == k])
                ax.plot(seg[:, 0], seg[:, 1], color=colour, lw=1.1,
                        label=f"t = {f:g} t_gamma" if k == min(row[7] for row in pts)
                        else None)
        ax.axhspan(-g - 0.3, -g, color="0.75", zorder=0)
        ax.axhline(-g, color="0.3", lw=1.0)
        ax.set_xlim(-WINDOW, WINDOW)
        ax.set_ylim(max(-WINDOW, -g - 0.15), WINDOW)
        ax.set_aspect("equal")
        ax.set_title(f"gamma = {g:g}" + (f" [{vname}]" if n_var > 1 else ""), fontsize=10)
        ax.set_xlabel("x / R0 [-]")
        ax.set_ylabel("y / R0 [-]")
        ax.grid(True, alpha=0.25)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels,
               loc="lower center", ncol=len(handles), fontsize=8,
               title="outline time (nearest snapshot; exact t/t_gamma in the CSV)",
               title_fontsize=8)
    p, r = rows[0][1], rows[0][2]
    fig.suptitle(f"Cavity outlines (paper Fig 5), P_inf = {fmt_pressure(p)}, R0/dL = {r}; "
                 f"grey: wall. Campaign {cube.attrs.get('campaign_name', '?')}")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    png = save_figure(fig, args.output)
    out_csv = write_csv(csv_path(png), CSV_HEADER, rows,
                        comment=provenance(cube) + "\noutline: 0.5 contour of the smoothed "
                                                   "particle number density (see sphmpi/"
                                                   "charts/outlines.py)")
    log.info(f"wrote {png} and {out_csv}")
    return 0
