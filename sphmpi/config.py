"""Run configuration: one frozen dataclass tree, SI units throughout.

Parameters are layered (as in pyro2): defaults -> preset -> TOML file ->
``section.key=value`` overrides. Every key has a default, a unit and a
validation rule; anything wrong raises :class:`ConfigError` with one line
naming the key and the rule, which the CLI prints before exiting with code 2.

The defaults are the paper's scene (R0 = 100 um, gamma = 1.2, P_inf = 5 MPa)
with sphmpi's most accurate method; ``preset = "paper"`` gives the paper's
numerical settings exactly (Lucy, h = 1.3 dL, alpha = 1, dt = 1e-10 s, fixed
shell).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Mapping

KERNELS = ("wendland_c2", "cubic_spline", "lucy")
WALLS = ("mirror", "dynamic", "fixed_density", "adami")
BOUNDARIES = ("pressure", "unbounded", "fixed_shell")
SYMMETRIES = ("none", "half", "quarter", "auto")
GEOMETRIES = ("planar", "axisymmetric")
#: sph.tension (physics.eos.TENSION_MODELS, kept here so that config imports no numba)
TENSION_MODELS = ("tait", "cutoff")
INTEGRATORS = ("symplectic", "predictor")


class ConfigError(ValueError):
    """Bad input: the message is one line naming the key and the rule."""


@dataclass(frozen=True)
class Option:
    """Metadata of one key: unit (SI), rule text and a check returning ok."""

    unit: str
    rule: str
    check: Callable[[Any], bool]
    hint: str = ""


def _pos(v: Any) -> bool:
    return _is_real(v) and v > 0 and math.isfinite(v)


def _is_seconds(v: str) -> bool:
    try:
        return v.endswith("s") and float(v[:-1]) > 0
    except ValueError:
        return False


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class SceneConfig:
    """Geometry and driving of the cavity (paper section 2.2, Fig 1)."""

    cavity_radius: float = 100e-6
    p_inf: float = 5e6
    standoff: float | str = 1.2
    resolution: int = 40
    liquid_radius: float = 5.0
    boundary: str = "pressure"
    symmetry: str = "auto"
    #: radius [R0] of the fully resolved region; beyond it the liquid, the far-field
    #: ring and the wall have twice the spacing (scene.geometry); "none": dL everywhere;
    #: "auto": AUTO_FINE_RADIUS where the scene admits it (:func:`resolve_fine_radius`)
    fine_radius: float | str = "auto"
    #: "planar": the (x, y) plane of a cylindrical cavity, masses per unit depth [kg/m];
    #: "axisymmetric": the (r, z) half plane of a spherical cavity on the axis x = r = 0,
    #: ring masses [kg] (sphmpi.physics.axisymmetric)
    geometry: str = "planar"


@dataclass(frozen=True)
class SphConfig:
    """SPH method: kernel, smoothing length, artificial viscosity, liquid."""

    kernel: str = "wendland_c2"
    h_over_dl: float = 1.3
    alpha: float = 0.1
    viscosity_eps: float = 0.01
    c0: float = 1484.0
    rho0: float = 1000.0
    skin: float = 0.4
    #: the wall: "mirror" (default) is the liquid's mirror image in the wall plane,
    #: the exact free-slip rigid wall of an inviscid liquid (ghost particles by
    #: reflection: Libersky et al. 1993, J. Comput. Phys. 109:67; Colagrossi &
    #: Landrini 2003, J. Comput. Phys. 191:448); nothing crosses it, and at gamma = 0
    #: it reproduces the free collapse cut in half; the particle walls are the
    #: paper's (fixed_density) and the SPH literature's alternatives
    wall: str = "mirror"
    #: sph.wall = "dynamic": may the wall's density fall below rho0, i.e. the wall pull
    #: on the liquid? false holds it at >= rho0, as DualSPHysics's dynamic boundary
    #: does; true keeps the peak wall pressure closer to the Adami wall's
    #: (docs/design-notes.md, "Wall models")
    wall_tension: bool = True
    gradient_correction: str = "lattice"
    delta: float = 0.0
    #: the liquid under tension (physics.eos.liquid_pressure): "tait" holds it down to
    #: -B, "cutoff" clips the pressure at vapour_pressure [Pa] (water at 20 C: 2.34 kPa)
    tension: str = "tait"
    vapour_pressure: float = 2.34e3
    # instability detector (sphmpi.run.stability.UnstableRun): bounds on the liquid density
    # [rho0] and on its kinetic energy [P_inf pi R0^2, the far field's work on the cavity].
    # Measured KE_max / (P_inf pi R0^2) of completed runs: 0.72-0.89 (Wendland C2, cubic
    # spline, Lucy at h = 1.5 dL; gamma 1.2 and free, 5 and 50 MPa, R0/dL 10-20), but Lucy
    # at h = 1.3 dL with lattice-corrected gradients gains energy (at the pressure ring):
    # 1.5, 2.0, 3.6 at R0/dL 10, 20, 40, and 5.0 at h = 2 dL, alpha 0; blow-ups (CFL 2)
    # reach 50-60000 within 10 steps. 10 leaves a factor 2 to 3 above every completed run.
    min_density: float = 0.5
    max_density: float = 2.0
    max_kinetic_energy: float = 10.0


@dataclass(frozen=True)
class TimeConfig:
    """Time stepping: integrator, fixed dt in seconds or "cfl"; end time or "auto".

    ``integrator = "symplectic"`` (default) is leapfrog with the density
    drifted like the positions, at the midpoint (numerics.integrator): it
    keeps the liquid's sound waves neutral, so CFL 0.7 (the default) is safe
    wherever CFL 0.5 is (docs/design-notes.md, 'Integrators and time step');
    ``"predictor"`` is LAMMPS's ``fix sph`` (density kicked like the
    velocities, rates at predicted values; the paper's), whose sound waves grow
    slowly unless the viscosity damps them (CFL 0.25 with alpha = 0.1).

    ``t_end = "auto"`` stops once the scene's observables are captured: the
    collapse (t_c) is detected and, with a wall, the wall probe pressure has
    decayed after its last peak, i.e. its excess over P_inf has stayed below
    ``decay_fraction`` of the peak's excess for ``auto_margin`` t_c. Without a
    wall it stops at t_c (1 + auto_margin). No collapse by ``max_time_factor``
    Rayleigh-Plesset times: status ``no_collapse``.
    """

    integrator: str = "symplectic"
    dt: float | str = "cfl"
    cfl: float = 0.7
    t_end: float | str = "auto"
    auto_margin: float = 0.1
    decay_fraction: float = 0.1
    max_time_factor: float = 3.0


@dataclass(frozen=True)
class OutputConfig:
    """Where and how often to write diagnostics and snapshots."""

    dir: str = "out"
    every: int = 10
    snapshot_every: int = 0
    #: half- and quarter-domain snapshots hold the whole scene (the simulated particles and
    #: their mirror images, io.snapshots.mirror_fields), so that a viewer shows the cavity
    snapshot_mirror: bool = True
    progress_seconds: float = 5.0
    checkpoint_every: int | str = 0


@dataclass(frozen=True)
class ParallelConfig:
    """Slab decomposition: slab axis, the load-imbalance that triggers re-balancing and
    what each rank's share of the work follows."""

    axis: str = "x"
    rebalance_threshold: float = 0.03
    balance: str = "time"


