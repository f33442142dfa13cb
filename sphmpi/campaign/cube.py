"""Aggregate a campaign's cases into one xarray/netCDF result cube, ``cube.nc``.

Dimensions: ``variant`` (the method variants, string coordinate in file
order, with ``variant_description``; one ``default`` for a campaign without
``[[variant]]``), ``standoff`` (gamma = d/R0 of the wall cases, float),
``p_inf`` [Pa], ``resolution`` (R0/dL) and ``time`` (for the histories). Every
variable has the leading ``variant`` dimension. The no-wall reference cases
(``scene.standoff = "none"``, which is not a float) have their own variables,
suffixed ``_reference``, on (``variant``, ``p_inf``, ``resolution``).

Cost
----
Per case: ``wall_seconds`` [s] (the run's own clock, from summary.json),
``core_seconds`` = wall_seconds x ranks [s], ``particle_steps`` =
n_particles x n_steps [1], ``n_particles``, ``n_steps``. ``status`` holds the
summary status (done, unstable, no_collapse, failed, ...) and, for unstable
runs, ``instability_reason`` the detector's reason from summary.json
(``instability.reason``; "" when absent).

Wall loads
----------
``peak_wall_pressure`` [Pa] (and its time) is the peak of the 0.01 mm wall
probe under the cavity centre, ``wall_impulse`` [Pa s] the time integral of
that probe's excess pressure (p - P_inf)^+, ``peak_wall_force`` [N m-1] the
peak over time of the wall force per unit depth, the integral of
(p - P_inf) dx along the wall, at ``peak_wall_force_time`` [s]. Without a
wall (the ``_reference`` variables) the probe sits at the cavity centre and
the force is that on the plane y = 0 through it, where a wall at gamma = 0
would be. A summary.json without a key (a run of an older solver) gives NaN
for it.

Numerical uncertainty
---------------------
A campaign with three or more resolutions has, for each measure ``q`` of
collapse_time, wall_impulse, peak_wall_force, peak_wall_pressure and
max_jet_speed, on the dimensions without ``resolution``:

``q_order`` [1]
    apparent order of convergence p in the particle spacing dL,
``q_extrapolated`` [units of q]
    the Richardson-extrapolated value (dL -> 0),
``q_gci`` [1]
    the fine-grid grid convergence index GCI21, relative to q at the finest
    resolution: the band q1 (1 +- GCI21), safety factor 1.25,
``q_convergence`` (string)
    ``converged``, or why the three numbers are NaN: ``insufficient`` (fewer
    than three resolutions with a value), ``oscillatory``, ``divergent``,
    ``undefined``, ``iteration_failed``, ``order_out_of_range``,

and the same for the no-wall cases (``q_reference_order``, ...). They follow
Celik, Ghia, Roache, Freitas, Coleman & Raad (2008, J. Fluids Eng. 130,
078001) on the three finest resolutions with a value, h = dL; see
:mod:`sphmpi.campaign.uncertainty`. The values are those of the variables
above: a case without numbers (failed, missing, unstable before its
collapse was measured) drops out, and fewer than three resolutions with a
value make the triplet ``insufficient``.

Characteristic pressure
-----------------------
``peak_wall_pressure_ratio`` divides the peak wall pressure by the
water-hammer pressure of liquid moving at the Rayleigh velocity scale::

    p_c = rho0 c0 U_R,   U_R = sqrt(P_inf / rho0)   =>   p_c = c0 sqrt(rho0 P_inf)

with rho0 and c0 the liquid's reference density and sound speed
(``sph.rho0``, ``sph.c0``). U_R is the velocity scale of the Rayleigh
collapse (Rayleigh 1917, Phil. Mag. 34:94-98, the paper's ref [2]); rho c v
is the water-hammer pressure of liquid hitting a rigid wall at speed v, the
estimate Plesset & Chapman (1971, J. Fluid Mech. 47:283-290, the paper's
ref [5]) use for the damage pressure of the re-entrant jet. For water
(rho0 = 1000 kg/m^3, c0 = 1484 m/s), p_c = 105 MPa at P_inf = 5 MPa and
332 MPa at 50 MPa. The scale is resolution- and stand-off-independent, so
the ratio compares wall loads across the matrix; ratios well above 1 mean
the collapse focuses energy beyond a plain water hammer at the Rayleigh
speed (shock emission at the final collapse, jet speeds >> U_R).

Histories
---------
``wall_probe_pressure``, ``equivalent_radius_ratio``, ``jet_speed`` and
``wall_force`` of every case are linearly interpolated on a common
**normalised** time axis t / t_inf, where t_inf is the collapse time of the
no-wall reference case of the same (variant, p_inf, resolution); the axis has
1001 points from 0 to the latest normalised end time of any case (rounded up
to 0.05). Outside a case's simulated time span, or when its reference case is
not complete, the history is NaN.

Wall profiles
-------------
``peak_wall_pressure_profile`` [Pa] and ``wall_impulse_profile`` [Pa s] of
every case (timeseries.nc) are interpolated on the common axis ``x`` = x/R0,
-3 to 3 in steps of 1/40 (the wall line's extent): the footprint of the load
on the wall, comparable across resolutions.

Missing and failed cases have NaN in every numeric variable and their
``status`` says why (``missing``, ``failed``, ``incomplete``, ``unstable``,
``no_collapse``, ``stale``), with the details in ``status_message``. The
points of the matrix a ``[[skip]]`` of the campaign file leaves out have no
case: NaN, with the status ``skipped``; the uncertainty estimates of their
(variant, standoff, p_inf) take the three finest resolutions that have a value.

Unstable runs
-------------
``instability_time`` [s] is when the detector stopped an unstable run (NaN for
the others). An unstable run that had **measured its collapse** first
(:func:`sphmpi.campaign.results.collapse_measured`: it went unstable after its
collapse time and after its probe pressure had last been loud) keeps its
numbers and histories, with the status ``unstable``: its collapse time, peak
wall pressure and jet speed are those of the collapse, the instability came
later. Any other unstable run has NaN like a failed one. To use done runs
only: ``cube.where(cube.status == "done")``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from sphmpi import __version__
from sphmpi.io import atomic_path
from sphmpi.io.provenance import git_commit
from sphmpi.io.summary import SUMMARY_UNITS

from .results import (CaseCheck, check_case, collapse_measured, instability_reason,
                      instability_time, summary_number)
from .spec import NO_WALL, Campaign, Case, CampaignError, parse_campaign
from .uncertainty import FLAGS, REFERENCE as UNCERTAINTY_REFERENCE, grid_convergence_along

__all__ = ["CUBE_FILE", "N_TIME", "SKIPPED", "aggregate", "build_cube", "characteristic_pressure",
           "git_commit"]

CUBE_FILE = "cube.nc"
#: status of a matrix point that a [[skip]] leaves out (no case, NaN)
SKIPPED = "skipped"
#: points of the common normalised time axis of the histories
N_TIME = 1001

CHARACTERISTIC_PRESSURE = ("p_c = c0 sqrt(rho0 P_inf): water-hammer pressure rho0 c0 U_R at the "
                           "Rayleigh velocity scale U_R = sqrt(P_inf/rho0) (Rayleigh 1917; "
                           "water-hammer estimate of Plesset & Chapman 1971)")
GCI_METHOD = ("grid convergence index procedure of Celik et al. 2008: apparent order p by "
              "fixed-point iteration, Richardson extrapolation, fine-grid GCI21 = 1.25 "
              "|(phi1 - phi2)/phi1| / (r21^p - 1) with h = dL")
REFERENCES = ("Albano & Alexiadis, Appl. Sci. 11 (2021) 3500, doi:10.3390/app11083500; "
              "Rayleigh, Phil. Mag. 34 (1917) 94-98; Plesset & Chapman, J. Fluid Mech. 47 "
              "(1971) 283-290")

# name -> long_name of the per-case scalars, taken from summary.json
_SCALAR_LONG_NAMES: dict[str, str] = {
    "collapse_time": "collapse time t_gamma: first time the void area is <= 1% of its initial "
                     "value",
    "peak_wall_pressure": "peak pressure of the 0.01 mm wall probe under the cavity centre",
    "peak_wall_pressure_time": "time of the peak wall pressure",
    "max_jet_speed": "largest interpolated downward liquid speed on the axis inside the "
                     "initial cavity",
    "wall_impulse": "wall impulse: time integral of the excess pressure (p - P_inf)^+ of the "
                    "0.01 mm wall probe under the cavity centre",
    "peak_wall_force": "peak over time of the wall force per unit depth: integral of "
                       "(p - P_inf) dx along the wall",
    "peak_wall_force_time": "time of the peak wall force",
    "rayleigh_plesset_collapse_time": "2D Rayleigh-Plesset collapse time (paper Eq 6, r_inf = "
                                      "R_S) to R = 0.1 R0, the radius at which the void area "
                                      "is 1% of its initial value",
    "wall_seconds": "wall-clock time of the run",
    "core_seconds": "cost of the run: wall_seconds x MPI ranks",
    "particle_steps": "cost of the run: n_particles x n_steps",
    "n_particles": "number of SPH particles (liquid and boundary)",
    "n_steps": "number of time steps",
}
# name -> (units, long_name): the units summary.json gives, and those of the cube's own costs
_SCALARS: dict[str, tuple[str, str]] = {
    name: ({"core_seconds": "s", "particle_steps": "1"}.get(name) or SUMMARY_UNITS[name], long)
    for name, long in _SCALAR_LONG_NAMES.items()}
# what the axisymmetric scene (scene.geometry) changes in _SCALARS and _HISTORIES: its
# particles are rings, its force is the wall's and its reference the spherical equation
_AXISYMMETRIC_SCALARS: dict[str, tuple[str, str]] = {
    "collapse_time": ("s", "collapse time t_gamma: first time the void volume is <= 0.1% of "
                           "its initial value, or its first minimum if the cavity rebounds "
                           "before"),
    "peak_wall_force": ("N", "peak over time of the force on the wall: integral of "
                             "(p - P_inf) 2 pi r dr over the wall"),
    "rayleigh_plesset_collapse_time": ("s", "spherical Rayleigh-Plesset collapse time to "
                                            "R = 0.1 R0, with P_inf at R_S (scene.boundary "
                                            "pressure) or at infinity (unbounded)"),
}
_AXISYMMETRIC_HISTORIES: dict[str, tuple[str, str, str]] = {
    "wall_force": ("wall_force", "N", "force on the wall in excess of P_inf, integral of "
                                      "(p - P_inf) 2 pi r dr over the wall"),
    "equivalent_radius": ("equivalent_radius_ratio", "1",
                          "equivalent spherical cavity radius over the initial radius, "
                          "(V/V0)^(1/3)"),
}


_AXISYMMETRIC_REFERENCE_LONG: dict[str, str] = {
    "collapse_time": "no-wall collapse time t_inf: first time the void volume is <= 0.1% of "
                     "its initial value",
    "peak_wall_force": "peak force on the plane y = 0 through the cavity centre: integral "
                       "of (p - P_inf) 2 pi r dr (no wall)",
}


def _axisymmetric(campaign: Campaign) -> bool:
    """Whether the campaign's cases are of the axisymmetric scene (scene.geometry)."""
    return bool(campaign.cases) and campaign.cases[0].config.axisymmetric


