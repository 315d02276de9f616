"""The propagation routes of the state sensitivities (faultiso.model.sensitivity), each against
the exact sample-by-sample propagation (``_run_state_sensitivity_stepwise``, Φ and Γ of every
interval by the matrix exponential; docs/theory.md "Exact discretisation")."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-300.0, 6000.0), st.sampled_from([0.0, 90.0, 180.0, 270.0, 45.0]),
                          st.sampled_from([0.0, 15.0, -20.0])), min_size=1, max_size=5),
       st.sampled_from([1.0, 10.0, 30.0]), st.floats(0.0, 50.0))
def test_several_positions_by_cached_stacks_equal_the_sample_by_sample_propagation(moves, step_s, t0):
    """An evenly sampled run with table moves, position by position through the cached
    stacks of Φ(kh), Γ(kh), is the exact sample-by-sample propagation (the reference
    route, faultiso.model.sensitivity._run_state_sensitivity_stepwise) to rounding."""
    from faultiso.model import sensitivity as S
    from faultiso.model.error_model import dynamics_matrix
    from faultiso.protocol import Position, Run

    positions = [Position(min(0.0, t0), 0.0, 0.0, 0.0)] + [Position(t, hd, p, 0.0) for t, hd, p in moves]
    time_s = t0 + step_s * np.arange(int(5400.0 / step_s))
    run = Run("r1", time_s, tuple(positions))
    lat = 52.0 * np.pi / 180.0
    f = dynamics_matrix(lat, 0.0)
    ref = S._run_state_sensitivity_stepwise(run, f, "strapdown", S._CORE_COLUMNS, lat, 0.0)
    got = S._run_state_sensitivity(run, f, "strapdown", tuple(range(7)), S._CORE_COLUMNS, lat, 0.0)
    scale = np.max(np.abs(ref), axis=(0, 1), keepdims=True) + 1e-300
    np.testing.assert_allclose(got / scale, ref / scale, rtol=0, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(1e-3, 400.0), min_size=1, max_size=12), st.floats(0.0, 80.0))
def test_many_step_lengths_at_once_equal_the_matrix_exponential(lengths_s, lat_deg):
    """Φ and Γ of many step lengths in one call (error_model.transitions: the Taylor series
    of every length from one set of powers of F, scipy's expm beyond TAYLOR_THETA) equal
    error_model.transition (Van Loan's block matrix through scipy's Padé expm) to rounding,
    and compose as a flow: Φ(a+b) = Φ(b)Φ(a), Γ(a+b) = Γ(a) + Φ(a)Γ(b)."""
    from faultiso.model.error_model import dynamics_matrix, transition, transitions

    f = dynamics_matrix(lat_deg * np.pi / 180.0, 0.0)
    h = np.round(np.array(lengths_s), 9)         # transition's cache key is the length to 1 ns
    phi, gamma = transitions(f, h)
    for k, hk in enumerate(h):
        phi_ref, gamma_ref = transition(f, float(hk))
        np.testing.assert_allclose(phi[k], phi_ref, rtol=0, atol=1e-13 * np.abs(phi_ref).max())
        np.testing.assert_allclose(gamma[k], gamma_ref, rtol=0, atol=1e-13 * np.abs(gamma_ref).max())
    a, b = float(h[0]), float(h[-1])
    (phi_a, phi_b, phi_ab), (gam_a, gam_b, gam_ab) = transitions(f, np.array([a, b, a + b]))
    np.testing.assert_allclose(phi_ab, phi_b @ phi_a, rtol=0, atol=1e-13 * np.abs(phi_ab).max())
    np.testing.assert_allclose(gam_ab, gam_a + phi_a @ gam_b, rtol=0, atol=1e-13 * np.abs(gam_ab).max())


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(1e-3, 400.0), min_size=1, max_size=8), st.floats(-30.0, 30.0),
       st.floats(0.0, 360.0))
def test_noise_discretisation_of_many_steps_equals_van_loan(lengths_s, tilt_deg, heading_deg):
    """Φ_b and each source's Q_d,b over many step lengths at once (stochastic.discretise_steps:
    Φ = Σ h^k/k! F^k, Q_d = Σ h^{k+1}/(k+1)! L^k(Q_c)) equal Van Loan's block matrix through
    scipy's expm (stochastic.discretise), and a level's Q_d is the sources' weighted sum."""
    from faultiso.model.error_model import dynamics_matrix, input_matrix_n
    from faultiso.model.sensitivity import sensor_dcm_np
    from faultiso.model.stochastic import (
        ProcessNoise,
        augmented_dynamics,
        balancing,
        continuous_noise,
        continuous_noise_parts,
        discretise,
        discretise_steps,
        source_variances,
    )
    from faultiso.protocol import Position

    f = dynamics_matrix(0.9, 0.0)
    g = input_matrix_n(sensor_dcm_np(Position(0.0, heading_deg, tilt_deg, 0.5 * tilt_deg), "strapdown"))
    fx, d = augmented_dynamics(f, g), balancing(f)
    noise = ProcessNoise(gyro_arw=1e-6, accel_vrw=5e-5, gyro_rrw=1e-9, accel_bias_walk=2e-7)
    lengths_s = np.round(np.array(lengths_s), 9)  # discretise's cache key is the length to 1 ns
    phi, q = discretise_steps(fx, continuous_noise_parts(g), d, lengths_s)
    w = source_variances(noise)
    for k, hk in enumerate(lengths_s):
        phi_ref, q_ref = discretise(fx, continuous_noise(g, noise), d, float(hk))
        np.testing.assert_allclose(phi[k], phi_ref, rtol=0, atol=1e-12 * np.abs(phi_ref).max())
        q_lvl = np.tensordot(w, q[k], axes=1)
        np.testing.assert_allclose(q_lvl, q_ref, rtol=0, atol=1e-11 * np.abs(q_ref).max())


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(20, 400), st.sampled_from([0.0, 0.4, 1.0]),
       st.booleans(), st.floats(-200.0, 100.0))
