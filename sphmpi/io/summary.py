"""JSON run summary (``summary.json``): key results of one run, with the units of its
numbers under "units".

Written atomically, indented by 2, keys sorted (stable diffs between runs).
JSON has no NaN or infinity, so non-finite floats (e.g. a collapse time
that was never reached) are written as ``null`` and read back as ``None``.
numpy scalars and arrays are converted to Python numbers and lists.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import PurePath
from typing import Any, Mapping

import numpy as np

from .atomic import atomic_write_text

__all__ = ["SUMMARY_UNITS", "write_summary", "read_summary"]

#: the units (UDUNITS strings, as in the netCDF files) of summary.json's numbers, written
#: into it as "units" (sphmpi.run.recorder) so that the file says what its numbers are;
#: "timing" and "wait_seconds" hold seconds, "work_shares" fractions of the work
SUMMARY_UNITS: dict[str, str] = {
    "collapse_time": "s", "max_jet_speed": "m s-1",
    "min_liquid_pressure": "Pa", "min_liquid_pressure_time": "s",
    "peak_wall_pressure": "Pa", "peak_wall_pressure_time": "s", "wall_impulse": "Pa s",
    "peak_wall_force": "N m-1", "peak_wall_force_time": "s", "last_loud_time": "s",
    "rayleigh_plesset_collapse_time": "s", "n_particles": "1", "n_liquid": "1",
    "n_steps": "1", "n_neighbour_builds": "1", "wall_seconds": "s",
    "total_wall_seconds": "s", "particle_steps_per_second": "s-1", "ranks": "1",
    "n_rebalances": "1", "work_shares": "1", "wait_seconds": "s", "comm_seconds": "s",
    "timing": "s", "final_time": "s", "first_step_done_after": "s"}


def _jsonable(value: Any, where: str) -> Any:
    """Recursively convert ``value`` to plain JSON types, NaN/inf -> None."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"summary key {k!r} at {where or 'top level'} must be a str")
            out[k] = _jsonable(v, f"{where}.{k}" if where else k)
        return out
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, f"{where}[{i}]") for i, v in enumerate(value)]
    raise TypeError(f"summary value at '{where}' of type {type(value).__name__} "
                    "is not JSON serialisable")


def write_summary(path: str | os.PathLike[str], summary: Mapping[str, Any]) -> None:
    """Write the run summary as JSON, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination ``.json`` file; its directory must exist.
    summary : mapping
        str -> JSON-like values (numbers in SI units, strings, lists,
        nested mappings, numpy scalars/arrays). Non-finite floats are
        written as ``null``.

    Raises
    ------
    TypeError
        A key is not a str or a value cannot be represented in JSON.
    """
    text = json.dumps(_jsonable(summary, ""), indent=2, sort_keys=True, allow_nan=False)
    atomic_write_text(path, text + "\n")


def read_summary(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a summary written by :func:`write_summary`.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.json`` file.

    Returns
    -------
    dict
        The summary; values that were NaN or infinite are ``None``.
    """
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    if not isinstance(data, dict):
        raise ValueError(f"summary file '{path}' does not hold a JSON object")
    return data
