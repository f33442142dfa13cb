"""Model no more than a scene needs: what symmetry, R_S and the early stop cost.

Three measurements, each written as a markdown table to ``--out``:

1. cost of the full domain against the half (gamma = 1.2) and the quarter
   (free collapse) domain at ``--resolution`` (default 40): whole runs to the
   automatic end, one process each, run back to back;
2. t_c and the peak wall pressure against the liquid radius R_S (2, 3, 5, 8
   R0) at ``--rs-resolution`` (default 20), with the 2D Rayleigh-Plesset t_c for
   r_inf = R_S beside them;
3. steps of the automatic end (``t_end = "auto"``: the collapse detected and
   the wall pressure decayed after its last peak, see sphmpi.config.TimeConfig)
   against a fixed end time of 1.5 t_c, for several stand-offs and pressures.

    python benchmarks/economy.py [--parts symmetry rs early] [--preset paper]
        [--out benchmarks/results/economy.md]

``--preset`` runs every case with a numerical preset (e.g. the paper's method); the
symmetry table then shows what the half and quarter domains keep of the full domain's
throughput (particle-steps per second) with that method.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from sphmpi.config import load_config
from sphmpi.diagnostics.rayleigh_plesset import rayleigh_collapse_time
from sphmpi.solver import Simulation


def run(*sets: str, preset: str | None = None) -> dict:
    cfg = load_config(overrides=list(sets), preset=preset)
    t0 = time.perf_counter()
    s = Simulation(cfg).run()
    s["process_seconds"] = time.perf_counter() - t0
    s["cfg"] = cfg
    return s


def particle_steps_per_second(summary: dict) -> float:
    """Throughput of a run: particles x steps over its loop seconds."""
    return summary["n_particles"] * summary["n_steps"] / summary["wall_seconds"]


def symmetry_part(args: argparse.Namespace) -> list[str]:
    """The reduced domains against the full one, at --resolution."""
    r = args.resolution
    lines = ["## Symmetry planes\n",
             "| scene | domain | particles | steps | wall [s] | t_c [us] | peak wall pressure "
             "[MPa] | max jet [m/s] | cost full / reduced | particle-steps/s reduced / full |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for scene, reduced in (("1.2", "half"), ("none", "quarter")):
        sets = (f"scene.resolution={r}", f"scene.standoff={scene}")
        full = run(*sets, "scene.symmetry=none", preset=args.preset)
        red = run(*sets, f"scene.symmetry={reduced}", preset=args.preset)
        for name, s in (("full", full), (reduced, red)):
            ratio = full["wall_seconds"] / s["wall_seconds"]
            kept = particle_steps_per_second(s) / particle_steps_per_second(full)
            lines.append(f"| gamma = {scene} | {name} | {s['n_particles']} | {s['n_steps']} | "
                         f"{s['wall_seconds']:.1f} | {s['collapse_time'] * 1e6:.4f} | "
                         f"{s['peak_wall_pressure'] / 1e6:.1f} | {s['max_jet_speed']:.1f} | "
                         f"{ratio:.2f} | {kept:.2f} |")
        print("\n".join(lines[-2:]), flush=True)
    return lines


def radius_part(args: argparse.Namespace) -> list[str]:
    """The liquid radius R_S, at --rs-resolution."""
    rr = args.rs_resolution
    lines = ["## Liquid radius R_S\n",
             f"R0/dL = {rr}, P_inf = 5 MPa. t_RP: 2D Rayleigh-Plesset (Eq 6), r_inf = R_S.\n",
             "| R_S [R0] | t_RP [us] | t_c no wall [us] | t_c / t_RP | t_c gamma=1.2 [us] | "
             "peak wall pressure gamma=1.2 [MPa] | particles (gamma=1.2) | wall [s] |",
             "|---|---|---|---|---|---|---|---|"]
    for rs in (2.0, 3.0, 5.0, 8.0):
        free = run(f"scene.resolution={rr}", "scene.standoff=none", f"scene.liquid_radius={rs}",
                   preset=args.preset)
        t_rp = rayleigh_collapse_time(100e-6, 5e6, 1000.0, rs * 100e-6)
        row = (f"| {rs:g} | {t_rp * 1e6:.4f} | {free['collapse_time'] * 1e6:.4f} | "
               f"{free['collapse_time'] / t_rp:.4f} | ")
        if rs - 1.0 > 1.2:  # the wall at gamma = 1.2 must lie inside the liquid
            wall = run(f"scene.resolution={rr}", "scene.standoff=1.2",
                       f"scene.liquid_radius={rs}", preset=args.preset)
            row += (f"{wall['collapse_time'] * 1e6:.4f} | {wall['peak_wall_pressure'] / 1e6:.1f} "
                    f"| {wall['n_particles']} | {wall['wall_seconds']:.1f} |")
        else:
            row += "n/a (wall outside the liquid) | | | |"
        lines.append(row)
        print(lines[-1], flush=True)
    return lines


def early_part(args: argparse.Namespace) -> list[str]:
    """The automatic end against a fixed one, at --rs-resolution."""
    rr = args.rs_resolution
    lines = ["## Early stop\n",
             f"R0/dL = {rr}: `t_end = \"auto\"` (stop once the collapse is detected and the "
             "wall probe pressure's excess over P_inf has stayed below time.decay_fraction = "
             "0.1 of the peak's for time.auto_margin = 0.1 t_c) against a fixed end time of "
             "1.5 t_c.\n",
             "| scene | t_c [us] | auto end [t_c] | steps auto | steps 1.5 t_c | steps avoided "
             "| peak auto [MPa] | peak 1.5 t_c [MPa] |", "|---|---|---|---|---|---|---|---|"]
    for gamma, p_inf in ((0.6, 5e6), (1.2, 5e6), (0.0, 5e7), (1.2, 5e7)):
        sets = (f"scene.resolution={rr}", f"scene.standoff={gamma}", f"scene.p_inf={p_inf}")
        auto = run(*sets, preset=args.preset)
        tc = auto["collapse_time"]
        fixed = run(*sets, f"time.t_end={1.5 * tc!r}", preset=args.preset)
        saved = fixed["n_steps"] - auto["n_steps"]
        lines.append(f"| gamma {gamma:g}, {p_inf / 1e6:g} MPa | {tc * 1e6:.4f} | "
                     f"{auto['final_time'] / tc:.3f} | {auto['n_steps']} | {fixed['n_steps']} | "
                     f"{saved} ({saved / fixed['n_steps']:+.0%}) | "
                     f"{auto['peak_wall_pressure'] / 1e6:.1f} | "
                     f"{fixed['peak_wall_pressure'] / 1e6:.1f} |")
        print(lines[-1], flush=True)
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolution", type=int, default=40)
    ap.add_argument("--rs-resolution", type=int, default=20)
    ap.add_argument("--out", default="benchmarks/results/economy.md")
    ap.add_argument("--parts", nargs="+", choices=("symmetry", "rs", "early"),
                    default=["symmetry", "rs", "early"], help="which measurements to run")
    ap.add_argument("--preset", default=None, help='numerical preset of every case, e.g. "paper"')
    args = ap.parse_args()
    method = f" with the preset {args.preset!r}" if args.preset else " with the default method"
    lines = ["# Scene economy: symmetry, liquid radius, early stop\n",
             f"Generated by `python benchmarks/economy.py`{method}; one process, one core.\n"]

    parts = {"symmetry": symmetry_part, "rs": radius_part, "early": early_part}
    for name in args.parts:
        lines += parts[name](args) + [""]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
