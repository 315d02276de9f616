"""The stochastic error model of a real unit, and the whitening of each run with it.

A real inertial unit's sensors are not only biased: their errors also move at random.
These process noises drive the same error model as the constant parameters
(:mod:`faultiso.model.error_model`), so the velocity and position errors they cause are
*coloured*: Schuler-band random oscillations and random walks that third differences
cannot see (they remove slow signals by design).  A diagnosis that treats the outputs as
white noise around ``A x`` then explains those oscillations with the gyro drifts, and
its χ² thresholds are far too tight (issue 14).

The process noises (IEEE Std 952-1997, *IEEE Standard Specification Format Guide and
Test Procedure for Single-Axis Interferometric Fiber Optic Gyros*, Annex C, the
Allan-variance terms; the same definitions for accelerometers in IEEE Std 1293-1998):

====================  ===========================================  =========================
datasheet term        model (per sensor axis, sensor frame)        SI level
====================  ===========================================  =========================
gyro ARW  N_g         δω_b += w_g,   E[w_g(t) w_g(s)] = N_g² δ(t−s)  rad/√s
accel VRW N_a         δf_b += w_a,   E[w_a w_a] = N_a² δ             m/s/√s
gyro RRW  K_g         δω_b += b_g,   ḃ_g = n_g, E[n_g n_g] = K_g² δ   rad/s/√s
accel bias walk K_a   δf_b += b_a,   ḃ_a = n_a, E[n_a n_a] = K_a² δ   m/s²/√s
turn-on   σ_tg, σ_ta  b_g(0) ~ N(0, σ_tg²), b_a(0) ~ N(0, σ_ta²),       rad/s, m/s²
                      drawn afresh at each navigation start (a run)
====================  ===========================================  =========================

With the random bias states appended, each run's error state is X = (x, b_a, b_g), 13
states, and

    Ẋ = F_X X + G_X w,    F_X = [[F, G_a, G_g], [0, 0, 0], [0, 0, 0]],

F and G = [G_a G_g] the 7-state error model's matrices at the run's table position
(sensor axes resolved in n), w = (w_a, w_g, n_a, n_g).  The outputs of a run are
y_i = A_i x + H_i X(t_i) + v_i: the deterministic response to the parameters, the
response to the process noise, and white output noise v_i ~ N(0, R_i) whose σ is
measured from the data (:mod:`faultiso.estimate.noise`).  So each run's output errors
have the covariance

    Σ_k = B_k Q B_kᵀ + R_k,

B_k the response of the run's outputs to the process noise.  The diagnosis needs
L_k⁻¹ y and L_k⁻¹ A with L_k the Cholesky factor of Σ_k.  Those are exactly the
normalised innovations of a Kalman filter run over the run's samples in time order (the
innovations representation: Kailath, Sayed & Hassibi, *Linear Estimation*, 2000,
§9.5 and Theorem 9.5.1; Anderson & Moore, *Optimal Filtering*, 1979, §5.3): the filter's
gains depend only on Σ, not on the data, so one filter pass applied to y and to every
column of A whitens the run in O(m) — without ever forming the m × m matrix Σ_k.
Several channels at one instant are processed one after the other (sequential scalar
updates), which is the Cholesky factorisation of that instant's innovation covariance in
channel order.  Without process noise the filter's covariance stays zero, every gain
is zero and the whitening is the plain 1/σ row scaling of the white-noise model.

The process noise between two samples is discretised exactly (Van Loan 1978,
*Computing integrals involving the matrix exponential*, IEEE TAC 23(3), §2): with
M = [[−F_X, G_X Q_c G_Xᵀ], [0, F_Xᵀ]] h, expm(M) = [[·, Φ⁻¹Q_d], [0, Φᵀ]], so
Φ = exp(F_X h) and Q_d = ∫₀ʰ Φ(s) G_X Q_c G_Xᵀ Φ(s)ᵀ ds.  States are balanced first
(positions by 1/R, velocities by 1/√(gR), accelerometer biases by 1/g, gyro biases by
1/ω_s), so that every coupling is ≈ ω_s and the filter's covariance is well scaled.

What is *not* here: quantisation of the sensor pulses (RLG angle pulses, accelerometer
velocity pulses).  With carried remainders (the usual pulse counting) a pulse quantum q
leaves a bounded, non-accumulating error of variance q²/12 in the integrated angle or
velocity, which reaches the outputs as white noise; it is part of the output noise R
the diagnosis measures (docs/theory.md, "The stochastic error model").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg

from faultiso.conventions import euler_error_to_tilt_n
from faultiso.estimate.kernels import filter_levels
from faultiso.model.error_model import (
    I_DR_E,
    I_DR_N,
    I_DV_E,
    I_DV_N,
    I_PSI_D,
    I_PSI_E,
    I_PSI_N,
    N_STATES,
    dynamics_matrix,
    input_matrix_n,
)
from faultiso.model.run_cache import RunCache
from faultiso.units import DEG, DEG_PER_H, DEG_PER_H_PER_RTH, DEG_PER_RTH, MICRO_G, UG_PER_RTH, UG_PER_RTHZ

#: Number of states of a run's augmented error state: 7 error states, 3 + 3 random biases.
N_AUGMENTED = N_STATES + 6
#: Index of the first accelerometer-bias and gyro-bias state in the augmented state.
I_BA, I_BG = N_STATES, N_STATES + 3

@dataclass(frozen=True)
class ProcessNoise:
    """Process-noise levels of a unit's sensors, in SI (one value for the three axes of a triad).

    Attributes
    ----------
    gyro_arw : float — gyro angle random walk N_g [rad/√s]
    accel_vrw : float — accelerometer velocity random walk N_a [m/s/√s]
    gyro_rrw : float — gyro rate random walk K_g [rad/s/√s]
    accel_bias_walk : float — accelerometer bias walk K_a [m/s²/√s]
    gyro_turn_on : float — gyro turn-on repeatability, 1σ per run [rad/s]
    accel_turn_on : float — accelerometer turn-on repeatability, 1σ per run [m/s²]
    """

    gyro_arw: float = 0.0
    accel_vrw: float = 0.0
    gyro_rrw: float = 0.0
    accel_bias_walk: float = 0.0
    gyro_turn_on: float = 0.0
    accel_turn_on: float = 0.0

    def __post_init__(self):
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"The '{name}' of ProcessNoise must be a finite number ≥ 0. Got {v!r} instead.")

    @classmethod
    def from_datasheet(cls, sheet) -> ProcessNoise:
        """From a profile's noise datasheet (its ``[noise]`` table, :class:`faultiso.model.sensor_noise.NoiseDatasheet`,
        or a mapping with the same keys in datasheet units; missing keys are 0).

        Keys read: ``gyro_arw_deg_rth`` [deg/√h], ``accel_vrw_ug_rthz`` [µg/√Hz],
        ``gyro_rrw_deg_h_rth`` [deg/h/√h], ``accel_bias_walk_ug_rth`` [µg/√h],
        ``gyro_turn_on_deg_h`` [deg/h], ``accel_turn_on_ug`` [µg]; converted by
        :mod:`faultiso.units`.
        """
        def get(key):
            v = sheet.get(key, 0.0) if hasattr(sheet, "get") else getattr(sheet, key, 0.0)
            return float(v or 0.0)

        return cls(gyro_arw=get("gyro_arw_deg_rth") * DEG_PER_RTH,
                   accel_vrw=get("accel_vrw_ug_rthz") * UG_PER_RTHZ,
                   gyro_rrw=get("gyro_rrw_deg_h_rth") * DEG_PER_H_PER_RTH,
                   accel_bias_walk=get("accel_bias_walk_ug_rth") * UG_PER_RTH,
                   gyro_turn_on=get("gyro_turn_on_deg_h") * DEG_PER_H,
                   accel_turn_on=get("accel_turn_on_ug") * MICRO_G)

    def scaled(self, gyro: float = 1.0, accel: float = 1.0) -> ProcessNoise:
        """The levels with every gyro term × ``gyro`` and every accelerometer term × ``accel`` [-]."""
        return ProcessNoise(self.gyro_arw * gyro, self.accel_vrw * accel, self.gyro_rrw * gyro,
                            self.accel_bias_walk * accel, self.gyro_turn_on * gyro, self.accel_turn_on * accel)

    @property
    def is_zero(self) -> bool:
        """True when there is no process noise at all (the white-noise model)."""
        return not any(getattr(self, k) for k in self.__dataclass_fields__)

    def key(self) -> tuple:
        """A hashable key of the levels, for caches."""
        return tuple(round(float(getattr(self, k)), 18) for k in self.__dataclass_fields__)

    def to_dict(self) -> dict:
        """The levels in datasheet units, as in a profile's ``[noise]`` table."""
        return {"gyro_arw_deg_rth": self.gyro_arw / DEG_PER_RTH,
                "accel_vrw_ug_rthz": self.accel_vrw / UG_PER_RTHZ,
                "gyro_rrw_deg_h_rth": self.gyro_rrw / DEG_PER_H_PER_RTH,
                "accel_bias_walk_ug_rth": self.accel_bias_walk / UG_PER_RTH,
                "gyro_turn_on_deg_h": self.gyro_turn_on / DEG_PER_H,
                "accel_turn_on_ug": self.accel_turn_on / MICRO_G}


