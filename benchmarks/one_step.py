"""This checkout's whole runs against another checkout's, side by side in one run.

Each repeat runs every case once with this tree and once with the other (``--against
DIR``: a checkout of another commit, put first on PYTHONPATH with the same venv),
alternating, so that the host's noise hits both; the table reports medians of the
loop seconds (summary.json ``wall_seconds``) and of the whole process, their ratio
(this / other) and the median of the repeats' ratios, and whether all runs agree in
steps, collapse time, peak wall pressure and wall impulse (on two ranks the default
``parallel.balance = "time"`` cuts the slabs by measured speeds, so two runs of one tree
may differ by round-off there). The cases:

- ``paper``: the paper's method (``--preset paper``), gamma = 1.2, 5 MPa, R_S = 4 R0,
  R0/dL 40, full domain, 2000 steps of 1e-10 s (benchmarks/lammps_bench.py's scene);
- ``default``: ``sphmpi run`` with every default (the scene ``make run`` runs);
- ``paper_small``: ``paper`` at R0/dL 5 (~800 particles), where the step's fixed cost
  (the interpreter, numba's dispatch, MPI) outweighs its kernels' work.

Usage:

    python benchmarks/one_step.py --against DIR [--repeats 5] [--ranks 1 2]
        [--cases paper default] [--out benchmarks/results/one_step.md]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
HERE = Path(__file__).resolve().parent.parent
#: case -> (preset, settings)
CASES = {
    "paper": ("paper", ["scene.standoff=1.2", "scene.p_inf=5e6", "scene.liquid_radius=4.0",
                        "scene.symmetry=none", "scene.resolution=40",
                        f"time.t_end={1999.5e-10:.17g}"]),
    "default": (None, []),
    # the same at R0/dL 5 (~800 particles): what a step costs besides its kernels' work
    "paper_small": ("paper", ["scene.standoff=1.2", "scene.p_inf=5e6",
                              "scene.liquid_radius=4.0", "scene.symmetry=none",
                              "scene.resolution=5", f"time.t_end={1999.5e-10:.17g}"]),
}
#: summary.json values two runs must share to count as the same run
AGREE = ("n_steps", "collapse_time", "peak_wall_pressure", "wall_impulse")


def git_commit(tree: Path) -> str:
    """The commit checked out in ``tree`` (with "+" if its tracked files differ)."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(tree), *args], capture_output=True,
                              text=True).stdout.strip()
    return git("rev-parse", "--short", "HEAD") + ("+" if git("status", "--porcelain",
                                                             "-uno") else "")


def run_case(tree: Path, case: str, ranks: int, work: Path) -> dict:
    """One ``mpiexec -n ranks sphmpi run`` of ``case`` with ``tree``'s sphmpi: loop and
    process seconds [s] and the AGREE values."""
    preset, sets = CASES[case]
    out = work / "run"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [str(BIN / "mpiexec"), "-n", str(ranks), sys.executable, "-c",
           "import sys; from sphmpi.cli import main; sys.exit(main())", "run", "--out",
           str(out)]
    if preset:
        cmd += ["--preset", preset]
    for s in sets:
        cmd += ["--set", s]
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=work)
    wall = time.perf_counter() - t0
    summary_file = out / "summary.json"
    if not summary_file.exists():
        raise RuntimeError(f"{tree}: {case} failed (exit {proc.returncode}): "
                           f"{proc.stderr[-2000:]}")
    summary = json.loads(summary_file.read_text())
    return {"loop": float(summary["wall_seconds"]), "process": wall,
            **{k: summary.get(k) for k in AGREE}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", required=True, type=Path, help="the other checkout")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--cases", nargs="+", default=["paper", "default"], choices=list(CASES))
    ap.add_argument("--out", default="benchmarks/results/one_step.md")
    args = ap.parse_args()
    trees = {"this": HERE, "other": args.against.resolve()}
    load_start = os.getloadavg()[0]
    started = time.strftime("%Y-%m-%d %H:%M")
    runs: dict[tuple[str, int, str], list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for case in args.cases:  # a warm numba cache for every tree and case
            for tree in trees.values():
                run_case(tree, case, 1, work)
        for rep in range(args.repeats):
            for case in args.cases:
                for ranks in args.ranks:
                    for name, tree in trees.items():
                        r = run_case(tree, case, ranks, work)
                        runs.setdefault((case, ranks, name), []).append(r)
                        print(f"repeat {rep + 1}: {case} {ranks} rank(s) {name}: loop "
                              f"{r['loop']:.3f} s, process {r['process']:.3f} s",
                              flush=True)
    lines = [
        "# Whole runs, this tree against another, side by side",
        "",
        f"Written by `python benchmarks/one_step.py --against DIR --repeats {args.repeats}`, "
        f"started {started}; {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, load average {load_start:.2f} at the start and "
        f"{os.getloadavg()[0]:.2f} at the end. This tree: {git_commit(trees['this'])}; "
        f"the other: {git_commit(trees['other'])}. Medians of {args.repeats} alternating "
        "repeats; loop = summary.json `wall_seconds`, process = the whole `mpiexec` command.",
        "",
        "| case | ranks | loop this [s] | loop other [s] | loop this / other | "
        "median of the repeats' loop ratios | process this [s] | process other [s] | "
        "process this / other | same run |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case in args.cases:
        for ranks in args.ranks:
            a, b = runs[(case, ranks, "this")], runs[(case, ranks, "other")]
            la, lb = (statistics.median(r["loop"] for r in x) for x in (a, b))
            pa, pb = (statistics.median(r["process"] for r in x) for x in (a, b))
            paired = statistics.median(x["loop"] / y["loop"] for x, y in zip(a, b))
            same = all(r[k] == a[0][k] for r in a + b for k in AGREE)
            lines.append(f"| {case} | {ranks} | {la:.3f} | {lb:.3f} | **{la / lb:.3f}** | "
                         f"{paired:.3f} | {pa:.3f} | {pb:.3f} | {pa / pb:.3f} | "
                         f"{'yes' if same else 'no'} |")
    lines += ["", "All loops [s]: " + json.dumps(
        {f"{c} {n} {t}": [round(r["loop"], 3) for r in v] for (c, n, t), v in runs.items()})]
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
