"""Is a case's output complete and valid? The one rule shared by the runner,
the aggregation and the Snakemake workflow.

A case directory ``cases/<name>-<id>`` is **complete** iff

1. ``summary.json`` exists and parses (the solver writes it last, atomically,
   so its presence means the run finished),
2. the configuration it records equals the case's (every key except
   ``output.dir`` and ``output.progress_seconds``),
3. ``timeseries.nc`` opens with xarray and has ``time`` and
   ``wall_probe_pressure``,
4. its ``status`` is ``"done"``.

Anything else gets a status saying why: ``missing`` (never run), ``failed``
(the run ended without a summary: crash, bad exit code), ``incomplete``
(killed in flight, unreadable files), ``stale`` (results of other settings),
or the solver's own status (``unstable``, ``no_collapse``, ...).

A case whose run finished with ``unstable`` or ``no_collapse`` is **settled**:
those are verdicts on the method (the same settings give them again), not
failures of the run, so the runner does not re-run it unless asked
(``sphmpi campaign run --retry``).

An unstable run can still have **measured its collapse** (``collapse_measured``):
if it went unstable after its collapse time and after the last time its probe
pressure was loud (``last_loud_time``: the excess over P_inf at least
``time.decay_fraction`` of the peak's, the quiet the automatic end waits for),
its collapse time, peak wall pressure and jet speed are those of the collapse,
and the instability came later (typically in the rebound). The cube keeps them,
with the status ``unstable`` and the ``instability_time``.
"""

from __future__ import annotations

import json
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sphmpi.io import read_summary

from .spec import Case

__all__ = ["GOOD", "SETTLED", "CaseCheck", "RUNNER_FILE", "check_case", "collapse_measured",
           "instability_reason", "instability_time", "last_error_line", "summary_number"]

#: the one status of a complete, valid case
GOOD = "done"
#: the solver's verdicts on a method: finished runs that the runner does not repeat
SETTLED = ("unstable", "no_collapse")
#: serialises the HDF5 (netCDF4, h5py) calls of the threads of one process
HDF5_LOCK = threading.Lock()
#: written by the campaign runner into the case directory after the run
RUNNER_FILE = "runner.json"


@dataclass
class CaseCheck:
    """What a case directory holds.

    Attributes
    ----------
    status : str
        ``done`` or why not (see module doc).
    message : str
        Human-readable reason ("" when done).
    summary : dict or None
        The parsed ``summary.json`` if it parsed and matched the case.
    """

    status: str
    message: str = ""
    summary: dict[str, Any] | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """True iff the case is complete and valid."""
        return self.status == GOOD

    @property
    def settled(self) -> bool:
        """True iff the case is complete, or its run finished with a verdict on the method
        (SETTLED, with a valid summary and time series): re-running would repeat it."""
        return self.ok or (self.status in SETTLED and self.summary is not None)


def last_error_line(log_path: Path, limit: int = 300) -> str:
    """The most telling line of a run log: the last ERROR line, else the last line.

    Parameters
    ----------
    log_path : pathlib.Path
        A ``run.log`` (stdout and stderr of the run).
    limit : int
        Longest returned text [characters].

    Returns
    -------
    str
        "" if the log is missing or empty.
    """
    try:
        lines = [ln.strip() for ln in log_path.read_text(errors="replace").splitlines()
                 if ln.strip()]
    except OSError:
        return ""
    errors = [ln for ln in lines if "ERROR" in ln or "error:" in ln or "Error" in ln]
    line = (errors or lines or [""])[-1]
    return line if len(line) <= limit else line[:limit - 3] + "..."


def instability_reason(summary: dict[str, Any] | None) -> str:
    """The detector's reason of an unstable run, ``summary["instability"]["reason"]``.

    Parameters
    ----------
    summary : dict or None
        A parsed ``summary.json``.

    Returns
    -------
    str
        E.g. ``"density_bounds"``; "" when the summary has no such entry.
    """
    inst = summary.get("instability") if isinstance(summary, dict) else None
    reason = inst.get("reason") if isinstance(inst, dict) else None
    return str(reason) if reason else ""


