"""The ``sphmpi`` command.

    sphmpi run [SCENE.toml] [--preset paper] [--set section.key=value ...] [--out DIR]
    sphmpi validate [--resolution N] [--p-inf PA] [--set ...] [--out DIR]
    sphmpi plot DIR [-o PNG]     (the picture of a run, or of each case of a campaign)
    sphmpi campaign run CAMPAIGN.toml [--ranks N] [--jobs J] [--out DIR]
    sphmpi campaign aggregate DIR
    sphmpi chart KIND ...        (sphmpi/charts/: one module per figure kind)
    sphmpi study KIND ...        (sphmpi/study/: method studies via the campaign runner)

Exit codes, the same for every command: 0 done, 2 bad input or usage,
3 numerically unstable (status "unstable" in summary.json), 4 interrupted
with a checkpoint written, 1 anything else (e.g. no collapse).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from sphmpi import __version__
from sphmpi.campaign import add_campaign_parser, cmd_campaign
from sphmpi.config import Config, ConfigError, build_config, load_config
from sphmpi.plugins import add_family_parser

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_UNSTABLE, EXIT_INTERRUPTED = 0, 1, 2, 3, 4
STATUS_EXIT = {"done": EXIT_OK, "unstable": EXIT_UNSTABLE, "interrupted": EXIT_INTERRUPTED}


class _Parser(argparse.ArgumentParser):
    """argparse with the project's exit code 2 and a one-line message."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"sphmpi: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sphmpi", description=__doc__.split("\n\n")[0])
    p.add_argument("--version", action="version", version=f"sphmpi {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="SECTION.KEY=VALUE", help="override one config key (repeatable)")
        sp.add_argument("--preset", choices=None, default=None,
                        help='numerical preset, e.g. "paper" (Lucy, alpha=1, dt=1e-10 s, '
                             'fixed shell)')
        sp.add_argument("--out", default=None, help="output directory (output.dir)")

    run = sub.add_parser("run", help="run one scene")
    run.add_argument("scene", nargs="?", default=None, help="scene TOML file")
    run.add_argument("--resume", metavar="DIR", default=None,
                     help="continue the run in DIR from its newest valid checkpoint "
                          "(on any number of ranks)")
    common(run)
    val = sub.add_parser("validate",
                         help="symmetric collapse against the 2D Rayleigh-Plesset equation")
    val.add_argument("scene", nargs="?", default=None, help="scene TOML file")
    val.add_argument("--resolution", type=int, default=None, help="R0/dL")
    val.add_argument("--p-inf", type=float, default=None, help="driving pressure [Pa]")
    common(val)
    plot = sub.add_parser("plot", help="draw run.png of a run directory, or of every "
                          "finished case of a campaign directory")
    plot.add_argument("directory", help="run directory (summary.json) or campaign directory")
    plot.add_argument("-o", "--output", default=None,
                      help="PNG to write (one run only; default DIR/run.png)")
    add_campaign_parser(sub, _Parser)
    add_family_parser(sub, "chart", "sphmpi.charts",
                      "draw a figure (PNG, plus its numbers as CSV/netCDF)", _Parser)
    add_family_parser(sub, "study", "sphmpi.study",
                      "run a method study through the campaign runner", _Parser)
    return p


def _prepare_output(cfg: Config, comm: MPI.Comm) -> Path:
    """Rank 0 creates output.dir and checks it is writable (bad input, exit 2, if not)."""
    out = Path(cfg.output.dir)
    error = None
    if comm.Get_rank() == 0:
        try:
            out.mkdir(parents=True, exist_ok=True)
            probe = out / f".write-test-{os.getpid()}"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            error = (f"output.dir = '{out}' is not writable ({exc.strerror}); "
                     "choose another directory with --out")
    error = comm.bcast(error, root=0)
    if error:
        raise ConfigError(error)
    return out


def _progress(log: Any):
    def report(state: Any, end_time: float, wall: float) -> None:
        rate = state.step / wall if wall > 0 else 0.0
        frac = min(state.time / end_time, 1.0) if end_time > 0 else 0.0
        eta = wall * (1.0 - frac) / frac if frac > 0 else math.inf
        log.info(f"t = {state.time * 1e6:.4f} us ({100 * frac:.0f}% of "
                 f"{end_time * 1e6:.3f} us), step {state.step}, {rate:.0f} steps/s, "
                 f"ETA {eta:.0f} s")
    return report


def _warn_if_oversubscribed(comm: MPI.Comm, log: Any) -> None:
    """One warning (rank 0) if a node runs more ranks than it has cores (collective)."""
    from sphmpi.parallel.slabs import ranks_and_cores_on_node

    ranks, cores = ranks_and_cores_on_node(comm)
    if ranks > cores and comm.Get_rank() == 0:
        log.warning(f"{ranks} ranks share {cores} core(s) on this node: MPI waits by "
                    "spinning, so a waiting rank takes the core of a working one (3 ranks "
                    "on 2 cores ran 15-18x slower than 2, docs/design-notes.md, 'Parallel "
                    "decomposition and load balance'); use at "
                    f"most {cores} rank(s) per node")


def run_scene(cfg: Config, log: Any, checkpoint: Any = None) -> tuple[dict, Any]:
    """Run ``cfg`` (from ``checkpoint`` if given) and write timeseries.nc,
    snapshots and (last) summary.json; an interrupted run writes a checkpoint only."""
    from sphmpi.io import SnapshotWriter, mirror_fields, write_summary, write_timeseries
    from sphmpi.memory import check_memory
    from sphmpi.physics.eos import liquid_pressures
    from sphmpi.solver import Simulation

    comm = MPI.COMM_WORLD
    root = comm.Get_rank() == 0
    check_memory(cfg, comm)  # a scene that cannot fit is refused before anything is built
    out = _prepare_output(cfg, comm)
    t0 = time.perf_counter()
    sim = Simulation(cfg, comm, checkpoint=checkpoint)
    if checkpoint is not None:
        log.info(f"resumed from {checkpoint.path} at step {sim.state.step}, "
                 f"t = {sim.state.time:.4e} s")

    def request_stop(signum: int, frame: Any) -> None:
        sim.stop_requested = True  # acted on at the next output step, on every rank

    signal.signal(signal.SIGTERM, request_stop)
    _warn_if_oversubscribed(comm, log)
    log.info(f"{sim.n_particles} particles ({sim.n_liquid} liquid) on {comm.Get_size()} "
             f"rank(s), dL = {cfg.dl:.3e} m, h = {cfg.h:.3e} m, kernel {cfg.sph.kernel}, "
             f"boundary {cfg.scene.boundary}, standoff {cfg.scene.standoff}; set-up "
             f"{time.perf_counter() - t0:.1f} s")
    writer = SnapshotWriter(out) if cfg.output.snapshot_every and root else None

    def snapshot(s: Simulation) -> None:
        ps, n = s.ps, s.ps.n_local
        # p of owned particles is that of the predicted density; recompute from rho
        fields = {"x": ps.x[:n], "y": ps.y[:n], "vx": ps.vx[:n], "vy": ps.vy[:n],
                  "density": ps.rho[:n],
                  "pressure": liquid_pressures(ps.rho[:n], cfg.sph.rho0, s.b, s.p_min),
                  "kind": ps.kind[:n], "id": ps.pid[:n]}
        if s.geo.refined:  # two resolution levels: each particle's smoothing length
            fields["h"] = cfg.h * 2.0 ** ps.level[:n]
        parts = comm.gather(fields, root=0)
        if writer:
            whole = {k: np.concatenate([p[k] for p in parts]) for k in fields}
            order = np.argsort(whole["id"])
            whole = {k: v[order] for k, v in whole.items()}
            if cfg.output.snapshot_mirror:
                whole = mirror_fields(whole, cfg.mirror_planes)
            writer.write(s.state.step, s.state.time, whole)

    try:
        summary = sim.run(progress=_progress(log),
                          snapshot=snapshot if cfg.output.snapshot_every else None)
    finally:
        sim.domain.close()
    if writer:
        writer.close()
    summary["config"] = cfg.to_dict()
    if root and summary["status"] != "interrupted":
        attrs = {"sphmpi_version": __version__, "title": "sphmpi cavity collapse time series"}
        write_timeseries(out / "timeseries.nc", sim.series_arrays(), cfg.to_dict(), attrs,
                         sim.wall_line_arrays())
        write_summary(out / "summary.json", summary)  # last: its presence means complete
    return summary, sim


def _report(summary: dict, log: Any) -> int:
    st = summary["status"]
    if MPI.COMM_WORLD.Get_rank() != 0:
        return STATUS_EXIT.get(st, EXIT_ERROR)
    if st == "done" and summary["message"]:
        log.info(f"done: {summary['message']}")
    elif st == "done":
        log.info(f"done: t_c = {summary['collapse_time'] * 1e6:.4f} us "
                 f"(Rayleigh-Plesset {summary['rayleigh_plesset_collapse_time'] * 1e6:.4f} us), "
                 f"peak wall pressure {summary['peak_wall_pressure'] / 1e6:.1f} MPa at "
                 f"{summary['peak_wall_pressure_time'] * 1e6:.4f} us, max jet speed "
                 f"{summary['max_jet_speed']:.1f} m/s; {summary['n_steps']} steps in "
                 f"{summary['wall_seconds']:.1f} s "
                 f"({summary['particle_steps_per_second']:.3g} particle-steps/s)")
    elif st == "interrupted":
        log.warning(summary["message"])
    else:
        log.error(f"{st}: {summary['message']}")
    if summary.get("timing") and summary["wall_seconds"] > 0:
        log.info(timing_line(summary["timing"], summary["wall_seconds"]))
    return STATUS_EXIT.get(st, EXIT_ERROR)


def timing_line(timing: dict[str, dict[str, float]], wall_seconds: float) -> str:
    """One log line of summary.json's "timing": each phase's largest time over the
    ranks and its share of the loop, biggest first; the smallest when it differs
    by more than 10% (a rank that waited)."""
    parts = []
    for name, t in sorted(timing.items(), key=lambda kv: -kv[1]["max"]):
        if t["max"] < 5e-3 * wall_seconds:
            continue
        spread = f" (min {t['min']:.2f})" if t["min"] < 0.9 * t["max"] else ""
        parts.append(f"{name} {t['max']:.2f} s{spread} {100 * t['max'] / wall_seconds:.0f}%")
    return f"time per phase, max over ranks: {', '.join(parts)}"


def cmd_run(args: argparse.Namespace, log: Any) -> int:
    if args.resume is None:
        summary, _ = run_scene(_load(args), log)
        return _report(summary, log)
    if args.scene or args.overrides or args.preset or args.out:
        raise ConfigError("--resume DIR continues the run with its own settings: "
                          "give no scene file, --set, --preset or --out with it")
    from sphmpi.io.checkpoint import CheckpointError, newest_valid_checkpoint

    try:
        ck = newest_valid_checkpoint(Path(args.resume), warn=log.warning)
    except CheckpointError as exc:
        raise ConfigError(str(exc)) from None
    layers = tomllib.loads(ck.config_toml)
    layers["output"]["dir"] = args.resume
    summary, _ = run_scene(build_config(layers), log, checkpoint=ck)
    return _report(summary, log)


def cmd_validate(args: argparse.Namespace, log: Any) -> int:
    from sphmpi.diagnostics.rayleigh_plesset import symmetric_collapse_errors
    from sphmpi.io import write_summary

    # only t_c and R_eq(t < t_c) are compared, so stop soon after the collapse
    fixed: dict[str, dict[str, Any]] = {"scene": {"standoff": "none"},
                                        "time": {"auto_margin": 0.05}}
    if args.resolution is not None:
        fixed["scene"]["resolution"] = args.resolution
    if args.p_inf is not None:
        fixed["scene"]["p_inf"] = args.p_inf
    if args.out is None:
        fixed["output"] = {"dir": "validate"}
    cfg = _load(args, extra=fixed)
    summary, sim = run_scene(cfg, log)
    if summary["status"] != "done":
        return _report(summary, log)
    s = cfg.scene
    series = sim.series_arrays()
    geometry = "spherical" if cfg.axisymmetric else "planar"
    errors = symmetric_collapse_errors(s.cavity_radius, s.p_inf, cfg.sph.rho0,
                                       cfg.rayleigh_plesset_r_inf, summary["collapse_time"],
                                       series["time"], series["equivalent_radius"],
                                       geometry=geometry)
    t_rp, tc_err = errors["rayleigh_plesset_collapse_time"], errors["collapse_time_relative_error"]
    rms = errors["radius_rms_error"]
    result = {"collapse_time": summary["collapse_time"], **errors,
              "resolution": s.resolution, "p_inf": s.p_inf, "kernel": cfg.sph.kernel,
              "alpha": cfg.sph.alpha, "boundary": s.boundary,
              "liquid_radius": s.liquid_radius, "wall_seconds": summary["wall_seconds"]}
    if MPI.COMM_WORLD.Get_rank() == 0:
        write_summary(Path(cfg.output.dir) / "validation.json", result)
    equation = "the spherical equation" if cfg.axisymmetric else "Eq 6"
    r_inf = "inf" if math.isinf(cfg.rayleigh_plesset_r_inf) else f"{s.liquid_radius} R0"
    log.info(f"validate: t_c = {summary['collapse_time'] * 1e6:.4f} us, Rayleigh-Plesset "
             f"({equation}, r_inf = {r_inf}) {t_rp * 1e6:.4f} us: relative "
             f"error {100 * tc_err:+.2f}%; RMS error of R_eq/R0 over t < t_c: {rms:.4f}")
    return EXIT_OK


def cmd_plot(args: argparse.Namespace, log: Any) -> int:
    from sphmpi.charts.run_picture import plot_directory

    for path in plot_directory(args.directory, args.output):
        print(path)
    return EXIT_OK


def _load(args: argparse.Namespace, extra: dict | None = None) -> Config:
    extra = dict(extra or {})
    if args.out is not None:
        extra["output"] = {**extra.get("output", {}), "dir": args.out}
    return load_config(args.scene, overrides=args.overrides, preset=args.preset, extra=extra)


def main(argv: list[str] | None = None) -> int:
    from sphmpi.log import ensure_mpi, get_logger

    args = _parser().parse_args(argv)
    if args.command in ("run", "validate"):
        from sphmpi.numerics.jit_startup import start_numba

        ensure_mpi()
        start_numba()
    log = get_logger()
    commands = {"run": cmd_run, "validate": cmd_validate, "campaign": cmd_campaign,
                "plot": cmd_plot}
    try:
        if args.command in ("chart", "study"):
            return args.family_module.run(args, log)
        return commands[args.command](args, log)
    except ConfigError as exc:
        # every rank reads the same input, so every rank stops here; rank 0 says why
        if not MPI.Is_initialized() or MPI.COMM_WORLD.Get_rank() == 0:
            print(f"sphmpi: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        # the reader of stdout left (e.g. `sphmpi campaign run C --dry-run | head`): no
        # traceback, the rest of the output to /dev/null, exit 1 (Python's advice)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_ERROR
    except BaseException as exc:  # noqa: BLE001 - any failure must stop every rank
        log.error(f"{type(exc).__name__}: {exc}", exc_info=not isinstance(exc, KeyboardInterrupt))
        for h in log.handlers:
            h.flush()
        if MPI.Is_initialized() and MPI.COMM_WORLD.Get_size() > 1:
            # the other ranks may be waiting in a collective: end the whole job now,
            # after a moment for mpiexec to forward the message (on a loaded machine
            # the abort's teardown could drop this rank's last stderr lines: 1 of 4
            # runs of tests/test_mpi.py's fault test on a loaded machine)
            time.sleep(0.2)
            MPI.COMM_WORLD.Abort(EXIT_ERROR)
        return EXIT_ERROR


def entry() -> None:
    """The ``sphmpi`` command (console script, ``python -m sphmpi.cli``): :func:`main`.

    After ``run`` and ``validate``, whose outputs are all written and closed by then
    (atomic renames, summary.json last), the process ends without the interpreter's
    teardown of its modules (numba, llvmlite, numpy), which takes ~0.16 s per
    process, a sixth of a small campaign case (docs/design-notes.md, 'Start-up cost'): the logs
    are flushed, MPI finalised, then ``os._exit``. Other commands exit as usual."""
    code = main()
    if sys.argv[1:2] not in (["run"], ["validate"]):
        sys.exit(code)
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    if MPI.Is_initialized() and not MPI.Is_finalized():
        MPI.Finalize()
    os._exit(code)


if __name__ == "__main__":
    entry()