@dataclass(frozen=True)
class Config:
    """The whole run configuration. Build with :func:`load_config`."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    sph: SphConfig = field(default_factory=SphConfig)
    time: TimeConfig = field(default_factory=TimeConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    parallel: ParallelConfig = field(default_factory=ParallelConfig)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Fully resolved parameters, section -> key -> value."""
        return dataclasses.asdict(self)

    @property
    def has_wall(self) -> bool:
        return self.scene.standoff != "none"

    @property
    def symmetry(self) -> str:
        """Resolved symmetry: "none", "half" (x >= 0) or "quarter" (x, y >= 0)."""
        if self.scene.symmetry == "auto":
            return "half" if self.has_wall else "quarter"
        return self.scene.symmetry

    @property
    def axisymmetric(self) -> bool:
        """True for the (r, z) scene of a spherical cavity (scene.geometry)."""
        return self.scene.geometry == "axisymmetric"

    @property
    def rayleigh_plesset_r_inf(self) -> float:
        """r_inf [m] of the scene's Rayleigh-Plesset reference: R_S, where the far-field
        ring holds P_inf, or infinity beyond the unbounded outer flow (scene.boundary)."""
        s = self.scene
        return math.inf if s.boundary == "unbounded" else s.liquid_radius * s.cavity_radius

    @property
    def mirror_planes(self) -> tuple[str, ...]:
        """Mirror planes through the cavity centre: () , ("x",) or ("x", "y")."""
        return {"none": (), "half": ("x",), "quarter": ("x", "y")}[self.symmetry]

    @property
    def wall_mirror(self) -> tuple[str, float] | None:
        """The wall as a mirror plane, ("y", -d) [m], with sph.wall = "mirror" (else None)."""
        if not self.has_wall or self.sph.wall != "mirror":
            return None
        return ("y", -float(self.scene.standoff) * self.scene.cavity_radius)

    @property
    def dl(self) -> float:
        """Initial particle spacing dL = R0 / resolution [m]."""
        return self.scene.cavity_radius / self.scene.resolution

    @property
    def h(self) -> float:
        """Smoothing length h = h_over_dl * dL [m]."""
        return self.sph.h_over_dl * self.dl


