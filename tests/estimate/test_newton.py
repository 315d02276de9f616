"""The exact iteration (numpy, with compiled kernels): its box QP against scipy's bounded least squares, its line
search against a direct scalar minimisation, and the Newton iteration against the cvxpy
reference formulation.  Reference values come from scipy.optimize (lsq_linear, BVLS;
minimize_scalar, bounded Brent) and cvxpy with Clarabel."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear, minimize_scalar

from faultiso.estimate import newton, problem
from faultiso.estimate.system import RobustSystem, huber


def _assert_box_qp_matches_bvls(a, box, rng):
    """box_qp on ‖a z − y‖² over a random box of half-width ~box, cold and warm, reaches
    scipy's BVLS optimum (the reference) and stays in the box."""
    n = a.shape[1]
    y = rng.normal(size=a.shape[0]) * 5.0
    lo = -box * rng.uniform(0.5, 1.5, n)
    hi = box * rng.uniform(0.5, 1.5, n)
    ref = lsq_linear(a, y, bounds=(lo, hi), method="bvls", tol=1e-14)
    f_ref = np.sum((a @ ref.x - y) ** 2)
    for warm in (False, True):
        z = newton.box_qp(a.T @ a, a.T @ y, lo, hi, rng.uniform(lo, hi), warm=warm)
        assert np.all(z >= lo) and np.all(z <= hi)
        f = np.sum((a @ z - y) ** 2)
        assert f <= f_ref + 1e-9 * (1.0 + f_ref)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 12), st.booleans(), st.floats(0.05, 3.0),
       st.one_of(st.none(), st.floats(-4.5, -2.0)))
def test_box_qp_matches_bounded_least_squares(seed, n, dead_column, box, collinear_log10):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3 * n + 2, n)) * rng.uniform(0.1, 10.0, n)
    if collinear_log10 is not None and n >= 3:
        # A near-collinear pair, as an ambiguity group's members are (condition up to ~1e10).
        a[:, 2] = a[:, 1] * rng.uniform(0.5, 2.0) + rng.normal(size=a.shape[0]) * 10.0**collinear_log10
    if dead_column:
        a[:, 0] = 0.0                                      # an unobservable parameter
    _assert_box_qp_matches_bvls(a, box, rng)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 100_000), st.integers(3, 10), st.integers(1, 3), st.floats(0.05, 3.0))
def test_box_qp_with_exactly_collinear_columns_matches_bounded_least_squares(seed, n, copies, box):
    # Exact copies of a column (a protocol that cannot separate two parameters at all): the
    # free block's Cholesky factorisation breaks down and the compiled kernel takes the
    # least-norm step (Jacobi eigen-decomposition) and follows null-space rays to the bounds.
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3 * n + 2, n)) * rng.uniform(0.1, 10.0, n)
    for k in range(1, min(copies, n - 1) + 1):
        a[:, k] = a[:, 0] * rng.choice([-2.0, -1.0, 0.5, 1.0, 3.0])
    _assert_box_qp_matches_bvls(a, box, rng)


def test_least_norm_solve_matches_numpy_lstsq():
    # Reference: numpy.linalg.lstsq (SVD), the same rcond convention.
    from faultiso.estimate.kernels import _least_norm_solve

    rng = np.random.default_rng(7)
    for rank in (1, 3, 5):
        b = rng.normal(size=(6, rank))
        h = b @ b.T                                         # 6 × 6, PSD, of this rank
        rhs = rng.normal(size=6)
        x = np.zeros(6)
        _least_norm_solve(h, rhs, x, 1e-12)
        np.testing.assert_allclose(x, np.linalg.lstsq(h, rhs, rcond=1e-12)[0], rtol=1e-8, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 100_000), st.floats(0.1, 4.0), st.floats(-5.0, 5.0))
def test_ray_min_is_the_exact_minimiser_along_the_ray(seed, t_max, lin):
    rng = np.random.default_rng(seed)
    m = 3.0
    r = rng.normal(size=60) * 3.0
    d = rng.normal(size=60) * 2.0

    def phi(t):
        return float(huber(r - t * d, m).sum() - t * lin)

    t = newton.ray_min(m, r, d, lin, t_max)
    ref = minimize_scalar(phi, bounds=(0.0, t_max), method="bounded", options={"xatol": 1e-12})
    assert 0.0 <= t <= t_max
    assert phi(t) <= min(ref.fun, phi(0.0), phi(t_max)) + 1e-9 * (1.0 + abs(ref.fun))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("tilted", [False, True])