NO_PROCESS_NOISE = ProcessNoise()


# ----------------------------------------------------------------------------------------
# The augmented model and its exact discretisation
# ----------------------------------------------------------------------------------------

def augmented_dynamics(f: np.ndarray, g: np.ndarray) -> np.ndarray:
    """F_X (13 × 13): the error model F with the random biases b_a, b_g driving it through G."""
    fx = np.zeros((N_AUGMENTED, N_AUGMENTED))
    fx[:N_STATES, :N_STATES] = f
    fx[:N_STATES, I_BA:] = g
    return fx


def continuous_noise(g: np.ndarray, noise: ProcessNoise) -> np.ndarray:
    """G_X Q_c G_Xᵀ (13 × 13): the white noises' spectral density in the augmented state."""
    qc = np.zeros((N_AUGMENTED, N_AUGMENTED))
    w = np.array([noise.accel_vrw] * 3 + [noise.gyro_arw] * 3) ** 2
    qc[:N_STATES, :N_STATES] = (g * w[None, :]) @ g.T
    qc[I_BA:I_BG, I_BA:I_BG] = np.eye(3) * noise.accel_bias_walk**2
    qc[I_BG:, I_BG:] = np.eye(3) * noise.gyro_rrw**2
    return qc


#: The four white-noise sources of Q_c, in the order of :func:`continuous_noise_parts` and
#: :func:`source_variances`: accelerometer VRW, gyro ARW, accelerometer bias walk, gyro RRW.
N_SOURCES = 4