def _tables(campaign: Campaign) -> tuple[dict, dict, dict]:
    """(_SCALARS, _HISTORIES, _REFERENCE_LONG) as the campaign's scene geometry writes
    them."""
    if _axisymmetric(campaign):
        return ({**_SCALARS, **_AXISYMMETRIC_SCALARS},
                {**_HISTORIES, **_AXISYMMETRIC_HISTORIES},
                {**_REFERENCE_LONG, **_AXISYMMETRIC_REFERENCE_LONG})
    return _SCALARS, _HISTORIES, _REFERENCE_LONG


# reference-case long_names where the meaning differs (no wall: the probe is at the centre)
_REFERENCE_LONG: dict[str, str] = {
    "collapse_time": "no-wall collapse time t_inf: first time the void area is <= 1% of its "
                     "initial value",
    "peak_wall_pressure": "peak pressure of the 0.01 mm probe at the cavity centre (no wall)",
    "peak_wall_pressure_time": "time of the peak probe pressure at the cavity centre (no wall)",
    "max_jet_speed": "largest interpolated downward liquid speed on the axis inside the "
                     "initial cavity (no wall)",
    "wall_impulse": "impulse of the 0.01 mm probe at the cavity centre: time integral of "
                    "(p - P_inf)^+ (no wall)",
    "peak_wall_force": "peak force per unit depth on the plane y = 0 through the cavity "
                       "centre (no wall)",
    "peak_wall_force_time": "time of the peak force on the plane y = 0 (no wall)",
}
# measures with a numerical uncertainty estimate when a campaign has >= 3 resolutions
_CONVERGENCE_MEASURES = ("collapse_time", "wall_impulse", "peak_wall_force",
                         "peak_wall_pressure", "max_jet_speed")
