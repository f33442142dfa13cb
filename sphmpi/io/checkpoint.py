"""Checkpoints: the complete state of a run in one HDF5 file.

Layout of ``ckpt_<step:09d>.h5``:

- ``particles/<name>``: every owned particle array (all ranks, concatenated
  in rank order and, within a rank, in storage order), float64 or int;
- ``rank_counts``: owned particles per rank, so a resume on the same number
  of ranks restores each rank's particles in the same order (bit-exact);
- ``cuts``: the slab boundaries;
- ``series/<name>``: the diagnostics recorded so far;
- attributes: ``state`` (JSON of the scalar run state: step, time, dt, ...),
  ``config_toml`` (the fully resolved config), ``checksum`` (SHA-256 over
  every dataset, so a truncated or corrupted file is detected).

Files are written through :func:`sphmpi.io.atomic.atomic_path`, and only the
newest ``keep`` are kept. :func:`newest_valid_checkpoint` returns the newest
file that opens and whose checksum matches, saying why it skipped others.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from sphmpi.io.atomic import atomic_path

CHECKPOINT_DIR = "checkpoints"


class CheckpointError(RuntimeError):
    """A checkpoint cannot be used (missing, corrupt, truncated)."""


@dataclass
class Checkpoint:
    """Contents of one checkpoint (SI units, see the module docstring)."""

    particles: dict[str, np.ndarray]
    rank_counts: np.ndarray
    cuts: np.ndarray
    series: dict[str, np.ndarray]
    state: dict[str, Any]
    config_toml: str
    path: Path | None = None


def _checksum(groups: dict[str, dict[str, np.ndarray]]) -> str:
    h = hashlib.sha256()
    for gname in sorted(groups):
        for name in sorted(groups[gname]):
            a = np.ascontiguousarray(groups[gname][name])
            h.update(f"{gname}/{name}:{a.dtype.str}:{a.shape}".encode())
            h.update(a.tobytes())
    return h.hexdigest()


def checkpoint_path(out_dir: Path, step: int) -> Path:
    return Path(out_dir) / CHECKPOINT_DIR / f"ckpt_{step:09d}.h5"


def write_checkpoint(out_dir: Path, ckpt: Checkpoint, keep: int = 2) -> Path:
    """Write ``ckpt`` atomically; delete all but the newest ``keep`` checkpoints."""
    path = checkpoint_path(out_dir, int(ckpt.state["step"]))
    path.parent.mkdir(parents=True, exist_ok=True)
    groups = {"particles": ckpt.particles, "series": ckpt.series,
              "meta": {"rank_counts": ckpt.rank_counts, "cuts": ckpt.cuts}}
    import h5py  # here, not at the top: a run that writes none does not need it (~50 ms)

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            for gname, arrays in groups.items():
                g = f.create_group(gname)
                for name, a in arrays.items():
                    g.create_dataset(name, data=np.asarray(a))
            f.attrs["state"] = json.dumps(ckpt.state)
            f.attrs["config_toml"] = ckpt.config_toml
            f.attrs["checksum"] = _checksum(groups)
    for old in list_checkpoints(out_dir)[:-keep]:
        old.unlink(missing_ok=True)
    return path


def list_checkpoints(out_dir: Path) -> list[Path]:
    """Checkpoint files of ``out_dir``, oldest first."""
    return sorted((Path(out_dir) / CHECKPOINT_DIR).glob("ckpt_*.h5"))


def read_checkpoint(path: Path) -> Checkpoint:
    """Read and verify one checkpoint; CheckpointError if it is unusable."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            groups = {g: {k: f[g][k][()] for k in f[g]} for g in ("particles", "series", "meta")}
            state = json.loads(f.attrs["state"])
            config_toml = str(f.attrs["config_toml"])
            checksum = str(f.attrs["checksum"])
    except (OSError, KeyError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} is unreadable ({exc})") from None
    if _checksum(groups) != checksum:
        raise CheckpointError(f"checkpoint {path} is corrupt (checksum mismatch)")
    return Checkpoint(groups["particles"], groups["meta"]["rank_counts"],
                      groups["meta"]["cuts"], groups["series"], state, config_toml, Path(path))


def newest_valid_checkpoint(out_dir: Path, warn: Callable[[str], None] = print) -> Checkpoint:
    """The newest usable checkpoint of ``out_dir``; earlier ones if newer are corrupt."""
    paths = list_checkpoints(out_dir)
    if not paths:
        raise CheckpointError(f"no checkpoint in {Path(out_dir) / CHECKPOINT_DIR}: "
                              "run with output.checkpoint_every > 0 to write some")
    for path in reversed(paths):
        try:
            return read_checkpoint(path)
        except CheckpointError as exc:
            warn(f"{exc}; trying the previous one")
    raise CheckpointError(f"no valid checkpoint in {Path(out_dir) / CHECKPOINT_DIR}")