def continuous_noise_parts(g: np.ndarray) -> np.ndarray:
    """(4, 13, 13): G_X Q_c G_Xᵀ of each noise source at unit spectral density, so that
    :func:`continuous_noise` is ``Σ_i source_variances(noise)[i] · parts[i]``.

    Q_d is linear in Q_c (Van Loan 1978, §2: Q_d = ∫ Φ Q_c Φᵀ), so a run's transitions
    are discretised once per source and every process-noise level is a weighted sum of
    the four tables (the noise-level search of :mod:`faultiso.estimate.noise_levels` asks
    for six levels of the same runs)."""
    parts = np.zeros((N_SOURCES, N_AUGMENTED, N_AUGMENTED))
    parts[0, :N_STATES, :N_STATES] = g[:, :3] @ g[:, :3].T
    parts[1, :N_STATES, :N_STATES] = g[:, 3:] @ g[:, 3:].T
    parts[2, I_BA:I_BG, I_BA:I_BG] = np.eye(3)
    parts[3, I_BG:, I_BG:] = np.eye(3)
    return parts


def source_variances(noise: ProcessNoise) -> np.ndarray:
    """(4,): the spectral densities N_a², N_g², K_a², K_g² of the sources of
    :func:`continuous_noise_parts` [SI²]."""
    return np.array([noise.accel_vrw, noise.gyro_arw, noise.accel_bias_walk, noise.gyro_rrw]) ** 2