# timeseries.nc variable -> (cube name, units, long_name) of the histories
_HISTORIES: dict[str, tuple[str, str, str]] = {
    "wall_probe_pressure": ("wall_probe_pressure", "Pa",
                            "pressure of the 0.01 mm wall probe under the cavity centre"),
    "equivalent_radius": ("equivalent_radius_ratio", "1",
                          "equivalent cavity radius over the initial radius, R_eq/R0"),
    "jet_speed": ("jet_speed", "m s-1",
                  "largest interpolated downward liquid speed on the axis inside the "
                  "initial cavity"),
    "wall_force": ("wall_force", "N m-1",
                   "force per unit depth on the wall in excess of P_inf, integral of "
                   "(p - P_inf) dx along the wall"),
}
# timeseries.nc profile along the wall -> (units, long_name); on the cube's x axis (x/R0)
_PROFILES: dict[str, tuple[str, str]] = {
    "peak_wall_pressure_profile": ("Pa", "largest liquid pressure on the wall over the run"),
    "wall_impulse_profile": ("Pa s", "time integral of (p - P_inf)^+ on the wall over the "
                                     "run"),
}
#: the cube's wall axis x/R0: the wall line's extent (diagnostics.probes), R0/40 apart
PROFILE_AXIS = np.linspace(-3.0, 3.0, 241)
_HISTORY_REFERENCE_LONG: dict[str, str] = {
    "wall_probe_pressure": "pressure of the 0.01 mm probe at the cavity centre (no wall)",
    "equivalent_radius": "equivalent cavity radius over the initial radius, R_eq/R0 (no wall)",
    "jet_speed": "largest interpolated downward liquid speed on the axis inside the initial "
                 "cavity (no wall)",
    "wall_force": "force per unit depth on the plane y = 0 through the cavity centre in excess "
                  "of P_inf (no wall)",
}


