"""``sphmpi study accuracy CAMPAIGN.toml [--out DIR] [--jobs N] [--dry-run] [--score-only]``.

Accuracy against cost of method variants.

Runs a campaign with ``[[variant]]`` tables (e.g. ``campaigns/accuracy.toml``)
through the campaign runner (:func:`sphmpi.campaign.cli.run_campaign`: the
same resumable runner, case directories and ``cube.nc``), then scores every
variant and resolution and writes ``DIR/accuracy.nc`` and ``DIR/accuracy.csv``.

Accuracy
--------
- **Symmetric collapse** (the no-wall reference cases, ``scene.standoff =
  "none"``, one per variant, P_inf and resolution): ``tc_error`` = (t_c -
  t_RP)/t_RP, the relative error of the collapse time against the 2D
  Rayleigh-Plesset time (paper Eq 6, r_inf = R_S, to R = 0.1 R0: the radius at
  which the void area is 1% of its initial value, the simulation's t_c), and
  ``rms`` = RMS of (R_eq(t) - R_RP(t))/R0 over 0 <= t < t_RP, both from
  :func:`sphmpi.diagnostics.rayleigh_plesset.symmetric_collapse_errors` on
  each case's own ``timeseries.nc``.
- **Wall cases** (every stand-off x P_inf of the campaign): ``tc_dev``,
  ``peak_dev``, ``jet_dev``, ``impulse_dev``, ``force_dev`` = (q - q_ref)/q_ref
  for the collapse time, the peak wall pressure, the max jet speed, the wall
  impulse and the peak wall force, where q_ref is the same variant's
  Richardson-extrapolated value over the resolutions run when the three
  finest values converge monotonically (:func:`converged_value`), else its
  finest-resolution value. The wall impulse is the converged wall measure
  (the peak pressure grows with resolution);
  ``{quantity}_converged_method`` records which ("richardson", "finest" or
  "none") per variant, stand-off and P_inf.

Cost
----
Per case ``wall_seconds``, ``core_seconds`` (x ranks) and ``particle_steps``
(from the cube); per variant and resolution the sums over its cases,
``cost_*`` (all cases), ``cost_core_seconds_symmetric`` (reference cases) and
``cost_core_seconds_wall`` (wall cases).

Chart metrics
-------------
``metric_<name>`` (variant, resolution), what ``sphmpi chart pareto`` plots
against the matching cost (attribute ``cost``): ``tc_error`` and ``rms`` are
the root mean square over P_inf of |tc_error| and rms; ``tc_dev``,
``peak_dev``, ``jet_dev``, ``impulse_dev``, ``force_dev`` the root mean square
over stand-offs and P_inf of the deviations. A case that is not done (unstable,
no_collapse, failed...) makes its metric NaN; ``status_summary`` says which and why (with the
detector's ``instability_reason``). Such a variant is recorded, never fatal.

Exit codes: 0 accuracy.nc written (even if some cases are not done: see
``status_summary``), 2 bad input, 4 interrupted (re-run to resume), 1 other.
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from sphmpi.campaign.spec import Campaign, Case
from sphmpi.campaign.uncertainty import CONVERGED, grid_convergence

NAME = "accuracy"
HELP = ("accuracy against cost of a campaign's method variants: symmetric collapse vs "
        "Rayleigh-Plesset (Eq 6), wall cases vs Richardson extrapolation; writes accuracy.nc")

__all__ = ["ACCURACY_FILE", "METRICS", "HELP", "NAME", "accuracy_dataset", "accuracy_table",
           "add_arguments", "converged_value", "estimate_case_seconds", "run",
           "symmetric_errors_of_run", "write_accuracy"]

ACCURACY_FILE = "accuracy.nc"
#: default study directory parent: out/studies/<campaign name>
DEFAULT_ROOT = Path("out") / "studies"
#: observed orders of convergence accepted for Richardson extrapolation (see converged_value)
MIN_ORDER, MAX_ORDER = 0.5, 4.0
#: wall quantity: (cube variable, deviation name, units, long name)
WALL_QUANTITIES: tuple[tuple[str, str, str, str], ...] = (
    ("collapse_time", "tc_dev", "s", "collapse time t_gamma"),
    ("peak_wall_pressure", "peak_dev", "Pa", "peak wall pressure"),
    ("max_jet_speed", "jet_dev", "m s-1", "max jet speed"),
    ("wall_impulse", "impulse_dev", "Pa s", "wall impulse"),
    ("peak_wall_force", "force_dev", "N m-1", "peak wall force"),
)
#: chart metric -> (long name, the cost variable it is plotted against)
METRICS: dict[str, tuple[str, str]] = {
    "tc_error": ("|t_c - t_RP|/t_RP, symmetric collapse vs Eq 6 (RMS over P_inf)",
                 "cost_core_seconds_symmetric"),
    "rms": ("RMS of (R_eq - R_RP)/R0 over t < t_RP, symmetric collapse (RMS over P_inf)",
            "cost_core_seconds_symmetric"),
    "tc_dev": ("|t_gamma - t_gamma,ref|/t_gamma,ref, wall cases (RMS over stand-offs, P_inf)",
               "cost_core_seconds_wall"),
    "peak_dev": ("|p_peak - p_peak,ref|/p_peak,ref, wall cases (RMS over stand-offs, P_inf)",
                 "cost_core_seconds_wall"),
    "jet_dev": ("|v_jet - v_jet,ref|/v_jet,ref, wall cases (RMS over stand-offs, P_inf)",
                "cost_core_seconds_wall"),
    "impulse_dev": ("|I - I_ref|/I_ref, wall impulse, wall cases (RMS over stand-offs, "
                    "P_inf)", "cost_core_seconds_wall"),
    "force_dev": ("|F - F_ref|/F_ref, peak wall force, wall cases (RMS over stand-offs, "
                  "P_inf)", "cost_core_seconds_wall"),
}
#: measured single-core throughput [particle-steps/s] and start-up [s] of one case
#: (sphmpi run at R0/dL = 10..40 on this machine's cores), for --dry-run estimates only
THROUGHPUT = 5.0e6
STARTUP_SECONDS = 2.7
#: adaptive steps over the acoustic estimate t_end c0 / (cfl h): measured 1.3 on the
#: default scene (the jet and the collapse speed shorten the step near t_c)
_STEP_FACTOR = 1.3
#: t_gamma / t_RP of a wall case, for the estimate (paper Fig 4: up to ~1.3)
_WALL_DELAY = 1.25


# ----------------------------------------------------------------------------- arithmetic


def converged_value(resolutions: Sequence[float],
                    values: Sequence[float]) -> tuple[float, str, float]:
    """The value a quantity converges to with resolution, and how it was obtained.

    The Richardson-extrapolated value of the three finest finite values
    (:func:`sphmpi.campaign.uncertainty.grid_convergence`, Celik et al. 2008: any
    refinement ratios), used when they converge monotonically with an apparent
    order p in [:data:`MIN_ORDER`, :data:`MAX_ORDER`]: an order far from SPH's (1
    to 2) means the three values are not in the asymptotic range (p -> 0
    extrapolates without bound). Otherwise the finest finite value.

    Parameters
    ----------
    resolutions : sequence of float
        R0/dL of each value [1].
    values : sequence of float
        The quantity at each resolution (NaN where the case is not done).

    Returns
    -------
    (float, str, float)
        The reference value, ``"richardson"``, ``"finest"`` or ``"none"`` (no
        finite value), and the apparent order p (NaN unless Richardson).
    """
    pts = sorted((float(r), float(v)) for r, v in zip(resolutions, values)
                 if math.isfinite(float(v)))
    if not pts:
        return math.nan, "none", math.nan
    if len(pts) >= 3:
        g = grid_convergence([1.0 / r for r, _ in pts], [v for _, v in pts])
        if g.flag == CONVERGED and MIN_ORDER <= g.order <= MAX_ORDER:
            return g.extrapolated, "richardson", g.order
    return pts[-1][1], "finest", math.nan


def relative_deviation(values: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(values - reference) / reference [1], NaN where the reference is 0 or NaN."""
    ref = np.asarray(reference, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (np.asarray(values, dtype=float) - ref) / ref
    return np.where(ref != 0, out, np.nan)


def _done_values(cube: Any, name: str) -> np.ndarray:
    """``cube[name]`` as floats, NaN where the case is not done: the cube keeps the
    numbers of an unstable run that had measured its collapse
    (sphmpi.campaign.results.collapse_measured), the study scores done runs only."""
    status = cube["status_reference" if name.endswith("_reference") else "status"].values
    return np.where(status == "done", np.asarray(cube[name].values, dtype=float), np.nan)


def symmetric_errors_of_run(case_dir: Path, config: Any) -> dict[str, float]:
    """Score one free-collapse run directory against Eq 6.

    Parameters
    ----------
    case_dir : pathlib.Path
        A complete run directory (``summary.json`` and ``timeseries.nc``).
    config : sphmpi.config.Config
        Its configuration (R0, P_inf, rho0, R_S).

    Returns
    -------
    dict
        :func:`sphmpi.diagnostics.rayleigh_plesset.symmetric_collapse_errors`
        (``rayleigh_plesset_collapse_time`` [s], ``collapse_time_relative_error``,
        ``radius_rms_error`` [1]) plus ``collapse_time`` [s].
    """
    import xarray as xr

    from sphmpi.diagnostics.rayleigh_plesset import symmetric_collapse_errors
    from sphmpi.io import read_summary

    summary = read_summary(case_dir / "summary.json")
    tc = summary.get("collapse_time")
    tc = float(tc) if isinstance(tc, (int, float)) else math.nan
    with xr.open_dataset(case_dir / "timeseries.nc", engine="netcdf4") as ds:
        t = np.asarray(ds["time"].values, dtype=float)
        r_eq = np.asarray(ds["equivalent_radius"].values, dtype=float)
    s = config.scene
    errors = symmetric_collapse_errors(s.cavity_radius, s.p_inf, config.sph.rho0,
                                       s.liquid_radius * s.cavity_radius, tc, t, r_eq,
                                       geometry="spherical" if config.axisymmetric
                                       else "planar")
    return {"collapse_time": tc, **errors}


# ----------------------------------------------------------------------------- the dataset


def _summarise_status(statuses: list[str], reasons: list[str]) -> str:
    """'done' or e.g. '3 done, 1 unstable (density_bounds)'."""
    counts: dict[str, list[str]] = {}
    for st, why in zip(statuses, reasons):
        counts.setdefault(st, []).append(why)
    if set(counts) == {"done"}:
        return "done"
    parts = []
    for st in sorted(counts, key=lambda k: (k != "done", k)):
        whys = sorted({w for w in counts[st] if w})
        parts.append(f"{len(counts[st])} {st}" + (f" ({', '.join(whys)})" if whys else ""))
    return ", ".join(parts)


#: the dimensions of a wall case, of a wall measure's converged value, of a free-collapse
#: (reference) case and of a per-(variant, resolution) summary
_WALL_DIMS = ("variant", "standoff", "p_inf", "resolution")
_CONVERGED_DIMS = ("variant", "standoff", "p_inf")
_SYMMETRIC_DIMS = ("variant", "p_inf", "resolution")
_SUMMARY_DIMS = ("variant", "resolution")
#: the cost variables of the cube, per case
_COST_KEYS = ("wall_seconds", "core_seconds", "particle_steps")


def _attrs(units: str, long_name: str, **extra: Any) -> dict[str, Any]:
    return {"units": units, "long_name": long_name, **extra}


def _matrix_shape(campaign: Campaign) -> tuple[int, int, int, int]:
    """(variants, stand-offs, P_inf values, resolutions) of the campaign's matrix."""
    return (len(campaign.variants), len(campaign.standoffs), len(campaign.p_infs),
            len(campaign.resolutions))


def _symmetric_variables(campaign: Campaign, directory: Path) -> dict[str, Any]:
    """tc_error [1], rms [1], t_RP [s] and t_c [s] of every complete reference case.

    Each free collapse is scored on its own ``timeseries.nc`` against Eq 6
    (:func:`symmetric_errors_of_run`); NaN where the case is not complete.
    """
    import xarray as xr

    from sphmpi.campaign.results import check_case

    names = campaign.variant_names
    V, _, P, R = _matrix_shape(campaign)
    sym = {k: np.full((V, P, R), np.nan) for k in
           ("tc_error", "rms", "rayleigh_plesset_collapse_time", "collapse_time")}
    for case in campaign.cases:
        if not case.reference:
            continue
        at = (names.index(case.variant), campaign.p_infs.index(case.p_inf),
              campaign.resolutions.index(case.resolution))
        case_dir = directory / "cases" / case.dirname
        if not check_case(case, case_dir).ok:
            continue
        e = symmetric_errors_of_run(case_dir, case.config)
        sym["tc_error"][at] = e["collapse_time_relative_error"]
        sym["rms"][at] = e["radius_rms_error"]
        sym["rayleigh_plesset_collapse_time"][at] = e["rayleigh_plesset_collapse_time"]
        sym["collapse_time"][at] = e["collapse_time"]
    dims = _SYMMETRIC_DIMS
    return {
        "tc_error": xr.Variable(dims, sym["tc_error"], _attrs(
            "1", "relative collapse-time error of the free collapse against 2D "
                 "Rayleigh-Plesset (paper Eq 6, r_inf = R_S, to R = 0.1 R0): (t_c - t_RP)/t_RP")),
        "rms": xr.Variable(dims, sym["rms"], _attrs(
            "1", "RMS of (R_eq(t) - R_RP(t))/R0 over 0 <= t < t_RP, free collapse")),
        "rayleigh_plesset_collapse_time": xr.Variable(
            dims, sym["rayleigh_plesset_collapse_time"],
            _attrs("s", "2D Rayleigh-Plesset collapse time t_RP (Eq 6, r_inf = R_S) to "
                        "R = 0.1 R0")),
        "collapse_time_reference": xr.Variable(dims, sym["collapse_time"], _attrs(
            "s", "free-collapse time t_c: void area 1% of its initial value (R_eq = 0.1 R0)")),
    }


def _wall_deviation_variables(campaign: Campaign, cube: Any) -> dict[str, Any]:
    """Per wall quantity: its done values, converged value, how, order and deviation [1].

    The converged value is the same variant's :func:`converged_value` over
    the resolutions, in the quantity's units (``WALL_QUANTITIES``).
    """
    import xarray as xr

    V, S, P, R = _matrix_shape(campaign)
    res = np.asarray(campaign.resolutions, dtype=float)
    data: dict[str, Any] = {}
    for qname, dev, units, long_name in WALL_QUANTITIES:
        vals = _done_values(cube, qname).reshape(V, S, P, R)
        conv = np.full((V, S, P), np.nan)
        order = np.full((V, S, P), np.nan)
        method = np.full((V, S, P), "none", dtype=object)
        for v in range(V):
            for i in range(S):
                for j in range(P):
                    conv[v, i, j], method[v, i, j], order[v, i, j] = \
                        converged_value(res, vals[v, i, j])
        data[qname] = xr.Variable(_WALL_DIMS, vals, _attrs(units,
                                                           f"{long_name} of the wall case"))
        data[f"{qname}_converged"] = xr.Variable(_CONVERGED_DIMS, conv, _attrs(
            units, f"{long_name}: the same variant's Richardson-extrapolated value over "
                   "the resolutions (three finest converging monotonically), else its "
                   "finest-resolution value; see _converged_method"))
        data[f"{qname}_converged_method"] = xr.Variable(_CONVERGED_DIMS, method, {
            "long_name": f"how {qname}_converged was obtained: richardson, finest or none"})
        data[f"{qname}_convergence_order"] = xr.Variable(_CONVERGED_DIMS, order, _attrs(
            "1", f"observed order of convergence p of the {long_name} (Richardson only)"))
        data[dev] = xr.Variable(_WALL_DIMS, relative_deviation(vals, conv[..., None]), _attrs(
            "1", f"relative deviation of the {long_name} from {qname}_converged"))
    return data


def _cost_variables(campaign: Campaign, cube: Any) -> dict[str, Any]:
    """Cost of every done case and its sums per (variant, resolution), in the cube's units.

    ``wall_seconds`` [s], ``core_seconds`` [s] and ``particle_steps`` [1] per
    case (NaN if not done), ``cost_<key>`` over all cases, and the
    core-seconds of the reference and of the wall cases apart.
    """
    import xarray as xr

    V, S, P, R = _matrix_shape(campaign)
    data: dict[str, Any] = {}
    for key in _COST_KEYS:
        for suffix, dims, shape in (("", _WALL_DIMS, (V, S, P, R)),
                                    ("_reference", _SYMMETRIC_DIMS, (V, P, R))):
            src = cube[key + suffix]
            data[key + suffix] = xr.Variable(dims, _done_values(cube, key + suffix).reshape(
                shape), dict(src.attrs))
    for key in _COST_KEYS:
        wall = np.asarray(data[key].values).reshape(V, S * P, R)
        ref = np.asarray(data[key + "_reference"].values)
        both = np.concatenate([wall, ref], axis=1)
        unit = cube[key].attrs.get("units", "1")
        data[f"cost_{key}"] = xr.Variable(_SUMMARY_DIMS, np.sum(both, axis=1), _attrs(
            unit, f"{key} summed over every case of the variant at this resolution "
                  "(NaN if any is not done)"))
    data["cost_core_seconds_symmetric"] = xr.Variable(
        _SUMMARY_DIMS, np.sum(np.asarray(data["core_seconds_reference"].values), axis=1),
        _attrs("s", "core-seconds of the free-collapse (reference) cases of the variant at "
                    "this resolution, summed over P_inf"))
    data["cost_core_seconds_wall"] = xr.Variable(
        _SUMMARY_DIMS,
        np.sum(np.asarray(data["core_seconds"].values).reshape(V, S * P, R), axis=1),
        _attrs("s", "core-seconds of the wall cases of the variant at this resolution, "
                    "summed over stand-offs and P_inf"))
    return data


def _status_variables(campaign: Campaign, cube: Any) -> dict[str, Any]:
    """Every case's status and instability reason, summarised per (variant, resolution)."""
    import xarray as xr

    V, S, P, R = _matrix_shape(campaign)
    st_w = np.asarray(cube["status"].values, dtype=object).reshape(V, S, P, R)
    st_r = np.asarray(cube["status_reference"].values, dtype=object).reshape(V, P, R)
    why_w = np.asarray(cube["instability_reason"].values, dtype=object).reshape(V, S, P, R)
    why_r = np.asarray(cube["instability_reason_reference"].values,
                       dtype=object).reshape(V, P, R)
    summary = np.full((V, R), "", dtype=object)
    for v in range(V):
        for k in range(R):
            sts = [str(x) for x in st_w[v, :, :, k].ravel()] + [str(x) for x in st_r[v, :, k]]
            whys = ([str(x) for x in why_w[v, :, :, k].ravel()]
                    + [str(x) for x in why_r[v, :, k]])
            summary[v, k] = _summarise_status(sts, whys)
    return {
        "status": xr.Variable(_WALL_DIMS, st_w, {"long_name": "wall case status"}),
        "status_reference": xr.Variable(_SYMMETRIC_DIMS, st_r,
                                        {"long_name": "free-collapse case status"}),
        "instability_reason": xr.Variable(_WALL_DIMS, why_w, {
            "long_name": "why an unstable wall case was stopped (empty if none)"}),
        "instability_reason_reference": xr.Variable(_SYMMETRIC_DIMS, why_r, {
            "long_name": "why an unstable free-collapse case was stopped (empty if none)"}),
        "status_summary": xr.Variable(_SUMMARY_DIMS, summary, {
            "long_name": "statuses of the variant's cases at this resolution, e.g. 'done' or "
                         "'5 done, 1 unstable (density_bounds)'"}),
    }


def _metric_variables(campaign: Campaign, data: dict[str, Any]) -> dict[str, Any]:
    """``metric_<name>`` [1] per (variant, resolution): the RMS of each error of ``METRICS``.

    tc_error and rms over P_inf, the wall deviations over stand-offs and
    P_inf, from the variables of ``data``; each carries the cost variable it
    is charted against.
    """
    import xarray as xr

    V, S, P, R = _matrix_shape(campaign)
    out: dict[str, Any] = {}
    for metric, (long_name, cost) in METRICS.items():
        if metric in ("tc_error", "rms"):
            src = np.abs(np.asarray(data[metric].values))  # (V, P, R)
            m = np.sqrt(np.mean(src * src, axis=1)) if P else np.full((V, R), np.nan)
        else:
            src = np.abs(np.asarray(data[metric].values)).reshape(V, S * P, R)
            m = np.sqrt(np.mean(src * src, axis=1)) if S * P else np.full((V, R), np.nan)
        out[f"metric_{metric}"] = xr.Variable(_SUMMARY_DIMS, m, _attrs("1", long_name,
                                                                        cost=cost))
    return out


def _accuracy_coordinates(campaign: Campaign, cube: Any) -> dict[str, Any]:
    """variant (and its description), stand-off d/R0 [1], P_inf [Pa], resolution R0/dL."""
    import xarray as xr

    return {
        "variant": xr.Variable(("variant",), np.asarray(campaign.variant_names, dtype=object),
                               {"long_name": "method variant"}),
        "variant_description": xr.Variable(
            ("variant",), np.asarray(cube["variant_description"].values, dtype=object),
            {"long_name": "method variant description"}),
        "standoff": xr.Variable(("standoff",), np.asarray(campaign.standoffs, dtype=float),
                                _attrs("1", "stand-off gamma = d/R0 of the wall cases")),
        "p_inf": xr.Variable(("p_inf",), np.asarray(campaign.p_infs, dtype=float),
                             _attrs("Pa", "driving pressure P_inf")),
        "resolution": xr.Variable(("resolution",), np.asarray(campaign.resolutions,
                                                                dtype=np.int64),
                                  _attrs("1", "resolution R0/dL")),
    }


def accuracy_dataset(campaign: Campaign, directory: Path, cube: Any) -> Any:
    """Score every variant and resolution of a run campaign (see the module doc).

    Parameters
    ----------
    campaign : Campaign
        The campaign (with its variants).
    directory : pathlib.Path
        Its directory (``cases/`` holds the runs).
    cube : xarray.Dataset
        Its ``cube.nc`` (:func:`sphmpi.campaign.cube.build_cube`).

    Returns
    -------
    xarray.Dataset
        Dimensions ``variant``, ``standoff``, ``p_inf``, ``resolution``.
    """
    import xarray as xr

    data = {**_symmetric_variables(campaign, directory),
            **_wall_deviation_variables(campaign, cube),
            **_cost_variables(campaign, cube), **_status_variables(campaign, cube)}
    data.update(_metric_variables(campaign, data))
    return xr.Dataset(data, coords=_accuracy_coordinates(campaign, cube), attrs={
        "title": f"sphmpi accuracy study of campaign {campaign.name}: error against cost "
                 "of the method variants",
        "campaign_name": campaign.name,
        "campaign_toml": campaign.text,
        "source": cube.attrs.get("source", "sphmpi"),
        "git_commit": cube.attrs.get("git_commit", "unknown"),
        "symmetric_reference": "2D Rayleigh-Plesset equation, paper Eq 6, r_inf = R_S, "
                               "collapse to R = 0.1 R0 (sphmpi.diagnostics.rayleigh_plesset)",
        "wall_reference": "the same variant's Richardson extrapolation over the resolutions "
                          "(three finest, constant ratio, monotone convergence, observed "
                          f"order in [{MIN_ORDER}, {MAX_ORDER}]), else its finest-resolution "
                          "value; see *_converged_method",
        "metrics": "; ".join(f"metric_{k}: {v[0]} against {v[1]}" for k, v in METRICS.items()),
    })


def accuracy_table(ds: Any) -> Any:
    """One row per (variant, resolution): metrics, per-P_inf / per-stand-off errors, cost.

    Parameters
    ----------
    ds : xarray.Dataset
        From :func:`accuracy_dataset`.

    Returns
    -------
    pandas.DataFrame
    """
    import pandas as pd

    rows = []
    for v in ds["variant"].values:
        for r in ds["resolution"].values:
            row: dict[str, Any] = {"variant": str(v), "resolution": int(r)}
            for p in ds["p_inf"].values:
                tag = f"p{p / 1e6:g}MPa"
                for name in ("tc_error", "rms"):
                    row[f"{name}_{tag}"] = float(ds[name].sel(variant=v, p_inf=p,
                                                              resolution=r))
                for g in ds["standoff"].values:
                    for _, dev, _, _ in WALL_QUANTITIES:
                        row[f"{dev}_g{g:g}_{tag}"] = float(
                            ds[dev].sel(variant=v, standoff=g, p_inf=p, resolution=r))
            for metric in METRICS:
                row[f"metric_{metric}"] = float(ds[f"metric_{metric}"].sel(variant=v,
                                                                           resolution=r))
            for key in ("cost_wall_seconds", "cost_core_seconds", "cost_particle_steps",
                        "cost_core_seconds_symmetric", "cost_core_seconds_wall"):
                row[key] = float(ds[key].sel(variant=v, resolution=r))
            row["status"] = str(ds["status_summary"].sel(variant=v, resolution=r).item())
            rows.append(row)
    return pd.DataFrame(rows)


def write_accuracy(ds: Any, path: Path) -> tuple[Path, Path]:
    """Write ``path`` (netCDF) and the table beside it (``.csv``), atomically.

    Returns
    -------
    (pathlib.Path, pathlib.Path)
        The netCDF and CSV files.
    """
    from sphmpi.io import atomic_path, atomic_write_text

    encoding: dict[str, dict[str, Any]] = {}
    for name, var in ds.variables.items():
        if var.dtype == object:
            encoding[name] = {"dtype": str}
        elif var.dtype.kind == "f" and name not in ds.coords:
            encoding[name] = {"_FillValue": np.nan}
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=encoding)
    csv = path.with_suffix(".csv")
    atomic_write_text(csv, accuracy_table(ds).to_csv(index=False, float_format="%.6g"))
    return path, csv