def balancing(f: np.ndarray) -> np.ndarray:
    """Diagonal scaling D of the augmented state (X_b = D X) that makes D F_X D⁻¹ ≈ ω_s.

    R and g are read back from F itself (F[v_N, ψ_E] = −g, F[ψ_E, v_N] = 1/R_M), as in
    :func:`faultiso.model.error_model._balancing`.
    """
    g = abs(f[I_DV_N, I_PSI_E]) or 1.0
    inv_r = abs(f[I_PSI_E, I_DV_N]) or 1.0
    omega_s = math.sqrt(g * inv_r)
    v = 1.0 / math.sqrt(g / inv_r)
    return np.array([inv_r, inv_r, v, v, 1.0, 1.0, 1.0] + [1.0 / g] * 3 + [1.0 / omega_s] * 3)


@lru_cache(maxsize=512)
def _discretise_cached(fx_bytes: bytes, qc_bytes: bytes, d_bytes: bytes, h_s: float):
    fx = np.frombuffer(fx_bytes).reshape(N_AUGMENTED, N_AUGMENTED)
    qc = np.frombuffer(qc_bytes).reshape(N_AUGMENTED, N_AUGMENTED)
    d = np.frombuffer(d_bytes)
    fb = (d[:, None] * fx) / d[None, :]
    qb = d[:, None] * qc * d[None, :]
    n = N_AUGMENTED
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -fb * h_s
    m[:n, n:] = qb * h_s
    m[n:, n:] = fb.T * h_s
    e = scipy.linalg.expm(m)
    phi = e[n:, n:].T
    q = phi @ e[:n, n:]
    q = 0.5 * (q + q.T)
    phi.setflags(write=False)
    q.setflags(write=False)
    return phi, q


