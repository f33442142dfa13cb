"""The axisymmetric scene against the spherical bubble's references.

Runs (one rank each, two at a time, resumable: a run with a summary.json is reused)
the free spherical collapse at each --resolution, and the collapse at the stand-offs
--standoff above the mirror wall at each --wall-resolution, for each far-field
--boundary (scene.boundary: "unbounded", the liquid beyond R_S as the outer flow of an
unbounded liquid; "pressure", P_inf held at R_S), default method otherwise (5 MPa,
R_S = 5 R0), and writes, per boundary:

- the free collapse's t_c against the spherical Rayleigh-Plesset equation with P_inf
  where the boundary puts it (at R_S, or at infinity), the compressible radial
  reference with the same outer boundary (diagnostics.radial_reference, converged)
  and the unbounded Rayleigh time t(R = 0.1 R0) = 0.99830 x 0.91468 R0 sqrt(rho/P_inf),
  with the RMS of (R_eq - R_RP)/R0 down to R_RP = 0.2 R0;
- near the wall, t_c over the free collapse's (the collapse's prolongation) against
  Rattray's 1 + 0.205/gamma, and the largest jet speed on the axis up to t_c in units
  of sqrt(P_inf/rho) against
  Plesset & Chapman 1971 (13 at gamma = 1, 17 at gamma = 1.5: 130 and 170 m/s at
  P_inf/rho = 100 m^2/s^2, when the jet strikes the far side of the bubble) and
  against Supponen et al. 2016's scaling 0.9 / zeta with zeta = 0.195 gamma^-2, where
  zeta < 0.1 (diagnostics.bubble_references), whose speeds grow as gamma^2. Their weak
  and intermediate jets pierce the bubble in the last phase of the collapse and emerge
  in the rebound, after R_eq = 0.1 R0, so the table also gives the largest jet of the
  recorded series up to JET_WINDOW t_c, against which Supponen's figure is set;
- the jet at --jet-standoff by --jet-resolution (in the first --boundary), with the
  Celik et al. 2008 extrapolation of the three finest grids and the largest value the
  recorded series holds over three successive records (output.every steps apart),
  which one particle's one-record spike does not reach.

    python benchmarks/axisymmetric_checks.py --runs out/axisymmetric \\
        --out benchmarks/results/axisymmetric.md
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import xarray as xr

from sphmpi.campaign.uncertainty import grid_convergence
from sphmpi.diagnostics.bubble_references import (SUPPONEN_MAX_ANISOTROPY,
                                                  supponen_anisotropy, supponen_jet_speed)
from sphmpi.diagnostics.radial_reference import converged_collapse_time
from sphmpi.diagnostics.rayleigh_plesset import solve_rayleigh_plesset

#: Plesset & Chapman 1971: jet speed / sqrt(P_inf / rho) at the stand-offs they computed
PLESSET_CHAPMAN = {1.0: 13.0, 1.5: 17.0}
#: the jet compared with Supponen et al.'s is the largest up to this multiple of t_c
JET_WINDOW = 1.05


def case_dir(runs: Path, resolution: int, standoff: str, boundary: str) -> Path:
    suffix = "" if boundary == "pressure" else f"_{boundary}"
    return runs / f"r{resolution}_g{standoff}{suffix}"


def run_case(runs: Path, resolution: int, standoff: str, boundary: str) -> Path:
    out = case_dir(runs, resolution, standoff, boundary)
    if (out / "summary.json").exists():
        return out
    args = [sys.executable, "-m", "sphmpi.cli", "run", "--out", str(out)]
    for s in ("scene.geometry=axisymmetric", f"scene.standoff={standoff}",
              f"scene.resolution={resolution}", f"scene.boundary={boundary}"):
        args += ["--set", s]
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(f"{out}.log", "w") as log:
        subprocess.run(args, stdout=log, stderr=subprocess.STDOUT, check=False)
    return out


def load(out: Path) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    s = json.loads((out / "summary.json").read_text())
    with xr.open_dataset(out / "timeseries.nc") as ds:
        return (s, ds["time"].values, ds["equivalent_radius"].values, ds["jet_speed"].values)


#: where each far-field boundary puts P_inf for the Rayleigh-Plesset reference
P_INF_AT = {"pressure": "R_S", "unbounded": "infinity"}


def free_table(runs: Path, resolutions: list[int], boundary: str) -> list[str]:
    lines = ["### Free collapse\n",
             f"| R0/dL | status | t_c [us] | Rayleigh-Plesset, P_inf at {P_INF_AT[boundary]} "
             "[us] | compressible, same boundary [us] | unbounded Rayleigh [us] | RMS "
             "(R_eq - R_RP)/R0 to 0.2 R0 | steps | loop [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for res in resolutions:
        s, t, r_eq, _ = load(case_dir(runs, res, "none", boundary))
        sc, rho = s["config"]["scene"], s["config"]["sph"]["rho0"]
        r0, p_inf, r_s = sc["cavity_radius"], sc["p_inf"], sc["liquid_radius"] * sc["cavity_radius"]
        r_inf = math.inf if boundary == "unbounded" else r_s
        sol = solve_rayleigh_plesset(r0, p_inf, rho, r_inf, geometry="spherical")
        t_comp = converged_collapse_time(r0, p_inf, r_s, rho, s["config"]["sph"]["c0"],
                                         geometry="spherical", outer=boundary)[0]
        t_inf = 0.99830 * 0.91468 * r0 * math.sqrt(rho / p_inf)
        ref = sol.radius_at(np.minimum(t, sol.collapse_time))
        upto = (t < sol.collapse_time) & (ref >= 0.2 * r0)
        rms = float(np.sqrt(np.mean(((r_eq[upto] - ref[upto]) / r0) ** 2)))
        tc = s["collapse_time"]
        refs = " | ".join(f"{ref_t * 1e6:.4f}" + (f" ({tc / ref_t - 1:+.2%})" if tc else "")
                          for ref_t in (sol.collapse_time, t_comp, t_inf))
        lines.append(f"| {res} | {s['status']} | {tc * 1e6 if tc else math.nan:.4f} | "
                     f"{refs} | {rms:.2%} | {s['n_steps']} | {s['wall_seconds']:.1f} |")
    return lines


def wall_table(runs: Path, resolution: int, standoffs: list[str], boundary: str) -> list[str]:
    free = load(case_dir(runs, resolution, "none", boundary))[0]
    t_free = free["collapse_time"]
    lines = ["\n### Near the wall\n",
             f"R0/dL = {resolution}; the free collapse's t_c is {t_free * 1e6:.4f} us.\n",
             "| gamma | status | t_c [us] | lowest R_eq to t_c [R0] | prolongation | "
             "Rattray 1 + 0.205/gamma | largest jet to t_c [m/s] | jet / sqrt(P_inf/rho) | "
             "Plesset & Chapman | largest jet to "
             f"{JET_WINDOW:g} t_c [m/s] | / sqrt(P_inf/rho) | zeta | Supponen et al. 0.9/zeta |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in standoffs:
        s, t, r_eq, jet = load(case_dir(runs, resolution, g, boundary))
        sc, rho = s["config"]["scene"], s["config"]["sph"]["rho0"]
        tc, v = s["collapse_time"], s["max_jet_speed"]
        if not tc:
            lines.append(f"| {g} | {s['status']} | no collapse | | | | | | | | | | |")
            continue
        factor, rattray = tc / t_free, 1.0 + 0.205 / float(g)
        unit = math.sqrt(sc["p_inf"] / rho)
        pc = PLESSET_CHAPMAN.get(float(g))
        pc_text = f"{pc:g} ({v / unit / pc - 1:+.0%})" if pc else "-"
        late = float(np.nanmax(jet[t <= JET_WINDOW * tc]))
        zeta = supponen_anisotropy(float(g))
        sup_text = "- (zeta >= 0.1)"
        if zeta < SUPPONEN_MAX_ANISOTROPY:
            sup = supponen_jet_speed(zeta, sc["p_inf"], rho) / unit
            sup_text = f"{sup:.1f} ({late / unit / sup - 1:+.0%})"
        lines.append(f"| {g} | {s['status']} | {tc * 1e6:.4f} | "
                     f"{np.nanmin(r_eq[t <= tc]) / sc['cavity_radius']:.3f} | {factor:.4f} | "
                     f"{rattray:.4f} ({factor / rattray - 1:+.1%}) | {v:.0f} | {v / unit:.2f} | "
                     f"{pc_text} | {late:.0f} | {late / unit:.2f} | {zeta:.4f} | {sup_text} |")
    return lines


def jet_table(runs: Path, resolutions: list[int], standoff: str, boundary: str) -> list[str]:
    """The jet at ``standoff`` by resolution against Plesset & Chapman, with the Celik et
    al. 2008 extrapolation (sphmpi.campaign.uncertainty) of the three finest grids."""
    unit = math.nan
    lines = [f"\n### The jet at gamma = {standoff} by resolution\n",
             "| R0/dL | status | t_c [us] | largest jet to t_c [m/s] | / sqrt(P_inf/rho) | "
             f"Plesset & Chapman | largest jet to {JET_WINDOW:g} t_c [m/s] | "
             "/ sqrt(P_inf/rho) | largest jet held over 3 records to t_c [m/s] | steps | "
             "loop [s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    pc = PLESSET_CHAPMAN.get(float(standoff))
    to_tc = []
    for res in resolutions:
        s, t, _, jet = load(case_dir(runs, res, standoff, boundary))
        tc, v = s["collapse_time"], s["max_jet_speed"]
        unit = math.sqrt(s["config"]["scene"]["p_inf"] / s["config"]["sph"]["rho0"])
        if not tc:
            lines.append(f"| {res} | {s['status']} | no collapse | | | | | | | | |")
            to_tc.append(math.nan)
            continue
        late = float(np.nanmax(jet[t <= JET_WINDOW * tc]))
        # the smallest of each three successive recorded values: a one-record spike of
        # one particle's speed does not count
        upto = jet[t <= tc]
        held = float(np.nanmax(np.minimum(np.minimum(upto[:-2], upto[1:-1]), upto[2:])))
        pc_text = f"{pc:g} ({v / unit / pc - 1:+.0%})" if pc else "-"
        lines.append(f"| {res} | {s['status']} | {tc * 1e6:.4f} | {v:.0f} | {v / unit:.2f} | "
                     f"{pc_text} | {late:.0f} | {late / unit:.2f} | {held:.0f} | "
                     f"{s['n_steps']} | {s['wall_seconds']:.1f} |")
        to_tc.append(v)
    gc = grid_convergence([1.0 / r for r in resolutions], to_tc)
    if gc.flag == "converged":
        pc_text = f", {gc.extrapolated / unit / pc - 1:+.0%} against Plesset & Chapman" if pc \
            else ""
        lines.append(f"\nThe jet to t_c on the three finest grids (Celik et al. 2008): "
                     f"apparent order {gc.order:.2f}, extrapolated {gc.extrapolated:.0f} m/s "
                     f"= {gc.extrapolated / unit:.2f} sqrt(P_inf/rho){pc_text}; GCI "
                     f"{gc.gci:.1%}.")
    else:
        lines.append(f"\nThe jet to t_c on the three finest grids has no extrapolation: "
                     f"{gc.flag}.")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("out/axisymmetric"))
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/axisymmetric.md"))
    ap.add_argument("--resolution", type=int, nargs="+", default=[40, 80])
    ap.add_argument("--standoff", nargs="+", default=["1.5", "2", "3"])
    ap.add_argument("--wall-resolution", type=int, nargs="+", default=[40, 80])
    ap.add_argument("--boundary", nargs="+", choices=tuple(P_INF_AT),
                    default=["unbounded", "pressure"])
    ap.add_argument("--jet-resolution", type=int, nargs="*", default=[40, 80, 160],
                    help="resolutions of the jet table at --jet-standoff, in the first "
                         "--boundary only (empty: no table)")
    ap.add_argument("--jet-standoff", default="1.5")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    cases = [(r, g, b) for b in a.boundary
             for r, g in ([(r, "none") for r in sorted(set(a.resolution) | set(a.wall_resolution))]
                          + [(r, g) for r in a.wall_resolution for g in a.standoff])]
    cases += [(r, a.jet_standoff, a.boundary[0]) for r in a.jet_resolution
              if (r, a.jet_standoff, a.boundary[0]) not in cases]
    with ThreadPoolExecutor(a.jobs) as pool:
        list(pool.map(lambda c: run_case(a.runs, *c), cases))
    commits = sorted({json.loads((case_dir(a.runs, *c) / "summary.json").read_text())
                      .get("git_commit", "unknown") or "unknown" for c in cases})
    lines = ["# The axisymmetric scene against the spherical bubble's references\n",
             "Written by `python benchmarks/axisymmetric_checks.py`: 5 MPa, R_S = 5 R0, the "
             "default method, one rank per run. t_c is the run's (summary.json): the void "
             "volume at 0.1% (R_eq = 0.1 R0), or its first minimum if the cavity rebounds "
             "before (diagnostics.collapse); the jet is the largest interpolated downward liquid "
             "speed on the axis inside the initial cavity up to t_c."]
    for b in a.boundary:
        lines += [f'\n## scene.boundary = "{b}": P_inf at {P_INF_AT[b]}\n',
                  *free_table(a.runs, a.resolution, b),
                  *(line for r in a.wall_resolution
                    for line in wall_table(a.runs, r, a.standoff, b))]
        if b == a.boundary[0] and len(a.jet_resolution) >= 1:
            lines += jet_table(a.runs, sorted(a.jet_resolution), a.jet_standoff, b)
    lines += ["", f"Runs of sphmpi commit(s): {', '.join(commits)}."]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
