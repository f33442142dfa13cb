"""SPH rates: continuity and momentum equations (paper Eq 3), pairs once.

    drho_i/dt = sum_j m_j (v_i - v_j) . grad_i W_ij
    dv_i/dt   = -sum_j m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) grad_i W_ij

with grad_i W_ij = (dW/dr / r)(x_i - x_j) and Pi_ij the Monaghan viscosity
(paper Eq 4). (The paper prints P_i/rho_i; the symmetric P/rho^2 form used
here and in LAMMPS is the one that conserves momentum.) Each pair of the half
list adds equal and opposite momentum to i and j, so the pair forces conserve
total momentum to round-off. Rates of boundary particles and ghosts are
computed as a by-product and ignored by the integrator.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numba import njit

from sphmpi.physics.axisymmetric import add_hoop_pair
from sphmpi.physics.eos import liquid_pressure, tait_sound_speed
from sphmpi.physics.kernels import (PAIR_CLASS_SCALE, kernel_dwdr_over_r_pre,
                                    kernel_gradient_constants)
from sphmpi.physics.viscosity import monaghan_pi_pre
from sphmpi.scene.particles import WALL


@njit(cache=True, error_model="numpy")
def update_eos(rho: np.ndarray, p: np.ndarray, pob2: np.ndarray, cs: np.ndarray, n: int,
               rho0: float, c0: float, b: float, p_min: float) -> None:
    """Pressure p [Pa], p/rho^2 and sound speed cs [m/s] from density, i < n.

    p = max(B((rho/rho0)^7 - 1), p_min), pob2 = p/rho^2, cs = c0 (rho/rho0)^3
    (physics.eos.liquid_pressure; p_min [Pa] from physics.eos.pressure_floor, -inf:
    the Tait EOS as it is). error_model="numpy" (no zero-division check) lets the
    loop vectorise.
    """
    for i in range(n):
        r = rho[i]
        pi = liquid_pressure(r, rho0, b, p_min)
        p[i] = pi
        pob2[i] = pi / (r * r)
        cs[i] = tait_sound_speed(r, rho0, c0)


@njit(cache=True, inline="always")
def continuity_pair(vdotr: float, f: float, r2: float, rhoi: float, rhoj: float, mi: float,
                    mj: float, delta_hc: float, eps_h2: float) -> tuple[float, float]:
    """(drho_i, drho_j) [kg m^-3 s^-1] of one pair: m_j (v_ij . x_ij) F and m_i (...) F,
    plus, if delta_hc > 0, the delta-SPH density diffusion (see ``compute_rates``)."""
    t = vdotr * f
    d_i = mj * t
    d_j = mi * t
    if delta_hc > 0.0:
        dd = -2.0 * delta_hc * (rhoj - rhoi) * f * r2 / (r2 + eps_h2)
        d_i += dd * mj / rhoj
        d_j -= dd * mi / rhoi
    return d_i, d_j


@njit(cache=True)
def pair_class_constants(kernel_code: int, h: float, support: float, alpha: float, eps: float,
                         grad_scale: float, delta_hc: float) -> np.ndarray:
    """The constants of ``compute_rates`` for each pair class t (columns 0, 1, 2:
    h_ij = h PAIR_CLASS_SCALE[t], physics.kernels), shape (6, 3), rows: support^2
    [m^2], 1/h_ij [1/m], kernel gradient constant x grad_scale [1/m^4], alpha h_ij
    [m], eps h_ij^2 [m^2], delta h_ij c0 [m^2/s]. Computed once per run: the pair
    loop reads them from this array (per-pair tuple indexing measured 40% slower)."""
    out = np.empty((6, 3))
    for t in range(3):
        k = PAIR_CLASS_SCALE[t]
        hk = h * k
        inv_h, cf = kernel_gradient_constants(kernel_code, hk)
        out[0, t] = (support * k) ** 2
        out[1, t] = inv_h
        out[2, t] = cf * grad_scale
        out[3, t] = alpha * hk
        out[4, t] = eps * hk * hk
        out[5, t] = delta_hc * k
    return out


class SkinPairTuner:
    """Chooses compute_rates's ``skip_skin`` on each rank by timing both, which is
    safe because both give the same rates bit for bit.

    Which is faster depends on how predictable the branch is: skipping the listed
    pairs beyond the support pays on a lattice and where they are many (Lucy at the
    paper's 1.3 dL: half the list; 1.54x faster), evaluating them with f = 0 pays
    in the disordered liquid of a collapse (Wendland C2 at 2.6 dL, default scene:
    the symplectic step's two passes 1.26-1.49x faster late in the collapse, while
    on the lattice skipping is 1.15x faster); docs/design-notes.md, 'Pair loop'. So the
    ``every``-th call is made the other way, and its time per listed pair is compared
    with the median of the last calls: if it is faster by more than ``margin``, it
    becomes the choice, and the next trial comes ``every`` calls later. A trial that
    loses doubles the interval to the next one, up to ``max_every``: a trial costs
    what the slower way costs more (1.54x on the paper's lattice, 2% of the pair
    passes at one trial in 25 calls, 0.5% at one in 100), and the liquid changes
    over hundreds of steps, not tens. A trial slowed by the machine only keeps the
    current choice until the next one.
    """

    def __init__(self, skip: bool = True, every: int = 25, window: int = 12,
                 margin: float = 0.03, max_every: int = 100) -> None:
        self.skip = skip
        self.every = every
        self.max_every = max(max_every, every)
        self.margin = margin
        #: seconds per listed pair of the last calls made the chosen way
        self._recent: deque[float] = deque(maxlen=window)
        self._calls = 0
        self._interval = every
        self._next_trial = every - 1  # the call index of the next trial
        self._trial = False

    def choose(self) -> bool:
        """``skip_skin`` for the next call (then :meth:`record` its time)."""
        self._trial = (self._calls >= self._next_trial
                       and 2 * len(self._recent) >= self._recent.maxlen)
        return (not self.skip) if self._trial else self.skip

    def record(self, seconds_per_pair: float) -> None:
        """The time of the call just made [s per listed pair]."""
        self._calls += 1
        if self._trial:
            recent = sorted(self._recent)
            if seconds_per_pair < (1.0 - self.margin) * recent[len(recent) // 2]:
                self.skip = not self.skip
                self._recent.clear()
                self._interval = self.every
            else:
                self._interval = min(2 * self._interval, self.max_every)
            self._next_trial = self._calls - 1 + self._interval
            return
        self._recent.append(seconds_per_pair)


@njit(cache=True, error_model="numpy", fastmath={"contract"}, inline="always")
def _pair_rates(x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray,
                  rho: np.ndarray, pob2: np.ndarray, cs: np.ndarray, m: np.ndarray,
                  pair_start: np.ndarray, pair_j: np.ndarray, n_total: int,
                  kernel_code: int, h: float, support: float, alpha: float, eps: float,
                  ax: np.ndarray, ay: np.ndarray, drho: np.ndarray,
                  grad_scale: float = 1.0, delta_hc: float = 0.0,
                  free_slip_kind: np.ndarray | None = None, continuity: bool = True,
                  momentum: bool = True, level: np.ndarray | None = None,
                  class_constants: np.ndarray | None = None,
                  skip_skin: bool = True, hoop: np.ndarray | None = None,
                  dvr: np.ndarray | None = None) -> None:
    """The pair loop of ``compute_rates`` (inlined there, with the flags constant)."""
    for i in range(n_total):
        if momentum:
            ax[i] = ay[i] = 0.0
        drho[i] = 0.0
    s2 = support * support
    inv_h, cf = kernel_gradient_constants(kernel_code, h)
    cf *= grad_scale
    alpha_h = alpha * h
    eps_h2 = eps * h * h
    if level is not None:  # rows of the class constants (views: nothing is allocated)
        s2_t, inv_h_t, cf_t = class_constants[0], class_constants[1], class_constants[2]
        alpha_h_t, eps_h2_t, delta_hc_t = (class_constants[3], class_constants[4],
                                           class_constants[5])
    lvi = 0
    s2p, inv_hp, cfp, alpha_hp, eps_h2p, delta_hcp = s2, inv_h, cf, alpha_h, eps_h2, delta_hc
    s2i, inv_hi, cfi, alpha_hi, eps_h2i, delta_hci = s2, inv_h, cf, alpha_h, eps_h2, delta_hc
    vol_i = wi = 0.0
    for i in range(n_total):
        xi = x[i]
        yi = y[i]
        vxi = vx[i]
        vyi = vy[i]
        rhoi = rho[i]
        pi_ = pob2[i]
        ci = cs[i]
        mi = m[i]
        if level is not None:
            lvi = level[i]
            ti = 2 * lvi  # the class of i's pairs of its own level
            s2i, inv_hi, cfi = s2_t[ti], inv_h_t[ti], cf_t[ti]
            alpha_hi, eps_h2i, delta_hci = alpha_h_t[ti], eps_h2_t[ti], delta_hc_t[ti]
        axi = ayi = dri = hoop_i = dvr_i = 0.0
        if continuity and hoop is not None:
            vol_i = mi / rhoi
            wi = vol_i * vxi
        for k in range(np.uint64(pair_start[i]), np.uint64(pair_start[i + 1])):
            j = pair_j[k]
            dx = xi - x[j]
            dy = yi - y[j]
            r2 = dx * dx + dy * dy
            if level is not None:
                if level[j] == lvi:
                    s2p, inv_hp, cfp = s2i, inv_hi, cfi
                    alpha_hp, eps_h2p, delta_hcp = alpha_hi, eps_h2i, delta_hci
                else:  # a fine-coarse pair (class 1): only near the interface
                    s2p, inv_hp, cfp = s2_t[1], inv_h_t[1], cf_t[1]
                    alpha_hp, eps_h2p, delta_hcp = alpha_h_t[1], eps_h2_t[1], delta_hc_t[1]
            # a listed pair beyond the support (in the skin) adds nothing: skipped, or
            # with f = 0 exactly (a select, no branch; see the docstring)
            if skip_skin and r2 >= s2p:
                continue
            f = kernel_dwdr_over_r_pre(kernel_code, math.sqrt(r2), inv_hp, cfp)
            f = f if r2 < s2p else 0.0
            vdotr = (vxi - vx[j]) * dx + (vyi - vy[j]) * dy
            mj = m[j]
            if continuity:
                d_i, d_j = continuity_pair(vdotr, f, r2, rhoi, rho[j], mi, mj, delta_hcp,
                                           eps_h2p)
                dri += d_i
                drho[j] += d_j
                if hoop is not None:
                    h_i, g_i = add_hoop_pair(hoop, dvr, j, dx, f, vxi, vx[j], wi, vol_i,
                                             mj / rho[j])
                    hoop_i += h_i
                    dvr_i += g_i
            if momentum:
                vdotr_visc = vdotr
                if free_slip_kind is not None:
                    if free_slip_kind[i] == WALL or free_slip_kind[j] == WALL:
                        vdotr_visc = (vyi - vy[j]) * dy
                visc = monaghan_pi_pre(vdotr_visc, r2, ci, cs[j], rhoi, rho[j], alpha_hp,
                                       eps_h2p)
                fac = (pi_ + pob2[j] + visc) * f
                fx = fac * dx
                fy = fac * dy
                axi -= mj * fx
                ayi -= mj * fy
                ax[j] += mi * fx
                ay[j] += mi * fy
        if momentum:
            ax[i] += axi
            ay[i] += ayi
        drho[i] += dri
        if continuity and hoop is not None:
            hoop[i] += hoop_i
            dvr[i] += dvr_i


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def compute_rates(x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray,
                  rho: np.ndarray, pob2: np.ndarray, cs: np.ndarray, m: np.ndarray,
                  pair_start: np.ndarray, pair_j: np.ndarray, n_total: int,
                  kernel_code: int, h: float, support: float, alpha: float, eps: float,
                  ax: np.ndarray, ay: np.ndarray, drho: np.ndarray,
                  grad_scale: float = 1.0, delta_hc: float = 0.0,
                  free_slip_kind: np.ndarray | None = None, continuity: bool = True,
                  momentum: bool = True, level: np.ndarray | None = None,
                  class_constants: np.ndarray | None = None,
                  skip_skin: bool = True, hoop: np.ndarray | None = None,
                  dvr: np.ndarray | None = None) -> None:
    """Accumulate ax, ay [m/s^2] and drho [kg m^-3 s^-1] over the half list.

    For each listed pair (i, j) with r = |x_i - x_j| < support, F = (dW/dr)/r:

        drho_i += m_j (v_ij . x_ij) F        drho_j += m_i (v_ij . x_ij) F
        a_i    -= m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) F x_ij     a_j += m_i (...) F x_ij

    Pairs in the list farther apart than ``support`` (inside the skin) add nothing.
    ``grad_scale`` multiplies every kernel gradient (the lattice correction of
    ``physics.kernels.lattice_gradient_factor``; 1 = none): one constant for all
    pairs, so the pair terms stay antisymmetric and conservation is unchanged.

    ``delta_hc`` = delta h c0 [m^2/s] switches on the density diffusion of
    delta-SPH (Molteni & Colagrossi 2009), added to the continuity equation:

        drho_i += 2 delta h c0 sum_j (rho_j - rho_i) (-F) r^2/(r^2 + eps h^2) m_j/rho_j

    which damps the acoustic noise that otherwise grows into tensile
    instability at high resolution (sphmpi.sph.delta).

    ``free_slip_kind`` (the particle kinds, or None) makes the wall free-slip
    (sph.wall = "adami", numerics.wall): in pairs with a WALL particle the
    Monaghan term sees only the wall-normal (+y) relative velocity, so it acts
    on approach to the wall but not on sliding along it. The continuity
    equation keeps the full relative velocity. Omitted (None), the branch is
    compiled out for the other wall options.
    ``continuity = False`` leaves drho at 0, ``momentum = False`` leaves ax, ay
    untouched: the symplectic integrator (numerics.integrator) evaluates the
    continuity equation alone at the midpoint of the step and the momentum
    equation alone at its end (see the last paragraph for how the flags are used).

    ``hoop`` and ``dvr`` (arrays (>= n_total,) of zeros, or None) make the continuity
    pass also sum the axisymmetric scene's hoop terms over the same pairs, r_i
    <v_r / r>_i [m/s] and (dv_r/dr)_i [1/s] (physics.axisymmetric.add_hoop_pair, with
    ``m`` the masses per radian and ``vx`` the radial velocity), for
    ``apply_hoop_divergence`` to turn into the density rate: the pairs, their distances
    and kernel gradients are loaded once for both sums. None compiles the sums out.

    ``level`` (the particles' resolution levels, or None for one level) gives
    each pair the mean smoothing length of its class t = level_i + level_j,
    h_ij = h PAIR_CLASS_SCALE[t] (physics.kernels), with its support, viscosity
    and diffusion constants, ``class_constants`` (``pair_class_constants`` of the
    same arguments); ``h`` and ``support`` are those of level 0. None compiles the
    lookup out: one level runs the plain single-level loop.
    Hot-loop choices, each measured (docs/design-notes.md, 'Pair loop'): the pair index k runs
    unsigned (no negative-index wrap-around code; pair_j is unsigned too),
    error_model="numpy", 1/h and the kernel and viscosity constants hoisted, one
    division per pair (in Pi_ij), and fastmath={"contract"} only (fused
    multiply-add: round-off changes, no reassociation, no vectorisation). Listed
    pairs beyond the support (in the skin) get f = 0 by a select; ``skip_skin``
    also skips them with a branch, which pays where the branch is predictable (a
    lattice) and mispredicts in the disordered liquid of a collapse: the same
    results either way, bit for bit, so the solver picks it by timing
    (:class:`SkinPairTuner`). The loop is bound by instruction throughput (~55
    per pair).

    The flags select one of three copies of the pair loop (``_pair_rates``, inlined
    with the flags as constants; neither flag only zeroes drho). One loop that read
    them per pair kept the other equation's branches in it: on a mid-collapse state
    the continuity pass took 563 us there against 519 us in its own copy, the
    momentum pass 754 against 708 us, for the same results bit for bit
    (docs/design-notes.md, 'Pair loop').
    """
    if continuity and momentum:
        _pair_rates(x, y, vx, vy, rho, pob2, cs, m, pair_start, pair_j, n_total,
                    kernel_code, h, support, alpha, eps, ax, ay, drho,
                    grad_scale, delta_hc, free_slip_kind, True, True, level,
                    class_constants, skip_skin, hoop, dvr)
    elif continuity:
        _pair_rates(x, y, vx, vy, rho, pob2, cs, m, pair_start, pair_j, n_total,
                    kernel_code, h, support, alpha, eps, ax, ay, drho,
                    grad_scale, delta_hc, free_slip_kind, True, False, level,
                    class_constants, skip_skin, hoop, dvr)
    elif momentum:
        _pair_rates(x, y, vx, vy, rho, pob2, cs, m, pair_start, pair_j, n_total,
                    kernel_code, h, support, alpha, eps, ax, ay, drho,
                    grad_scale, delta_hc, free_slip_kind, False, True, level,
                    class_constants, skip_skin, hoop, dvr)
    else:  # neither equation: what the loop would do, without a fourth copy of it
        for i in range(n_total):
            drho[i] = 0.0