def characteristic_pressure(p_inf: float | np.ndarray, rho0: float,
                            c0: float) -> float | np.ndarray:
    """Characteristic Rayleigh-collapse pressure p_c = c0 sqrt(rho0 P_inf) [Pa].

    The water-hammer pressure rho0 c0 U_R of liquid at the Rayleigh velocity
    scale U_R = sqrt(P_inf/rho0) (Rayleigh 1917; Plesset & Chapman 1971);
    see the module docstring.

    Parameters
    ----------
    p_inf : float or numpy.ndarray
        Driving pressure [Pa].
    rho0 : float
        Liquid reference density [kg m-3].
    c0 : float
        Liquid reference sound speed [m s-1].

    Returns
    -------
    float or numpy.ndarray
        p_c [Pa].
    """
    pc = c0 * np.sqrt(rho0 * np.asarray(p_inf, dtype=float))
    return float(pc) if pc.ndim == 0 else pc


def _num(summary: dict[str, Any] | None, key: str) -> float:
    if summary is None:
        return math.nan
    if key == "core_seconds":
        return _num(summary, "wall_seconds") * _num(summary, "ranks")
    if key == "particle_steps":
        return _num(summary, "n_particles") * _num(summary, "n_steps")
    return summary_number(summary, key)



def _load_history(case_dir: Path, cavity_radius: float) -> dict[str, np.ndarray]:
    with xr.open_dataset(case_dir / "timeseries.nc", engine="netcdf4") as ds:
        out = {"time": np.asarray(ds["time"].values, dtype=float)}
        for name in _HISTORIES:
            if name in ds.variables:
                v = np.asarray(ds[name].values, dtype=float)
                out[name] = v / cavity_radius if name == "equivalent_radius" else v
        if "x" in ds.variables:
            xs = np.asarray(ds["x"].values, dtype=float) / cavity_radius
            for name in _PROFILES:
                if name in ds.variables:
                    out[name] = np.interp(PROFILE_AXIS, xs, np.asarray(ds[name].values, float),
                                          left=np.nan, right=np.nan)
    return out


def _attrs(units: str, long_name: str, **extra: Any) -> dict[str, Any]:
    return {"units": units, "long_name": long_name, **extra}


def _uncertainty_variables(name: str, values: np.ndarray, resolutions: list[int],
                           dims: tuple[str, ...], units: str,
                           long_name: str) -> dict[str, xr.Variable]:
    """``<name>_order``, ``_extrapolated``, ``_gci`` and ``_convergence`` of one measure.

    ``values`` has the resolution as its last axis; ``dims`` are its dimensions
    without ``resolution``. The grid size is h = dL = R0/resolution, of which
    only the ratios count (see :mod:`sphmpi.campaign.uncertainty`).
    """
    gci = grid_convergence_along([1.0 / r for r in resolutions], values, axis=-1)
    comment = (f"{GCI_METHOD}; from the three finest resolutions with a value; NaN unless "
               f"{name}_convergence is 'converged'")
    extra = {"comment": comment, "references": UNCERTAINTY_REFERENCE}
    return {
        f"{name}_order": xr.Variable(dims, gci["order"], _attrs(
            "1", f"apparent order of convergence in dL of the {long_name}", **extra)),
        f"{name}_extrapolated": xr.Variable(dims, gci["extrapolated"], _attrs(
            units, f"Richardson-extrapolated (dL -> 0) {long_name}", **extra)),
        f"{name}_gci": xr.Variable(dims, gci["gci"], _attrs(
            "1", f"fine-grid grid convergence index GCI21 of the {long_name}, relative to "
                 "its value at the finest resolution (safety factor 1.25)", **extra)),
        f"{name}_convergence": xr.Variable(dims, gci["flag"], {
            "long_name": f"convergence of the {long_name} over the three finest resolutions",
            "comment": "one of " + ", ".join(FLAGS) + f" ({GCI_METHOD})",
            "references": UNCERTAINTY_REFERENCE}),
    }


#: the cube's dimensions of a wall case and of a no-wall reference case
_WALL_DIMS = ("variant", "standoff", "p_inf", "resolution")
_REFERENCE_DIMS = ("variant", "p_inf", "resolution")
#: the per-case text variables (and their ``_reference`` twins)
_TEXT_KEYS = ("status", "status_message", "instability_reason", "case_name", "case_id")
_TEXT_LONG = {"status": "case status: done, missing, failed, incomplete, stale, unstable, "
                        "no_collapse or skipped (left out by a [[skip]], no case)",
              "status_message": "why a case is not done (empty when done)",
              "instability_reason": "why an unstable run was stopped (summary.json "
                                    "instability.reason, e.g. density_bounds; empty if none)",
              "case_name": "readable case name", "case_id": "case id (hash of its resolved "
                                                            "configuration)"}


