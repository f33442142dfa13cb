"""How a spherical collapse thins out the axisymmetric scene's particles in the plane.

A ring's volume 2 pi r A is conserved and r ~ s (the distance from the cavity centre)
as the liquid converges, so its area A = mu / rho in the (r, z) plane grows as R0 / s
near the cavity: with a fixed h the rings on the cavity's surface lose neighbours. This
runs the free collapse (R0/dL 20, 5 MPa, with snapshots) and tables, at each snapshot
up to the first rebound,
R_eq, the median area of the liquid rings within 3 dL of the cavity [dL^2] near the axis
(polar angle < 20 deg) and elsewhere, the Lagrangian estimate R0 / R_eq, their median
distance to the nearest particle [dL] and the largest gap along the axis column
(x < dL) above the cavity [dL].

    python benchmarks/axisymmetric_dilution.py --runs out/axisymmetric_dilution \\
        --out benchmarks/results/axisymmetric_dilution.md
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import xarray as xr
from scipy.spatial import cKDTree

from sphmpi.scene.particles import LIQUID

RESOLUTION = 20


def run(out: Path) -> None:
    if (out / "summary.json").exists():
        return
    args = [sys.executable, "-m", "sphmpi.cli", "run", "--out", str(out)]
    for s in ("scene.geometry=axisymmetric", "scene.standoff=none",
              f"scene.resolution={RESOLUTION}", "output.snapshot_every=50",
              "output.snapshot_mirror=false"):
        args += ["--set", s]
    subprocess.run(args, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def snapshot(path: Path) -> tuple[np.ndarray, ...]:
    with h5py.File(path) as f:
        pos = f["Position"][:]
        return pos[:, 0], pos[:, 1], f["density"][:], f["id"][:], f["kind"][:]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("out/axisymmetric_dilution"))
    ap.add_argument("--out", type=Path,
                    default=Path("benchmarks/results/axisymmetric_dilution.md"))
    a = ap.parse_args()
    run(a.runs)
    summary = json.loads((a.runs / "summary.json").read_text())
    r0 = summary["config"]["scene"]["cavity_radius"]
    dl = r0 / RESOLUTION
    files = sorted((a.runs / "snapshots").glob("*.h5"))
    x0, _, rho0, id0, _ = snapshot(files[0])
    order = np.argsort(id0)
    with xr.open_dataset(a.runs / "timeseries.nc") as ts:
        steps = ts["step"].values
        r_eq_series = ts["equivalent_radius"].values
    # the first collapse: the samples before R_eq has risen by 0.05 R0 above its lowest
    lowest, first_rise = np.inf, len(steps)
    for k, r in enumerate(r_eq_series):
        lowest = min(lowest, r)
        if r > lowest + 0.05 * r0:
            first_rise = k
            break
    lines = ["# The axisymmetric scene's particles thin out in the plane as the cavity "
             "collapses\n", f"Written by `python benchmarks/axisymmetric_dilution.py`: free "
             f"collapse, R0/dL {RESOLUTION}, 5 MPa, default method, status "
             f"{summary['status']}, sphmpi commit {summary['git_commit']}.\n",
             "| step | R_eq [R0] | area near the axis [dL^2] | area elsewhere [dL^2] | "
             "R0 / R_eq | nearest neighbour near the axis [dL] | elsewhere [dL] | largest "
             "gap on the axis [dL] |", "|---|---|---|---|---|---|---|---|"]
    for path in files:
        x, y, rho, ids, kind = snapshot(path)
        step = int(path.stem.split("_")[1])
        row = np.argmin(np.abs(steps - step))
        if row >= first_rise:  # the first collapse, not the rebounds after it
            break
        r_eq = float(r_eq_series[row])
        liq = kind == LIQUID
        x, y, rho, ids = x[liq], y[liq], rho[liq], ids[liq]
        k = order[np.searchsorted(id0, ids, sorter=order)]
        # A / dL^2 = (r0 rho0) / (r rho): the ring's mass per radian over rho, in dL^2
        area = x0[k] * rho0[k] / (x * rho)
        nearest = cKDTree(np.c_[np.r_[x, -x], np.r_[y, y]]).query(np.c_[x, y], k=2)[0][:, 1]
        s = np.hypot(x, y)
        polar = np.degrees(np.arctan2(x, np.abs(y)))
        shell = s < r_eq + 3 * dl
        axis, other = shell & (polar < 20), shell & (polar >= 20)
        column = np.sort(y[(x < dl) & (y > 0) & (y < r_eq + 8 * dl)])
        gap = np.diff(column).max() / dl if len(column) > 1 else np.nan
        def median(v: np.ndarray) -> float:
            return float(np.median(v)) if len(v) else np.nan
        lines.append(f"| {step} | {r_eq / r0:.3f} | {median(area[axis]):.2f} | "
                     f"{median(area[other]):.2f} | {r0 / r_eq:.2f} | "
                     f"{median(nearest[axis]) / dl:.2f} | {median(nearest[other]) / dl:.2f}"
                     f" | {gap:.2f} |")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
