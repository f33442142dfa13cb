"""2D SPH smoothing kernels W(r, h) with compact support kappa*h.

All kernels are normalised in 2D, so that the integral of W over the plane is 1.
With q = r/h:

- Lucy (kappa = 1; the paper's, so the cutoff is h as in LAMMPS):
  W = 5/(pi h^2) (1 + 3q)(1 - q)^3,            q < 1
- cubic spline (Monaghan & Lattanzio 1985; kappa = 2):
  W = 10/(7 pi h^2) [1 - 3/2 q^2 + 3/4 q^3],   q < 1
    = 10/(7 pi h^2) (2 - q)^3 / 4,             1 <= q < 2
- Wendland C2 (Wendland 1995; kappa = 2):
  W = 7/(4 pi h^2) (1 - q/2)^4 (2q + 1),       q < 2

The jitted functions take an integer kernel code (``KERNEL_CODES``) so that one
compiled pair loop serves every kernel; the branch is perfectly predictable
(and loop-invariant: LLVM unswitches it, a per-kernel specialised loop measured
no faster). The pair loop uses ``kernel_gradient_constants`` /
``kernel_dwdr_over_r_pre``: the same (dW/dr)/r with 1/h and the normalisation
hoisted out of the loop, so that a pair costs one multiplication instead of the
division q = r/h; the interpolation at sample points (void grid, wall probe)
uses ``kernel_value_constants`` / ``kernel_w_pre`` for W the same way.

Two resolution levels (scene.geometry): a particle of level L has smoothing
length h 2^L, and a pair takes the mean of its two, h_ij = (h_i + h_j)/2, so
that W_ij = W(r, h_ij) is symmetric and the pair terms stay antisymmetric
(momentum is conserved as with one h). With levels 0 and 1 the pair class
t = L_i + L_j (0, 1, 2) fixes h_ij = h (1 + t/2): ``PAIR_CLASS_SCALE``.
"""

from __future__ import annotations

import math

from numba import njit

KERNEL_CODES: dict[str, int] = {"lucy": 0, "cubic_spline": 1, "wendland_c2": 2}
SUPPORT_FACTOR: dict[str, float] = {"lucy": 1.0, "cubic_spline": 2.0, "wendland_c2": 2.0}

LUCY, CUBIC_SPLINE, WENDLAND_C2 = 0, 1, 2


def lattice_gradient_factor(kernel: str, h_over_dl: float) -> float:
    """S = -sum_j V_j (x_j . e)^2 (dW/dr / r)(|x_j|) over a square lattice of
    spacing dL (V_j = dL^2) around a particle at the origin [dimensionless].

    S is the ratio of the SPH gradient sum_j V_j (f_j - f_i) grad W of a linear
    field f to its true gradient on the lattice (and the same for the
    divergence): 0.712 for Lucy, 1.011 for the cubic spline and 0.974 for
    Wendland C2 at h = 1.3 dL. It does not improve with resolution at fixed
    h/dL, so sphmpi.sph.gradient_correction = "lattice" divides every kernel
    gradient by it, making both the continuity and momentum equations exact for
    linear fields on the initial lattice.
    """
    code = KERNEL_CODES[kernel]
    h = float(h_over_dl)
    n = int(math.ceil(SUPPORT_FACTOR[kernel] * h)) + 1
    total = 0.0
    for i in range(-n, n + 1):
        for j in range(-n, n + 1):
            r = math.hypot(i, j)
            if 0.0 < r < SUPPORT_FACTOR[kernel] * h:
                total -= i * i * kernel_dwdr_over_r(code, r, h)
    return total


#: h_ij / h of the pair classes t = L_i + L_j = 0, 1, 2 (levels 0 and 1): fine-fine,
#: fine-coarse and coarse-coarse pairs
PAIR_CLASS_SCALE = (1.0, 1.5, 2.0)


def support_radius(kernel: str, h: float) -> float:
    """Support radius kappa*h [m] of ``kernel`` for smoothing length ``h`` [m]."""
    return SUPPORT_FACTOR[kernel] * h


@njit(cache=True, inline="always")
def kernel_w(code: int, r: float, h: float) -> float:
    """Kernel value W(r, h) [1/m^2] for kernel ``code``, distance r [m]."""
    q = r / h
    if code == LUCY:
        if q >= 1.0:
            return 0.0
        s = 1.0 - q
        return 5.0 / (math.pi * h * h) * (1.0 + 3.0 * q) * s * s * s
    elif code == CUBIC_SPLINE:
        sigma = 10.0 / (7.0 * math.pi * h * h)
        if q < 1.0:
            return sigma * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
        if q < 2.0:
            s = 2.0 - q
            return sigma * 0.25 * s * s * s
        return 0.0
    else:
        if q >= 2.0:
            return 0.0
        s = 1.0 - 0.5 * q
        return 7.0 / (4.0 * math.pi * h * h) * s * s * s * s * (2.0 * q + 1.0)


