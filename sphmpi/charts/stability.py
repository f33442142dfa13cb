"""``sphmpi chart stability STABILITY.nc -o FILE.png``: the stability map.

Reads the study file of ``sphmpi study stability`` (dimensions kernel x
time_step x alpha x h_over_dl, see :mod:`sphmpi.study.stability`) and draws
one panel per (kernel, alpha): the time step on the horizontal axis (the CFL
numbers of the adaptive step, then the paper's fixed step as its own
column), h/dL on the vertical one, each cell coloured by how the run ended
(stable, unstable by the detector's reason, no collapse, crashed, bad input,
not run) and labelled with a short code for readers who cannot tell the
colours apart. Completed runs are labelled with t_c / t_RP (the 2D
Rayleigh-Plesset time, Eq 6, r_inf = R_S) and drawn pale when they are
suspect though not caught by the detector: t_c off by more than
:data:`TC_TOLERANCE` or a kinetic energy above :data:`KE_PHYSICAL` times the
far field's work P_inf pi R0^2 (measured 0.4-0.9 for sound settings; energy
created by the method). FILE.csv holds one row per cell.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path
from typing import Any

from sphmpi.config import ConfigError

from ._cube import csv_path, load_netcdf, pyplot, save_figure, write_csv

NAME = "stability"
HELP = "stability map: outcome per kernel, time step, alpha and h/dL (from stability.nc)"

#: category -> (colour, cell label, legend text); unstable runs by reason
#: a completed run is suspect when |t_c / t_RP - 1| exceeds this [1] ...
TC_TOLERANCE = 0.1
#: ... or its largest kinetic energy exceeds this many P_inf pi R0^2 [1]
KE_PHYSICAL = 2.0

CATEGORIES: dict[str, tuple[str, str, str]] = {
    "stable": ("#4daf4a", "", "stable (collapsed; label t_c / t_RP)"),
    "stable/suspect": ("#c7e9c0", "", f"completed, but t_c off > {100 * TC_TOLERANCE:g}% "
                                      f"or KE > {KE_PHYSICAL:g} P_inf pi R0^2"),
    "unstable/non_finite": ("#e41a1c", "NaN", "unstable: non-finite values"),
    "unstable/density_bounds": ("#ff7f00", "rho", "unstable: density outside bounds"),
    "unstable/left_domain": ("#984ea3", "out", "unstable: liquid left the domain"),
    "unstable/through_wall": ("#a65628", "wall", "unstable: liquid through the wall"),
    "unstable/kinetic_energy": ("#f781bf", "KE", "unstable: kinetic energy bound"),
    "unstable/unknown": ("#67000d", "?", "unstable: reason not recorded"),
    "no_collapse": ("#377eb8", "NC", "no collapse within the time limit"),
    "crashed": ("#222222", "X", "crashed (run failed)"),
    "bad_input": ("#d9d9d9", "bad", "bad input (refused by the config)"),
    "not_run": ("#ffffff", "", "not run"),
}
CSV_HEADER = ("kernel", "alpha", "time_step", "cfl", "dt_s", "h_over_dl", "category",
              "outcome", "reason", "collapse_time_ratio", "max_kinetic_energy_ratio",
              "message")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", help="stability study file (stability.nc of sphmpi study "
                                      "stability)")
    parser.add_argument("-o", "--output", required=True,
                        help="PNG to write; the plotted cells go to the same name .csv")


def category(outcome: str, reason: str, tc_ratio: float = 1.0, ke_ratio: float = 0.0) -> str:
    """Key of :data:`CATEGORIES` for a cell (t_c / t_RP and KE_max / (P_inf pi R0^2) [1])."""
    if outcome == "stable" and not (abs(tc_ratio - 1.0) <= TC_TOLERANCE
                                    and ke_ratio <= KE_PHYSICAL):
        return "stable/suspect"
    if outcome == "unstable":
        key = f"unstable/{reason}"
        return key if key in CATEGORIES else "unstable/unknown"
    return outcome if outcome in CATEGORIES else "crashed"


def open_study(path: str | Path) -> Any:
    """The study dataset, loaded (ConfigError if missing or not a stability study)."""
    p = Path(path)
    study = load_netcdf(p, f"study file '{p}'", "run sphmpi study stability first")
    for dim in ("kernel", "time_step", "alpha", "h_over_dl"):
        if dim not in study.dims or "outcome" not in study:
            raise ConfigError(f"'{p}' is not a sphmpi stability study (no '{dim}' dimension "
                              "or 'outcome' variable)")
    return study


def _step_label(study: Any, i: int) -> str:
    cfl, dt = float(study["cfl"].values[i]), float(study["dt"].values[i])
    return f"{cfl:g}" if math.isfinite(cfl) else f"fixed\n{dt:g} s"


def cells(study: Any) -> list[tuple]:
    """One tuple per cell, as :data:`CSV_HEADER`."""
    out = []
    for k in study["kernel"].values:
        for a in study["alpha"].values:
            for i, s in enumerate(study["time_step"].values):
                for h in study["h_over_dl"].values:
                    c = study.sel(kernel=k, alpha=a, time_step=s, h_over_dl=h)
                    outcome, reason = str(c["outcome"].values), str(c["reason"].values)
                    tc = float(c["collapse_time_ratio"].values)
                    ke = float(c["max_kinetic_energy_ratio"].values)
                    out.append((str(k), float(a), str(s), float(study["cfl"].values[i]),
                                float(study["dt"].values[i]), float(h),
                                category(outcome, reason, tc, ke), outcome, reason, tc, ke,
                                str(c["message"].values)))
    return out


def run(args: argparse.Namespace, log: logging.Logger) -> int:
    """Draw the map; exit code 0."""
    import json

    from matplotlib.patches import Patch, Rectangle

    study = open_study(args.study)
    data = cells(study)
    kernels = [str(k) for k in study["kernel"].values]
    alphas = [float(a) for a in study["alpha"].values]
    steps = list(study["time_step"].values)
    hs = [float(h) for h in study["h_over_dl"].values]
    plt = pyplot()
    fig, axes = plt.subplots(len(kernels), len(alphas), squeeze=False,
                             figsize=(3.4 * len(alphas), 2.3 * len(kernels) + 1.2),
                             sharex=True, sharey=True)
    used: set[str] = set()
    by_panel: dict[tuple[str, float], list[tuple]] = {}
    for row in data:
        by_panel.setdefault((row[0], row[1]), []).append(row)
    for r, k in enumerate(kernels):
        for c, a in enumerate(alphas):
            ax = axes[r][c]
            for row in by_panel.get((k, a), []):
                x, y = steps.index(row[2]), hs.index(row[5])
                colour, label, _ = CATEGORIES[row[6]]
                if row[7] == "stable" and math.isfinite(row[9]):
                    label = f"{row[9]:.2f}"
                used.add(row[6])
                ax.add_patch(Rectangle((x - 0.5, y - 0.5), 1, 1, facecolor=colour,
                                       edgecolor="white", linewidth=1.0,
                                       hatch="//" if row[6] == "bad_input" else None))
                if label:
                    dark = row[6] in ("crashed", "unstable/unknown", "unstable/non_finite",
                                      "unstable/left_domain", "unstable/through_wall",
                                      "no_collapse")
                    ax.text(x, y, label, ha="center", va="center", fontsize=7,
                            color="white" if dark else "black")
            ax.set_xlim(-0.5, len(steps) - 0.5)
            ax.set_ylim(-0.5, len(hs) - 0.5)
            ax.axvline(len(steps) - 1.5, color="black", linewidth=1.2)  # fixed-step column
            ax.set_xticks(range(len(steps)))
            ax.set_xticklabels([_step_label(study, i) for i in range(len(steps))], fontsize=7)
            ax.set_yticks(range(len(hs)))
            ax.set_yticklabels([f"{h:g}" for h in hs], fontsize=8)
            ax.set_title(f"{k}, alpha = {a:g}", fontsize=9)
            if c == 0:
                ax.set_ylabel("h / dL [1]")
            if r == len(kernels) - 1:
                ax.set_xlabel("CFL number [1] | fixed dt")
    try:
        scene = json.loads(study.attrs.get("scene", "{}"))
    except ValueError:
        scene = {}
    where = (f"free collapse, R0/dL = {scene.get('resolution', '?')}, R_S = "
             f"{scene.get('liquid_radius', '?')} R0, P_inf = "
             f"{float(scene.get('p_inf', math.nan)) / 1e6:g} MPa, {scene.get('symmetry', '')} "
             "domain") if scene else ""
    fig.suptitle(f"sphmpi stability map: how each run ended\n{where}", fontsize=11)
    handles = [Patch(facecolor=CATEGORIES[k][0], edgecolor="grey",
                     hatch="//" if k == "bad_input" else None,
                     label=(f"{CATEGORIES[k][1]}: " if CATEGORIES[k][1] else "")
                     + CATEGORIES[k][2]) for k in CATEGORIES if k in used]
    fig.legend(handles=handles, loc="lower center", ncol=min(4, len(handles)), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, -0.01))
    fig.tight_layout(rect=(0, 0.07 + 0.025 * ((len(handles) - 1) // 4), 1, 1))
    png = save_figure(fig, args.output)
    table = write_csv(csv_path(png), CSV_HEADER, data,
                      comment=f"stability map cells from {args.study}; dt_s [s], "
                              "max_kinetic_energy_ratio = max KE / (P_inf pi R0^2) [1]")
    log.info(f"chart stability: wrote {png} and {table}")
    return 0