def summary_number(summary: dict[str, Any] | None, key: str) -> float:
    """``summary[key]`` as a float; NaN if absent, null or not a number."""
    v = summary.get(key) if isinstance(summary, dict) else None
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def instability_time(summary: dict[str, Any] | None) -> float:
    """When the detector stopped an unstable run, ``summary["instability"]["time"]``
    [s]; NaN when the summary has no such entry."""
    return summary_number(summary.get("instability") if isinstance(summary, dict) else None,
                          "time")


def collapse_measured(summary: dict[str, Any] | None) -> bool:
    """True if an unstable run went unstable only after its collapse was measured
    (see the module doc): its collapse time is finite, and its instability time is
    later than both the collapse time and ``last_loud_time``.

    Parameters
    ----------
    summary : dict or None
        A parsed ``summary.json`` (one without ``last_loud_time``, from an older
        solver, never counts).

    Returns
    -------
    bool
        False for any other status.
    """
    if not isinstance(summary, dict) or summary.get("status") != "unstable":
        return False
    t_c, loud = summary_number(summary, "collapse_time"), summary_number(summary,
                                                                          "last_loud_time")
    t_u = instability_time(summary)
    return all(map(math.isfinite, (t_c, loud, t_u))) and t_u > max(t_c, loud)


def _runner_record(case_dir: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((case_dir / RUNNER_FILE).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def check_case(case: Case, case_dir: Path) -> CaseCheck:
    """Check the output of ``case`` in ``case_dir`` (see the module doc for the rules).

    Parameters
    ----------
    case : Case
        The case the directory should hold.
    case_dir : pathlib.Path
        Its directory.

    Returns
    -------
    CaseCheck
    """
    if not case_dir.is_dir():
        return CaseCheck("missing", "not run yet")
    summary_path = case_dir / "summary.json"
    if not summary_path.exists():
        rec = _runner_record(case_dir)
        why = last_error_line(case_dir / "run.log")
        if rec is not None and rec.get("returncode", 0) != 0:
            rc = rec.get("returncode")
            how = f"killed by signal {-rc}" if isinstance(rc, int) and rc < 0 else f"exit code {rc}"
            return CaseCheck("failed", f"sphmpi run ended with {how} and no summary.json"
                                       + (f": {why}" if why else ""))
        return CaseCheck("incomplete", "no summary.json (the run did not finish)"
                                       + (f"; last log line: {why}" if why else ""))
    try:
        summary = read_summary(summary_path)
    except (OSError, ValueError) as exc:
        return CaseCheck("incomplete", f"summary.json is unreadable: {exc}")
    config = summary.get("config")
    if not isinstance(config, dict):
        return CaseCheck("incomplete", "summary.json has no 'config' table")
    diff = case.matches(config)
    if diff:
        return CaseCheck("stale", f"results are for other settings: {diff}")
    try:
        import xarray as xr

        # HDF5 as built into the pip wheels is not thread-safe, and the campaign runner
        # checks finished cases from its worker threads: concurrent opens segfaulted
        with HDF5_LOCK, xr.open_dataset(case_dir / "timeseries.nc", engine="netcdf4") as ds:
            missing = [v for v in ("time", "wall_probe_pressure") if v not in ds.variables]
    except (OSError, ValueError, RuntimeError, KeyError) as exc:
        return CaseCheck("incomplete", f"timeseries.nc cannot be opened: {exc}")
    if missing:
        return CaseCheck("incomplete", f"timeseries.nc lacks {', '.join(missing)}")
    status = summary.get("status")
    if status != GOOD:
        return CaseCheck(str(status or "failed"), str(summary.get("message") or "")
                         or f"run ended with status {status!r}", summary)
    return CaseCheck(GOOD, "", summary)
