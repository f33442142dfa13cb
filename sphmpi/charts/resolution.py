"""``sphmpi chart resolution CUBE.nc -o FILE.png``: resolution convergence (paper Fig 2).

Four panels against R0/dL (log axis): (a) collapse times t_gamma (with the
wall) and t_inf (no-wall reference) [us], (b) t_gamma/t_inf, (c) peak wall
pressure [MPa], (d) largest jet speed [m/s] (the paper's Fig 2b). One line
per (variant, stand-off, P_inf) of the cube. FILE.csv holds the plotted
numbers, one row per point, in SI units.
"""

from __future__ import annotations

import argparse
import logging
import math

from ._cube import (add_cube_arguments, csv_path, fmt_pressure, open_cube, provenance, pyplot,
                    save_figure, variant_label, variants, write_csv)

NAME = "resolution"
HELP = "collapse time, t_gamma/t_inf, peak wall pressure and jet speed against R0/dL (Fig 2)"

CSV_HEADER = ("variant", "standoff", "p_inf_Pa", "resolution", "t_gamma_s", "t_inf_s",
              "t_gamma_over_t_inf", "peak_wall_pressure_Pa", "max_jet_speed_m_s", "status")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CUBE, -o, --variant."""
    add_cube_arguments(parser)


def rows(cube_path: str, variant: str | None = None) -> list[tuple]:
    """The chart's numbers: one tuple per (variant, standoff, p_inf, resolution), as
    :data:`CSV_HEADER` (times [s], pressure [Pa], speed [m s-1])."""
    cube = open_cube(cube_path)
    out: list[tuple] = []
    for vname, c in variants(cube, variant):
        for g in c["standoff"].values:
            for p in c["p_inf"].values:
                for r in c["resolution"].values:
                    at = dict(standoff=g, p_inf=p, resolution=r)
                    s = c.sel(**at)
                    ref = c.sel(p_inf=p, resolution=r)
                    out.append((vname, float(g), float(p), int(r),
                                float(s["collapse_time"]),
                                float(ref["collapse_time_reference"]),
                                float(s["collapse_time_ratio"]),
                                float(s["peak_wall_pressure"]), float(s["max_jet_speed"]),
                                str(s["status"].values)))
    return out


def run(args: argparse.Namespace, log: logging.Logger) -> int:
    """Draw the chart; exit code 0."""
    data = rows(args.cube, args.variant)
    cube = open_cube(args.cube)
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), sharex=True)
    (ax_t, ax_ratio), (ax_p, ax_jet) = axes
    n_var = len({d[0] for d in data})
    series: dict[tuple, list[tuple]] = {}
    for d in data:
        series.setdefault((d[0], d[1], d[2]), []).append(d)
    markers = "osd^v<>"
    for i, ((vname, g, p), pts) in enumerate(series.items()):
        pts.sort(key=lambda d: d[3])
        res = [d[3] for d in pts]
        lab = f"gamma = {g:g}, {fmt_pressure(p)}{variant_label(vname, n_var)}"
        m = markers[i % len(markers)]
        line = ax_t.plot(res, [d[4] * 1e6 for d in pts], marker=m, label=f"t_gamma, {lab}")[0]
        ax_t.plot(res, [d[5] * 1e6 for d in pts], marker=m, ls="--", color=line.get_color(),
                  mfc="none", label=f"t_inf (no wall), {fmt_pressure(p)}"
                                    f"{variant_label(vname, n_var)}")
        ax_ratio.plot(res, [d[6] for d in pts], marker=m, color=line.get_color(), label=lab)
        ax_p.plot(res, [d[7] / 1e6 for d in pts], marker=m, color=line.get_color(), label=lab)
        ax_jet.plot(res, [d[8] for d in pts], marker=m, color=line.get_color(), label=lab)
        for d in pts:
            if d[9] != "done":
                ax_ratio.annotate(d[9], (d[3], 1.0), fontsize=7, color=line.get_color(),
                                  rotation=90, va="bottom")
    titles = ("(a) collapse time", "(b) collapse time with the wall over without",
              "(c) peak wall pressure", "(d) largest jet speed (paper Fig 2b)")
    ylabels = ("collapse time [us]", "t_gamma / t_inf [-]", "peak wall pressure [MPa]",
               "max jet speed [m/s]")
    all_res = sorted({d[3] for d in data})
    for ax, title, ylab in zip(axes.flat, titles, ylabels):
        ax.set_title(title)
        ax.set_ylabel(ylab)
        ax.set_xscale("log")
        ax.set_xticks(all_res)
        ax.set_xticklabels([str(r) for r in all_res])
        ax.minorticks_off()
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("resolution R0/dL [-]")
    if all(not math.isfinite(d[4]) for d in data):
        fig.text(0.5, 0.5, "no case collapsed (see the status column of the CSV)",
                 ha="center", color="red")
    fig.suptitle(f"Resolution convergence (paper Fig 2): campaign "
                 f"{cube.attrs.get('campaign_name', '?')}")
    fig.tight_layout()
    png = save_figure(fig, args.output)
    out_csv = write_csv(csv_path(png), CSV_HEADER, data, comment=provenance(cube))
    log.info(f"wrote {png} and {out_csv}")
    return 0
