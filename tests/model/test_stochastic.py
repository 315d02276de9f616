"""The stochastic error model and the whitening of a run (faultiso.model.stochastic).

References: the output covariance Σ = B Q Bᵀ + R of a run is rebuilt here without the
Kalman filter and without Van Loan's discretisation: the augmented state's covariance
P(t) propagated as P ← Φ P Φᵀ + ∫₀ʰ e^{F s} G_X Q_c G_Xᵀ e^{Fᵀ s} ds, the integral by
Gauss–Legendre quadrature, and cross-covariances Cov(X(t_i), X(t_j)) = Φ(t_i, t_j) P(t_j)
(Anderson & Moore, *Optimal Filtering*, 1979, §4.2).  The filter's whitening L⁻¹ must then satisfy
L⁻¹ Σ L⁻ᵀ = I (Kailath, Sayed & Hassibi 2000, Theorem 9.5.1).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from faultiso.model.error_model import dynamics_matrix, input_matrix_n
from faultiso.model.sensitivity import sensitivity_matrix, sensor_dcm_np
from faultiso.model.stochastic import (
    I_BA,
    I_BG,
    N_AUGMENTED,
    NO_PROCESS_NOISE,
    ProcessNoise,
    augmented_dynamics,
    continuous_noise,
    output_covariance,
    output_row,
    whiten,
)
from faultiso.protocol import Position, Protocol, Run
from faultiso.units import DEG

#: A navigation-grade budget (issue 14's ranges), datasheet units.
SHEET = {"gyro_arw_deg_rth": 0.002, "accel_vrw_ug_rthz": 20.0, "gyro_rrw_deg_h_rth": 0.002,
         "accel_bias_walk_ug_rth": 10.0, "gyro_turn_on_deg_h": 0.003, "accel_turn_on_ug": 20.0}


def _protocol(turn: bool = True, tilt: float = 0.0) -> Protocol:
    t = np.arange(0.0, 1801.0, 60.0)
    pos = [Position(0.0, 30.0, tilt, 0.5 * tilt)]
    if turn:
        pos.append(Position(905.0, 120.0, tilt, 0.5 * tilt))
    return Protocol(52.0, (Run("r1", t, tuple(pos)), Run("r2", t[:20] + 7.0, (Position(0.0, 200.0),))))


def _dense_reference(protocol: Protocol, channels, r_var: float, noise: ProcessNoise, run: int = 0):
    """Σ of one run from the Lyapunov ODE and transition matrices (no filter, no Van Loan)."""
    f = dynamics_matrix(protocol.lat_deg * DEG, protocol.alt_m)
    rn = protocol.runs[run]
    starts = np.array([p.start_s for p in rn.positions])
    fx = [augmented_dynamics(f, input_matrix_n(sensor_dcm_np(p, protocol.mechanization))) for p in rn.positions]
    qc = [continuous_noise(input_matrix_n(sensor_dcm_np(p, protocol.mechanization)), noise) for p in rn.positions]

    def pos_at(t):
        return int(np.clip(np.searchsorted(starts, t, side="right") - 1, 0, None))

    p0 = np.zeros((N_AUGMENTED, N_AUGMENTED))
    p0[I_BA:I_BG, I_BA:I_BG] = np.eye(3) * noise.accel_turn_on**2
    p0[I_BG:, I_BG:] = np.eye(3) * noise.gyro_turn_on**2

    # Q over a piece of length h at position k: ∫₀ʰ e^{F s} Q_c e^{Fᵀ s} ds by 48-point
    # Gauss–Legendre quadrature (the integrand is smooth: |F| h ≤ ω h ≈ 2 rad here).
    nodes, weights = np.polynomial.legendre.leggauss(48)

    def q_piece(h, k):
        out = np.zeros((N_AUGMENTED, N_AUGMENTED))
        for x, w in zip(nodes, weights, strict=True):
            e = scipy.linalg.expm(fx[k] * (0.5 * h * (x + 1.0)))
            out += 0.5 * h * w * (e @ qc[k] @ e.T)
        return out

    times = np.asarray(rn.time_s, dtype=float)
    covs = {}
    p = p0
    t_now = 0.0
    for t_i in times:
        edges = [t_now, *[float(s) for s in starts if t_now < s < t_i], float(t_i)]
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            if b > a:
                e = scipy.linalg.expm(fx[pos_at(a)] * (b - a))
                p = e @ p @ e.T + q_piece(b - a, pos_at(a))
        covs[float(t_i)] = p
        t_now = float(t_i)

    def transition(t_from, t_to):
        phi = np.eye(N_AUGMENTED)
        edges = [t_from, *[float(s) for s in starts if t_from < s < t_to], t_to]
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            phi = scipy.linalg.expm(fx[pos_at(a)] * (b - a)) @ phi
        return phi

    m = len(times)
    steps = [transition(times[i - 1], times[i]) for i in range(1, m)]
    # cross[i][j] = Cov(X(t_i), X(t_j)) = Φ(t_i, t_j) P(t_j) for i ≥ j.
    cross = {}
    for j in range(m):
        c = covs[times[j]]
        cross[(j, j)] = c
        for i in range(j + 1, m):
            c = steps[i - 1] @ c
            cross[(i, j)] = c
    rows = [(i, c) for c in range(len(channels)) for i in range(m)]   # sensitivity row order
    h = {(i, c): output_row(channels[c], rn.positions[pos_at(times[i])], protocol.mechanization)
         for i, c in rows}
    sigma = np.zeros((len(rows), len(rows)))
    for a, (i, c) in enumerate(rows):
        for b, (j, d) in enumerate(rows):
            if i >= j:
                sigma[a, b] = h[(i, c)] @ cross[(i, j)] @ h[(j, d)]
            else:
                sigma[a, b] = h[(j, d)] @ cross[(j, i)] @ h[(i, c)]
    sigma += r_var * np.eye(len(rows))
    return sigma


def test_white_model_is_plain_row_scaling():
    """Without process noise the whitening is y/σ row by row (the white-noise model), exactly."""
    sens = sensitivity_matrix(_protocol(), channels=("vn", "ve"))
    r_var = np.linspace(1e-6, 4e-4, len(sens.row_run))
    w = whiten(sens, sens.matrix, r_var, NO_PROCESS_NOISE)
    np.testing.assert_array_equal(w.columns, sens.matrix / np.sqrt(r_var)[:, None])
    assert w.log_det == pytest.approx(float(np.sum(np.log(r_var))))


@pytest.mark.parametrize("channels", [("vn", "ve"), ("vn", "ve", "north", "heading")])
def test_covariance_matches_lyapunov_reference(channels):
    """Σ from the filter (Van Loan + innovations) equals Σ from the Lyapunov ODE, with a table
    move inside the run and every noise term on; to 1e-7 relative of the largest entry."""
    protocol = _protocol(turn=True, tilt=3.0)
    sens = sensitivity_matrix(protocol, channels=channels)
    noise = ProcessNoise.from_datasheet(SHEET)
    r = 1e-6
    sigma = output_covariance(sens, np.full(len(sens.row_run), r), noise, run=0)
    ref = _dense_reference(protocol, channels, r, noise, run=0)
    scale = np.abs(ref).max()
    assert np.abs(sigma - ref).max() <= 1e-7 * scale
    # And the whitening really whitens: L⁻¹ Σ L⁻ᵀ = I.
    in_run = np.flatnonzero(sens.row_run == 0)
    eye = np.zeros((len(sens.row_run), len(in_run)))
    eye[in_run, np.arange(len(in_run))] = 1.0
    l_inv = whiten(sens, eye, np.full(len(sens.row_run), r), noise).columns[in_run]
    np.testing.assert_allclose(l_inv @ ref @ l_inv.T, np.eye(len(in_run)), atol=1e-6)


def test_covariance_of_an_unevenly_sampled_run_matches_lyapunov_reference():
    """An unevenly sampled run (every step a different length, one 300-s gap beyond the
    Taylor route's reach, a tilted move inside the run): Σ from the filter, whose steps are
    discretised together (discretise_steps), equals Σ from the Lyapunov ODE."""
    rng = np.random.default_rng(11)
    t = np.concatenate([np.sort(rng.uniform(0.0, 1500.0, 30)), [1800.0]])
    pos = (Position(0.0, 30.0, 3.0, 1.5), Position(905.0, 120.0, 3.0, 1.5))
    protocol = Protocol(52.0, (Run("r1", t, pos),))
    channels = ("vn", "ve")
    sens = sensitivity_matrix(protocol, channels=channels)
    noise = ProcessNoise.from_datasheet(SHEET)
    r = 1e-6
    sigma = output_covariance(sens, np.full(len(sens.row_run), r), noise, run=0)
    ref = _dense_reference(protocol, channels, r, noise, run=0)
    assert np.abs(sigma - ref).max() <= 1e-7 * np.abs(ref).max()


def test_skipped_rows_are_left_out():
    """A skipped row neither appears nor updates the filter: the rest is whitened as if the
    sample were missing (the same as the whitening of the run without that row)."""
    protocol = _protocol(turn=False)
    sens = sensitivity_matrix(protocol, channels=("vn",))
    noise = ProcessNoise.from_datasheet(SHEET)
    r_var = np.full(len(sens.row_run), 1e-5)
    skip = np.zeros(len(sens.row_run), dtype=bool)
    skip[5] = True
    y = np.random.default_rng(3).normal(size=(len(sens.row_run), 1))
    w = whiten(sens, y, r_var, noise, skip_rows=skip)
    assert w.columns[5, 0] == 0.0 and np.isnan(w.innovation_variance[5])
    # The same run with sample 5 removed from the protocol.
    run0 = protocol.runs[0]
    keep = np.ones(run0.samples, dtype=bool)
    keep[5] = False
    short = Protocol(protocol.lat_deg, (Run("r1", run0.time_s[keep], run0.positions), protocol.runs[1]))
    sens2 = sensitivity_matrix(short, channels=("vn",))
    y2 = np.delete(y, 5, axis=0)
    w2 = whiten(sens2, y2, np.delete(r_var, 5), noise)
    np.testing.assert_allclose(np.delete(w.columns, 5, axis=0), w2.columns, rtol=1e-10, atol=1e-13)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(levels=st.lists(st.tuples(st.floats(0.0, 3.0), st.floats(0.0, 3.0)), min_size=1, max_size=5),
       skip_at=st.integers(0, 40))
def test_whitening_at_several_levels_at_once_is_each_whitening(levels, skip_at, monkeypatch):
    """whiten_levels (as Python, the K filters advance together through batched products)
    gives, level by level, what whiten gives one level at a time: columns, innovation
    variances and log det, with a table turn inside a run, a skipped row, and levels of 0
    (the white model) among them."""
    from faultiso.estimate import kernels
    from faultiso.model.stochastic import whiten_levels

    # The batched path is the Python one: hold the kernels as Python in this test (the
    # patches are the same for every example, so the function-scoped fixture is safe).
    monkeypatch.setitem(kernels._state, "engaged", False)
    monkeypatch.setitem(kernels._state, "python_s", 0.0)
    monkeypatch.setattr(kernels, "ENGAGE_AFTER_S", 1e9)
    sens = sensitivity_matrix(_protocol(turn=True), channels=("vn", "ve"))
    base = ProcessNoise.from_datasheet(SHEET)
    noises = [base.scaled(gyro=g, accel=a) for g, a in levels]
    rng = np.random.default_rng(skip_at)
    cols = rng.normal(size=(len(sens.row_run), 3))
    r_var = np.full(len(sens.row_run), 1e-5)
    skip = np.zeros(len(sens.row_run), dtype=bool)
    skip[skip_at] = True
    batched = whiten_levels(sens, cols, r_var, noises, skip_rows=skip)
    for nz, w in zip(noises, batched, strict=True):
        one = whiten(sens, cols, r_var, nz, skip_rows=skip)
        np.testing.assert_allclose(w.columns, one.columns, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(w.innovation_variance, one.innovation_variance, rtol=1e-10)
        assert w.log_det == pytest.approx(one.log_det, rel=1e-12, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(gyro=st.floats(0.0, 5.0), accel=st.floats(0.0, 5.0), r_log=st.floats(-8.0, -3.0))
def test_whitening_is_a_valid_cholesky_inverse(gyro, accel, r_log):
    """For any levels, the whitening is lower-triangular in time order with a positive diagonal,
    and log det Σ from the filter equals that of the dense Σ it implies."""
    sens = sensitivity_matrix(_protocol(turn=True), channels=("vn", "ve"))
    noise = ProcessNoise.from_datasheet(SHEET).scaled(gyro=gyro, accel=accel)
    r_var = np.full(len(sens.row_run), 10.0**r_log)
    sigma = output_covariance(sens, r_var, noise, run=1)
    sign, logdet = np.linalg.slogdet(sigma)
    in_run = np.flatnonzero(sens.row_run == 1)
    w = whiten(sens, np.zeros((len(sens.row_run), 1)), r_var, noise)
    assert sign > 0
    assert float(np.sum(np.log(w.innovation_variance[in_run]))) == pytest.approx(logdet, rel=1e-8, abs=1e-6)
    assert np.all(w.process_share[in_run] >= -1e-12) and np.all(w.process_share[in_run] < 1.0)


def test_datasheet_units():
    """Datasheet → SI: 1 deg/√h = (π/180)/60 rad/√s; 1 µg/√Hz = 9.80665e-6 m/s/√s;
    1 deg/h/√h = (π/180)/3600/60 rad/s/√s; 1 µg/√h = 9.80665e-6/60 m/s²/√s."""
    n = ProcessNoise.from_datasheet({"gyro_arw_deg_rth": 1.0, "accel_vrw_ug_rthz": 1.0, "gyro_rrw_deg_h_rth": 1.0,
                                     "accel_bias_walk_ug_rth": 1.0, "gyro_turn_on_deg_h": 1.0,
                                     "accel_turn_on_ug": 1.0})
    assert n.gyro_arw == pytest.approx(np.pi / 180 / 60)
    assert n.accel_vrw == pytest.approx(9.80665e-6)
    assert n.gyro_rrw == pytest.approx(np.pi / 180 / 3600 / 60)
    assert n.accel_bias_walk == pytest.approx(9.80665e-6 / 60)
    assert n.gyro_turn_on == pytest.approx(np.pi / 180 / 3600)
    assert n.accel_turn_on == pytest.approx(9.80665e-6)
    assert ProcessNoise.from_datasheet(n.to_dict()) == pytest.approx(n) or \
        ProcessNoise.from_datasheet(n.to_dict()).key() == n.key()


def test_invalid_levels_are_refused():
    with pytest.raises(ValueError, match="The 'gyro_arw' of ProcessNoise must be a finite number ≥ 0"):
        ProcessNoise(gyro_arw=-1.0)
    with pytest.raises(ValueError, match="r_var_rows must be finite and positive"):
        sens = sensitivity_matrix(_protocol(), channels=("vn",))
        whiten(sens, sens.matrix, np.zeros(len(sens.row_run)), NO_PROCESS_NOISE)