def test_newton_reaches_the_reference_optimum_on_spiky_data(seed, tilted):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(300, 5)) * rng.uniform(1, 20, 5)
    y = a @ rng.uniform(-1.5, 1.5, 5) + rng.normal(size=300)
    y[rng.choice(300, 9, replace=False)] += rng.choice([-1, 1], 9) * rng.uniform(30, 300, 9)
    sys = RobustSystem(a, y, 3.0)
    lo, hi = -np.ones(5), np.ones(5)
    tilt = rng.normal(size=5) * 50.0 if tilted else None
    z, res = newton.newton_polish(sys, np.zeros(5), lo, hi, max_iter=100, tilt=tilt)
    assert z is not None and res <= newton.KKT_TOL
    import cvxpy as cp

    x = cp.Variable(5)
    v = cp.Variable(300)
    obj = cp.sum_squares(sys.y - sys.a @ x - v) + 2 * sys.m * cp.norm1(v)
    if tilted:
        obj = obj - tilt @ x
    prob = cp.Problem(cp.Minimize(obj), [x >= lo, x <= hi])
    prob.solve(solver=cp.CLARABEL)
    f = sys.objective(z) - (0.0 if tilt is None else float(tilt @ z))
    assert f <= prob.value + 1e-6 * (1.0 + abs(prob.value))


def test_newton_is_the_first_step_of_the_ladder_for_a_plain_fit():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(100, 3))
    sys = RobustSystem(a, a @ np.array([0.2, -0.1, 0.4]) + rng.normal(size=100), 3.0)
    sol = problem.fit(sys, -np.ones(3), np.ones(3))
    assert [t.step for t in sol.trail] == ["newton"] and sol.trail[0].status == "kkt"
    # The L1-penalised fit (the selection program) is Clarabel's.
    sparse = problem.fit(sys, -np.ones(3) * 5, np.ones(3) * 5, l1_weight=4.0)
    assert sparse.trail[-1].step == "clarabel"


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 100_000), st.floats(0.5, 4.0), st.floats(-5.0, 5.0))
def test_ray_min_brackets_exactly_when_very_many_rows_cross(seed, t_max, lin):
    # More kinks than SORT_KINKS_MAX: the bracketing secant route, checked against the sorted one.
    rng = np.random.default_rng(seed)
    m = 3.0
    r = rng.normal(size=3000) * 4.0
    d = rng.normal(size=3000) * 3.0
    t_sorted = newton.ray_min(m, r, d, lin, t_max)
    old = newton.SORT_KINKS_MAX
    try:
        newton.SORT_KINKS_MAX = 10
        t_bracket = newton.ray_min(m, r, d, lin, t_max)
    finally:
        newton.SORT_KINKS_MAX = old
    assert t_bracket == pytest.approx(t_sorted, rel=1e-9, abs=1e-12)


def test_a_polish_settled_at_rounding_level_stops_at_the_same_point(monkeypatch):
    """Many rows and columns of very different scales: the relative KKT violation settles
    near 1e-10 from rounding.  The polish then stops after STALL_STEPS steps that do not
    halve it, at the point (and loss) the full max_iter iterations reach, in fewer steps."""
    rng = np.random.default_rng(75)
    rows, n = 20_000, 9
    a = rng.normal(size=(rows, n)) * np.logspace(-2, 4, n)
    y = a @ rng.uniform(-0.5, 0.5, n) * 1e-3 + rng.normal(size=rows)
    y[rng.choice(rows, 40, replace=False)] += rng.choice([-1, 1], 40) * rng.uniform(10, 100, 40)
    sys = RobustSystem(a, y, 3.0)
    lo, hi = -np.ones(n), np.ones(n)
    tilt = rng.normal(size=n) * 150.0

    steps = []
    real = newton._gradient
    monkeypatch.setattr(newton, "_gradient", lambda *x: steps.append(1) or real(*x))
    z1, res1 = newton.newton_polish(sys, np.zeros(n), lo, hi, max_iter=80, tilt=tilt)
    k1 = len(steps)
    monkeypatch.setattr(newton, "STALL_STEPS", 10**9)
    steps.clear()
    z2, res2 = newton.newton_polish(sys, np.zeros(n), lo, hi, max_iter=80, tilt=tilt)
    assert z1 is not None and z2 is not None and res1 <= newton.KKT_TOL_STALLED
    assert k1 <= len(steps)
    f1, f2 = sys.objective(z1) - tilt @ z1, sys.objective(z2) - tilt @ z2
    assert f1 == pytest.approx(f2, rel=1e-12, abs=1e-9)
    np.testing.assert_allclose(z1, z2, rtol=0, atol=1e-7)