SECTIONS: dict[str, type] = {
    "scene": SceneConfig,
    "sph": SphConfig,
    "time": TimeConfig,
    "output": OutputConfig,
    "parallel": ParallelConfig,
}

OPTIONS: dict[str, dict[str, Option]] = {
    "scene": {
        "cavity_radius": Option(
            "m", "must be in [1e-7, 0.1] m", lambda v: _pos(v) and 1e-7 <= v <= 0.1,
            "it is in metres: 100 um is 100e-6"),
        "p_inf": Option(
            "Pa", "must be in [1e3, 1e10] Pa", lambda v: _pos(v) and 1e3 <= v <= 1e10,
            "it is in pascals: 5 MPa is 5e6"),
        "standoff": Option(
            "1 (d/R0)", 'must be a number in [0, 10] or "none" (no wall)',
            lambda v: v == "none" or (_is_real(v) and 0 <= v <= 10)),
        "resolution": Option(
            "1 (R0/dL)", "must be an integer in [4, 2000]",
            lambda v: isinstance(v, int) and not isinstance(v, bool) and 4 <= v <= 2000),
        "liquid_radius": Option(
            "R0", "must be in (1.5, 50] cavity radii", lambda v: _pos(v) and 1.5 < v <= 50,
            "it is in units of the cavity radius R0"),
        "boundary": Option(
            "", f"must be one of {', '.join(BOUNDARIES)} (pressure: P_inf held at R_S; "
            "unbounded: the liquid beyond R_S as the flow of an unbounded liquid, "
            "axisymmetric scene only; fixed_shell: the paper's shell at rest)",
            lambda v: v in BOUNDARIES),
        "symmetry": Option(
            "", f"must be one of {', '.join(SYMMETRIES)} (auto: quarter without a wall, "
            "else half)", lambda v: v in SYMMETRIES),
        "fine_radius": Option(
            "R0", 'must be "auto", "none" (full resolution everywhere) or a radius in '
            "(1.2, 50] cavity radii (beyond it particles have twice the spacing)",
            lambda v: v in ("auto", "none") or (_pos(v) and 1.2 < v <= 50),
            "it is in units of the cavity radius R0, e.g. 2.0"),
        "geometry": Option(
            "", 'must be "planar" (a cylindrical cavity in the (x, y) plane) or '
            '"axisymmetric" (a spherical cavity: x is the distance r from the axis, y the '
            "axial coordinate z)", lambda v: v in GEOMETRIES),
    },
    "sph": {
        "kernel": Option("", f"must be one of {', '.join(KERNELS)}", lambda v: v in KERNELS),
        "h_over_dl": Option("1", "must be in [0.9, 3]", lambda v: _pos(v) and 0.9 <= v <= 3),
        "alpha": Option("1", "must be in [0, 5]", lambda v: _is_real(v) and 0 <= v <= 5),
        "viscosity_eps": Option("1", "must be in (0, 1]", lambda v: _pos(v) and v <= 1),
        "c0": Option("m/s", "must be in [10, 1e5] m/s", lambda v: _pos(v) and 10 <= v <= 1e5),
        "rho0": Option("kg/m^3", "must be in [1, 1e5] kg/m^3",
                       lambda v: _pos(v) and 1 <= v <= 1e5),
        "skin": Option("dL", "must be in [0, 2] particle spacings",
                       lambda v: _is_real(v) and 0 <= v <= 2),
        "delta": Option("1", "must be in [0, 1] (delta-SPH density diffusion; 0 = off, "
                        "the paper's)", lambda v: _is_real(v) and 0 <= v <= 1),
        "tension": Option(
            "", 'must be "tait" (the liquid holds tension down to -B, the Tait EOS as it '
            'is) or "cutoff" (the pressure clipped from below at sph.vapour_pressure: the '
            'cut-off model of cavitation)', lambda v: v in TENSION_MODELS),
        "vapour_pressure": Option(
            "Pa", "must be a finite pressure in [0, 1e8] Pa (the floor of the liquid "
            'pressure with sph.tension = "cutoff")',
            lambda v: _is_real(v) and math.isfinite(v) and 0 <= v <= 1e8,
            "it is in pascals: water's at 20 C is 2.34e3"),
        "gradient_correction": Option(
            "", 'must be "lattice" (kernel gradients divided by their lattice sum, '
            'physics.kernels.lattice_gradient_factor) or "none"',
            lambda v: v in ("lattice", "none")),
        "wall": Option("", f"must be one of {', '.join(WALLS)} (mirror: the liquid's mirror "
                       "image in the wall plane, free-slip; dynamic: wall particles whose "
                       "density follows the continuity equation; fixed_density: the paper's; "
                       "adami: pressure extrapolated from the liquid, free-slip, Adami et al. "
                       "2012)",
                       lambda v: v in WALLS),
        "wall_tension": Option(
            "", "must be true or false (true, the default: the dynamic wall's density may "
            "fall below rho0, so the wall can pull on the liquid; false: it is held at >= "
            "rho0, so the wall pushes but never pulls)", lambda v: isinstance(v, bool)),
        "min_density": Option(
            "rho0", "must be in (0, 1) (a liquid density below this stops the run as "
            "unstable)", lambda v: _pos(v) and v < 1, "it is a fraction of rho0, e.g. 0.5"),
        "max_density": Option(
            "rho0", "must be in (1, 100] (a liquid density above this stops the run as "
            "unstable)", lambda v: _pos(v) and 1 < v <= 100, "it is a multiple of rho0, e.g. 2"),
        "max_kinetic_energy": Option(
            "P_inf pi R0^2 (axisymmetric: P_inf 4/3 pi R0^3)", "must be in (0, 1000] (liquid "
            "kinetic energy above this many times the far field's work on the empty cavity "
            "stops the run as unstable)",
            lambda v: _pos(v) and v <= 1000),
    },
    "time": {
        "integrator": Option("", 'must be "symplectic" or "predictor"',
                             lambda v: v in INTEGRATORS,
                             "predictor is LAMMPS's fix sph, the paper's"),
        "dt": Option("s", 'must be "cfl" or a time step in (0, 1e-6] s',
                     lambda v: v == "cfl" or (_pos(v) and v <= 1e-6),
                     "the paper's step is 1e-10"),
        "cfl": Option("1", "must be in (0, 2] (the predictor integrator may go unstable "
                      "above ~0.25-0.5: see docs/stability.png)", lambda v: _pos(v) and v <= 2),
        "t_end": Option("s", 'must be "auto" or an end time in (0, 1] s',
                        lambda v: v == "auto" or (_pos(v) and v <= 1)),
        "auto_margin": Option("t_c", "must be in [0, 5] collapse times",
                              lambda v: _is_real(v) and 0 <= v <= 5,
                              "t_end = auto stops this long after the collapse and the "
                              "last loud wall pressure"),
        "decay_fraction": Option("1", "must be in (0, 1)",
                                 lambda v: _pos(v) and v < 1,
                                 "the wall pressure has decayed when its excess over "
                                 "P_inf stays below this fraction of the peak's"),
        "max_time_factor": Option("t_RP", "must be in (1, 100] Rayleigh-Plesset times",
                                  lambda v: _pos(v) and 1 < v <= 100),
    },
    "output": {
        "dir": Option("", "must be a non-empty path", lambda v: isinstance(v, str) and v != ""),
        "every": Option("steps", "must be an integer >= 1",
                        lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1),
        "snapshot_every": Option("steps", "must be an integer >= 0 (0 = no snapshots; "
                                 "with snapshots, the output step that first finds the "
                                 "collapse writes one too)",
                                 lambda v: (isinstance(v, int) and not isinstance(v, bool)
                                            and v >= 0)),
        "snapshot_mirror": Option(
            "", "must be true or false (true: snapshots of a half- or quarter-domain run hold "
            "the whole scene, the particles mirrored across the symmetry planes, with the "
            "field mirrored = 1 on the images; false: the simulated particles only)",
            lambda v: isinstance(v, bool), "OVITO and ParaView show the whole cavity with true"),
        "progress_seconds": Option("s", "must be > 0", _pos),
        "checkpoint_every": Option(
            "steps or s", 'must be a step count >= 0 (0 = none) or wall seconds like "600s"',
            lambda v: (isinstance(v, int) and not isinstance(v, bool) and v >= 0)
            or (isinstance(v, str) and _is_seconds(v))),
    },
    "parallel": {
        "axis": Option("", 'must be "x" or "y"', lambda v: v in ("x", "y")),
        "rebalance_threshold": Option(
            "1", "must be in (0, 10] (0.03 = re-balance when a rank's work, listed pairs + 2 "
            "per particle + the void test's share, is 3% above its share)",
            lambda v: _pos(v) and v <= 10),
        "balance": Option(
            "", 'must be "time" (each rank\'s share of the work by its measured speed: '
            'faster where cores run at different speeds; the order of the sums, and so the '
            'last digits, vary from run to run) or "work" (equal shares of the listed '
            'pairs: a rerun on as many ranks repeats bit for bit)',
            lambda v: v in ("work", "time")),
    },
}

PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    # The paper's numerical settings (Albano & Alexiadis 2021, section 2.2).
    "paper": {
        "sph": {"kernel": "lucy", "h_over_dl": 1.3, "alpha": 1.0, "wall": "fixed_density",
                "gradient_correction": "none", "delta": 0.0},
        # cfl: the predictor's safe step, for a run that swaps the fixed step for
        # dt = "cfl" (unused otherwise); also the value the preset's campaign cases were
        # run with (the default then), so that they keep their identity
        "time": {"dt": 1e-10, "integrator": "predictor", "cfl": 0.25},
        "scene": {"boundary": "fixed_shell", "fine_radius": "none"},
    },
}


def _nearest(name: str, choices: list[str]) -> str:
    close = difflib.get_close_matches(name, choices, n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _coerce(section: str, key: str, value: Any) -> Any:
    """Make TOML ints acceptable for float keys; keep strings for choice keys."""
    default = getattr(SECTIONS[section](), key)
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse ``section.key=value``; the value is read as a TOML value, else a string."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError(f"--set '{text}': expected section.key=value, e.g. scene.resolution=20")
    lhs, rhs = text.split("=", 1)
    section, key = lhs.strip().split(".", 1)
    rhs = rhs.strip()
    try:
        value = tomllib.loads(f"v = {rhs}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs  # bare words such as lucy or none
    return section, key, value


def _merge(layers: dict[str, dict[str, Any]], section: str, key: str, value: Any,
           origin: str) -> None:
    if section not in SECTIONS:
        raise ConfigError(f"{origin}: unknown section '{section}'"
                          f"{_nearest(section, list(SECTIONS))}; sections are "
                          f"{', '.join(SECTIONS)}")
    valid = [f.name for f in fields(SECTIONS[section])]
    if key not in valid:
        raise ConfigError(f"{origin}: unknown key '{section}.{key}'"
                          f"{_nearest(key, valid)}")
    layers.setdefault(section, {})[key] = value


def load_config(path: str | Path | None = None, overrides: list[str] | None = None,
                preset: str | None = None,
                extra: Mapping[str, Mapping[str, Any]] | None = None) -> Config:
    """Build and validate a :class:`Config`.

    Parameters
    ----------
    path : TOML scene file or None. A top-level ``preset = "paper"`` is allowed.
    overrides : ``section.key=value`` strings, applied last.
    preset : name in :data:`PRESETS`, applied before the file.
    extra : section -> key -> value applied after the file, before overrides
        (used by commands such as ``validate`` that fix some keys).
    """
    layers: dict[str, dict[str, Any]] = {}
    file_data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"scene file '{p}' does not exist")
        try:
            file_data = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"scene file '{p}' is not valid TOML: {exc}") from None
        preset = file_data.pop("preset", preset)
    if preset is not None:
        if preset not in PRESETS:
            raise ConfigError(f"unknown preset '{preset}'{_nearest(str(preset), list(PRESETS))};"
                              f" presets are {', '.join(PRESETS)}")
        for section, values in PRESETS[preset].items():
            for key, value in values.items():
                _merge(layers, section, key, value, f"preset {preset}")
    for section, values in file_data.items():
        if not isinstance(values, dict):
            raise ConfigError(f"scene file: '{section}' must be a [section] table, "
                              f"e.g. [scene] resolution = 20")
        for key, value in values.items():
            _merge(layers, section, key, value, f"scene file '{path}'")
    for section, values in (extra or {}).items():
        for key, value in values.items():
            _merge(layers, section, key, value, "command line")
    for text in overrides or []:
        section, key, value = parse_override(text)
        _merge(layers, section, key, value, f"--set {text}")
    return build_config(layers)