# ----------------------------------------------------------------------------- cost estimate


def estimate_case_seconds(case: Case) -> float:
    """Rough single-core wall time [s] of a case, for ``--dry-run`` (not a measurement).

    particles (:func:`sphmpi.config.estimated_particles` over the symmetry
    factor) x steps (t_end / dt: the fixed step, or the acoustic CFL step
    c0 / (cfl h) with a measured factor 1.3) / :data:`THROUGHPUT`, plus
    :data:`STARTUP_SECONDS`; t_end = t_RP (1 + auto_margin), x 1.25 for wall
    cases.
    """
    from sphmpi.config import estimated_particles
    from sphmpi.diagnostics.rayleigh_plesset import rayleigh_collapse_time

    cfg = case.config
    s = cfg.scene
    t_rp = rayleigh_collapse_time(s.cavity_radius, s.p_inf, cfg.sph.rho0,
                                  s.liquid_radius * s.cavity_radius)
    if cfg.time.t_end == "auto":
        t_end = t_rp * (1.0 + cfg.time.auto_margin) * (1.0 if case.reference else _WALL_DELAY)
    else:
        t_end = float(cfg.time.t_end)
    if cfg.time.dt == "cfl":
        steps = t_end * cfg.sph.c0 / (cfg.time.cfl * cfg.h) * _STEP_FACTOR
    else:
        steps = t_end / float(cfg.time.dt)
    particles = estimated_particles(cfg) / 2 ** len(cfg.mirror_planes)
    return particles * steps / THROUGHPUT + STARTUP_SECONDS


