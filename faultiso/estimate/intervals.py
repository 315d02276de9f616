"""Certified intervals: the range of a parameter, or of a group combination, consistent
with the data.

The interval of cᵀz is [min cᵀz, max cᵀz] subject to Σρ_M(r(z)) ≤ f* + Δ and the
physical bounds, where f* is the best robust fit within bounds and Δ the same
threshold as the FAIL test (so an interval entirely outside tolerance implies FAIL).
It is profiled over every other parameter.  Each endpoint is certified by a bracket:
an inner bound (a point checked in numpy against every row to satisfy the loss
constraint) and an outer bound (weak Lagrangian duality, evaluated in numpy, or the
solver's dual bound, which must agree with the primal value).

The fast path certifies every endpoint of a diagnosis together from the local quadratic
model at the best fit (:func:`certified_intervals`); an endpoint where that does not
close is refined by tilted Newton fits; only then are the extreme programs solved by
Clarabel (then SCS), see :func:`interval`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from faultiso.estimate.kernels import class_endpoint_kernel
from faultiso.estimate.newton import FrozenModel, newton_polish
from faultiso.estimate.problem import SCS_MAX_ROWS, Attempt, LadderExhausted, Solution, extreme, step_forced
from faultiso.estimate.system import RobustSystem, huber, huber_slope


@dataclass(frozen=True)
class Interval:
    """An interval of cᵀz [tolerance units], with its certificates.

    Attributes
    ----------
    low, high : float — the endpoints [tolerance units of cᵀz]
    low_dual, high_dual : float or None — the dual bounds that certify them
    trail : tuple — the solver attempts of both endpoints
    """

    low: float
    high: float
    low_dual: float | None
    high_dual: float | None
    trail: tuple


#: Largest gap between the certified inner and outer bound of an endpoint [tolerance units].
ENDPOINT_GAP = 1e-4
#: The golden-section search on log μ stops when its bracket is this narrow [-]: U(μ) is
#: then known to 1e-6 in μ relative, and each further step re-solves the same tilted fit.
MU_BRACKET_LOG = 1e-6
#: Multiplier updates of the Lagrangian refinement of one endpoint.
REFINE_STEPS = 8


def _lagrangian_bound(sys: RobustSystem, cc: np.ndarray, mu: float, f_max: float, z: np.ndarray,
                      f: float, grad_f: np.ndarray, lo, hi) -> float:
    """A certified upper bound on max cᶜᵀz over {f ≤ f_max, lo ≤ z ≤ hi}, from the point z.

    Weak duality (Boyd & Vandenberghe, *Convex Optimization*, 2004, §5.1.3): for μ > 0 the
    maximum is ≤ max over the box of the Lagrangian
    L(z') = cᶜᵀz' − μ (f(z') − f_max).  L is concave, so it lies below its tangent at z,
    and the tangent's maximum over the box is taken coordinate by coordinate — a bound
    computed in numpy from the loss and gradient at z on every row, whatever point z is
    (it is tight when z maximises L).
    """
    grad_l = cc - mu * grad_f
    lin = np.maximum(grad_l * (lo - z), grad_l * (hi - z))
    return float(cc @ z - mu * (f - f_max) + lin.sum())


def _feasible_on_segment(sys: RobustSystem, r_best: np.ndarray, z_best: np.ndarray, z: np.ndarray,
                         f_best: float, f_max: float, f_z: float | None = None) -> np.ndarray | None:
    """A point of the segment z* → z with loss ≤ f_max: z itself if its loss is, else the
    point where the chord from (0, f*) to (1, f(z)) reaches f_max.

    The loss is convex along the segment, so it lies below that chord: the chord's point
    t = (f_max − f*)/(f(z) − f*) is feasible (checked again on every row, and pulled back
    a little if rounding put it above).  None if no feasible point is found.  ``f_z``, the
    loss at z when the caller has it, saves a pass.
    """
    if f_z is not None and f_z <= f_max:
        return z
    d = sys.a @ (z - z_best)
    f_one = float(huber(r_best - d, sys.m).sum())
    if f_one <= f_max:
        return z
    t = (f_max - f_best) / (f_one - f_best)
    for _ in range(8):
        if float(huber(r_best - t * d, sys.m).sum()) <= f_max:
            return z_best + t * (z - z_best)
        t *= 1.0 - 1e-9
    return None


def _refine_endpoint(sys: RobustSystem, cc: np.ndarray, mu: float, z_start: np.ndarray, z_best, r_best,
                     f_best: float, delta: float, lo, hi):
    """Bracket max cᶜᵀz on {f ≤ f* + Δ} by an inner point and a Lagrangian outer bound.

    For a multiplier μ, the maximiser z(μ) of cᶜᵀz − μ f(z) over the box is found by the
    exact Newton iteration (a tilted fit), and μ is updated by the quadratic model's rule
    μ ← μ √((f(z(μ)) − f*)/Δ) until f(z(μ)) ≈ f* + Δ.  Inner: the feasible point of the
    segment z* → z(μ); outer: :func:`_lagrangian_bound` at z(μ).  Returns (inner, outer)
    once they agree to ``ENDPOINT_GAP``, else None.
    """
    f_max = f_best + delta
    z = z_start
    best_inner, best_outer = -np.inf, np.inf
    for _ in range(REFINE_STEPS):
        z_u, _ = newton_polish(sys, z, lo, hi, max_iter=50, tilt=cc / mu)
        if z_u is None:
            return None
        z = z_u
        r = sys.residual(z)
        f = float(huber(r, sys.m).sum())
        grad_f = -(sys.a.T @ huber_slope(r, sys.m))
        best_outer = min(best_outer, _lagrangian_bound(sys, cc, mu, f_max, z, f, grad_f, lo, hi))
        z_in = _feasible_on_segment(sys, r_best, z_best, z, f_best, f_max, f)
        if z_in is not None:
            best_inner = max(best_inner, float(cc @ z_in))
        if best_outer - best_inner <= ENDPOINT_GAP:
            return best_inner, best_outer
        if f <= f_best:
            return None
        mu *= float(np.sqrt((f - f_best) / delta))
    return None


def _class_endpoint(sys: RobustSystem, cc: np.ndarray, f_max: float, r_start: np.ndarray, z_ref: np.ndarray,
                    lo, hi, max_rounds: int = 8):
    """max cᶜᵀz s.t. f(z) ≤ f_max, by iterating on the rows' classes; (z, r, μ) or None.

    With the classes fixed (inlier, or outlier with its sign), the loss is the quadratic
    zᵀHz − 2bᵀz + k (:func:`faultiso.estimate.newton.frozen_quadratic`), and its
    constrained maximiser is closed-form: z = H⁻¹b + τ H⁻¹cᶜ with τ chosen so the
    quadratic equals f_max (τ = 1/(2μ), μ the multiplier).  The classes are re-read at
    that point; when they are the assumed ones, the true loss and gradient there equal the
    quadratic's, so z satisfies the KKT conditions of the true (convex) problem.  Starts
    from the classes at ``r_start``; None if they do not settle, the point leaves the box,
    or the quadratic cannot reach f_max.  The rounds run compiled
    (:func:`faultiso.estimate.kernels.class_endpoint_kernel`).
    """
    # Parameters with a zero column (not in the data at all) keep their value; cᶜ is zero
    # there (it lies in the range of the Gram matrix).
    live = np.diag(sys.gram) > 0
    if np.any(cc[~live] != 0):
        return None
    settled, z, r, mu = class_endpoint_kernel(sys.a, sys.y, sys.m, sys.gram, np.ascontiguousarray(cc, dtype=float),
                                              float(f_max), np.ascontiguousarray(r_start, dtype=float),
                                              np.ascontiguousarray(z_ref, dtype=float),
                                              np.ascontiguousarray(lo, dtype=float),
                                              np.ascontiguousarray(hi, dtype=float), live, int(max_rounds))
    return (z, r, float(mu)) if settled else None


def certified_intervals(sys: RobustSystem, cs: np.ndarray, z_best: np.ndarray, f_best: float, delta: float,
                        lo, hi, model: FrozenModel | None = None) -> list:
    """Intervals of every row cᵀz of ``cs`` at once, from the local quadratic model; None
    for those it cannot certify.

    At an interior optimum z* (∇f = 0) the loss is f* + δᵀ G_I δ near z*, with
    G_I = Ã_Iᵀ Ã_I over the inlier rows.  The model's endpoints z* ± G_I⁺c √(Δ/cᵀG_I⁺c)
    are checked all together on every row (one product of Ã with the 2k points): each
    is bracketed by an inner bound (its value, where the true loss is ≤ f* + Δ) and the
    outer bound of :func:`_lagrangian_bound` with the model's multiplier
    μ = √(cᵀG_I⁺c) / (2√Δ).  Where no row changes class between z* and the endpoint the
    two agree to rounding; elsewhere the endpoint is refined by
    :func:`_refine_endpoint`.  The outer bounds are returned, so an interval is never
    narrower than the true one.  None where the model does not apply (an optimum on a
    bound, c outside the range of G_I) or the brackets do not meet.
    """
    cs = np.atleast_2d(np.asarray(cs, dtype=float))
    k, n = cs.shape
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    out: list = [None] * k
    if delta <= 0 or step_forced("newton"):
        return out
    # The best fit's residual and frozen-class quadratic: the caller's, when it has them.
    if model is None or not np.array_equal(model.z_star, z_best):
        model = FrozenModel(sys, z_best)
    r_best = model.r_star
    grad = -(sys.a.T @ huber_slope(r_best, sys.m))
    gscale = 1.0 + float(np.max(sys.abs_a_t @ np.minimum(np.abs(r_best), sys.m), initial=0.0))
    if np.max(np.abs(grad), initial=0.0) > 1e-8 * gscale:
        return out
    g_i = model.h
    g_pinv = np.linalg.pinv(g_i, rcond=1e-12, hermitian=True)
    u = cs @ g_pinv                                               # rows G_I⁺c
    q = np.einsum("ij,ij->i", u, cs)
    in_range = np.linalg.norm(cs - u @ g_i, axis=1) <= 1e-8 * (1.0 + np.linalg.norm(cs, axis=1))
    usable = in_range & (q > 0)
    idx = np.flatnonzero(usable)
    if idx.size == 0:
        return out
    f_max = f_best + delta
    half = u[idx] * np.sqrt(delta / q[idx])[:, None]               # G_I⁺c √(Δ/q), one row per c
    points = np.concatenate([z_best + half, z_best - half])         # (2k', n): up, then down
    inside = np.all((points >= lo) & (points <= hi), axis=1)
    res = sys.y[:, None] - sys.a @ points.T                         # one pass for every endpoint
    f_pts = huber(res, sys.m).sum(axis=0)
    grad_pts = -(sys.a.T @ huber_slope(res, sys.m))                 # (n, 2k')
    mu = np.sqrt(q[idx]) / (2.0 * np.sqrt(delta))
    trail = (Attempt("newton-dual", "gram", "certified", True,
                     "endpoints bracketed by a feasible point and a Lagrangian bound"),)
    kk = idx.size
    for pos, i in enumerate(idx):
        ends = []
        for half_k, sense in ((pos, +1.0), (pos + kk, -1.0)):
            cc = sense * cs[i]
            z_e = points[half_k]
            got = None
            if inside[half_k]:
                outer = _lagrangian_bound(sys, cc, mu[pos], f_max, z_e, float(f_pts[half_k]),
                                          grad_pts[:, half_k], lo, hi)
                if f_pts[half_k] <= f_max * (1 + 1e-12) and outer - float(cc @ z_e) <= ENDPOINT_GAP:
                    got = (float(cc @ z_e), outer)
            if got is None:
                settled = _class_endpoint(sys, cc, f_max, res[:, half_k], z_best, lo, hi)
                if settled is not None:
                    z_s, r_s, mu_s = settled
                    f_s = float(huber(r_s, sys.m).sum())
                    outer = _lagrangian_bound(sys, cc, mu_s, f_max, z_s, f_s,
                                              -(sys.a.T @ huber_slope(r_s, sys.m)), lo, hi)
                    z_in = _feasible_on_segment(sys, r_best, z_best, z_s, f_best, f_max, f_s)
                    if z_in is not None and outer - float(cc @ z_in) <= ENDPOINT_GAP:
                        got = (float(cc @ z_in), outer)
            if got is None:
                got = _refine_endpoint(sys, cc, float(mu[pos]), np.clip(z_e, lo, hi), z_best, r_best,
                                       f_best, delta, lo, hi)
            if got is None:
                break
            ends.append(got)
        if len(ends) == 2:
            (_, up_outer), (_, down_outer) = ends
            out[i] = Interval(low=-down_outer, high=up_outer, low_dual=-down_outer, high_dual=up_outer,
                              trail=trail)
    return out


def ellipsoid_interval(sys: RobustSystem, c: np.ndarray, z_best: np.ndarray, f_best: float, delta: float,
                       lo, hi):
    """The interval of one cᵀz by :func:`certified_intervals`, or None."""
    return certified_intervals(sys, np.asarray(c, dtype=float)[None, :], z_best, f_best, delta, lo, hi)[0]


def dual_endpoint(sys: RobustSystem, c, sense: float, f_max: float, lo, hi, z_start: np.ndarray,
                  mu_guess: float = 1.0, return_outer: bool = False):
    """One endpoint by Lagrangian duality alone, certified by construction; or None.

    U(μ) = max_z [sense·cᵀz − μ (f(z) − F)] over the box bounds sense·cᵀz on {f ≤ F} for
    every μ > 0 (weak duality); U is convex in μ, so a golden-section search on log μ
    finds its minimum.  Each U(μ) is a tilted fit solved exactly by the Newton iteration
    (KKT checked in numpy); each of those points that is feasible (f ≤ F) is an inner
    bound.  Returns (inner, outer) when they agree to ``ENDPOINT_GAP``; with
    ``return_outer``, also when they do not, as long as the outer bound is finite (inner is
    then −inf where no feasible point was met).
    """
    cc = sense * np.asarray(c, dtype=float)
    best_inner = -np.inf
    z_prev = np.asarray(z_start, dtype=float)
    memo = {}

    def upper(log_mu):
        nonlocal best_inner, z_prev
        if log_mu in memo:
            return memo[log_mu]
        mu = float(np.exp(log_mu))
        z, _ = newton_polish(sys, z_prev, lo, hi, max_iter=80, tilt=cc / mu)
        if z is None:
            memo[log_mu] = np.inf
            return np.inf
        z_prev = z
        r = sys.residual(z)
        f = float(huber(r, sys.m).sum())
        if f <= f_max * (1 + 1e-12):
            best_inner = max(best_inner, float(cc @ z))
        val = _lagrangian_bound(sys, cc, mu, f_max, z, f, -(sys.a.T @ huber_slope(r, sys.m)), lo, hi)
        memo[log_mu] = val
        return val

    a, b = np.log(mu_guess) - 12.0, np.log(mu_guess) + 12.0
    g = (np.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = b - g * (b - a), a + g * (b - a)
    u1, u2 = upper(x1), upper(x2)
    outer = min(u1, u2)
    for _ in range(60):
        if u1 <= u2:
            b, x2, u2 = x2, x1, u1
            x1 = b - g * (b - a)
            u1 = upper(x1)
        else:
            a, x1, u1 = x1, x2, u2
            x2 = a + g * (b - a)
            u2 = upper(x2)
        outer = min(outer, u1, u2)
        if np.isfinite(outer) and outer - best_inner <= ENDPOINT_GAP:
            return best_inner, outer
        if b - a <= MU_BRACKET_LOG:
            break   # μ is settled: further sections re-solve the same tilted fit
    if not return_outer or not np.isfinite(outer):
        return None
    return best_inner, outer


def interval(sys: RobustSystem, c: np.ndarray, f_best: float, delta: float, lo, hi,
             start: np.ndarray | None = None, route: str = "gram", model_first: bool = True) -> Interval:
    """Profile interval of cᵀz at loss level f_best + delta, within [lo, hi].

    The exact ellipsoid route (:func:`ellipsoid_interval`) when it applies, else the two
    extreme programs, each certified by its numpy check and dual bound.
    """
    if route == "gram" and start is not None and model_first:
        quick = ellipsoid_interval(sys, c, start, f_best, delta, lo, hi)
        if quick is not None:
            return quick
    f_max = f_best + delta
    ends = {}
    trail: tuple = ()
    for sense in (+1.0, -1.0):
        try:
            # Clarabel first (both settings); SCS is held back: it is slow, and the dual
            # route below certifies the endpoint just as well.
            sol: Solution = extreme(sys, c, sense, f_max, lo, hi, route=route, start=start,
                                    steps=("clarabel", "clarabel-retry") if route == "gram" else None)
            trail += sol.trail
            ends[sense] = (sol.value, sol.dual_bound)
            continue
        except LadderExhausted as exc:
            trail += exc.trail
        z0 = start if start is not None else np.clip(np.zeros(sys.n), lo, hi)
        # One dual search: its endpoint when the bounds meet, else its certified outer
        # bound, kept for the last rung below.
        dual = None if step_forced("newton") else dual_endpoint(sys, c, sense, f_max, lo, hi, z0,
                                                                   return_outer=True)
        if dual is not None and dual[1] - dual[0] <= ENDPOINT_GAP:
            trail += (Attempt("newton-dual", "gram", "certified", True,
                              "endpoint bracketed by Lagrangian duality"),)
            ends[sense] = (dual[1], dual[1])
            continue
        trail += (Attempt("newton-dual", "gram", "gap_too_large", False, "bounds did not meet"),)
        if sys.rows <= SCS_MAX_ROWS:
            try:
                sol = extreme(sys, c, sense, f_max, lo, hi, route=route, start=start, steps=("scs",))
                trail += sol.trail
                ends[sense] = (sol.value, sol.dual_bound)
                continue
            except LadderExhausted as exc:
                trail += exc.trail
        # No program closed the endpoint: its certified outer bound (weak duality) is a valid
        # endpoint, wider than the true one by at most the gap, so a status read from it is
        # never too optimistic.
        got = dual
        if got is None:
            raise LadderExhausted(trail)
        gap = got[1] - got[0]
        trail += (Attempt("newton-dual", "gram", "outer_bound", True,
                          f"endpoint taken at its certified outer bound (gap to a feasible point "
                          f"{gap:.2g} tol)"),)
        ends[sense] = (got[1], got[1])
    up, down = ends[+1.0], ends[-1.0]
    return Interval(low=float(-down[0]), high=float(up[0]),
                    low_dual=None if down[1] is None else float(-down[1]),
                    high_dual=up[1], trail=trail)


def profile_intervals(sys: RobustSystem, cs, f_best: float, delta: float, lo, hi, start: np.ndarray,
                      route: str = "gram", model: FrozenModel | None = None) -> list[Interval]:
    """:func:`interval` of every row of ``cs``: all together by :func:`certified_intervals`
    on the fast route, and one by one for those it leaves."""
    cs = np.atleast_2d(np.asarray(cs, dtype=float))
    quick = (certified_intervals(sys, cs, start, f_best, delta, lo, hi, model=model) if route == "gram"
             else [None] * len(cs))
    # Those it left go straight to the extreme programs: the model route has been tried.
    return [iv if iv is not None else interval(sys, c, f_best, delta, lo, hi, start=start, route=route,
                                               model_first=False)
            for c, iv in zip(cs, quick, strict=True)]
