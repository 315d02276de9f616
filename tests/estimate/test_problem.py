"""The convex programs: the fast Gram route against the cvxpy reference formulation, the
certificates, and the noise estimate.  Reference values are analytic (normal-distribution
integrals) or from the reference formulation solved by cvxpy with Clarabel."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from faultiso.estimate import newton, problem, system
from faultiso.estimate.engine import huber_correction
from faultiso.estimate.intervals import ellipsoid_interval, interval
from faultiso.estimate.noise import detect_quantum, estimate_noise


def spiky_system(seed: int, m: int = 400, n: int = 6, spikes: int = 10, fault: float = 2.5):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(m, n)) * rng.uniform(1, 30, size=n)
    z = rng.uniform(-0.7, 0.7, n)
    z[0] = fault
    y = a @ z + rng.normal(size=m)
    idx = rng.choice(m, spikes, replace=False)
    y[idx] += rng.choice([-1, 1], spikes) * rng.uniform(50, 500, spikes)
    return system.RobustSystem(a, y, 3.0), n


@pytest.mark.parametrize("seed", range(4))
def test_gram_fit_agrees_with_cvxpy_reference_on_spiky_data(seed):
    sys, n = spiky_system(seed)
    for lo, hi in ((-20 * np.ones(n), 20 * np.ones(n)), (-np.ones(n), np.ones(n))):
        fast = problem.fit(sys, lo, hi, route="gram")
        ref = problem.fit(sys, lo, hi, route="cvxpy")
        assert fast.objective == pytest.approx(ref.objective, rel=1e-7, abs=1e-6)
        np.testing.assert_allclose(fast.z, ref.z, atol=2e-4)
        assert newton.kkt_residual(sys, fast.z, lo, hi) < 1e-7


@pytest.mark.parametrize("seed", range(3))
def test_gram_extremes_and_certified_intervals_agree_with_cvxpy(seed):
    sys, n = spiky_system(seed, fault=0.3)
    lo, hi = -20 * np.ones(n), 20 * np.ones(n)
    best = problem.fit(sys, lo, hi)
    delta = 15.0
    for j in range(n):
        c = np.eye(n)[j]
        ref_hi = problem.extreme(sys, c, +1, best.objective + delta, lo, hi, route="cvxpy").value
        ref_lo = -problem.extreme(sys, c, -1, best.objective + delta, lo, hi, route="cvxpy").value
        fast = problem.extreme(sys, c, +1, best.objective + delta, lo, hi, route="gram", start=best.z)
        assert fast.value == pytest.approx(ref_hi, abs=1e-5)
        iv = interval(sys, c, best.objective, delta, lo, hi, start=best.z)
        assert iv.low == pytest.approx(ref_lo, abs=2e-4)
        assert iv.high == pytest.approx(ref_hi, abs=2e-4)
        # The certified interval is never narrower than the true one (outer bounds).
        assert iv.low <= ref_lo + 1e-7 and iv.high >= ref_hi - 1e-7


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("huber_m", [3.0, 0.3])   # few outlier rows; most rows outliers (H from the inliers)
def test_class_endpoint_reaches_the_reference_extreme(seed, huber_m):
    from faultiso.estimate.intervals import _class_endpoint

    base, n = spiky_system(seed, fault=0.3)
    sys = system.RobustSystem(base.a, base.y, huber_m)
    lo, hi = -20 * np.ones(n), 20 * np.ones(n)
    best = problem.fit(sys, lo, hi)
    f_max = best.objective + 15.0
    r_best = sys.residual(best.z)
    settled = 0
    for j in range(n):
        for sense in (+1.0, -1.0):
            got = _class_endpoint(sys, sense * np.eye(n)[j], f_max, r_best, best.z, lo, hi)
            if got is None:
                continue                      # classes did not settle: the caller refines instead
            z, r, mu = got
            settled += 1
            ref = problem.extreme(sys, np.eye(n)[j], sense, f_max, lo, hi, route="cvxpy").value
            assert sense * z[j] == pytest.approx(ref, abs=1e-5)
            np.testing.assert_allclose(r, sys.residual(z), rtol=0, atol=1e-9)
            assert system.huber(r, sys.m).sum() == pytest.approx(f_max, rel=1e-9)
            assert mu > 0
    assert settled >= n                       # most endpoints settle from the best fit's classes


def test_ellipsoid_interval_declines_at_a_bound():
    sys, n = spiky_system(0, fault=5.0)
    lo, hi = -np.ones(n), np.ones(n)     # the fault is pinned at its bound
    best = problem.fit(sys, lo, hi)
    assert ellipsoid_interval(sys, np.eye(n)[0], best.z, best.objective, 10.0, lo, hi) is None


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.5, 4.0))
def test_frank_wolfe_bound_never_exceeds_the_minimum(seed, box):
    sys, n = spiky_system(seed, m=120, n=4, spikes=4)
    lo, hi = -box * np.ones(n), box * np.ones(n)
    exact = problem.fit(sys, lo, hi).objective
    z = np.random.default_rng(seed).uniform(lo, hi)
    assert newton.frank_wolfe_bound(sys, z, lo, hi) <= exact + 1e-6 * (1 + exact)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 10_000), st.floats(-0.5, 0.5))
def test_compare_min_decides_like_the_exact_solve(seed, offset):
    sys, n = spiky_system(seed, m=150, n=4, spikes=5)
    lo, hi = -np.ones(n), np.ones(n)
    exact = problem.fit(sys, lo, hi).objective
    threshold = exact * (1 + offset) if abs(offset) > 1e-3 else exact + 1.0
    cmp = problem.compare_min(sys, lo, hi, threshold, start=np.zeros(n))
    assert cmp.above == (exact > threshold)
    assert cmp.lower <= exact * (1 + 1e-9) + 1e-9 and cmp.upper >= exact * (1 - 1e-9) - 1e-9


def test_huber_correction_matches_normal_integrals():
    # M → ∞ is least squares: c = 1.  M = 1.345 (95 % efficiency): E[min(r², M²)] / P(|r| ≤ M).
    assert huber_correction(50.0) == pytest.approx(1.0, abs=1e-12)
    from scipy import integrate, stats

    m = 1.345
    e = integrate.quad(lambda r: min(r * r, m * m) * stats.norm.pdf(r), -np.inf, np.inf)[0]
    p = stats.norm.cdf(m) - stats.norm.cdf(-m)
    assert huber_correction(m) == pytest.approx(e / p, rel=1e-9)


def test_noise_estimate_recovers_sigma_and_ignores_a_slow_signal_and_spikes():
    rng = np.random.default_rng(1)
    t = np.arange(0, 5040, 30.0)
    slow = 0.8 * np.sin(2 * np.pi * t / 5064.0)          # a Schuler-period signal [m/s]
    y = slow + rng.normal(0, 0.01, t.size)
    y[rng.choice(t.size, 4, replace=False)] += 5.0       # bus glitches
    est = estimate_noise(y)
    assert est.sigma == pytest.approx(0.01, rel=0.25)
    assert est.quantum is None


def test_quantised_output_floors_sigma():
    rng = np.random.default_rng(2)
    t = np.arange(0, 5040, 30.0)
    q = 0.125 * 0.514444                                  # 0.125 kt, an ARINC velocity step [m/s]
    y = np.round((0.5 * np.sin(2 * np.pi * t / 5064.0) + rng.normal(0, 0.001, t.size)) / q) * q
    assert detect_quantum(y) == pytest.approx(q, rel=1e-9)
    assert estimate_noise(y).sigma >= q / np.sqrt(12) - 1e-12


@settings(max_examples=60, deadline=None)
@given(st.integers(5, 60), st.floats(-1.0, 1.0), st.floats(-0.05, 0.05), st.sampled_from([0, 1, -2, -1]),
       st.floats(1.0, 10.0), st.integers(0, 2**31 - 1))
def test_running_median_sees_a_glitch_at_either_end(m, offset, slope, where, size, seed):
    """The 5-point running median of a sloped, noisy run-channel with one glitch at one of its
    two end samples on either side stays near the signal there (within one step of it, as a
    glitch moves it a little), so the 5 σ screen catches the glitch (≥ 100 σ), and it stays
    near the genuine end samples without one; elsewhere it is the centred median.  The
    bounds are those measured in running_median5's docstring with a margin (a genuine end
    sample beyond 5 σ has a chance of 2e-5, which a property test would meet)."""
    from faultiso.estimate.engine import running_median5

    rng = np.random.default_rng(seed)
    sigma = 0.01
    clean = offset + slope * np.arange(m) + rng.normal(0.0, sigma, m)
    med = running_median5(clean)
    for i in (0, 1, m - 2, m - 1):
        assert abs(clean[i] - med[i]) < 6 * sigma
    y = clean.copy()
    y[where] += size
    med = running_median5(y)
    assert abs(med[where] - (offset + slope * (where % m))) < 15 * sigma
    assert abs(y[where] - med[where]) > 5 * sigma
    window = np.lib.stride_tricks.sliding_window_view(y, 5)
    np.testing.assert_array_equal(med[2 : m - 2], np.median(window, axis=1))