@dataclass
class _CaseTable:
    """What the cases of a campaign hold, on the cube's grid.

    The wall arrays are (variant, standoff, p_inf, resolution), the no-wall
    reference arrays (variant, p_inf, resolution); NaN or "" where a case
    has no value.
    """

    #: summary scalars of the wall cases, key of ``_SCALARS`` -> array (its units)
    wall: dict[str, np.ndarray]
    #: the same for the no-wall reference cases
    ref: dict[str, np.ndarray]
    #: text of the wall cases, key of ``_TEXT_KEYS`` -> object array
    wall_txt: dict[str, np.ndarray]
    #: the same for the no-wall reference cases
    ref_txt: dict[str, np.ndarray]
    #: characteristic pressure p_c [Pa] of every wall case that has numbers, else NaN
    p_c_case: np.ndarray
    #: time [s] each unstable run was stopped, "wall" and "ref" arrays, NaN if not
    t_unstable: dict[str, np.ndarray]
    #: characteristic pressure p_c [Pa] on (variant, p_inf)
    p_c: np.ndarray
    #: (v, i, j, k) -> the case's timeseries (see ``_load_history``); i = -1: the reference
    histories: dict[tuple[int, int, int, int], dict[str, np.ndarray]]
    #: git commits of the solver that ran the cases ("unknown" for summaries without one)
    run_commits: set[str]


def _empty_table(campaign: Campaign) -> _CaseTable:
    """A :class:`_CaseTable` of the campaign's shape with no case in it (NaN, "")."""
    V = len(campaign.variants)
    S, P, R = len(campaign.standoffs), len(campaign.p_infs), len(campaign.resolutions)
    return _CaseTable(
        wall={k: np.full((V, S, P, R), np.nan) for k in _SCALARS},
        ref={k: np.full((V, P, R), np.nan) for k in _SCALARS},
        wall_txt={k: np.full((V, S, P, R), "", dtype=object) for k in _TEXT_KEYS},
        ref_txt={k: np.full((V, P, R), "", dtype=object) for k in _TEXT_KEYS},
        p_c_case=np.full((V, S, P, R), np.nan),
        t_unstable={"wall": np.full((V, S, P, R), np.nan), "ref": np.full((V, P, R), np.nan)},
        p_c=np.full((V, P), np.nan), histories={}, run_commits=set())


def _case_index(campaign: Campaign, case: Case) -> tuple[int, int, int, int]:
    """(variant, standoff, p_inf, resolution) indices of ``case``; standoff -1: reference."""
    i = -1 if case.reference else campaign.standoffs.index(float(case.standoff))
    return (campaign.variant_names.index(case.variant), i, campaign.p_infs.index(case.p_inf),
            campaign.resolutions.index(case.resolution))


def _add_case(table: _CaseTable, campaign: Campaign, case: Case, case_dir: Path) -> None:
    """Check one case's directory and put its status, numbers and timeseries in ``table``.

    A case that is neither complete nor an unstable run that measured its
    collapse keeps NaN numbers; a timeseries.nc that cannot be read makes the
    case ``incomplete`` with NaN numbers.
    """
    check: CaseCheck = check_case(case, case_dir)
    if check.summary is not None:  # summaries before this key: "unknown"
        table.run_commits.add(str(check.summary.get("git_commit", "unknown")))
    v, i, j, k = _case_index(campaign, case)
    table.p_c[v, j] = characteristic_pressure(case.p_inf, case.config.sph.rho0,
                                              case.config.sph.c0)
    num, txt = (table.ref, table.ref_txt) if i < 0 else (table.wall, table.wall_txt)
    at = (v, j, k) if i < 0 else (v, i, j, k)
    txt["status"][at] = check.status
    txt["status_message"][at] = check.message
    txt["instability_reason"][at] = instability_reason(check.summary)
    txt["case_name"][at] = case.name
    txt["case_id"][at] = case.id
    table.t_unstable["ref" if i < 0 else "wall"][at] = instability_time(check.summary)
    if not (check.ok or collapse_measured(check.summary)):
        return
    for key in _SCALARS:
        num[key][at] = _num(check.summary, key)
    if i >= 0:
        table.p_c_case[at] = table.p_c[v, j]
    try:
        table.histories[(v, i, j, k)] = _load_history(case_dir,
                                                      case.config.scene.cavity_radius)
    except (OSError, ValueError, KeyError) as exc:  # checked above; a race at most
        txt["status"][at] = "incomplete"
        txt["status_message"][at] = f"timeseries.nc cannot be read: {exc}"
        for key in _SCALARS:
            num[key][at] = math.nan


