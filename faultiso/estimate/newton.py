"""Exact active-set Newton iterations on the Huber loss over a box, in numpy.

This is the diagnosis issue's "floor" (§8): with the class of every row fixed —
inlier (|r| ≤ M, quadratic) or outlier (linear, with its sign) — the loss is a
quadratic in n dimensions whose data are n × n (the Gram matrix of the inlier rows and
a vector), so each Newton step is a bound-constrained quadratic program of n
variables.  The step is followed by an exact line search of the true loss, which is
piecewise quadratic along a ray, and the classes are re-read at the new point; the
iteration ends at a point that satisfies the KKT conditions of the true loss, checked
on every row (the same idea as the finite Newton algorithms for Huber regression of
Madsen & Nielsen, BIT 30 (1990) 682–699).  The loss is convex, so a KKT point is its
minimum: the check certifies the answer independently of how it was found.

Also here, because they are numpy certificates of the same loss:
:func:`frank_wolfe_bound` (a lower bound on the minimum over a box) and
:class:`FrozenModel` (the loss with classes frozen at a point, for cheap candidates).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from faultiso.estimate.kernels import box_qp_kernel, ray_min_kernel
from faultiso.estimate.system import RobustSystem, huber, huber_slope

#: KKT violation below which a point is accepted as the exact minimum [relative].
KKT_TOL = 1e-10
#: KKT violation still accepted when the iteration can make no further progress [relative].
KKT_TOL_STALLED = 1e-7
#: Steps in a row that fail to halve a violation already below KKT_TOL_STALLED before the
#: iteration is taken as settled at rounding level.
STALL_STEPS = 2


# ----------------------------------------------------------------------------------------
# The n-dimensional step: a box-constrained quadratic program
# ----------------------------------------------------------------------------------------

def solve_psd(h: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """A solution of h x = rhs for symmetric positive semidefinite h (least norm if singular).

    LAPACK's Cholesky solver dposv, called directly: for these n ≤ a few tens systems the
    call overhead dominates, and numpy.linalg.solve's was 4× dposv's (4.6 µs against
    1.1 µs for 9 × 9, measured here).  A matrix that is not positive definite (dposv's
    info > 0) falls back to a least-squares solve.
    """
    _, x, info = _dposv(h, rhs)
    if info == 0 and np.all(np.isfinite(x)):
        return x
    return np.linalg.lstsq(h, rhs, rcond=1e-12)[0]


def _f64(x, n: int | None = None) -> np.ndarray:
    """x as a C-contiguous float64 array (of n elements when given), copied only if needed."""
    if not (isinstance(x, np.ndarray) and x.dtype == np.float64 and x.flags.c_contiguous):
        x = np.ascontiguousarray(x, dtype=float)
    if n is not None and x.shape != (n,):
        x = np.ascontiguousarray(np.broadcast_to(x, (n,)))
    return x


def box_qp(h: np.ndarray, b: np.ndarray, lo, hi, z0, max_iter: int | None = None, warm: bool = False) -> np.ndarray:
    """Minimise zᵀHz − 2bᵀz over lo ≤ z ≤ hi, for symmetric positive semidefinite H.

    The primal active-set method (Nocedal & Wright, *Numerical Optimization*, 2nd ed.,
    2006, §16.5, Algorithm 16.3) with bounds as the only constraints: minimise over the
    free coordinates with the others held at their bounds; step until a bound blocks
    (it joins the working set); at a stationary point, release the bound whose
    multiplier has the wrong sign; stop when none has.  Where H restricted to the free
    coordinates is singular and the gradient has a component in its null space, the
    objective decreases linearly along that component, which is followed to the first
    bound.  n is the number of parameters (≤ a few tens), so every solve is tiny.
    Bounds with lo = hi pin their coordinate.

    The start is the better of ``z0`` and the unconstrained minimiser clipped to the box,
    with the clipped coordinates as the first working set: from there a fit with a few
    active bounds takes one or two solves.  With ``warm``, ``z0`` and the bounds it sits on
    are the start (the Newton iteration's previous working set, usually the final one).
    The iteration runs compiled (:func:`faultiso.estimate.kernels.box_qp_kernel`); where a
    free block is not positive definite its step is the least-norm one.
    """
    b = _f64(b)
    n = b.size
    return box_qp_kernel(_f64(h), b, _f64(lo, n), _f64(hi, n), _f64(z0, n),
                         int(max_iter or 6 * n + 20), bool(warm))


# ----------------------------------------------------------------------------------------
# The line search: exact along a ray
# ----------------------------------------------------------------------------------------

def ray_min(m: float, r: np.ndarray, d: np.ndarray, lin: float, t_max: float) -> float:
    """The t in [0, t_max] that minimises φ(t) = Σ ρ_M(rᵢ − t dᵢ) − t·lin, exactly.

    φ is convex and piecewise quadratic: its derivative φ'(t) = −Σ ψ_M(rᵢ − t dᵢ) dᵢ − lin
    is non-decreasing and piecewise linear, with a kink where a row crosses ±M, and a
    slope of 2 Σ dᵢ² over the rows inside ±M.  The kinks in (0, t_max) are sorted; the
    slope of each piece follows from the rows that enter or leave the inlier band
    there, and φ' is integrated piece by piece to its zero.  O(m) work plus a sort of
    the kinks, compiled (:func:`faultiso.estimate.kernels.ray_min_kernel`); above
    ``SORT_KINKS_MAX`` kinks the root is bracketed instead.  Returns 0 when φ'(0) ≥ 0
    (no descent).
    """
    r = _f64(r)
    d = _f64(d)
    t, status = ray_min_kernel(float(m), r, d, float(lin), float(t_max), SORT_KINKS_MAX)
    if status == 0:
        return float(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plus = (r - m) / d
        t_minus = (r + m) / d
    kinks = np.concatenate([t_plus[(t_plus > 0) & (t_plus < t_max)], t_minus[(t_minus > 0) & (t_minus < t_max)]])
    dphi0 = float(-(huber_slope(r, m) @ d) - lin)
    return _ray_root_bracketed(m, r, d, lin, t_max, dphi0, kinks)


#: Above this many kinks on a ray, :func:`ray_min` brackets the root instead of sorting them.
SORT_KINKS_MAX = 4096


def _ray_root_bracketed(m, r, d, lin, t_max, dphi0, kinks) -> float:
    """The zero of φ' on (0, t_max) by a bracketing secant iteration (the Illinois variant of
    regula falsi: Dowell & Jarratt, BIT 11 (1971) 168–174), exact once
    no kink lies inside the bracket (φ' is linear there).  O(m) per probe; for rays that
    cross very many rows' thresholds, where sorting the kinks would cost more."""
    def dphi(t):
        return float(-(huber_slope(r - t * d, m) @ d) - lin)

    a_t, ga = 0.0, dphi0                 # φ'(a) < 0 ≤ φ'(b): the true values
    b_t, gb = float(t_max), dphi(t_max)
    fa, fb = ga, gb                      # the values the Illinois rule scales
    side = 0
    for _ in range(100):
        if not np.any((kinks > a_t) & (kinks < b_t)):
            return a_t - ga * (b_t - a_t) / (gb - ga) if gb > ga else a_t
        t = a_t - fa * (b_t - a_t) / (fb - fa) if fb > fa else 0.5 * (a_t + b_t)
        if not a_t < t < b_t:
            t = 0.5 * (a_t + b_t)
        gt = dphi(t)
        if gt < 0:
            a_t, ga, fa = t, gt, gt
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b_t, gb, fb = t, gt, gt
            if side == +1:
                fa *= 0.5
            side = +1
    return a_t


# ----------------------------------------------------------------------------------------
# KKT conditions and the Newton iteration
# ----------------------------------------------------------------------------------------

def _gradient(sys: RobustSystem, r: np.ndarray, tilt: np.ndarray) -> np.ndarray:
    """∇(Σρ_M(ỹ − Ãz) − tiltᵀz) from the residual r."""
    return -(sys.a.T @ huber_slope(r, sys.m)) - tilt


def _gradient_scale(sys: RobustSystem, r: np.ndarray) -> float:
    """The scale of the gradient's terms, 1 + maxⱼ Σᵢ |ãᵢⱼ| |ψ(rᵢ)|/2, for relative KKT checks."""
    return 1.0 + float(np.max(sys.abs_a_t @ np.minimum(np.abs(r), sys.m), initial=0.0))


def _kkt_violation(z, g, lo, hi) -> float:
    """Largest projected-gradient violation: a free coordinate needs gᵢ = 0, one at its
    lower bound gᵢ ≥ 0, one at its upper bound gᵢ ≤ 0."""
    at_lo = z <= lo + 1e-12 * (1 + np.abs(lo))
    at_hi = z >= hi - 1e-12 * (1 + np.abs(hi))
    viol = np.where(at_lo, np.minimum(g, 0.0), np.where(at_hi, np.maximum(g, 0.0), g))
    return float(np.max(np.abs(viol), initial=0.0))


def kkt_residual(sys: RobustSystem, z: np.ndarray, lo, hi, tilt=None) -> float:
    """Largest violation of the KKT conditions of min Σρ_M − tiltᵀz s.t. lo ≤ z ≤ hi at z,
    relative to the gradient's scale (the sum of the magnitudes of its terms)."""
    r = sys.residual(z)
    tl = np.zeros(sys.n) if tilt is None else np.asarray(tilt, dtype=float)
    return _kkt_violation(z, _gradient(sys, r, tl), lo, hi) / _gradient_scale(sys, r)


def frozen_quadratic(sys: RobustSystem, r: np.ndarray):
    """(H, b) of the loss with every row's class frozen at residual r: zᵀHz − 2bᵀz + const.

    Inlier rows (|r| ≤ M) contribute their Gram matrix; outlier rows the linear term of
    2M s (ỹ − ãz), s their sign.  H = G − Ã_OᵀÃ_O from the outlier rows, or Ã_IᵀÃ_I when
    the inliers are fewer; b in one pass over the rows.
    """
    out = np.abs(r) > sys.m
    k = int(np.count_nonzero(out))
    if k == 0:
        return sys.gram, sys.aty
    # b = Σ_I ãᵢỹᵢ + M Σ_O ãᵢsᵢ = Ãᵀv in one pass; H from whichever class has fewer rows.
    b = sys.a.T @ np.where(out, sys.m * np.sign(r), sys.y)
    if 2 * k <= sys.rows:
        a_o = sys.a[out]
        h = sys.gram - a_o.T @ a_o
    else:
        a_i = sys.a[~out]
        h = a_i.T @ a_i
    return h, b


def newton_polish(sys: RobustSystem, z: np.ndarray, lo, hi, max_iter: int = 30, tilt=None, stop=None):
    """Exact active-set Newton iterations from z for min Σρ_M − tiltᵀz s.t. lo ≤ z ≤ hi.

    Each iteration minimises the frozen-class quadratic (:func:`frozen_quadratic`) over the
    box (:func:`box_qp`), then searches the true loss exactly along the step
    (:func:`ray_min`).  Returns (z, kkt_residual) at a point whose KKT violation is
    ≤ ``KKT_TOL`` (the exact minimum), or (None, inf) when it does not settle.
    ``stop(z, f, g)``, when given, is asked at every iterate (loss f, gradient g) and
    ends the iteration early with (z, nan) when it returns True — for callers that only
    need a bound.
    """
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    tl = np.zeros(sys.n) if tilt is None else np.asarray(tilt, dtype=float)
    z = np.clip(np.asarray(z, dtype=float), lo, hi)
    r = sys.residual(z)
    scale = _gradient_scale(sys, r)
    res = np.inf
    stalled = 0
    for _ in range(max_iter):
        g = _gradient(sys, r, tl)
        prev, res = res, _kkt_violation(z, g, lo, hi) / scale
        if res <= KKT_TOL:
            return z, res
        # At rounding level (many rows, a loss of large dynamic range) the violation stops
        # falling short of KKT_TOL: two steps that do not halve it end the iteration.
        stalled = stalled + 1 if (res <= KKT_TOL_STALLED and res > 0.5 * prev) else 0
        if stalled >= STALL_STEPS:
            return z, res
        if stop is not None and stop(z, float(huber(r, sys.m).sum() - tl @ z), g):
            return z, float("nan")
        h, b = frozen_quadratic(sys, r)
        step = box_qp(h, b + 0.5 * tl, lo, hi, z, warm=True) - z
        d = sys.a @ step
        t = ray_min(sys.m, r, d, float(tl @ step), 1.0)
        if t <= 0.0:
            # At a kink the frozen model's step may not descend: minimise exactly along the
            # projected gradient instead.
            at_lo = (z <= lo) & (g > 0)
            at_hi = (z >= hi) & (g < 0)
            step = np.where(at_lo | at_hi, 0.0, -g)
            with np.errstate(divide="ignore", invalid="ignore"):
                t_b = np.where(step > 0, (hi - z) / step, np.where(step < 0, (lo - z) / step, np.inf))
            t_cap = float(np.min(t_b, initial=np.inf))
            if not np.isfinite(t_cap):
                break
            d = sys.a @ step
            t = ray_min(sys.m, r, d, float(tl @ step), t_cap)
            if t <= 0.0:
                break
        z_new = np.clip(z + t * step, lo, hi)
        if np.array_equal(z_new, z):
            break
        z = z_new
        r = sys.residual(z)
    g = _gradient(sys, r, tl)
    res = _kkt_violation(z, g, lo, hi) / scale
    return (z, res) if res <= KKT_TOL_STALLED else (None, float("inf"))


# ----------------------------------------------------------------------------------------
# Certificates and cheap candidates
# ----------------------------------------------------------------------------------------

def frank_wolfe_bound(sys: RobustSystem, z: np.ndarray, lo, hi) -> float:
    """A lower bound on min over the box of Σρ_M, from convexity at z.

    f(z') ≥ f(z) + ∇f(z)ᵀ(z' − z) for every z' (f is convex and C¹), and the right side
    is minimised over the box coordinate by coordinate (Frank & Wolfe 1956; the bound
    is the "Frank–Wolfe gap").  Computed in numpy, independently of any solver.
    """
    r = sys.residual(z)
    g = -(sys.a.T @ huber_slope(r, sys.m))
    step = np.minimum(g * (lo - z), g * (hi - z))
    return float(huber(r, sys.m).sum() + step.sum())


class FrozenModel:
    """The loss with every row's class frozen at a point z*: a quadratic in n dimensions.

    Inlier rows (|r| ≤ M at z*) stay quadratic and outlier rows linear with their sign,
    from n × n data only (:func:`frozen_quadratic`).  Its minimiser over a box is a
    cheap candidate point for :func:`faultiso.estimate.problem.compare_min`, whose
    bounds are then computed on the true loss.
    """

    def __init__(self, sys: RobustSystem, z_star: np.ndarray):
        self.z_star = np.asarray(z_star, dtype=float)
        self.r_star = sys.residual(self.z_star)
        self.h, self.q = frozen_quadratic(sys, self.r_star)

    def argmin(self, lo, hi) -> np.ndarray:
        return box_qp(self.h, self.q, lo, hi, np.clip(self.z_star, lo, hi))