def discretise(fx: np.ndarray, qc: np.ndarray, d: np.ndarray, h_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Φ_b and Q_d,b over ``h_s`` seconds, in balanced coordinates (Van Loan 1978, §2).

    Returns (Φ_b, Q_b) with X_b(t+h) = Φ_b X_b(t) + noise of covariance Q_b, where X_b = D X.
    Cached by (F_X, Q_c, D, h).
    """
    return _discretise_cached(np.ascontiguousarray(fx).tobytes(), np.ascontiguousarray(qc).tobytes(),
                              np.ascontiguousarray(d).tobytes(), round(float(h_s), 9))


#: Largest ‖F_b‖₁·h [-] for which a step is discretised by its Taylor series
#: (:func:`discretise_steps`); a longer step goes to scipy's expm (Van Loan's block form).
TAYLOR_THETA = 1.0
#: Relative size of the first Taylor term left out [-]: below double precision's rounding.
TAYLOR_TAIL = 1e-17


def _taylor_order(theta: float) -> int:
    """The number of terms N such that the Lyapunov series' first term left out,
    (2θ)^N / (N+1)!, is below :data:`TAYLOR_TAIL` (it bounds the exponential's as well)."""
    n, term = 1, 2.0 * theta
    while term / (n + 1) > TAYLOR_TAIL:
        n += 1
        term *= 2.0 * theta / n
    return n + 1


def discretise_steps(fx: np.ndarray, qc_parts: np.ndarray, d: np.ndarray,
                     h_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Φ_b and the Q_d,b of each noise source over each of the steps ``h_s`` at one table
    position, in balanced coordinates: shapes (K, 13, 13) and (K, 4, 13, 13).

    F_X is constant over a position, so Φ(h) = Σ_k h^k/k! F^k and
    Q_d(h) = Σ_k h^{k+1}/(k+1)! L^k(Q_c), with L(X) = F X + X Fᵀ the Lyapunov operator
    (e^{Fs} Q_c e^{Fᵀs} has the derivative L applied to it, so its Taylor coefficients are
    L^k(Q_c)/k!; integrating term by term gives Q_d).  The powers do not depend on h: one
    set of matrix products serves every step of the position, and the steps are summed
    in one product — which is what makes an unevenly sampled run (every step a different
    length) cost about as much as an evenly sampled one.  In balanced coordinates
    ‖F_b‖₁ ≈ 3 ω_s, so a 10-s step has ‖F_b h‖₁ ≈ 0.04 and 12 terms reach rounding
    (:data:`TAYLOR_TAIL`); a step with ‖F_b h‖₁ > :data:`TAYLOR_THETA` is discretised by
    scipy's Padé expm of Van Loan's block matrix instead (as :func:`discretise`).
    """
    h = np.asarray(h_s, dtype=float).ravel()
    fb = (d[:, None] * fx) / d[None, :]
    qb = d[None, :, None] * qc_parts * d[None, None, :]
    n = N_AUGMENTED
    phi = np.empty((len(h), n, n))
    q = np.empty((len(h), N_SOURCES, n, n))
    norm = float(np.abs(fb).sum(axis=0).max())
    series = norm * h <= TAYLOR_THETA
    if series.any():
        hs = h[series]
        order = _taylor_order(norm * float(hs.max()))
        f_pow = np.empty((order + 1, n, n))
        c_pow = np.empty((order + 1, N_SOURCES, n, n))
        f_pow[0] = np.eye(n)
        c_pow[0] = qb
        for k in range(1, order + 1):
            f_pow[k] = fb @ f_pow[k - 1]
            fc = fb[None] @ c_pow[k - 1]
            c_pow[k] = fc + np.swapaxes(fc, -1, -2)
        k = np.arange(order + 1)
        fact = np.cumprod(np.maximum(k, 1)).astype(float)                # k!
        coef_phi = np.power(hs[:, None], k[None, :]) / fact[None, :]     # h^k/k!
        coef_q = coef_phi * (hs[:, None] / (k + 1)[None, :])             # h^{k+1}/(k+1)!
        phi[series] = np.tensordot(coef_phi, f_pow, axes=(1, 0))
        qq = np.tensordot(coef_q, c_pow, axes=(1, 0))
        q[series] = 0.5 * (qq + np.swapaxes(qq, -1, -2))
    for i in np.flatnonzero(~series):
        # Van Loan's block matrix per source, each Q_c scaled to unit size first (Q_d is
        # linear in it): the Padé expm's scaling is chosen from the whole block's norm, and a
        # large Q block would cost Φ accuracy.  Φ itself from F alone.
        phi[i] = scipy.linalg.expm(fb * h[i])
        for s in range(N_SOURCES):
            size = float(np.abs(qb[s]).max()) or 1.0
            m = np.zeros((2 * n, 2 * n))
            m[:n, :n] = -fb * h[i]
            m[:n, n:] = qb[s] / size * h[i]
            m[n:, n:] = fb.T * h[i]
            e = scipy.linalg.expm(m)
            qq = phi[i] @ e[:n, n:] * size
            q[i, s] = 0.5 * (qq + qq.T)
    return phi, q


# ----------------------------------------------------------------------------------------
# Output rows of the augmented state
# ----------------------------------------------------------------------------------------

def output_row(channel: str, position, mechanization: str) -> np.ndarray:
    """H (13,): the row that reads ``channel`` off the augmented state at a table position.

    Velocities and positions read their error states; attitude outputs (indicated minus
    table Euler angles) read ψ_n through the inverse Euler-error map at the table attitude
    (as :func:`faultiso.model.sensitivity._channel_rows` does for the parameters).
    """
    h = np.zeros(N_AUGMENTED)
    simple = {"vn": I_DV_N, "ve": I_DV_E, "north": I_DR_N, "east": I_DR_E}
    if channel in simple:
        h[simple[channel]] = 1.0
        return h
    axis = {"roll": 0, "pitch": 1, "heading": 2}[channel]
    inv = np.linalg.inv(euler_error_to_tilt_n(position.heading_deg * DEG, position.pitch_deg * DEG))
    h[I_PSI_N:I_PSI_D + 1] = inv[axis]
    return h


# ----------------------------------------------------------------------------------------
# Whitening
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Whitened:
    """A stacked system whitened run by run with the stochastic error model.

    Attributes
    ----------
    columns : ndarray (rows, p) — L⁻¹ applied to each column given, in the input's row
        order [σ units]; rows that were skipped are zero
    innovation_variance : ndarray (rows,) — the variance s of each row's innovation [SI²]
        (the diagonal of the Cholesky factor, squared); NaN for skipped rows
    log_det : float — log det Σ over the used rows [log SI²]: Σ log s
    process_share : ndarray (rows,) — 1 − R/s per row: the share of each row's innovation
        variance that is process noise [-] (0 without process noise); NaN for skipped rows
    """

    columns: np.ndarray
    innovation_variance: np.ndarray
    log_det: float
    process_share: np.ndarray


def whiten(sens, columns: np.ndarray, r_var_rows: np.ndarray, noise: ProcessNoise,
           skip_rows: np.ndarray | None = None) -> Whitened:
    """Whiten ``columns`` (rows of ``sens``, e.g. [A | y]) with Σ_k = B_k Q B_kᵀ + R_k per run.

    Parameters
    ----------
    sens : Sensitivity — the stacked system whose rows ``columns`` follow (its protocol,
        channels and row metadata)
    columns : ndarray (rows, p) — what to whiten, in the rows of ``sens`` [SI of each row]
    r_var_rows : ndarray (rows,) — white output-noise variance R of each row [SI²]
    noise : ProcessNoise — the process-noise levels
    skip_rows : ndarray of bool (rows,) or None — rows left out of the filter (screened
        bus glitches): their whitened rows are zero and they do not update the filter

    Returns
    -------
    Whitened

    Rows are processed run by run in time order, channels in ``sens.channels`` order at
    each instant; without process noise the result is ``columns / √R`` exactly.
    """
    return whiten_levels(sens, columns, r_var_rows, (noise,), skip_rows)[0]


def whiten_levels(sens, columns: np.ndarray, r_var_rows: np.ndarray, noises,
                  skip_rows: np.ndarray | None = None) -> list[Whitened]:
    """:func:`whiten` at several process-noise levels at once (one :class:`Whitened` each,
    in the order of ``noises``): the filters of a run share its transitions and output
    rows, and as Python they advance together (:func:`faultiso.estimate.kernels.filter_levels`)."""
    cols = np.ascontiguousarray(columns, dtype=float)
    if cols.ndim == 1:
        cols = cols[:, None]
    rows_total, p = cols.shape
    r_var = np.asarray(r_var_rows, dtype=float)
    if r_var.shape != (rows_total,) or len(sens.row_run) != rows_total:
        raise ValueError(f"columns, r_var_rows and sens must have the same rows; got {cols.shape}, "
                         f"{r_var.shape} and {len(sens.row_run)}")
    if np.any(~np.isfinite(r_var)) or np.any(r_var <= 0):
        raise ValueError("r_var_rows must be finite and positive")
    skip = np.zeros(rows_total, dtype=bool) if skip_rows is None else np.asarray(skip_rows, dtype=bool)
    noises = tuple(noises)
    results: list = [None] * len(noises)
    coloured = [k for k, nz in enumerate(noises) if not nz.is_zero]
    for k, nz in enumerate(noises):
        if nz.is_zero:
            use = ~skip
            sd = np.sqrt(r_var)
            out = np.zeros_like(cols)
            out[use] = cols[use] / sd[use, None]
            s_out = np.full(rows_total, np.nan)
            s_out[use] = r_var[use]
            results[k] = Whitened(out, s_out, float(np.sum(np.log(r_var[use]))), np.where(use, 0.0, np.nan))
    if not coloured:
        return results
    protocol = sens.protocol
    lat_rad = protocol.lat_deg * DEG
    f = dynamics_matrix(lat_rad, protocol.alt_m)
    d = balancing(f)
    n_ch = len(sens.channels)
    outs = np.zeros((len(coloured), rows_total, p))
    s_outs = np.full((len(coloured), rows_total), np.nan)
    log_det = np.zeros(len(coloured))
    for k, run in enumerate(protocol.runs):
        m = run.samples
        if m == 0:
            continue
        in_run = np.flatnonzero(sens.row_run == k)
        rows = np.full((n_ch, m), -1, dtype=np.int64)
        rows[sens.row_channel[in_run], sens.row_sample[in_run]] = in_run
        if np.any(rows < 0):
            raise ValueError(f"run {run.run_id!r}: every channel must have a row for every sample")
        # The transitions and output rows do not depend on the levels (Φ is Q-free), and
        # Q_d is linear in the sources' spectral densities: one set of tables per run, each
        # level's Q_d a weighted sum of the sources' (continuous_noise_parts).
        step_trans, phi_tab, q_parts, step_pos, h_tab = _run_transitions(run, protocol.mechanization, f, d,
                                                                         sens.channels)
        # The cached tables are read-only; the compiled filter gets writable copies, or numba
        # would compile (and cache) a second, read-only specialisation of it.
        step_trans, phi_tab, step_pos, h_tab = (np.array(a) for a in (step_trans, phi_tab, step_pos, h_tab))
        weights = np.stack([source_variances(noises[c]) for c in coloured])
        q_tabs = np.ascontiguousarray(np.einsum("ls,tsab->ltab", weights, q_parts))
        q_tabs = 0.5 * (q_tabs + np.swapaxes(q_tabs, -1, -2))
        p0s = np.stack([_initial_covariance(noises[c], d) for c in coloured])
        log_det += filter_levels(phi_tab, q_tabs, step_trans, h_tab, step_pos, rows, r_var, ~skip, p0s, cols,
                                 outs, s_outs)
    for i, c in enumerate(coloured):
        s_out = s_outs[i]
        share = np.where(np.isfinite(s_out), 1.0 - r_var / np.where(np.isfinite(s_out), s_out, 1.0), np.nan)
        results[c] = Whitened(outs[i], s_out, float(log_det[i]), share)
    return results


def _initial_covariance(noise: ProcessNoise, d: np.ndarray) -> np.ndarray:
    """P0 (13 × 13) of a run in balanced coordinates: the turn-on biases, drawn afresh at
    each navigation start; the error states start at zero (they are the parameters')."""
    p0 = np.zeros((N_AUGMENTED, N_AUGMENTED))
    for i in range(3):
        p0[I_BA + i, I_BA + i] = (noise.accel_turn_on * d[I_BA + i]) ** 2
        p0[I_BG + i, I_BG + i] = (noise.gyro_turn_on * d[I_BG + i]) ** 2
    return p0


#: Recent runs' filter tables, by run identity: a diagnosis whitens the same runs at up to
#: eight levels in four calls (the datasheet's, the level search's, the fit's).  An unevenly
#: sampled run of 2,500 samples holds about 17 MB of tables, so few are kept.
_TRANSITIONS = RunCache(8)


def _run_transitions(run, mechanization: str, f: np.ndarray, d: np.ndarray, channels):
    """:func:`_run_tables` of a run, cached by run identity (read-only)."""
    key = (mechanization, np.ascontiguousarray(f).tobytes(), np.ascontiguousarray(d).tobytes(), tuple(channels))
    return _TRANSITIONS.get(run, key, lambda: _run_tables(run, mechanization, f, d, channels))


def _run_tables(run, mechanization: str, f: np.ndarray, d: np.ndarray, channels):
    """The filter's tables for one run, in balanced coordinates, for every process-noise level.

    Returns (step_trans, Φ table, Q-parts table, step_pos, H table): the transition into
    sample i is the table entry ``step_trans[i]`` (−1: none, the sample is at the time of the
    previous one), with Φ and the Q_d of each noise source at unit spectral density (shape
    (entries, 4, 13, 13), see :func:`continuous_noise_parts`), and sample i reads its
    channels through the H rows of position ``step_pos[i]``.  A step that spans a table
    move is split at the move and its pieces composed: Φ = Φ₂Φ₁, Q = Φ₂Q₁Φ₂ᵀ + Q₂ (for each
    source: the composition is linear in Q).
    """
    from faultiso.model.sensitivity import sensor_dcm_np

    positions = run.positions
    fxs, qcs = [], []
    for pos in positions:
        g = input_matrix_n(sensor_dcm_np(pos, mechanization))
        fxs.append(augmented_dynamics(f, g))
        qcs.append(continuous_noise_parts(g))
    starts = np.array([p.start_s for p in positions])
    t = np.asarray(run.time_s, dtype=float)
    # Position in force at each sample (the last that has started).
    step_pos = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, None).astype(np.int64)
    d_inv = 1.0 / d
    h_tab = np.empty((len(positions), len(channels), N_AUGMENTED))
    for j, pos in enumerate(positions):
        for c, ch in enumerate(channels):
            h_tab[j, c] = output_row(ch, pos, mechanization) * d_inv    # h_b = h D⁻¹

    # Transitions, one table entry per distinct step shape: (length, position) for a step
    # inside one position (almost all of them), the pieces for a step that spans a move.
    t_prev = np.concatenate([[0.0], np.maximum.accumulate(t)[:-1]])
    h_step = t - t_prev
    first_cut = np.searchsorted(starts, t_prev, side="right")      # first start after t_prev
    spans = (first_cut < len(starts)) & (starts[np.minimum(first_cut, len(starts) - 1)] < t)
    pos_prev = np.clip(first_cut - 1, 0, None)
    step_trans = np.full(len(t), -1, dtype=np.int64)
    # Table blocks, each (entries, 13, 13) and (entries, 4, 13, 13), joined at the end.
    phi_blocks = [np.zeros((0, N_AUGMENTED, N_AUGMENTED))]
    q_blocks = [np.zeros((0, N_SOURCES, N_AUGMENTED, N_AUGMENTED))]
    n_entries = 0

    moving = h_step > 0
    simple = moving & ~spans
    if simple.any():
        # The steps inside one position, by position: all their lengths in one call.
        keys = np.column_stack([np.round(h_step[simple], 9), pos_prev[simple]])
        uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
        ids = np.empty(len(uniq), dtype=np.int64)
        for j in np.unique(uniq[:, 1]).astype(np.int64):
            at = np.flatnonzero(uniq[:, 1] == j)
            phi_j, q_j = discretise_steps(fxs[j], qcs[j], d, uniq[at, 0])
            ids[at] = n_entries + np.arange(len(at))
            n_entries += len(at)
            phi_blocks.append(phi_j)
            q_blocks.append(q_j)
        step_trans[simple] = ids[inverse.ravel()]
    table: dict = {}
    for i in np.flatnonzero(moving & spans):
        pieces = _pieces(float(t_prev[i]), float(t[i]), starts)
        key = tuple((round(h, 9), j) for h, j in pieces)
        if key not in table:
            phi = np.eye(N_AUGMENTED)
            q = np.zeros((N_SOURCES, N_AUGMENTED, N_AUGMENTED))
            for h, j in pieces:
                ph, qq = discretise_steps(fxs[j], qcs[j], d, np.array([h]))
                phi = ph[0] @ phi
                q = ph[0][None] @ q @ ph[0].T[None] + qq[0]
            table[key] = n_entries
            n_entries += 1
            phi_blocks.append(phi[None])
            q_blocks.append(q[None])
        step_trans[i] = table[key]
    phi_tab = np.ascontiguousarray(np.concatenate(phi_blocks))
    q_tab = np.ascontiguousarray(np.concatenate(q_blocks))
    return step_trans, phi_tab, q_tab, step_pos, np.ascontiguousarray(h_tab)


def _pieces(t0: float, t1: float, starts: np.ndarray) -> list[tuple[float, int]]:
    """The interval (t0, t1] cut at the positions' start times: [(length [s], position index)]."""
    cuts = [float(s) for s in starts if t0 < s < t1]
    edges = [t0, *cuts, t1]
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        j = int(np.clip(np.searchsorted(starts, a, side="right") - 1, 0, None))
        if b > a:
            out.append((b - a, j))
    return out


def output_covariance(sens, r_var_rows: np.ndarray, noise: ProcessNoise, run: int = 0) -> np.ndarray:
    """Σ_k of one run, dense (rows of that run, in ``sens`` row order) [SI²] — for tests and docs.

    Built from the whitening itself: with L⁻¹ the whitening of the run's identity, Σ = L Lᵀ.
    O(m³): use on short runs only.
    """
    in_run = np.flatnonzero(sens.row_run == run)
    eye = np.zeros((len(sens.row_run), len(in_run)))
    eye[in_run, np.arange(len(in_run))] = 1.0
    w = whiten(sens, eye, r_var_rows, noise).columns[in_run]          # L⁻¹ (rows × rows)
    l_inv = w
    l_mat = np.linalg.inv(l_inv)
    return l_mat @ l_mat.T


__all__ = [
    "NO_PROCESS_NOISE",
    "N_AUGMENTED",
    "N_SOURCES",
    "ProcessNoise",
    "Whitened",
    "augmented_dynamics",
    "continuous_noise",
    "continuous_noise_parts",
    "discretise",
    "discretise_steps",
    "output_covariance",
    "output_row",
    "source_variances",
    "whiten",
    "whiten_levels",
]
