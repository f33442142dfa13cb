"""``sphmpi chart standoff CUBE.nc -o FILE.png``: the stand-off study (paper Fig 4).

(a) t_gamma/t_inf and (b) the dimensionless peak wall pressure
p_max / p_c, p_c = c0 sqrt(rho0 P_inf) (cube variable
``peak_wall_pressure_ratio``), against gamma = d/R0, one line per (variant,
P_inf) at one resolution (``--resolution``, default the highest). Failed or
not-collapsed cases are gaps in the lines and are listed in the CSV's status
column.
"""

from __future__ import annotations

import argparse
import logging

from ._cube import (add_cube_arguments, csv_path, fmt_pressure, open_cube, pick_resolution,
                    provenance, pyplot, save_figure, variant_label, variants, write_csv)

NAME = "standoff"
HELP = "t_gamma/t_inf and peak wall pressure / p_c against gamma, one line per P_inf (Fig 4)"

CSV_HEADER = ("variant", "p_inf_Pa", "resolution", "standoff", "t_gamma_over_t_inf",
              "peak_wall_pressure_ratio", "peak_wall_pressure_Pa", "status")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CUBE, -o, --variant, --resolution."""
    add_cube_arguments(parser)
    parser.add_argument("--resolution", type=int, default=None,
                        help="R0/dL to draw (default: the cube's highest)")


def rows(cube_path: str, variant: str | None = None,
         resolution: int | None = None) -> list[tuple]:
    """The chart's numbers, one tuple per (variant, p_inf, gamma), as :data:`CSV_HEADER`."""
    cube = open_cube(cube_path)
    r = pick_resolution(cube, resolution)
    out: list[tuple] = []
    for vname, c in variants(cube, variant):
        for p in c["p_inf"].values:
            for g in c["standoff"].values:
                s = c.sel(standoff=g, p_inf=p, resolution=r)
                out.append((vname, float(p), r, float(g), float(s["collapse_time_ratio"]),
                            float(s["peak_wall_pressure_ratio"]),
                            float(s["peak_wall_pressure"]), str(s["status"].values)))
    return out


def run(args: argparse.Namespace, log: logging.Logger) -> int:
    """Draw the chart; exit code 0."""
    data = rows(args.cube, args.variant, args.resolution)
    cube = open_cube(args.cube)
    plt = pyplot()
    fig, (ax_t, ax_p) = plt.subplots(1, 2, figsize=(11, 4.5))
    n_var = len({d[0] for d in data})
    series: dict[tuple, list[tuple]] = {}
    for d in data:
        series.setdefault((d[0], d[1]), []).append(d)
    styles = ("-", "--", ":", "-.")
    variant_names = list(dict.fromkeys(d[0] for d in data))
    for (vname, p), pts in series.items():
        pts.sort(key=lambda d: d[3])
        g = [d[3] for d in pts]
        ls = styles[variant_names.index(vname) % len(styles)]
        lab = f"P_inf = {fmt_pressure(p)}{variant_label(vname, n_var)}"
        marker = "o" if p < 2e7 else "s"
        line = ax_t.plot(g, [d[4] for d in pts], ls=ls, marker=marker, label=lab)[0]
        ax_p.plot(g, [d[5] for d in pts], ls=ls, marker=marker, color=line.get_color(),
                  label=lab)
        failed = [d for d in pts if d[7] != "done"]
        for d in failed:
            ax_t.annotate(d[7], (d[3], 1.0), fontsize=7, rotation=90, color=line.get_color())
    ax_t.axhline(1.0, color="grey", lw=0.8, ls=":")
    ax_t.set_title("(a) dimensionless collapse time")
    ax_t.set_ylabel("t_gamma / t_inf [-]")
    ax_p.set_title("(b) dimensionless peak wall pressure")
    ax_p.set_ylabel("p_max / (c0 sqrt(rho0 P_inf)) [-]")
    for ax in (ax_t, ax_p):
        ax.set_xlabel("stand-off gamma = d/R0 [-]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    r = data[0][2] if data else "?"
    study = ("Stand-off study of the spherical cavity"
             if cube.attrs.get("scene_geometry") == "axisymmetric"
             else "Stand-off study (paper Fig 4)")
    fig.suptitle(f"{study}, R0/dL = {r}: campaign {cube.attrs.get('campaign_name', '?')}")
    fig.tight_layout()
    png = save_figure(fig, args.output)
    out_csv = write_csv(csv_path(png), CSV_HEADER, data, comment=provenance(cube))
    log.info(f"wrote {png} and {out_csv}")
    return 0