def build_config(layers: Mapping[str, Mapping[str, Any]]) -> Config:
    """Validate section -> key -> value and build the frozen Config."""
    parts = {}
    for section, cls in SECTIONS.items():
        values = {}
        for key, value in layers.get(section, {}).items():
            value = _coerce(section, key, value)
            opt = OPTIONS[section][key]
            if not opt.check(value):
                hint = f"; {opt.hint}" if opt.hint else ""
                unit = f" [{opt.unit}]" if opt.unit else ""
                raise ConfigError(f"{section}.{key} = {value!r}{unit}: {opt.rule}{hint}")
            values[key] = value
        parts[section] = cls(**values)
    cfg = Config(**parts)
    # stored resolved, so that every output (and a campaign case's identity) holds the
    # radius the run used
    cfg = dataclasses.replace(cfg, scene=dataclasses.replace(
        cfg.scene, fine_radius=resolve_fine_radius(cfg)))
    _check_consistency(cfg)
    return cfg


#: the fine region's radius [R0] of scene.fine_radius = "auto": validated over paper
#: Fig 4's matrix, R0/dL 10-80 and against Eq 6 (docs/design-notes.md, 'Two resolution levels')
AUTO_FINE_RADIUS = 2.0
#: "auto" keeps one level below this liquid radius [R0]: a coarse ring under 1 R0 thick
#: saves little and puts the level interface near the far-field boundary
AUTO_MIN_LIQUID_RADIUS = 3.0


