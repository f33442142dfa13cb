"""The symmetry identity of the wall load, for each wall model.

At gamma = 0 the half cavity on a flat free-slip wall is the free cavity cut in
half: the wall probe must read what the free collapse's centre probe reads. This
runs, at each resolution and driving pressure, the free collapse and the gamma = 0
collapse on each wall model (default method otherwise, one rank each, two at a
time), and writes the table of peak wall pressure, wall impulse, peak wall force
and collapse time against the free collapse's.

    python benchmarks/wall_identity.py --runs out/wall_identity \
        --out benchmarks/results/wall_identity.md

Runs already complete in --runs (a summary.json) are reused, so an interrupted
benchmark resumes, and the table shows every run in --runs: a finer resolution can be
added for some walls alone, e.g. ``--resolution 160 --p-inf 5e6 --walls adami``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

WALLS = ("mirror", "adami", "dynamic")
MEASURES = (("peak_wall_pressure", 1e-6, "MPa"), ("wall_impulse", 1.0, "Pa s"),
            ("peak_wall_force", 1e-3, "kN/m"), ("collapse_time", 1e6, "us"))


def case_dir(runs: Path, resolution: int, p_inf: float, label: str) -> Path:
    return runs / f"r{resolution}_p{p_inf:g}_{label}"


def run_case(runs: Path, resolution: int, p_inf: float, label: str) -> Path:
    """One run (skipped if complete): label "free" or a wall model at gamma = 0."""
    out = case_dir(runs, resolution, p_inf, label)
    if (out / "summary.json").exists():
        return out
    scene = ["scene.standoff=none"] if label == "free" else ["scene.standoff=0",
                                                             f"sph.wall={label}"]
    args = [sys.executable, "-m", "sphmpi.cli", "run", "--out", str(out)]
    for s in [f"scene.resolution={resolution}", f"scene.p_inf={p_inf}", *scene]:
        args += ["--set", s]
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(f"{out}.log", "w") as log:
        subprocess.run(args, stdout=log, stderr=subprocess.STDOUT, check=False)
    return out


def table(runs: Path, resolutions: list[int], pressures: list[float]) -> str:
    lines = ["# Symmetry identity of the wall load (gamma = 0 against the free collapse)", "",
             "Written by `benchmarks/wall_identity.py`: each wall model at gamma = 0 against",
             "the free collapse's centre probe and plane y = 0, default method otherwise,",
             "one rank per run. Relative deviations in brackets; the target is a peak",
             "within 10% and an impulse within 5%.", "",
             "| R0/dL | P_inf [MPa] | wall | status | " + " | ".join(
                 f"{name} [{unit}]" for name, _, unit in MEASURES) + " |",
             "|---|---|---|---|" + "---|" * len(MEASURES)]
    for res in resolutions:
        for p in pressures:
            free = _summary(case_dir(runs, res, p, "free"))
            for label in ("free", *WALLS):
                s = _summary(case_dir(runs, res, p, label))
                if s is None:
                    continue
                cells = []
                for name, scale, _ in MEASURES:
                    v = s.get(name)
                    text = "n/a" if v is None else f"{v * scale:.4g}"
                    if label != "free" and free and v is not None and free.get(name):
                        text += f" ({v / free[name] - 1:+.1%})"
                    cells.append(text)
                lines.append(f"| {res} | {p / 1e6:g} | {label} | {s['status']} | "
                             + " | ".join(cells) + " |")
    summaries = [_summary(case_dir(runs, r, p, label))
                 for r in resolutions for p in pressures for label in ("free", *WALLS)]
    commits = sorted({str(s.get("git_commit")) for s in summaries if s is not None})
    lines += ["", f"Runs of sphmpi commit(s): {', '.join(commits)}."]
    return "\n".join(lines) + "\n"


def _summary(path: Path) -> dict | None:
    f = path / "summary.json"
    return json.loads(f.read_text()) if f.exists() else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("out/wall_identity"))
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/wall_identity.md"))
    ap.add_argument("--resolution", type=int, nargs="+", default=[40, 80])
    ap.add_argument("--p-inf", type=float, nargs="+", default=[5e6, 5e7])
    ap.add_argument("--walls", nargs="+", choices=WALLS, default=list(WALLS),
                    help="the wall models to run (the table shows every run present)")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    cases = [(r, p, label) for r in a.resolution for p in a.p_inf
             for label in ("free", *a.walls)]
    with ThreadPoolExecutor(a.jobs) as pool:
        list(pool.map(lambda c: run_case(a.runs, *c), cases))
    present = [d.name.split("_") for d in a.runs.glob("r*_p*_*") if (d / "summary.json").exists()]
    text = table(a.runs, sorted({int(r[1:]) for r, _, _ in present}),
                 sorted({float(p[1:]) for _, p, _ in present}))
    a.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