def _mark_skipped(table: _CaseTable, campaign: Campaign) -> None:
    """Give the points a ``[[skip]]`` leaves out the status ``skipped``."""
    names = campaign.variant_names
    for variant, standoff, p_inf, resolution in campaign.skipped:
        txt = table.ref_txt if standoff == NO_WALL else table.wall_txt
        at_v = (names.index(variant),) if standoff == NO_WALL else (
            names.index(variant), campaign.standoffs.index(float(standoff)))
        at = (*at_v, campaign.p_infs.index(p_inf), campaign.resolutions.index(resolution))
        txt["status"][at] = SKIPPED
        txt["status_message"][at] = "left out of the matrix by a [[skip]] table"


def _gather_cases(campaign: Campaign, directory: Path) -> _CaseTable:
    """Every case of ``campaign`` under ``directory/cases``, and the skipped points."""
    table = _empty_table(campaign)
    for case in campaign.cases:
        _add_case(table, campaign, case, directory / "cases" / case.dirname)
    _mark_skipped(table, campaign)
    return table


def _normalised_time_axis(table: _CaseTable, n_time: int) -> np.ndarray:
    """The common axis t/t_inf [1]: ``n_time`` points from 0 to the latest normalised end.

    The end is rounded up to 0.05; 1.5 when no case has both a history and a
    reference collapse time t_inf.
    """
    t_inf = table.ref["collapse_time"]
    ends = [h["time"][-1] / t_inf[v, j, k] for (v, i, j, k), h in table.histories.items()
            if h["time"].size and math.isfinite(t_inf[v, j, k]) and t_inf[v, j, k] > 0]
    t_max = math.ceil(max(ends) * 20.0 - 1e-9) / 20.0 if ends else 1.5
    return np.linspace(0.0, t_max, n_time)


def _profiles_on_grid(table: _CaseTable) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The wall profiles of ``_PROFILES`` (wall cases, references) on ``PROFILE_AXIS``.

    Arrays are the case grid with a last ``x`` axis, in the profile's units;
    NaN where a case has no profile.
    """
    n_x = len(PROFILE_AXIS)
    prof_wall = {n: np.full((*table.wall["collapse_time"].shape, n_x), np.nan)
                 for n in _PROFILES}
    prof_ref = {n: np.full((*table.ref["collapse_time"].shape, n_x), np.nan)
                for n in _PROFILES}
    for (v, i, j, k), h in table.histories.items():
        for name in _PROFILES:
            if name in h:
                (prof_ref[name][v, j, k] if i < 0 else prof_wall[name][v, i, j, k])[:] = h[name]
    return prof_wall, prof_ref


def _histories_on_axis(table: _CaseTable, axis: np.ndarray
                       ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The histories of ``_HISTORIES`` (wall cases, references) interpolated on ``axis``.

    ``axis`` is t/t_inf [1]; arrays are the case grid with a last ``time``
    axis, in the history's units. NaN outside a case's time span and where
    its reference has no positive collapse time t_inf.
    """
    t_inf = table.ref["collapse_time"]
    n_time = axis.size
    hist_wall = {n: np.full((*table.wall["collapse_time"].shape, n_time), np.nan)
                 for n in _HISTORIES}
    hist_ref = {n: np.full((*t_inf.shape, n_time), np.nan) for n in _HISTORIES}
    for (v, i, j, k), h in table.histories.items():
        tau = t_inf[v, j, k]
        if not (math.isfinite(tau) and tau > 0) or h["time"].size < 2:
            continue
        x = h["time"] / tau
        for name in _HISTORIES:
            if name in h:
                y = np.interp(axis, x, h[name], left=np.nan, right=np.nan)
                (hist_ref[name][v, j, k] if i < 0 else hist_wall[name][v, i, j, k])[:] = y
    return hist_wall, hist_ref


def _scalar_variables(campaign: Campaign, table: _CaseTable) -> dict[str, xr.Variable]:
    """The summary scalars of ``_SCALARS`` and, with three or more resolutions, their GCI."""
    data: dict[str, xr.Variable] = {}
    scalars, _, reference_long = _tables(campaign)
    for key, (units, long_name) in scalars.items():
        data[key] = xr.Variable(_WALL_DIMS, table.wall[key], _attrs(units, long_name))
        data[f"{key}_reference"] = xr.Variable(
            _REFERENCE_DIMS, table.ref[key],
            _attrs(units, reference_long.get(key, long_name + " (no wall)")))
    if len(campaign.resolutions) >= 3:
        res = list(campaign.resolutions)
        for key in _CONVERGENCE_MEASURES:
            units, long_name = scalars[key]
            data.update(_uncertainty_variables(key, table.wall[key], res, _WALL_DIMS[:-1],
                                               units, long_name))
            data.update(_uncertainty_variables(
                f"{key}_reference", table.ref[key], res, _REFERENCE_DIMS[:-1], units,
                reference_long.get(key, long_name + " (no wall)")))
    return data


