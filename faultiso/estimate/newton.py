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

from faultiso.estimate.system import RobustSystem, huber, huber_slope

#: KKT violation below which a point is accepted as the exact minimum [relative].
KKT_TOL = 1e-10
#: KKT violation still accepted when the iteration can make no further progress [relative].
KKT_TOL_STALLED = 1e-7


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
    """
    b = np.asarray(b, dtype=float)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    n = b.size
    z = np.minimum(np.maximum(np.asarray(z0, dtype=float), lo), hi)
    # A coordinate with a zero diagonal has a zero row and column (H is PSD): the objective
    # is linear in it, −2bᵢzᵢ, so it goes to the bound that b's sign picks (or stays).
    diag = h.diagonal()
    dead = diag <= 0.0
    if dead.any():
        for i in np.flatnonzero(dead):     # usually one column (an unobservable parameter)
            if b[i] != 0.0:
                z[i] = hi[i] if b[i] > 0 else lo[i]
    pinned = (lo >= hi) | dead
    live = ~pinned
    if live.any() and not warm:
        # The unconstrained minimiser over the live coordinates, clipped: a better start
        # when its objective is lower.
        zu = z.copy()
        rhs = b[live] - h[live][:, pinned] @ z[pinned]
        zu[live] = solve_psd(h[live][:, live], rhs)
        zu = np.minimum(np.maximum(zu, lo), hi)
        if zu @ (h @ zu) - 2.0 * (b @ zu) < z @ (h @ z) - 2.0 * (b @ z):
            z = zu
    fixed = pinned | (z <= lo) | (z >= hi)
    tol = 1e-12 * (float(np.abs(diag).max(initial=0.0)) * (1.0 + float(np.abs(z).max(initial=0.0)))
                   + float(np.abs(b).max(initial=0.0)) + 1e-300)
    stationary = False
    released = -1
    d = np.zeros(n)
    for _ in range(max_iter or 6 * n + 20):
        g = h @ z - b                      # half the gradient
        ray = False
        if not stationary:
            free = ~fixed
            d[:] = 0.0
            if free.any():
                hff = h[free][:, free]
                gf = g[free]
                _, d_f, info = _dposv(hff, -gf)
                if info != 0:
                    # Not positive definite: the least-norm step, and the part of −g the
                    # free block cannot reach (its null space), if any, to follow to a bound.
                    d_f = np.linalg.lstsq(hff, -gf, rcond=1e-12)[0]
                    miss = gf + hff @ d_f
                    # A null-space component: a relative residual far above what rounding
                    # leaves in an ill-conditioned but regular block (ε·cond ≈ 1e-9 at 1e7).
                    if miss @ miss > 1e-12 * (gf @ gf) + 1e-300 and float(gf @ miss) > 0.0:
                        d_f, ray = -miss, True
                d[free] = d_f
                stationary = not ray and float(np.abs(d_f).max()) <= 1e-14 * (1.0 + float(np.abs(z).max()))
            else:
                stationary = True
        if stationary:
            # Multipliers of the bounds in the working set must be ≥ 0.
            mult = np.where(z <= lo, g, -g)
            mult[~fixed | pinned] = np.inf
            j = int(np.argmin(mult))
            if mult[j] >= -tol:
                return z
            fixed[j] = False
            stationary = False
            released = j
            continue
        # Ratio test: the step length at which each moving coordinate meets its bound.
        t_b = np.divide(np.where(d > 0, hi - z, lo - z), d, out=np.full(n, np.inf), where=d != 0)
        j = int(np.argmin(t_b))
        t_max = float(t_b[j])
        if j == released and t_max <= 1e-12:
            # Rounding in an ill-conditioned block made the step push the coordinate just
            # released back out through its bound (in exact arithmetic it points inward, its
            # multiplier being negative): minimise along that coordinate alone instead, which
            # lowers the objective by gⱼ²/hⱼⱼ, and go on.
            z[j] = min(max(z[j] - g[j] / h[j, j], lo[j]), hi[j])
            fixed[j] = bool(z[j] <= lo[j] or z[j] >= hi[j])
            released = -1
            continue
        released = -1
        if ray and not np.isfinite(t_max):
            return z                        # unbounded below: impossible in a finite box
        alpha = t_max if ray else min(1.0, t_max)
        z = np.minimum(np.maximum(z + alpha * d, lo), hi)
        if alpha >= t_max:
            z[j] = hi[j] if d[j] > 0 else lo[j]
            fixed[j] = True
        else:
            stationary = True               # a full Newton step: stationary on this working set
    return z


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
    the kinks.  Returns 0 when φ'(0) ≥ 0 (no descent).
    """
    dphi0 = float(-(huber_slope(r, m) @ d) - lin)
    if not dphi0 < 0:
        return 0.0
    if float(-(huber_slope(r - t_max * d, m) @ d) - lin) <= 0.0:
        return float(t_max)                 # still descending at the end (a full Newton step)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plus = (r - m) / d
        t_minus = (r + m) / d
    ok_p = (t_plus > 0) & (t_plus < t_max)
    ok_m = (t_minus > 0) & (t_minus < t_max)
    crossing = ok_p | ok_m
    if np.count_nonzero(crossing) > SORT_KINKS_MAX:
        return _ray_root_bracketed(m, r, d, lin, t_max, dphi0, np.concatenate([t_plus[ok_p], t_minus[ok_m]]))
    first = np.where(ok_p & ok_m, np.minimum(t_plus, t_minus), np.where(ok_p, t_plus, t_minus))
    t_first = float(np.min(first[crossing], initial=t_max))
    tau = 0.5 * t_first
    inside0 = np.abs(r - tau * d) <= m
    d2 = 2.0 * d * d
    kappa0 = float(d2[inside0].sum())
    if not crossing.any():
        kinks = np.zeros(0)
        deltas = np.zeros(0)
    else:
        idx = np.flatnonzero(crossing)
        sign0 = np.where(inside0[idx], -1.0, 1.0) * d2[idx]      # first crossing: leave or enter
        t1 = first[idx]
        both = ok_p[idx] & ok_m[idx]
        t2 = np.maximum(t_plus[idx], t_minus[idx])[both]
        kinks = np.concatenate([t1, t2])
        deltas = np.concatenate([sign0, -sign0[both]])
        order = np.argsort(kinks, kind="stable")
        kinks, deltas = kinks[order], deltas[order]
    edges = np.concatenate([[0.0], kinks, [t_max]])
    slopes = kappa0 + np.concatenate([[0.0], np.cumsum(deltas)])
    slopes = np.maximum(slopes, 0.0)                               # rounding of the running sum
    at_edges = dphi0 + np.concatenate([[0.0], np.cumsum(slopes * np.diff(edges))])
    hit = np.flatnonzero(at_edges[1:] >= 0.0)
    if hit.size == 0:
        return float(t_max)
    k = int(hit[0])
    if slopes[k] <= 0.0:
        return float(edges[k])
    return float(min(edges[k] - at_edges[k] / slopes[k], edges[k + 1]))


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
    for _ in range(max_iter):
        g = _gradient(sys, r, tl)
        res = _kkt_violation(z, g, lo, hi) / scale
        if res <= KKT_TOL:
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