def resolve_fine_radius(cfg: Config) -> float | str:
    """scene.fine_radius with "auto" resolved: AUTO_FINE_RADIUS [R0] if the scene admits
    two levels (sph.wall is not "adami", which takes two levels only when they are asked
    for: validated on fewer scenes, docs/design-notes.md, 'Two resolution levels'; liquid_radius >=
    AUTO_MIN_LIQUID_RADIUS; a coarse ring at least three coarse kernel supports thick;
    the planar geometry), else "none". Other values are returned as they are."""
    s = cfg.scene
    if s.fine_radius != "auto":
        return s.fine_radius
    if s.geometry == "axisymmetric":
        return "none"
    coarse_support = 2.0 * _support_dl(cfg) / s.resolution  # [R0]
    if (cfg.sph.wall == "adami" or s.liquid_radius < AUTO_MIN_LIQUID_RADIUS
            or s.liquid_radius - AUTO_FINE_RADIUS < 3.0 * coarse_support):
        return "none"
    return AUTO_FINE_RADIUS


def _support_dl(cfg: Config) -> float:
    """The kernel support [dL]: h for Lucy, 2h for the others."""
    return cfg.sph.h_over_dl * (1.0 if cfg.sph.kernel == "lucy" else 2.0)


def _check_consistency(cfg: Config) -> None:
    s = cfg.scene
    if cfg.has_wall and float(s.standoff) >= s.liquid_radius - 1.0:
        raise ConfigError(f"scene.standoff = {s.standoff} puts the wall outside the liquid "
                          f"(liquid_radius = {s.liquid_radius} R0): use a standoff below "
                          f"{s.liquid_radius - 1.0:g} or a larger liquid_radius")
    if s.symmetry == "quarter" and cfg.has_wall:
        raise ConfigError("scene.symmetry = 'quarter' needs the free collapse (standoff = "
                          "\"none\"): a wall breaks the up-down symmetry; use 'half'")
    if s.geometry == "axisymmetric":
        _check_axisymmetric(cfg)
    elif s.boundary == "unbounded":
        raise ConfigError('scene.boundary = "unbounded" needs scene.geometry = "axisymmetric":'
                          " the potential of a line sink grows without bound, and a cylinder"
                          ' in unbounded liquid does not collapse; use "pressure" (P_inf at'
                          " R_S, paper Eq 6)")
    if cfg.sph.tension == "cutoff" and cfg.sph.vapour_pressure >= s.p_inf:
        raise ConfigError(f"sph.vapour_pressure = {cfg.sph.vapour_pressure:g} Pa is not below "
                          f"scene.p_inf = {s.p_inf:g} Pa: with sph.tension = \"cutoff\" the "
                          "liquid at rest would be clipped; use a vapour pressure below P_inf")
    support = _support_dl(cfg)
    if s.fine_radius != "none":
        if float(s.fine_radius) >= s.liquid_radius:
            raise ConfigError(f"scene.fine_radius = {s.fine_radius} is not inside the liquid "
                              f"(liquid_radius = {s.liquid_radius} R0): use a smaller one, or "
                              '"none" for full resolution everywhere')
    if support <= 1.0:
        # no lattice neighbour lies strictly inside the support: no forces at all
        raise ConfigError(f"sph.h_over_dl = {cfg.sph.h_over_dl} with kernel {cfg.sph.kernel}: "
                          f"the support ({support:g} dL) reaches no neighbour particle; use "
                          "h_over_dl > 1 (the paper's is 1.3)")
    if (s.liquid_radius - 1.0) * s.resolution < 3 * support:
        raise ConfigError(f"scene.liquid_radius = {s.liquid_radius}: the liquid ring must be at "
                          f"least three kernel supports thick at resolution {s.resolution}")