@njit(cache=True, inline="always")
def kernel_dwdr_over_r(code: int, r: float, h: float) -> float:
    """(dW/dr)/r [1/m^4], so that grad_i W_ij = (dW/dr / r) * (x_i - x_j).

    Written without dividing by r, so it is finite at r = 0.
    Lucy: dW/dr = -60/(pi h^3) q (1-q)^2; cubic: sigma/h (-3q + 9/4 q^2) and
    -sigma/h 3/4 (2-q)^2; Wendland C2: -35/(4 pi h^3) q (1 - q/2)^3.
    """
    q = r / h
    if code == LUCY:
        if q >= 1.0:
            return 0.0
        s = 1.0 - q
        return -60.0 / (math.pi * h * h * h * h) * s * s
    elif code == CUBIC_SPLINE:
        sigma = 10.0 / (7.0 * math.pi * h * h)
        if q < 1.0:
            return sigma / (h * h) * (-3.0 + 2.25 * q)
        if q < 2.0:
            s = 2.0 - q
            return -sigma * 0.75 * s * s / (h * r)
        return 0.0
    else:
        if q >= 2.0:
            return 0.0
        s = 1.0 - 0.5 * q
        return -35.0 / (4.0 * math.pi * h * h * h * h) * s * s * s


@njit(cache=True)
def kernel_gradient_constants(code: int, h: float) -> tuple[float, float]:
    """(1/h [1/m], cf [1/m^4]) for ``kernel_dwdr_over_r_pre``.

    cf = -60/(pi h^4) (Lucy), sigma/h^2 = 10/(7 pi h^4) (cubic spline),
    -35/(4 pi h^4) (Wendland C2).
    """
    h4 = h * h * h * h
    if code == LUCY:
        cf = -60.0 / (math.pi * h4)
    elif code == CUBIC_SPLINE:
        cf = 10.0 / (7.0 * math.pi * h4)
    else:
        cf = -35.0 / (4.0 * math.pi * h4)
    return 1.0 / h, cf


@njit(cache=True, inline="always")
def kernel_dwdr_over_r_pre(code: int, r: float, inv_h: float, cf: float) -> float:
    """(dW/dr)/r [1/m^4] as ``kernel_dwdr_over_r``, with (inv_h, cf) from
    ``kernel_gradient_constants``; q = r inv_h:

    Lucy        cf (1-q)^2,                          q < 1
    cubic       cf (-3 + 9/4 q),  q < 1;   -3/4 cf (2-q)^2 / q,  1 <= q < 2
    Wendland C2 cf (1-q/2)^3,                        q < 2
    and 0 beyond the support. Equal to ``kernel_dwdr_over_r`` up to round-off.

    No branch on q: the factor (1-q), (2-q), (1-q/2) is clamped at 0, which gives
    the same value inside the support and 0 beyond it, and the cubic spline's two
    pieces are both evaluated and one selected. The pair loop then needs no branch
    on the distance either (``numerics.rates.compute_rates``): in the disordered
    liquid of a collapse such branches mispredict often.
    """
    q = r * inv_h
    if code == LUCY:
        s = max(1.0 - q, 0.0)
        return cf * s * s
    elif code == CUBIC_SPLINE:
        s = max(2.0 - q, 0.0)
        inner = cf * (-3.0 + 2.25 * q)
        outer = -0.75 * cf * s * s / q
        return inner if q < 1.0 else outer
    else:
        s = max(1.0 - 0.5 * q, 0.0)
        return cf * s * s * s


@njit(cache=True)
def kernel_value_constants(code: int, h: float) -> tuple[float, float]:
    """(1/h [1/m], cw [1/m^2]) for ``kernel_w_pre``: the normalisation
    cw = 5/(pi h^2) (Lucy), 10/(7 pi h^2) (cubic spline), 7/(4 pi h^2) (Wendland C2)."""
    h2 = h * h
    if code == LUCY:
        cw = 5.0 / (math.pi * h2)
    elif code == CUBIC_SPLINE:
        cw = 10.0 / (7.0 * math.pi * h2)
    else:
        cw = 7.0 / (4.0 * math.pi * h2)
    return 1.0 / h, cw


@njit(cache=True, inline="always")
def kernel_w_pre(code: int, r: float, inv_h: float, cw: float) -> float:
    """W(r, h) [1/m^2] as ``kernel_w``, with (inv_h, cw) from ``kernel_value_constants``
    (q = r inv_h: no division); equal to ``kernel_w`` up to round-off. Not exactly 0
    at r = kappa h (q may round below the edge), so callers test r < kappa h first, as
    the pair loop does for ``kernel_dwdr_over_r_pre``; ``kernel_w`` keeps the exact
    edge and is the reference."""
    q = r * inv_h
    if code == LUCY:
        if q >= 1.0:
            return 0.0
        s = 1.0 - q
        return cw * (1.0 + 3.0 * q) * s * s * s
    elif code == CUBIC_SPLINE:
        if q < 1.0:
            return cw * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
        if q < 2.0:
            s = 2.0 - q
            return cw * 0.25 * s * s * s
        return 0.0
    else:
        if q >= 2.0:
            return 0.0
        s = 1.0 - 0.5 * q
        return cw * s * s * s * s * (2.0 * q + 1.0)