def _ratio_variables(campaign: Campaign, table: _CaseTable) -> dict[str, xr.Variable]:
    """t_gamma/t_inf [1], p_c [Pa], the peak wall pressure over p_c [1], instability times [s]."""
    base = campaign.cases[0].config
    t_inf = table.ref["collapse_time"]
    data: dict[str, xr.Variable] = {}
    data["collapse_time_ratio"] = xr.Variable(
        _WALL_DIMS, table.wall["collapse_time"] / t_inf[:, None, :, :],
        _attrs("1", "collapse time with the wall over the no-wall collapse time, "
                    "t_gamma/t_inf (same variant, p_inf and resolution)"))
    data["characteristic_pressure"] = xr.Variable(
        ("variant", "p_inf"), table.p_c,
        _attrs("Pa", "characteristic Rayleigh-collapse pressure p_c = c0 sqrt(rho0 P_inf)",
               formula=CHARACTERISTIC_PRESSURE, rho0=base.sph.rho0, c0=base.sph.c0))
    data["peak_wall_pressure_ratio"] = xr.Variable(
        _WALL_DIMS, table.wall["peak_wall_pressure"] / table.p_c_case,
        _attrs("1", "peak wall pressure over the characteristic pressure p_c = c0 "
                    "sqrt(rho0 P_inf)", formula=CHARACTERISTIC_PRESSURE,
               references=REFERENCES))
    long_unstable = ("time the run went unstable (summary.json instability.time; NaN if "
                     "it did not)")
    data["instability_time"] = xr.Variable(_WALL_DIMS, table.t_unstable["wall"],
                                           _attrs("s", long_unstable))
    data["instability_time_reference"] = xr.Variable(_REFERENCE_DIMS, table.t_unstable["ref"],
                                                     _attrs("s", long_unstable + " (no wall)"))
    return data


def _text_variables(table: _CaseTable) -> dict[str, xr.Variable]:
    """Status, status message, instability reason, case name and id of every case."""
    data: dict[str, xr.Variable] = {}
    for key in _TEXT_KEYS:
        data[key] = xr.Variable(_WALL_DIMS, table.wall_txt[key], {"long_name": _TEXT_LONG[key]})
        data[f"{key}_reference"] = xr.Variable(_REFERENCE_DIMS, table.ref_txt[key],
                                               {"long_name": _TEXT_LONG[key] + " (no wall)"})
    return data


def _history_variables(campaign: Campaign, table: _CaseTable,
                       axis: np.ndarray) -> dict[str, xr.Variable]:
    """The histories against t/t_inf (``time``) and the wall profiles against x/R0 (``x``)."""
    hist_wall, hist_ref = _histories_on_axis(table, axis)
    prof_wall, prof_ref = _profiles_on_grid(table)
    data: dict[str, xr.Variable] = {}
    for name, (cube_name, units, long_name) in _tables(campaign)[1].items():
        data[cube_name] = xr.Variable((*_WALL_DIMS, "time"), hist_wall[name],
                                      _attrs(units, long_name + ", against t/t_inf"))
        data[f"{cube_name}_reference"] = xr.Variable(
            (*_REFERENCE_DIMS, "time"), hist_ref[name],
            _attrs(units, _HISTORY_REFERENCE_LONG[name] + ", against t/t_inf"))
    for name, (units, long_name) in _PROFILES.items():
        data[name] = xr.Variable((*_WALL_DIMS, "x"), prof_wall[name], _attrs(units, long_name))
        data[f"{name}_reference"] = xr.Variable(
            (*_REFERENCE_DIMS, "x"), prof_ref[name],
            _attrs(units, long_name.replace("on the wall", "on the plane y = 0 through the "
                                            "cavity centre") + " (no wall)"))
    return data


def _coordinates(campaign: Campaign, axis: np.ndarray) -> dict[str, xr.Variable]:
    """x/R0 [1], variant (and its description), stand-off [1], P_inf [Pa], R0/dL, t/t_inf [1]."""
    return {
        "x": xr.Variable(("x",), PROFILE_AXIS, _attrs(
            "1", "position along the wall from under the cavity centre over R0, x/R0",
            axis="X")),
        "variant": xr.Variable(("variant",), np.asarray(campaign.variant_names, dtype=object),
                               {"long_name": "method variant ([[variant]] name of the "
                                             "campaign file, in file order)"}),
        "variant_description": xr.Variable(
            ("variant",), np.asarray([v.description for v in campaign.variants], dtype=object),
            {"long_name": "method variant description"}),
        "standoff": xr.Variable(("standoff",), np.asarray(campaign.standoffs, dtype=float),
                                _attrs("1", "stand-off gamma = d/R0: distance of the cavity "
                                            "centre to the wall over the cavity radius")),
        "p_inf": xr.Variable(("p_inf",), np.asarray(campaign.p_infs, dtype=float),
                             _attrs("Pa", "driving pressure P_inf")),
        "resolution": xr.Variable(("resolution",),
                                  np.asarray(campaign.resolutions, dtype=np.int64),
                                  _attrs("1", "resolution R0/dL (cavity radius over the "
                                              "particle spacing)")),
        "time": xr.Variable(("time",), axis, _attrs(
            "1", "time over the no-wall collapse time t_inf of the same variant, p_inf and "
                 "resolution, t/t_inf", axis="T")),
    }