def _check_axisymmetric(cfg: Config) -> None:
    """The axisymmetric scene's rules: the axis is the mirror plane x = 0 of a half or
    quarter domain, and the wall and resolution levels it supports."""
    s = cfg.scene
    if s.symmetry == "none":
        raise ConfigError('scene.geometry = "axisymmetric" needs scene.symmetry = "half", '
                          '"quarter" or "auto": the axis r = 0 is the mirror plane x = 0')
    if cfg.has_wall and cfg.sph.wall != "mirror":
        raise ConfigError(f'sph.wall = "{cfg.sph.wall}" is planar only: the axisymmetric '
                          'scene takes the mirror wall (sph.wall = "mirror")')
    if s.fine_radius not in ("auto", "none"):
        raise ConfigError(f"scene.fine_radius = {s.fine_radius}: two resolution levels are "
                          'planar only; use "none" (or "auto") with scene.geometry = '
                          '"axisymmetric"')


def estimated_particles(cfg: Config) -> float:
    """Particle count of the full scene (liquid + far-field ring + wall; no symmetry
    reduction: divide by 2 ** len(cfg.mirror_planes) for the part that is built), from
    the areas of scene.geometry's regions over the lattice cell, without building them.

    The region {r < R_S + shell, y > -d - shell} less the cavity {r < R0, y > -d}
    (no wall: d = inf; the mirror wall, which has no particles: y > -d), its part
    inside scene.fine_radius over dL^2 and the rest over (2 dL)^2 (two levels; the
    shell is then two fine shells thick). Each area is that of discs cut by horizontal
    lines (:func:`_disc_area_above`). The lattice count differs from the area by the
    cells that the region's edges cut, a fraction of order (perimeter dL / area):
    within 2% of build_particles's count from R0/dL 10, with and without a wall,
    symmetry or levels (tests/test_memory.py).
    """
    s = cfg.scene
    fine = resolve_fine_radius(cfg)
    coarse = 1.0 if fine == "none" else 2.0
    shell = coarse * (_support_dl(cfg) + 1.0) / s.resolution  # [R0]
    outer = s.liquid_radius + shell  # [R0]
    wall_y = -float(s.standoff) if s.standoff != "none" else -math.inf  # [R0]
    # the wall's particles fill a shell below y = -d; the mirror wall has none
    bottom = wall_y if cfg.sph.wall == "mirror" else wall_y - shell  # [R0]
    cavity = _disc_area_above(1.0, wall_y)
    if fine == "none":
        return (_disc_area_above(outer, bottom) - cavity) * s.resolution**2
    f = float(fine)
    inner_area = _disc_area_above(f, bottom) - cavity
    outer_area = _disc_area_above(outer, bottom) - _disc_area_above(f, bottom)
    return (inner_area + outer_area / 4.0) * s.resolution**2


