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
        # The transitions and output rows do not depend on the levels (Φ is Q-free): the
        # first level's; each level has its own Q_d table and initial covariance.
        tables = [_run_tables(run, protocol.mechanization, f, d, noises[c], sens.channels) for c in coloured]
        step_trans, phi_tab, _, step_pos, h_tab, _ = tables[0]
        q_tabs = np.stack([t[2] for t in tables])
        p0s = np.stack([t[5] for t in tables])
        log_det += filter_levels(phi_tab, q_tabs, step_trans, h_tab, step_pos, rows, r_var, ~skip, p0s, cols,
                                 outs, s_outs)
    for i, c in enumerate(coloured):
        s_out = s_outs[i]
        share = np.where(np.isfinite(s_out), 1.0 - r_var / np.where(np.isfinite(s_out), s_out, 1.0), np.nan)
        results[c] = Whitened(outs[i], s_out, float(log_det[i]), share)
    return results


def _run_tables(run, mechanization: str, f: np.ndarray, d: np.ndarray, noise: ProcessNoise, channels):
    """The filter's tables for one run, in balanced coordinates.

    Returns (step_trans, Φ table, Q table, step_pos, H table, P0): the transition into
    sample i is the table entry ``step_trans[i]`` (−1: none, the sample is at the time of the
    previous one), and sample i reads its channels through the H rows of position
    ``step_pos[i]``.  A step that spans a table move is split at the move and its pieces
    composed: Φ = Φ₂Φ₁, Q = Φ₂Q₁Φ₂ᵀ + Q₂.
    """
    from faultiso.model.sensitivity import sensor_dcm_np

    positions = run.positions
    fxs, qcs = [], []
    for pos in positions:
        g = input_matrix_n(sensor_dcm_np(pos, mechanization))
        fxs.append(augmented_dynamics(f, g))
        qcs.append(continuous_noise(g, noise))
    starts = np.array([p.start_s for p in positions])
    t = np.asarray(run.time_s, dtype=float)
    # Position in force at each sample (the last that has started).
    step_pos = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, None).astype(np.int64)
    d_inv = 1.0 / d
    h_tab = np.empty((len(positions), len(channels), N_AUGMENTED))
    for j, pos in enumerate(positions):
        for c, ch in enumerate(channels):
            h_tab[j, c] = output_row(ch, pos, mechanization) * d_inv    # h_b = h D⁻¹
    p0 = np.zeros((N_AUGMENTED, N_AUGMENTED))
    for i in range(3):
        p0[I_BA + i, I_BA + i] = (noise.accel_turn_on * d[I_BA + i]) ** 2
        p0[I_BG + i, I_BG + i] = (noise.gyro_turn_on * d[I_BG + i]) ** 2

    # Transitions, one table entry per distinct step shape: (length, position) for a step
    # inside one position (almost all of them), the pieces for a step that spans a move.
    t_prev = np.concatenate([[0.0], np.maximum.accumulate(t)[:-1]])
    h_step = t - t_prev
    first_cut = np.searchsorted(starts, t_prev, side="right")      # first start after t_prev
    spans = (first_cut < len(starts)) & (starts[np.minimum(first_cut, len(starts) - 1)] < t)
    pos_prev = np.clip(first_cut - 1, 0, None)
    table: dict = {}
    phis, qs = [], []
    step_trans = np.full(len(t), -1, dtype=np.int64)

    def entry(pieces):
        key = tuple((round(h, 9), j) for h, j in pieces)
        idx = table.get(key)
        if idx is None:
            phi = np.eye(N_AUGMENTED)
            q = np.zeros((N_AUGMENTED, N_AUGMENTED))
            for h, j in pieces:
                ph, qq = discretise(fxs[j], qcs[j], d, h)
                phi = ph @ phi
                q = ph @ q @ ph.T + qq
            idx = len(phis)
            table[key] = idx
            phis.append(phi)
            qs.append(0.5 * (q + q.T))
        return idx

    moving = h_step > 0
    simple = moving & ~spans
    if simple.any():
        keys = np.column_stack([np.round(h_step[simple], 9), pos_prev[simple]])
        uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
        ids = np.array([entry([(float(h), int(j))]) for h, j in uniq], dtype=np.int64)
        step_trans[simple] = ids[inverse.ravel()]
    for i in np.flatnonzero(moving & spans):
        step_trans[i] = entry(_pieces(float(t_prev[i]), float(t[i]), starts))
    phi_tab = np.ascontiguousarray(np.array(phis) if phis else np.zeros((0, N_AUGMENTED, N_AUGMENTED)))
    q_tab = np.ascontiguousarray(np.array(qs) if qs else np.zeros((0, N_AUGMENTED, N_AUGMENTED)))
    return step_trans, phi_tab, q_tab, step_pos, np.ascontiguousarray(h_tab), p0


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
    "ProcessNoise",
    "Whitened",
    "augmented_dynamics",
    "continuous_noise",
    "discretise",
    "output_covariance",
    "output_row",
    "whiten",
]