def _dry_run(campaign: Campaign, out: Path, jobs: int) -> None:
    from sphmpi.campaign.cli import print_dry_run
    from sphmpi.campaign.results import check_case

    print_dry_run(campaign, out)
    per_variant: dict[str, list[float]] = {}
    for case in campaign.cases:
        chk = check_case(case, out / "cases" / case.dirname)
        if chk.ok and chk.summary is not None:
            sec = float(chk.summary.get("wall_seconds", 0.0)) * case.ranks + STARTUP_SECONDS
        else:
            sec = estimate_case_seconds(case) * case.ranks
        per_variant.setdefault(case.variant, []).append(sec)
    total = 0.0
    for name, secs in per_variant.items():
        total += sum(secs)
        print(f"estimate {name:24s} {len(secs):3d} cases  {sum(secs):8.0f} core-s")
    ranks = campaign.ranks
    print(f"estimate total {total:.0f} core-seconds: about {total / 60 / (jobs * ranks):.0f} "
          f"min on {jobs} job(s) x {ranks} rank(s) (done cases: their measured time; others: "
          f"{THROUGHPUT:.0e} particle-steps/s per core + {STARTUP_SECONDS} s start-up)")


# ----------------------------------------------------------------------------- command


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``sphmpi study accuracy CAMPAIGN.toml [--out DIR] [--jobs N] [--dry-run]``."""
    from sphmpi.campaign.cli import RETRY_HELP

    parser.add_argument("campaign", help="campaign TOML file with [[variant]] tables, e.g. "
                                         "campaigns/accuracy.toml")
    parser.add_argument("--out", default=None,
                        help=f"study directory (default {DEFAULT_ROOT}/<campaign name>): the "
                             "campaign's cases and cube.nc, accuracy.nc and accuracy.csv")
    parser.add_argument("--jobs", type=int, default=1, help="cases run at once (default 1)")
    parser.add_argument("--ranks", type=int, default=None,
                        help="MPI ranks per case (overrides campaign.ranks)")
    parser.add_argument("--mpiexec", default=None, help="MPI launcher (default: the venv's)")
    parser.add_argument("--dry-run", action="store_true",
                        help="list the cases with their status and a cost estimate; run "
                             "nothing")
    parser.add_argument("--score-only", action="store_true",
                        help="run nothing: re-aggregate DIR/cube.nc from the case directories "
                             "and score them")
    parser.add_argument("--retry", action="store_true", help=RETRY_HELP)


def run(args: argparse.Namespace, log: logging.Logger) -> int:
    """Run the study (see the module doc); returns the exit code."""
    import shlex
    import shutil

    import xarray as xr

    from sphmpi.campaign.cli import run_campaign
    from sphmpi.campaign.cube import CUBE_FILE, aggregate
    from sphmpi.campaign.runner import EXIT_INTERRUPTED, default_mpiexec
    from sphmpi.campaign.spec import CampaignError, load_campaign

    if args.jobs < 1:
        raise CampaignError(f"--jobs {args.jobs}: must be an integer >= 1")
    campaign = load_campaign(args.campaign, ranks=args.ranks)
    out = Path(args.out) if args.out else DEFAULT_ROOT / campaign.name
    if args.dry_run:
        _dry_run(campaign, out, args.jobs)
        return 0
    mpiexec = shlex.split(args.mpiexec) if args.mpiexec else default_mpiexec()
    if not mpiexec or shutil.which(mpiexec[0]) is None:
        raise CampaignError(f"--mpiexec '{args.mpiexec or mpiexec[0]}': no such program")
    t0 = time.monotonic()
    if args.score_only:
        if not (out / "cases").is_dir():
            raise CampaignError(f"--score-only: '{out}' holds no cases; run the study first")
        aggregate(out, campaign=campaign)
        rc = 0
    else:
        rc = run_campaign(campaign, out, args.jobs, log, mpiexec, retry=args.retry)
    if rc == EXIT_INTERRUPTED:
        return rc
    cube_path = out / CUBE_FILE
    if not cube_path.is_file():
        log.error(f"study accuracy: no {cube_path}; see the campaign's messages above")
        return 1
    with xr.open_dataset(cube_path, engine="netcdf4") as cube:
        ds = accuracy_dataset(campaign, out, cube.load())
    nc, csv = write_accuracy(ds, out / ACCURACY_FILE)
    for v, r, st in zip(*(a.ravel() for a in np.meshgrid(
            ds["variant"].values, ds["resolution"].values, indexing="ij")),
            ds["status_summary"].values.ravel()):
        if st != "done":
            log.warning(f"study accuracy: variant {v} at R0/dL = {r}: {st}")
    log.info(f"study accuracy: wrote {nc} and {csv} in {time.monotonic() - t0:.0f} s "
             f"(campaign exit code {rc})")
    return 0