def test_segment_by_segment_equals_the_sample_by_sample_propagation(seed, samples, jitter, turn, first_start_s):
    """A run on an uneven time base (each step h·(1 ± jitter), a long gap at the end), with
    instantaneous moves or a measured 180° turn at 5 deg/s, segment by segment (every sample
    of a segment from its start in one product, error_model.transitions: the Taylor route)
    is the sample-by-sample propagation (one scipy expm per step) to rounding."""
    from faultiso.model import sensitivity as S
    from faultiso.model.error_model import dynamics_matrix
    from faultiso.protocol import AttitudeTrack, Position, Run

    rng = np.random.default_rng(seed)
    step = 3000.0 / samples
    time_s = np.cumsum(step * (1.0 + jitter * rng.uniform(-1.0, 1.0, samples)))
    time_s = np.concatenate([time_s, [time_s[-1] + 700.0]])        # a gap beyond the series' reach
    if turn:
        t_turn = float(time_s[samples // 2])
        heading = np.clip((time_s - t_turn) * 5.0, 0.0, 180.0)
        track = AttitudeTrack(time_s, np.zeros_like(time_s), np.full_like(time_s, 5.0), heading)
        positions = (Position(first_start_s, 0.0, 5.0, 0.0), Position(t_turn + 36.0, 180.0, 5.0, 0.0))
        run = Run("r1", time_s, positions, track)
    else:
        positions = (Position(first_start_s, 0.0, 0.0, 0.0), Position(float(time_s[samples // 3]), 90.0, 10.0, 0.0),
                     Position(float(time_s[samples // 2]) + 0.5 * step, 200.0))
        run = Run("r1", time_s, positions)
    lat = 40.0 * np.pi / 180.0
    f = dynamics_matrix(lat, 0.0)
    ref = S._run_state_sensitivity_stepwise(run, f, "strapdown", S._CORE_COLUMNS, lat, 0.0)
    got = S._run_state_sensitivity_segmentwise(run, f, "strapdown", S._CORE_COLUMNS, lat, 0.0)
    scale = np.max(np.abs(ref), axis=(0, 1), keepdims=True) + 1e-300
    # 1e-9 as for the evenly sampled routes: the reference keys every step's transition by
    # its length to 1 ns, and those roundings add up over the run's steps.
    np.testing.assert_allclose(got / scale, ref / scale, rtol=0, atol=1e-9)
