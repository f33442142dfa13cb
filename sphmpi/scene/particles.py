"""Particle data as a structure of contiguous float64 arrays (SoA).

Owned ("local") particles come first, ghost particles (halo copies from other
ranks, added by the parallel layer) after them: index i < n_local is owned.
Rates are computed for owned particles; ghosts only supply neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: particle kinds
LIQUID, FARFIELD, WALL = 0, 1, 2
KIND_NAMES = {LIQUID: "liquid", FARFIELD: "far-field ring", WALL: "wall"}

#: per-particle arrays that belong to the state (moved on sort and migration)
STATE_FIELDS = ("x", "y", "vx", "vy", "rho", "m", "ax", "ay", "drho", "kind", "pid", "level")
#: per-particle work arrays recomputed every step
WORK_FIELDS = ("vxe", "vye", "rhoe", "p", "pob2", "cs", "xb", "yb")
INT_FIELDS = ("kind", "pid", "level")
FIELD_DTYPES = {"kind": np.int8, "pid": np.int64, "level": np.int8}
#: what migrates with an owned particle at a rebuild (the predicted vxe, vye,
#: rhoe too, because a rebuild happens between the drift and the rates)
MIGRATE_FLOATS = ("x", "y", "vx", "vy", "rho", "m", "ax", "ay", "drho", "vxe", "vye", "rhoe")
#: what a ghost carries when the halo is set up (pressure and sound speed are
#: recomputed from rhoe with the same EOS on the receiving rank)
GHOST_FLOATS = ("x", "y", "vxe", "vye", "rhoe", "m")
#: what changes on a ghost between rebuilds, exchanged every step
GHOST_STEP_FLOATS = ("x", "y", "vxe", "vye", "rhoe")


@dataclass
class ParticleSet:
    """All particle arrays of one rank; shapes (capacity,), SI units: rows
    [0, n_local) are the owned particles, [n_local, n_total) the ghosts, and the
    rows beyond are spare (stale; see :meth:`reserve`).

    x, y [m] positions; vx, vy [m/s] velocities; rho [kg/m^3] density;
    m [kg/m] mass per unit depth (planar), [kg] ring mass (axisymmetric);
    ax, ay [m/s^2] and drho [kg/m^3/s] rates;
    kind (int8) LIQUID / FARFIELD / WALL; pid (int64) global particle id;
    level (int8) resolution level: 0 spacing dL, 1 spacing 2 dL (scene.geometry).
    Work arrays: vxe, vye, rhoe (predicted full-step velocity and density used
    by the rates), p [Pa], pob2 = p/rho^2, cs [m/s] sound speed,
    xb, yb [m] positions at the last neighbour build.
    """

    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    rho: np.ndarray
    m: np.ndarray
    kind: np.ndarray
    pid: np.ndarray
    n_local: int
    level: np.ndarray = field(default=None)  # type: ignore[assignment]
    ax: np.ndarray = field(default=None)  # type: ignore[assignment]
    ay: np.ndarray = field(default=None)  # type: ignore[assignment]
    drho: np.ndarray = field(default=None)  # type: ignore[assignment]
    vxe: np.ndarray = field(default=None)  # type: ignore[assignment]
    vye: np.ndarray = field(default=None)  # type: ignore[assignment]
    rhoe: np.ndarray = field(default=None)  # type: ignore[assignment]
    p: np.ndarray = field(default=None)  # type: ignore[assignment]
    pob2: np.ndarray = field(default=None)  # type: ignore[assignment]
    cs: np.ndarray = field(default=None)  # type: ignore[assignment]
    xb: np.ndarray = field(default=None)  # type: ignore[assignment]
    yb: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = len(self.x)
        if self.level is None:
            self.level = np.zeros(n, dtype=np.int8)
        for name in ("ax", "ay", "drho") + WORK_FIELDS:
            if getattr(self, name) is None:
                setattr(self, name, np.zeros(n))
        self.n_total = n

    def set_arrays(self, floats: dict[str, np.ndarray], ints: dict[str, np.ndarray],
                   n_local: int) -> None:
        """Replace every array by the given ones (missing float arrays become zeros)."""
        n = len(floats["x"])
        for name in STATE_FIELDS + WORK_FIELDS:
            src = ints.get(name) if name in INT_FIELDS else floats.get(name)
            if src is None:
                src = np.zeros(n)
            setattr(self, name, np.ascontiguousarray(src, dtype=FIELD_DTYPES.get(name, np.float64)))
        self.n_local = n_local
        self.n_total = n

    def drop_ghosts(self) -> None:
        """Keep the owned particles only (n_total = n_local). The arrays keep their
        length: the rows past n_total are stale, and every reader takes rows
        < n_total only (the next halo writes its ghosts over them)."""
        self.n_total = self.n_local

    def reserve(self, n: int) -> None:
        """Make every array hold at least ``n`` rows, keeping rows < n_total. Grown by
        a quarter more than asked, so that the rebuilds' halos and arrivals are written
        in place and seldom reallocate (a new set of arrays per rebuild cost ~0.4 ms
        on the TTS scene; docs/design-notes.md, 'Neighbour lists and skin')."""
        if len(self.x) >= n:
            return
        capacity = n + n // 4
        for name in STATE_FIELDS + WORK_FIELDS:
            old = getattr(self, name)
            new = np.zeros(capacity, dtype=old.dtype)
            new[: self.n_total] = old[: self.n_total]
            setattr(self, name, new)

    def append_rows(self, floats: np.ndarray, float_names: tuple[str, ...],
                    ints: np.ndarray) -> None:
        """Write rows after row n_total (n_total grows by their number, n_local stays):
        ``floats`` (k, len(float_names)) into those fields, ``ints`` (k, INT_FIELDS);
        the other MIGRATE_FLOATS 0 (a ghost's velocity and density, say)."""
        n, k = self.n_total, len(floats)
        self.reserve(n + k)
        rows = slice(n, n + k)
        for c, name in enumerate(float_names):
            getattr(self, name)[rows] = floats[:, c]
        for c, name in enumerate(INT_FIELDS):
            getattr(self, name)[rows] = ints[:, c]
        for name in MIGRATE_FLOATS:
            if name not in float_names:
                getattr(self, name)[rows] = 0.0
        self.n_total = n + k

    def permute_local(self, order: np.ndarray) -> None:
        """Reorder the owned particles by ``order`` (a permutation of range(n_local))."""
        nl = self.n_local
        for name in STATE_FIELDS + WORK_FIELDS:
            a = getattr(self, name)
            a[:nl] = a[:nl][order]

    def count(self, kind: int) -> int:
        """Number of owned particles of ``kind``."""
        return int(np.count_nonzero(self.kind[: self.n_local] == kind))
