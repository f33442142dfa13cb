"""netCDF time series of the run diagnostics, with the full resolved config.

The file has the dimension ``time``, whose coordinate is the simulated time
in seconds, and ``x``, the positions along the wall of the wall line's points
[m] (:data:`WALL_LINE_VARIABLES`: the wall pressure profile p(t, x) and its
peak and impulse profiles); every variable carries CF ``units`` and
``long_name`` attributes (see :data:`VARIABLES`). The resolved configuration is
stored twice as global attributes: flattened, one attribute per key (``config.<section>.<key>``),
for ``ncdump -h`` and ``xarray`` users, and whole as TOML text in
``config_toml``, which :func:`read_config_from_attrs` parses back, so a run
can be reproduced from its output file alone.

Open with ``xarray.open_dataset(path)`` (or netCDF4, ncview, Panoply...).
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

if TYPE_CHECKING:  # xarray costs ~0.4 s of import: only readers of the file need it
    import xarray as xr

from .atomic import atomic_path

__all__ = ["VARIABLES", "write_timeseries", "read_config_from_attrs", "config_to_toml",
           "flatten_config"]

#: name -> (CF/UDUNITS units, long_name) of every time-series variable.
VARIABLES: dict[str, tuple[str, str]] = {
    "time": ("s", "simulated time"),
    "step": ("1", "time step index"),
    "void_area": ("m2", "void area of the cavity (fluid fraction < 0.5)"),
    "equivalent_radius": ("m", "equivalent cavity radius R0*sqrt(A/A0)"),
    "max_speed": ("m s-1", "largest particle speed"),
    "jet_speed": ("m s-1",
                  "largest interpolated downward liquid speed on the axis inside the "
                  "initial cavity"),
    "wall_probe_pressure": ("Pa", "mean liquid pressure over the 0.01 mm wall probe disc"),
    "wall_force": ("N m-1", "force per unit depth on the wall line in excess of P_inf, "
                            "integral of (p - P_inf) dx"),
    "min_density": ("kg m-3", "smallest liquid density"),
    "min_liquid_pressure": ("Pa", "lowest liquid pressure (that of the smallest density, "
                            "sph.tension's EOS)"),
    "max_density": ("kg m-3", "largest liquid density"),
    "liquid_mass": ("kg m-1", "liquid mass per unit depth"),
    "kinetic_energy": ("J m-1", "liquid kinetic energy per unit depth"),
    "dt": ("s", "time step size"),
}

#: the variables whose units or meaning the axisymmetric scene (scene.geometry) changes:
#: its particles are rings, so its integrals are the sphere's
AXISYMMETRIC_VARIABLES: dict[str, tuple[str, str]] = {
    "void_area": ("m2", "void area of the cavity's meridional section (fluid fraction < 0.5)"),
    "equivalent_radius": ("m", "equivalent spherical cavity radius R0*(V/V0)^(1/3)"),
    "wall_force": ("N", "force on the wall in excess of P_inf, integral of "
                        "(p - P_inf) 2 pi r dr"),
    "liquid_mass": ("kg", "liquid mass"),
    "kinetic_energy": ("J", "liquid kinetic energy"),
}


def variables_of(config: Mapping[str, Mapping[str, Any]]) -> dict[str, tuple[str, str]]:
    """:data:`VARIABLES` as the run of ``config`` (section -> key -> value) writes them."""
    if config.get("scene", {}).get("geometry") == "axisymmetric":
        return {**VARIABLES, **AXISYMMETRIC_VARIABLES}
    return VARIABLES


#: name -> (dimensions, units, long_name) of the wall line's variables
WALL_LINE_VARIABLES: dict[str, tuple[tuple[str, ...], str, str]] = {
    "x": (("x",), "m", "position along the wall from under the cavity centre"),
    "wall_pressure_profile": (("time", "x"), "Pa", "liquid pressure on the wall line"),
    "peak_wall_pressure_profile": (("x",), "Pa", "largest liquid pressure on the wall line "
                                                 "over the run"),
    "wall_impulse_profile": (("x",), "Pa s", "time integral of (p - P_inf)^+ on the wall "
                                             "line over the run"),
}

Scalar = str | int | float | bool | None
AttrValue = str | int | float

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _scalar(value: Any) -> Any:
    """numpy scalars -> Python scalars; anything else unchanged."""
    if isinstance(value, np.generic):
        return value.item()
    return value


def _attr_value(value: Any) -> AttrValue:
    """Convert one value to a type a netCDF attribute can hold.

    bool -> int (0/1), int -> int, float -> float, str -> str, None -> "none";
    anything else (e.g. a list) -> its ``str``.
    """
    value = _scalar(value)
    if value is None:
        return "none"
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, (int, float, str)):
        return value
    return str(value)


def flatten_config(config: Mapping[str, Mapping[str, Any]]) -> dict[str, AttrValue]:
    """Flatten section -> key -> value into ``{"config.<section>.<key>": value}``.

    Parameters
    ----------
    config : mapping
        Resolved configuration, e.g. ``Config.to_dict()``.

    Returns
    -------
    dict
        Attribute name -> str/int/float (None becomes the string "none",
        bools become 0/1).
    """
    out: dict[str, AttrValue] = {}
    for section, keys in config.items():
        if not isinstance(keys, Mapping):
            raise TypeError(f"config section '{section}' must be a mapping of key -> value, "
                            f"got {type(keys).__name__}")
        for key, value in keys.items():
            out[f"config.{section}.{key}"] = _attr_value(value)
    return out


# ----------------------------------------------------------------------------- TOML


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_string(key)


def _toml_string(text: str) -> str:
    out = ['"']
    for ch in text:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(value: Any, where: str) -> str:
    value = _scalar(value)
    if value is None:
        return '"none"'  # TOML has no null; sphmpi spells "absent" as "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest round-trip form, valid TOML (1e-05, 5000000.0)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, where) for v in value) + "]"
    raise TypeError(f"config value {where} of type {type(value).__name__} cannot be written "
                    "as TOML (expected str, int, float, bool, None or a list of them)")


def config_to_toml(config: Mapping[str, Mapping[str, Any]]) -> str:
    """Serialise a section -> key -> scalar configuration as TOML text.

    Parameters
    ----------
    config : mapping
        Section name -> (key -> str/int/float/bool/None or list of those).
        None is written as the string ``"none"`` (TOML has no null).

    Returns
    -------
    str
        TOML text that ``tomllib.loads`` parses back to the same values.
    """
    lines: list[str] = []
    for section, keys in config.items():
        if not isinstance(keys, Mapping):
            raise TypeError(f"config section '{section}' must be a mapping of key -> value, "
                            f"got {type(keys).__name__}")
        if lines:
            lines.append("")
        lines.append(f"[{_toml_key(section)}]")
        for key, value in keys.items():
            lines.append(f"{_toml_key(key)} = {_toml_value(value, f'{section}.{key}')}")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- netCDF


def write_timeseries(path: str | os.PathLike[str], series: Mapping[str, np.ndarray],
                     config: Mapping[str, Mapping[str, Any]],
                     attrs: Mapping[str, AttrValue | bool | None],
                     wall_line: Mapping[str, np.ndarray] | None = None) -> None:
    """Write the diagnostics time series to a netCDF-4 file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination ``.nc`` file; its directory must exist.
    series : mapping of str -> numpy.ndarray
        Variable name -> 1-D array, one value per output step, in the units
        of :data:`VARIABLES`. Must contain ``"time"`` [s], which becomes the
        coordinate of dimension ``time``. All arrays have the same length.
    config : mapping
        Fully resolved configuration, section -> key -> scalar.
    attrs : mapping
        Extra global attributes (``sphmpi_version``, ``command`` ...).
    wall_line : mapping of str -> numpy.ndarray, optional
        The variables of :data:`WALL_LINE_VARIABLES` (``x`` among them), shaped as
        their dimensions say.

    Raises
    ------
    KeyError
        A variable is not in :data:`VARIABLES`, or ``"time"`` is missing.
    ValueError
        An array is not 1-D or its length differs from that of ``time``.
    """
    unknown = sorted(set(series) - set(VARIABLES))
    if unknown:
        raise KeyError(f"time-series variable(s) {unknown} not in sphmpi.io.VARIABLES; "
                       f"known: {sorted(VARIABLES)}. Add units and long_name there first.")
    if "time" not in series:
        raise KeyError("time series needs a 'time' variable [s] as its coordinate")

    table = variables_of(config)
    time = np.asarray(series["time"], dtype=np.float64)
    if time.ndim != 1:
        raise ValueError(f"'time' must be 1-D, got shape {time.shape}")
    # netCDF4 directly, not xarray: the file is the same, and a run does not pay xarray's
    # and pandas' import (~0.4 s) to write it; readers use xarray.open_dataset
    import netCDF4

    variables: dict[str, tuple[np.ndarray, dict[str, str]]] = {}
    for name, values in series.items():
        arr = np.asarray(values)
        if arr.shape != time.shape:
            raise ValueError(f"time-series variable '{name}' has shape {arr.shape}, "
                             f"expected {time.shape} like 'time'")
        if arr.dtype == bool:
            arr = arr.astype(np.int8)
        units, long_name = table[name]
        variables[name] = (arr, {"units": units, "long_name": long_name})
    variables["time"] = (time, {**variables["time"][1], "axis": "T"})

    global_attrs: dict[str, AttrValue] = {"Conventions": "CF-1.10"}
    global_attrs.update(flatten_config(config))
    global_attrs["config_toml"] = config_to_toml(config)
    for key, value in attrs.items():
        global_attrs[key] = _attr_value(value)

    with atomic_path(path) as tmp:
        with netCDF4.Dataset(tmp, "w", format="NETCDF4") as nc:
            nc.createDimension("time", len(time))
            for name in ["time", *sorted(set(variables) - {"time"})]:
                arr, var_attrs = variables[name]
                # no fill value: NaN means "not defined at this step" and stays NaN
                var = nc.createVariable(name, arr.dtype, ("time",), fill_value=False,
                                        contiguous=True)
                var.setncatts(var_attrs)
                var[:] = arr
            if wall_line is not None:
                nc.createDimension("x", len(wall_line["x"]))
                for name, values in wall_line.items():
                    dims, units, long_name = WALL_LINE_VARIABLES[name]
                    var = nc.createVariable(name, np.float64, dims, fill_value=False)
                    var.setncatts({"units": units, "long_name": long_name,
                                   **({"axis": "X"} if name == "x" else {})})
                    var[:] = np.asarray(values, dtype=np.float64)
            nc.setncatts(global_attrs)


def read_config_from_attrs(ds: xr.Dataset) -> dict[str, dict[str, Any]]:
    """Parse the configuration stored in a time-series file back to a dict.

    Parameters
    ----------
    ds : xarray.Dataset
        A dataset opened from a file written by :func:`write_timeseries`.

    Returns
    -------
    dict
        Section -> key -> value, as passed to ``write_timeseries`` (None
        values come back as the string ``"none"``).

    Raises
    ------
    KeyError
        The dataset has no ``config_toml`` attribute.
    """
    try:
        text = ds.attrs["config_toml"]
    except KeyError:
        raise KeyError("dataset has no 'config_toml' global attribute: "
                       "not written by sphmpi.io.write_timeseries") from None
    return tomllib.loads(str(text))