def _disc_area_above(radius: float, y_line: float) -> float:
    """Area of the disc r < ``radius`` centred at the origin above the line y =
    ``y_line`` (same length unit): r^2 acos(c/r) - c sqrt(r^2 - c^2), c = y_line."""
    if y_line >= radius:
        return 0.0
    if y_line <= -radius:
        return math.pi * radius * radius
    return (radius * radius * math.acos(y_line / radius)
            - y_line * math.sqrt(radius * radius - y_line * y_line))


def _markdown_value(value: Any) -> str:
    """A default as it is written in a scene file (TOML): "auto", true, 5e6, 0.1."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return format(value, ".6g").replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")
    return str(value)


def _markdown_cell(text: str) -> str:
    return text.replace("|", "\\|") if text else "-"


def configuration_markdown() -> str:
    """docs/configuration.md: every key of every section with its default, unit, rule
    and hint (:data:`OPTIONS`), and the presets (:data:`PRESETS`), as Markdown.

    ``python -m sphmpi.docs_config`` writes it; tests/test_config_cli.py checks that the
    committed file is this text."""
    import inspect

    lines = ["# Configuration", "",
             "<!-- generated from sphmpi/config.py by `python -m sphmpi.docs_config`; "
             "do not edit -->", "",
             "Every key of a run's configuration, by section. Settings are layered: the "
             "defaults below, then a preset, then the scene file, then `--set` overrides; "
             "a value that breaks its rule stops the command with exit code 2 and one line "
             "naming the key and the rule.", "",
             "A scene file sets keys by section, e.g. `[scene]` then `resolution = 20`; "
             "`sphmpi run --set scene.resolution=20` sets one key on the command line. "
             "Units are SI unless the unit column says otherwise (R0: cavity radii, dL: "
             "particle spacings, t_c: collapse times, t_RP: Rayleigh-Plesset collapse "
             "times).", ""]
    for section, cls in SECTIONS.items():
        defaults = cls()
        lines += [f"## [{section}]", "", inspect.cleandoc(cls.__doc__ or ""), "",
                  "| key | default | unit | rule | hint |",
                  "|---|---|---|---|---|"]
        for f in fields(cls):
            opt = OPTIONS[section][f.name]
            lines.append(f"| `{section}.{f.name}` | `{_markdown_value(getattr(defaults, f.name))}` "
                         f"| {_markdown_cell(opt.unit)} | {_markdown_cell(opt.rule)} "
                         f"| {_markdown_cell(opt.hint)} |")
        lines.append("")
    lines += ["## Presets", "",
              "`preset = \"NAME\"` at the top of a scene file, or `--preset NAME`, sets these "
              "keys before the file's own.", ""]
    for name, sections in PRESETS.items():
        settings = ", ".join(f"`{section}.{key} = {_markdown_value(value)}`"
                             for section, keys in sections.items()
                             for key, value in keys.items())
        lines += [f"- `{name}`: {settings}", ""]
    return "\n".join(lines)