def _global_attributes(campaign: Campaign, directory: Path,
                       table: _CaseTable) -> dict[str, Any]:
    """The cube's CF global attributes: provenance, the campaign file and case counts."""
    n_done = int((table.wall_txt["status"] == "done").sum()
                 + (table.ref_txt["status"] == "done").sum())
    axisymmetric = _axisymmetric(campaign)
    cavity = "spherical" if axisymmetric else "cylindrical"
    return {
        "Conventions": "CF-1.10",
        "title": f"sphmpi campaign {campaign.name}: {cavity} cavity collapse near a wall",
        "source": f"sphmpi {__version__} (2D weakly-compressible SPH)",
        # scene.geometry of the cases: "planar" (a cylinder) or "axisymmetric" (a sphere)
        "scene_geometry": "axisymmetric" if axisymmetric else "planar",
        "history": f"{datetime.now(timezone.utc).isoformat(timespec='seconds')} "
                   f"sphmpi campaign aggregate {directory}",
        "references": REFERENCES,
        "sphmpi_version": __version__,
        "git_commit": git_commit(),
        # the cube's aggregation commit above; the cases' runs may predate it
        "run_git_commits": " ".join(sorted(table.run_commits)) or "none",
        "python_version": sys.version.split()[0],
        "campaign_name": campaign.name,
        "campaign_description": campaign.description,
        "campaign_file": campaign.path,
        "campaign_toml": campaign.text,
        "ranks_per_case": campaign.ranks,
        "n_cases": len(campaign.cases),
        "n_cases_done": n_done,
        "n_cases_skipped": len(campaign.skipped),
        "time_normalisation": "histories are on t/t_inf, t_inf = collapse_time_reference of "
                              "the same (variant, p_inf, resolution)",
        "characteristic_pressure": CHARACTERISTIC_PRESSURE,
        "reference_cases": "the *_reference variables are the no-wall cases "
                           "(scene.standoff = \"none\") of each (variant, p_inf, "
                           "resolution); their probe sits at the cavity centre",
    }


def build_cube(campaign: Campaign, directory: Path, n_time: int = N_TIME) -> xr.Dataset:
    """Collect every case of ``campaign`` found under ``directory/cases`` into a Dataset.

    Parameters
    ----------
    campaign : Campaign
        The expanded campaign.
    directory : pathlib.Path
        The campaign directory (holding ``cases/<name>-<id>/``).
    n_time : int
        Points of the common normalised time axis.

    Returns
    -------
    xarray.Dataset
        The cube described in the module docstring.
    """
    table = _gather_cases(campaign, directory)
    axis = _normalised_time_axis(table, n_time)
    data = {**_scalar_variables(campaign, table), **_ratio_variables(campaign, table),
            **_text_variables(table), **_history_variables(campaign, table, axis)}
    return xr.Dataset(data, coords=_coordinates(campaign, axis),
                      attrs=_global_attributes(campaign, directory, table))


def aggregate(directory: str | Path, output: str | Path | None = None,
              campaign: Campaign | None = None) -> tuple[Path, xr.Dataset]:
    """Build the cube of the campaign in ``directory`` and write it atomically.

    Parameters
    ----------
    directory : str or pathlib.Path
        The campaign directory; its ``campaign.toml`` defines the cases
        unless ``campaign`` is given.
    output : str or pathlib.Path or None
        Where to write (default ``directory/cube.nc``).
    campaign : Campaign or None
        The campaign, if already loaded.

    Returns
    -------
    (pathlib.Path, xarray.Dataset)
        The file written and the cube.

    Raises
    ------
    CampaignError
        ``directory`` holds no campaign.
    """
    d = Path(directory)
    if campaign is None:
        f = d / "campaign.toml"
        if not f.is_file():
            raise CampaignError(f"'{d}' is not a campaign directory (no campaign.toml); run "
                                "sphmpi campaign run CAMPAIGN.toml --out DIR first")
        campaign = parse_campaign(f.read_text(encoding="utf-8"), str(f))
    cube = build_cube(campaign, d)
    out = Path(output) if output is not None else d / CUBE_FILE
    encoding: dict[str, dict[str, Any]] = {}
    for name, var in list(cube.variables.items()):
        if name in cube.coords:
            encoding[name] = {"_FillValue": None}
            if var.dtype == object:
                encoding[name]["dtype"] = str
        elif var.dtype.kind == "f":
            encoding[name] = {"_FillValue": np.nan}
        elif var.dtype == object:
            encoding[name] = {"dtype": str}
            if var.size == 0:  # netCDF4 cannot assign an empty object array to a VLEN str
                cube[name] = var.astype(str)
    with atomic_path(out) as tmp:
        cube.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=encoding)
    return out, cube
