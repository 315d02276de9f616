"""Isolation: which parameters, let out of tolerance, explain a FAIL.

Greedy, one fault per finding (docs/method.md):

1. F = ∅ (parameters already isolated).  The data are explained when the best fit
   with every parameter outside F inside its tolerance, and those in F within their
   physical bounds, is within Δ of the best fit within bounds.
2. While not explained: for every observable parameter j ∉ F, release j alone
   (within bounds) and refit.  The finding's candidates are the j whose release
   explains the data; when none does alone, the candidates are those within Δ of the
   best single release, and they join F before the next round.
3. A candidate that belongs to an ambiguity group brings its whole group; a finding
   with more than one candidate is ambiguous.

The L1 penalty on the excess over tolerance, λ Σ max(|zᵢ| − 1, 0), gives a sparse
first guess of which parameters are out of tolerance; it orders the hypotheses and is
reported, but the decisions come from the unpenalised fits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from faultiso.estimate.newton import FrozenModel, newton_polish
from faultiso.estimate.problem import Attempt, Comparison, compare_min, fit
from faultiso.estimate.problem import step_forced as _step_forced
from faultiso.estimate.system import RobustSystem


@dataclass(frozen=True)
class RawFinding:
    """One isolated fault, before it is put into words.

    Attributes
    ----------
    candidates : tuple of int — parameter indices, each alone explaining the deviation
    explained : bool — whether releasing one candidate explains the data fully
    excess : float — loss excess over the best fit after this finding [χ²-like]
    estimates : dict — index → estimate [tol units] with that candidate released alone
    """

    candidates: tuple[int, ...]
    explained: bool
    excess: float
    estimates: dict


def release_bounds(lo, hi, released) -> tuple[np.ndarray, np.ndarray]:
    """Tolerance box [−1, 1] for every parameter, physical bounds for the released ones."""
    lo_t = np.maximum(lo, -1.0)
    hi_t = np.minimum(hi, 1.0)
    for j in released:
        lo_t[j] = lo[j]
        hi_t[j] = hi[j]
    return lo_t, hi_t


def l1_selection(sys: RobustSystem, lo, hi, weight: float, model: FrozenModel):
    """Parameters whose excess over tolerance the L1-penalised robust fit leaves non-zero,
    largest excess first; returns (selection, Attempt).

    The sparse program min f(z) + λ Σ max(|zᵢ| − 1, 0) within the bounds, on the robust
    loss's quadratic model at the best fit (every row's class frozen there: exact near the
    best fit, from n × n data), solved by Clarabel.  A selection heuristic: it orders the
    hypotheses and is reported, while every decision comes from a certified comparison.
    """
    from types import SimpleNamespace

    from faultiso.estimate.problem import _gram_fit

    n = sys.n
    folded = SimpleNamespace(n=n, m=sys.m, gram=model.h, aty=model.q, yty=0.0, a=sys.a[:0], y=sys.y[:0])
    try:
        z, _, status, _ = _gram_fit(folded, lo, hi, weight, 1.0, np.zeros(0, dtype=int), "clarabel")
    except Exception as exc:  # noqa: BLE001 - a failed heuristic only loses the ordering
        return (), Attempt("clarabel", "gram-l1", "error", False, f"L1 selection: {type(exc).__name__}: {exc}")
    if status not in ("Solved",):
        return (), Attempt("clarabel", "gram-l1", status, False, "L1 selection not solved; hypotheses in "
                           "parameter order")
    excess = np.abs(z) - 1.0
    order = np.argsort(-excess)
    return (tuple(int(j) for j in order if excess[j] > 1e-3),
            Attempt("clarabel", "gram-l1", status, True, "L1 selection (orders the hypotheses)"))


def exact_min(sys: RobustSystem, lo, hi, start, route: str = "gram") -> Comparison:
    """The exact minimum of the loss over a box, as a Comparison whose bounds coincide."""
    z = None
    if route == "gram" and not _step_forced("newton"):
        z, _ = newton_polish(sys, np.zeros(sys.n) if start is None else start, lo, hi, max_iter=300)
    if z is not None:
        f = sys.objective(z)
        return Comparison(True, f, f, z, True, (Attempt("newton", "gram", "kkt", True, "exact KKT point"),))
    sol = fit(sys, lo, hi, route=route, start=start)
    return Comparison(True, sol.objective, sol.objective, sol.z, True, sol.trail)


def dual_bound(sys: RobustSystem, z: np.ndarray):
    """The Lagrangian dual of min Σρ_M over a box, at the dual point that z gives.

    Huber's loss is ρ_M(r) = max_{|u| ≤ M} (2ur − u²) (its conjugate representation; Boyd &
    Vandenberghe, *Convex Optimization*, 2004, §3.3 and §6.1.2), so for any u with |uᵢ| ≤ M and
    every z', Σρ_M(rᵢ(z')) ≥ 2uᵀỹ − uᵀu − 2(Ãᵀu)ᵀz' (weak duality), whose minimum over
    a box is taken coordinate by coordinate.  With u = clip(r(z), −M, M) the bound is
    tight at z for the box z is optimal in; for a box that only widens some bounds, the
    bound drops only by what the widened coordinates' gradient can buy.  Returns a
    function of (lo, hi) that gives the bound, O(n) per box.
    """
    u = np.clip(sys.residual(z), -sys.m, sys.m)
    s0 = 2.0 * float(u @ sys.y) - float(u @ u)
    g = 2.0 * (sys.a.T @ u)

    def bound(lo, hi) -> float:
        return s0 - float(np.maximum(g * lo, g * hi).sum())

    return bound


def isolate(sys: RobustSystem, lo, hi, f_best: float, delta: float, observable, groups,
            start=None, base_start=None, l1_weight: float = 4.0, route: str = "gram", max_findings: int = 4,
            model: FrozenModel | None = None):
    """Greedy isolation; returns (findings, l1_selected, trails).

    Parameters
    ----------
    sys : RobustSystem — the scaled system
    lo, hi : ndarray — physical bounds [tol units]
    f_best : float — best robust loss within bounds
    delta : float — the FAIL-test threshold
    observable : sequence of int — parameters that may be released
    groups : list of tuple of int — ambiguity groups (indices)
    start : ndarray — the best fit within bounds [tol units]
    base_start : ndarray or None — a point near the best fit within tolerance (the FAIL
        test's), where the exact solve of the first base problem starts
    model : FrozenModel or None — the loss's frozen-class quadratic at ``start``, when the
        caller has it
    """
    centre = np.clip(np.zeros(sys.n), lo, hi) if start is None else np.asarray(start, dtype=float)
    if model is None or not np.array_equal(model.z_star, centre):
        model = FrozenModel(sys, centre)
    selected, l1_attempt = l1_selection(sys, lo, hi, l1_weight, model)
    order = list(selected) + [j for j in observable if j not in selected]
    order = [j for j in order if j in set(observable)]
    group_of = {j: g for g in groups for j in g}
    released: list[int] = []
    findings: list[RawFinding] = []
    trails = [(l1_attempt,)]
    threshold = f_best + delta
    lo_t, hi_t = release_bounds(lo, hi, released)
    first = start if base_start is None else base_start
    if model is not None and not _step_forced("newton"):
        # The frozen-class minimiser is usually closer to the base optimum than either point.
        zq = model.argmin(lo_t, hi_t)
        if sys.objective(zq) < sys.objective(np.clip(first, lo_t, hi_t)):
            first = zq
    base = exact_min(sys, lo_t, hi_t, first, route)
    base = Comparison(base.lower > threshold, base.lower, base.upper, base.z, True, base.trail)
    trails.append(base.trail)
    while base.above and len(findings) < max_findings:
        results = {}
        # The exact point of the current base problem bounds every hypothesis from below
        # in O(n) (dual_bound): a parameter that is not pressing on its tolerance there
        # cannot explain the data when released, and needs no solve.
        bound = dual_bound(sys, base.z) if not _step_forced("newton") else None
        for j in order:
            if j in released:
                continue
            lo_j, hi_j = release_bounds(lo, hi, released + [j])
            low = bound(lo_j, hi_j) if bound is not None else -np.inf
            if low > threshold:
                cmp = Comparison(True, low, base.upper, base.z, False,
                                 (Attempt("dual-bound", "gram-bound", "bounded", True,
                                          "Lagrangian dual bound from the base problem's exact point"),))
            else:
                cmp = compare_min(sys, lo_j, hi_j, threshold, start=start, route=route, model=model)
            trails.append(cmp.trail)
            results[j] = cmp
        if not results:
            break
        explaining = [j for j in results if not results[j].above]
        if explaining:
            cands = explaining
            explained = True
        else:
            # None explains alone: the candidates are those within Δ of the best single
            # release.  The hypotheses that may qualify are solved exactly first, so the
            # choice does not depend on how tight the bounds of the comparisons were.
            best_upper = min(results[j].upper for j in results)
            for j in [j for j in results if results[j].lower <= best_upper + delta]:
                lo_j, hi_j = release_bounds(lo, hi, released + [j])
                results[j] = exact_min(sys, lo_j, hi_j, results[j].z, route)
                trails.append(results[j].trail)
            best_value = min(results[j].upper for j in results)
            cands = [j for j in results if results[j].lower <= best_value + delta]
            explained = False
        # Whole ambiguity groups: their members cannot be told apart.
        full = []
        for j in cands:
            for k in group_of.get(j, (j,)):
                if k not in full and k not in released:
                    full.append(k)
        cands = sorted(full, key=lambda j: results[j].upper if j in results else np.inf)
        estimates = {j: float(results[j].z[j]) for j in cands if j in results}
        released.extend(cands)
        lo_t, hi_t = release_bounds(lo, hi, released)
        best_j = min(cands, key=lambda j: results[j].upper if j in results else np.inf)
        base = exact_min(sys, lo_t, hi_t, results[best_j].z if best_j in results else start, route)
        base = Comparison(base.lower > threshold, base.lower, base.upper, base.z, True, base.trail)
        trails.append(base.trail)
        findings.append(RawFinding(tuple(cands), explained, float(base.lower - f_best), estimates))
        if explained or not base.above:
            break
    return findings, selected, trails
