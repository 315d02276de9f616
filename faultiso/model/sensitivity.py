"""The stacked sensitivity system ``y = A x`` of a whole protocol.

Each row of A is one sample of one output channel of one run; each column is
one parameter, per one of its reporting units (1 µg, 1 deg/h or 1 mrad), so
``A @ x_reporting`` is the model's prediction in SI (m/s, m or rad).

Rows are ordered run by run; within a run, channel by channel (in the order
asked for); within a channel, sample by sample.  :class:`Sensitivity` carries
that row metadata.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from faultiso.constants import EARTH_RATE_RADPS, normal_gravity_mps2
from faultiso.conventions import (
    PARAMETER_NAMES,
    PARAMETERS,
    dcm_nb_from_euler,
    euler_error_to_tilt_n,
    rot_z,
    spec_of,
    split_name,
)
from faultiso.model import parameters as _families
from faultiso.model.error_model import (
    ALL_TERMS,
    I_DR_E,
    I_DR_N,
    I_DV_E,
    I_DV_N,
    I_PSI_D,
    I_PSI_N,
    N_STATES,
    EarthTerms,
    dynamics_matrix,
    input_matrix_n,
    transition,
    transitions,
)
from faultiso.model.run_cache import RunCache
from faultiso.protocol import Position, Protocol, Run
from faultiso.records.schema import ALL_CHANNELS
from faultiso.units import DEG


class _Columns:
    """The base parameters of a sensitivity, grouped by family: how each family's input
    columns (:meth:`~faultiso.model.parameters.ParameterFamily.sensor_columns`,
    :meth:`~faultiso.model.parameters.ParameterFamily.initial_columns`) fill the
    columns of a run's state sensitivity."""

    def __init__(self, bases: tuple[str, ...]):
        self.bases = bases
        self.index = {b: k for k, b in enumerate(bases)}
        groups: dict[str, tuple] = {}
        for k, b in enumerate(bases):
            fam, axis = _families.family_of(b)
            cols, axes = groups.get(fam.key, (fam, [], []))[1:]
            groups[fam.key] = (fam, [*cols, k], [*axes, axis])
        self.groups = tuple((fam, np.array(cols), np.array(axes)) for fam, cols, axes in groups.values())

    def sensor_inputs(self, pose: _families.Pose) -> np.ndarray:
        """u = (δf_p, δω_p) per SI unit of each base parameter at ``pose``: (6, bases)."""
        out = np.zeros((6, len(self.bases)))
        for fam, cols, axes in self.groups:
            if fam.entry == "sensor":
                out[:, cols] = fam.sensor_columns(pose)[:, axes]
        return out

    def sensor_inputs_many(self, poses) -> np.ndarray:
        """:meth:`sensor_inputs` at many poses at once: (k, 6, bases)."""
        f = np.array([p.f_p_mps2 for p in poses], dtype=float).reshape(-1, 3)
        w = np.array([p.omega_p_radps for p in poses], dtype=float).reshape(-1, 3)
        out = np.zeros((len(f), 6, len(self.bases)))
        for fam, cols, axes in self.groups:
            if fam.entry == "sensor":
                out[:, :, cols] = fam.sensor_columns_many(f, w)[:, :, axes]
        return out

    def initial_tilt(self, pose: _families.Pose) -> np.ndarray:
        """ψ_n(0) per SI unit of each base parameter: (3, bases)."""
        out = np.zeros((3, len(self.bases)))
        for fam, cols, axes in self.groups:
            if fam.entry == "initial":
                out[:, cols] = fam.initial_columns(pose)[:, axes]
        return out


#: The base parameters of every sensitivity: the nine core ones (always, so that their
#: columns are computed the same way whatever else is asked), then any other in canonical order.
def _bases_for(parameters: tuple[str, ...]) -> tuple[str, ...]:
    asked = {split_name(p)[0] for p in parameters}
    return PARAMETER_NAMES + tuple(n for n in _families.ALL_NAMES if n in asked and n not in PARAMETER_NAMES)


_CORE_COLUMNS = _Columns(PARAMETER_NAMES)


@dataclass(frozen=True)
class Sensitivity:
    """The stacked linear system of a protocol.

    Attributes
    ----------
    matrix : ndarray, shape (rows, parameters) — A; column j is the response to one
        reporting unit of ``parameters[j]``, in the SI unit of the row's channel
    parameters : tuple of str — column names (canonical, or ``<name>@<run_id>``)
    channels : tuple of str — the channels stacked, e.g. ("vn", "ve")
    row_run : ndarray of int — index of each row's run in ``protocol.runs``
    row_channel : ndarray of int — index of each row's channel in ``channels``
    row_sample : ndarray of int — index of each row's sample within its run
    row_time_s : ndarray of float — sample time of each row [s]
    protocol : Protocol
    """

    matrix: np.ndarray
    parameters: tuple[str, ...]
    channels: tuple[str, ...]
    row_run: np.ndarray
    row_channel: np.ndarray
    row_sample: np.ndarray
    row_time_s: np.ndarray
    protocol: Protocol

    @property
    def shape(self) -> tuple[int, int]:
        return self.matrix.shape

    def predict(self, x_reporting) -> np.ndarray:
        """Model output (SI) for parameters in reporting units, in row order."""
        return self.matrix @ np.asarray(x_reporting, dtype=float)

    def rows(self, run: int, channel: str) -> np.ndarray:
        """Boolean mask of the rows of one run and channel."""
        return (self.row_run == run) & (self.row_channel == self.channels.index(channel))

    def __repr__(self) -> str:
        return (f"<Sensitivity {self.matrix.shape[0]} rows × {self.matrix.shape[1]} parameters, "
                f"{len(self.protocol.runs)} runs, channels {','.join(self.channels)}>")


def default_parameters(protocol: Protocol, run_level_alignment: bool = False) -> tuple[str, ...]:
    """The 9 canonical parameters, or with alignment errors copied per run."""
    if not run_level_alignment:
        return PARAMETER_NAMES
    sensors = tuple(n for n in PARAMETER_NAMES if PARAMETERS[n].kind != "alignment")
    alignment = tuple(f"{n}@{r.run_id}" for r in protocol.runs
                      for n in PARAMETER_NAMES if PARAMETERS[n].kind == "alignment")
    return sensors + alignment


def sensor_dcm_np(position: Position, mechanization: str) -> np.ndarray:
    """Attitude of the sensor axes in n: the table attitude (strapdown) or the platform azimuth."""
    if mechanization == "platform":
        az = 0.0 if position.platform_azimuth_deg is None else position.platform_azimuth_deg
        return rot_z(az * DEG)
    return dcm_nb_from_euler(position.heading_deg * DEG, position.pitch_deg * DEG, position.roll_deg * DEG)


def pose_at(position: Position, mechanization: str, lat_rad: float, alt_m: float = 0.0,
            table_rate_p_radps: np.ndarray | None = None) -> _families.Pose:
    """The :class:`~faultiso.model.parameters.Pose` of a unit on the table at one attitude.

    The unit stays at its station, so the sensors read the reaction to gravity and the
    Earth's rate: f_n = (0, 0, −g) with g the normal gravity (WGS84, Somigliana) and
    ω_ie,n = Ω (cos L, 0, −sin L), resolved in sensor axes through ``dcm_np`` (the table
    attitude of a strapdown unit; a north-slaved or free platform turns with the
    local-level frame, so its gyros sense the Earth rate in platform axes), plus, while
    the table turns, its angular rate relative to n, ``table_rate_p_radps`` (sensor axes).
    The table turns about the unit's own centre: no lever-arm acceleration.
    """
    dcm = sensor_dcm_np(position, mechanization)
    g = float(normal_gravity_mps2(lat_rad, alt_m))
    f_n = np.array([0.0, 0.0, -g])
    w_n = EARTH_RATE_RADPS * np.array([np.cos(lat_rad), 0.0, -np.sin(lat_rad)])
    w_p = dcm.T @ w_n
    if table_rate_p_radps is not None:
        w_p = w_p + np.asarray(table_rate_p_radps, dtype=float)
    return _families.Pose(dcm_np=dcm, f_p_mps2=dcm.T @ f_n, omega_p_radps=w_p,
                          euler_to_tilt_n=alignment_tilt_n(position, mechanization))


#: Longest sub-step of the propagation through a moving table [s]: 0.05 s is 0.25° of a
#: 5 deg/s turn, where the error of holding the midpoint attitude over a sub-step is of
#: order (0.25° in rad)² / 24 ≈ 1e-6 of the signal.
MAX_SUBSTEP_S = 0.05


def _track_position(track, time_s: float, mechanization: str) -> Position:
    rph = track.at(time_s)[0]
    az = track.azimuth_at(time_s)
    return Position(float(time_s), float(rph[2]), float(rph[1]), float(rph[0]),
                    None if az is None else float(az[0]))


def _rotation_rates_p(dcm_a: np.ndarray, dcm_b: np.ndarray, h_s: np.ndarray) -> np.ndarray:
    """The constant body rates [rad/s] that turn each ``dcm_a`` into ``dcm_b`` in ``h_s``
    seconds, in body axes: the rotation vector of dcm_aᵀ dcm_b (the inverse of Rodrigues'
    formula) over h.  Shapes (k, 3, 3), (k, 3, 3), (k,) → (k, 3)."""
    r = np.einsum("kji,kjl->kil", dcm_a, dcm_b)
    angle = np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    axis_sin = 0.5 * np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], axis=1)
    small = angle < 1e-8
    scale = np.where(small, 1.0, angle / np.where(small, 1.0, np.sin(angle)))
    return axis_sin * (scale / h_s)[:, None]


def _dcms_from_euler_deg(heading_deg: np.ndarray, pitch_deg: np.ndarray, roll_deg: np.ndarray) -> np.ndarray:
    """Stacked ``dcm_nb_from_euler`` (z-y-x): Rz(ψ) Ry(θ) Rx(φ), shape (k, 3, 3)."""
    h, p, r = (np.asarray(a, dtype=float) * DEG for a in (heading_deg, pitch_deg, roll_deg))
    ch, sh, cp, sp, cr, sr = np.cos(h), np.sin(h), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    out = np.empty((len(h), 3, 3))
    out[:, 0, 0] = ch * cp
    out[:, 0, 1] = ch * sp * sr - sh * cr
    out[:, 0, 2] = ch * sp * cr + sh * sr
    out[:, 1, 0] = sh * cp
    out[:, 1, 1] = sh * sp * sr + ch * cr
    out[:, 1, 2] = sh * sp * cr - ch * sr
    out[:, 2, 0] = -sp
    out[:, 2, 1] = cp * sr
    out[:, 2, 2] = cp * cr
    return out


def _sensor_dcms(track, time_s: np.ndarray, mechanization: str) -> np.ndarray:
    """The sensor axes' attitude along a track at ``time_s``: the table's (strapdown) or the
    platform azimuth's (platform), shape (k, 3, 3)."""
    if mechanization == "platform":
        az = track.azimuth_at(time_s)
        az = np.zeros(len(time_s)) if az is None else az
        zero = np.zeros(len(time_s))
        return _dcms_from_euler_deg(az, zero, zero)
    rph = track.at(time_s)
    return _dcms_from_euler_deg(rph[:, 2], rph[:, 1], rph[:, 0])


def _sensor_heading_pitch_deg(track, time_s: np.ndarray, mechanization: str) -> np.ndarray:
    """(heading, pitch) [deg] of the sensor axes along a track (for the Euler-error map)."""
    if mechanization == "platform":
        az = track.azimuth_at(time_s)
        az = np.zeros(len(time_s)) if az is None else az
        return np.column_stack([az, np.zeros(len(time_s))])
    rph = track.at(time_s)
    return np.column_stack([rph[:, 2], rph[:, 1]])


def run_segments(run: Run, mechanization: str, lat_rad: float, alt_m: float = 0.0,
                 max_substep_s: float = MAX_SUBSTEP_S) -> tuple[list[float], list[_families.Pose], _families.Pose]:
    """The run's attitude as piecewise-constant segments: start times [s], poses, and the
    pose at navigation start (for the initial-condition families).

    Without a track, one segment per table position (moves are instantaneous).  With a
    :class:`~faultiso.protocol.AttitudeTrack`, the positions hold before and after it, and
    through it every interval in which the attitude changes is cut into sub-steps of at
    most ``max_substep_s``, each held at its midpoint attitude and carrying the table's
    rate over it (:func:`pose_at`): the gyros' scale factors and misalignments then see
    the turn rate, and the accelerometer errors turn with the table, at the turn's real
    rate.
    """
    track = run.track
    positions = run.positions
    if track is None:
        poses = [pose_at(p, mechanization, lat_rad, alt_m) for p in positions]
        return [p.start_s for p in positions], poses, poses[0]
    starts: list[float] = []
    poses: list[_families.Pose] = []
    for p in positions:
        if p.start_s < track.start_s:
            # Before the track: the position, until the next one or the track.
            starts.append(p.start_s)
            poses.append(pose_at(p, mechanization, lat_rad, alt_m))
    # Through the track, vectorised: every sub-step edge and midpoint at once.
    t_knots = track.time_s
    rph = np.column_stack([track.rph_deg(), track.platform_azimuth_deg if track.platform_azimuth_deg is not None
                           else np.full(len(t_knots), np.nan)])
    same = np.all((rph[1:] == rph[:-1]) | (np.isnan(rph[1:]) & np.isnan(rph[:-1])), axis=1)
    n_sub = np.where(same, 1, np.maximum(1, np.ceil(np.diff(t_knots) / max_substep_s - 1e-9).astype(int)))
    interval = np.repeat(np.arange(len(t_knots) - 1), n_sub)
    j = np.arange(len(interval)) - np.repeat(np.cumsum(n_sub) - n_sub, n_sub)
    ta, dt = t_knots[interval], np.diff(t_knots)[interval]
    e0 = ta + dt * j / n_sub[interval]
    e1 = ta + dt * (j + 1) / n_sub[interval]
    mid = 0.5 * (e0 + e1)
    dcm0, dcm1, dcm_mid = (_sensor_dcms(track, x, mechanization) for x in (e0, e1, mid))
    rates = _rotation_rates_p(dcm0, dcm1, e1 - e0)
    rates[same[interval]] = 0.0
    heading_pitch = _sensor_heading_pitch_deg(track, mid, mechanization)
    g = float(normal_gravity_mps2(lat_rad, alt_m))
    f_n = np.array([0.0, 0.0, -g])
    w_n = EARTH_RATE_RADPS * np.array([np.cos(lat_rad), 0.0, -np.sin(lat_rad)])
    f_p = np.einsum("kji,j->ki", dcm_mid, f_n)
    w_p = np.einsum("kji,j->ki", dcm_mid, w_n) + rates
    e_tilt = euler_error_to_tilt_n(heading_pitch[:, 0] * DEG, heading_pitch[:, 1] * DEG)
    for k in range(len(e0)):
        starts.append(float(e0[k]))
        poses.append(_families.Pose(dcm_np=dcm_mid[k], f_p_mps2=f_p[k], omega_p_radps=w_p[k],
                                    euler_to_tilt_n=e_tilt[k]))
    # After the track: its last attitude (that of the position then in force), until any
    # later position.
    starts.append(track.end_s)
    poses.append(pose_at(_track_position(track, track.end_s, mechanization), mechanization, lat_rad, alt_m))
    for p in positions:
        if p.start_s > track.end_s:
            starts.append(p.start_s)
            poses.append(pose_at(p, mechanization, lat_rad, alt_m))
    at0 = (_track_position(track, 0.0, mechanization) if track.start_s <= 0.0 else positions[0])
    return starts, poses, pose_at(at0, mechanization, lat_rad, alt_m)


def alignment_tilt_n(position: Position, mechanization: str) -> np.ndarray:
    """Map of (roll, pitch, heading) alignment errors [rad] to the initial ψ_n [rad].

    Strapdown: errors of the initial Euler angles of the body (see
    :func:`faultiso.conventions.euler_error_to_tilt_n`).  Platform: leveling
    errors about the platform's own x and y axes, and the azimuth error about down.
    """
    if mechanization == "platform":
        az = 0.0 if position.platform_azimuth_deg is None else position.platform_azimuth_deg
        return euler_error_to_tilt_n(az * DEG, 0.0)
    return euler_error_to_tilt_n(position.heading_deg * DEG, position.pitch_deg * DEG)


@lru_cache(maxsize=64)
def _uniform_stack_cached(f_bytes: bytes, h_s: float, count: int) -> tuple[np.ndarray, np.ndarray]:
    f = np.frombuffer(f_bytes).reshape(N_STATES, N_STATES)
    phi1, gam1 = transition(f, h_s)
    phis = np.empty((count, N_STATES, N_STATES))
    gams = np.empty((count, N_STATES, N_STATES))
    phis[0] = np.eye(N_STATES)
    gams[0] = 0.0
    # Φ(kh) = Φ((k−1)h) Φ(h) and Γ(kh) = Γ((k−1)h) + Φ((k−1)h) Γ(h): exact, no Euler step.
    for k in range(1, count):
        phis[k] = phis[k - 1] @ phi1
        gams[k] = gams[k - 1] + phis[k - 1] @ gam1
    phis.setflags(write=False)
    gams.setflags(write=False)
    return phis, gams


def _uniform_step(t: np.ndarray) -> float | None:
    """The sample interval of an evenly sampled time vector [s], or None."""
    if len(t) < 2:
        return None
    d = np.diff(t)
    # The mean step; the run is evenly sampled when every step equals it (to 1e-9 s).
    h = float(t[-1] - t[0]) / (len(t) - 1)
    if h > 0 and float(np.max(np.abs(d - h))) <= 1e-9 * max(1.0, h):
        return h
    return None


@lru_cache(maxsize=64)
def _uniform_rows_cached(f_bytes: bytes, h_s: float, count: int, rows: tuple[int, ...]):
    """The rows ``rows`` of the stacks of :func:`_uniform_stack_cached`, contiguous."""
    phis, gams = _uniform_stack_cached(f_bytes, h_s, count)
    idx = list(rows)
    out = (np.ascontiguousarray(phis[:, idx, :]), np.ascontiguousarray(gams[:, idx, :]))
    for a in out:
        a.setflags(write=False)
    return out


def _run_state_sensitivity(run: Run, f: np.ndarray, mechanization: str,
                           rows: tuple[int, ...] = tuple(range(N_STATES)), columns: _Columns = _CORE_COLUMNS,
                           lat_rad: float = 0.0, alt_m: float = 0.0) -> np.ndarray:
    """State sensitivity of one run to the base parameters of ``columns`` in SI: shape
    (samples, len(rows), bases), for the error states ``rows`` (all 7 by default).

    Each family gives its input columns at each table pose: sensor errors u = (δf_p, δω_p)
    enter through G (:func:`~faultiso.model.error_model.input_matrix_n`) as B = G U, and
    initial attitude errors as ψ_n(0).  Evenly sampled runs take a vectorised route
    through cached stacks of Φ(kh) and Γ(kh), restricted to the states asked for (a
    velocity-only record needs 2 of the 7), position by position where the table moves
    (instantaneously); a run with a measured attitude track, or unevenly sampled, goes
    segment by segment, every sample from its segment's start in one product
    (:func:`_run_state_sensitivity_segmentwise`; a track's states cached by run).  All
    are exact, and each is held to the sample-by-sample propagation by a property test.
    """
    h = _uniform_step(run.time_s)
    if h is not None and len(run.positions) == 1 and run.track is None and run.time_s[0] >= 0.0:
        pose = pose_at(run.positions[0], mechanization, lat_rad, alt_m)
        s0 = np.zeros((N_STATES, len(columns.bases)))
        s0[I_PSI_N : I_PSI_D + 1, :] = columns.initial_tilt(pose)
        b = input_matrix_n(pose.dcm_np) @ columns.sensor_inputs(pose)
        t0 = float(run.time_s[0])
        if t0 > 0.0:
            phi, gamma = transition(f, t0)
            s0 = phi @ s0
            s0 += gamma @ b
        phis, gams = _uniform_rows_cached(np.ascontiguousarray(f).tobytes(), round(h, 9), run.samples,
                                          tuple(rows))
        out = phis @ s0
        out += gams @ b
        return out
    if run.track is None and h is not None and run.time_s[0] >= 0.0:
        return _run_state_sensitivity_piecewise(run, f, mechanization, tuple(rows), columns, lat_rad, alt_m, h)
    if run.track is None:
        return _run_state_sensitivity_segmentwise(run, f, mechanization, columns, lat_rad, alt_m)[:, list(rows), :]
    return _track_run_states(run, f, mechanization, columns, lat_rad, alt_m)[:, list(rows), :]


def _run_state_sensitivity_piecewise(run: Run, f: np.ndarray, mechanization: str, rows: tuple[int, ...],
                                     columns: _Columns, lat_rad: float, alt_m: float, h: float) -> np.ndarray:
    """:func:`_run_state_sensitivity_stepwise` of an evenly sampled run with several table
    positions and instantaneous moves, position by position through the cached stacks of
    Φ(kh) and Γ(kh): within a position the samples follow from the state at its first
    sample in one product, and the state is carried exactly (Φ, Γ of the remaining
    interval) to the next position's start.  Shape (samples, len(rows), bases)."""
    t = run.time_s
    m = len(t)
    starts = [p.start_s for p in run.positions]
    poses = [pose_at(p, mechanization, lat_rad, alt_m) for p in run.positions]
    inputs = [input_matrix_n(pose.dcm_np) @ columns.sensor_inputs(pose) for pose in poses]
    s = np.zeros((N_STATES, len(columns.bases)))
    s[I_PSI_N : I_PSI_D + 1, :] = columns.initial_tilt(poses[0])
    k = 0
    while k + 1 < len(starts) and starts[k + 1] <= 0.0:     # the position in force at time 0
        k += 1
    f_bytes, h_key = np.ascontiguousarray(f).tobytes(), round(h, 9)
    phis_r, gams_r = _uniform_rows_cached(f_bytes, h_key, m, rows)
    phis, gams = _uniform_stack_cached(f_bytes, h_key, m)
    out = np.empty((m, len(rows), len(columns.bases)))
    t_now, i = 0.0, 0
    while i < m:
        b = inputs[k]
        # The samples up to the next position's start (one at it is reached under this one:
        # the state is continuous).
        j = int(np.searchsorted(t, starts[k + 1], side="right")) if k + 1 < len(starts) else m
        if j > i:
            off = float(t[i]) - t_now
            if off > 0.0:
                phi, gamma = transition(f, off)
                s = phi @ s + gamma @ b
            n_seg = j - i
            out[i:j] = phis_r[:n_seg] @ s + gams_r[:n_seg] @ b
            s = phis[n_seg - 1] @ s + gams[n_seg - 1] @ b
            t_now, i = float(t[j - 1]), j
        if k + 1 < len(starts):
            dt = starts[k + 1] - t_now
            if dt > 0.0:
                phi, gamma = transition(f, dt)
                s = phi @ s + gamma @ b
                t_now = starts[k + 1]
            k += 1
    return out


#: Recent runs with a measured table attitude and their state sensitivities (all 7 states),
#: by run identity: the costliest build (every sub-step of the track propagated), which a
#: diagnosis asks for again when its advice re-analyses protocols that keep the record's own
#: runs (attitude outputs recorded, an extra tilted run).
_TRACK_STATES = RunCache(16)


def _track_run_states(run: Run, f: np.ndarray, mechanization: str, columns: _Columns,
                      lat_rad: float, alt_m: float) -> np.ndarray:
    """:func:`_run_state_sensitivity_segmentwise` of a run with a track, cached by run identity."""
    key = (np.ascontiguousarray(f).tobytes(), mechanization, columns.bases, lat_rad, alt_m)
    return _TRACK_STATES.get(run, key, lambda: _run_state_sensitivity_segmentwise(run, f, mechanization, columns,
                                                                                 lat_rad, alt_m))


def _segment_inputs(columns: _Columns, poses, tracked: bool) -> np.ndarray:
    """B = G U of every segment of :func:`run_segments`: shape (segments, 7, bases) [SI]; a
    track's sub-steps all at once."""
    if tracked:
        u = columns.sensor_inputs_many(poses)
        return np.array([input_matrix_n(pose.dcm_np) for pose in poses]) @ u
    return np.array([input_matrix_n(pose.dcm_np) @ columns.sensor_inputs(pose) for pose in poses])


def _run_state_sensitivity_segmentwise(run: Run, f: np.ndarray, mechanization: str,
                                       columns: _Columns = _CORE_COLUMNS, lat_rad: float = 0.0,
                                       alt_m: float = 0.0) -> np.ndarray:
    """:func:`_run_state_sensitivity_stepwise`, segment by segment: shape (samples, 7, bases).

    Within a segment of :func:`run_segments` (a table position, or a sub-step of a track)
    F and the input B = G U are constant, so each sample follows from the state at the
    segment's start s_p (time t_p) in closed form, x(t_i) = Φ(t_i − t_p) s_p + Γ(t_i − t_p) B,
    with every Φ, Γ of the segment formed in one call (:func:`~faultiso.model.error_model.transitions`);
    only the segments are visited in Python, not the samples.  An unevenly sampled run
    (a bus timestamped on arrival: every step its own length) then costs about what an
    evenly sampled one does.  A sample at a segment's end belongs to that segment (the
    state is continuous), as in the step-by-step route.
    """
    t = np.asarray(run.time_s, dtype=float)
    n = len(t)
    nb = len(columns.bases)
    out = np.empty((n, N_STATES, nb))
    s = np.zeros((N_STATES, nb))
    starts, poses, pose0 = run_segments(run, mechanization, lat_rad, alt_m)
    s[I_PSI_N : I_PSI_D + 1, :] = columns.initial_tilt(pose0)
    inputs = _segment_inputs(columns, poses, run.track is not None)
    k0 = 0
    while k0 + 1 < len(starts) and starts[k0 + 1] <= 0.0:    # the segment in force at time 0
        k0 += 1
    # Segment k (from k0) is integrated from t_k (0 for the first) to its end e_k (the next
    # segment's start; +∞ for the last).  A sample at t belongs to the first segment whose
    # end is ≥ t; samples at or before 0 hold the initial state.
    seg_t = np.maximum(np.asarray(starts[k0:], dtype=float), 0.0)
    seg_t[0] = 0.0
    seg_e = np.append(seg_t[1:], np.inf)
    first = int(np.searchsorted(t, 0.0, side="right"))
    out[:first] = s
    if first == n:
        return out
    seg_of = np.searchsorted(seg_e, t[first:], side="left")          # segment of each later sample
    last = int(seg_of[-1])
    # Every Φ, Γ the run needs, in one call: each sample's from its segment's start, and each
    # segment's whole length (to carry the state to the next start).
    tau = np.concatenate([t[first:] - seg_t[seg_of], seg_e[:last] - seg_t[:last]])
    phis, gams = transitions(f, np.round(tau, 9))
    m = n - first
    bounds = np.searchsorted(seg_of, np.arange(last + 2), side="left")  # samples of segment k: bounds[k]:bounds[k+1]
    for k in range(last + 1):
        b = inputs[k0 + k]
        i, j = int(bounds[k]), int(bounds[k + 1])
        if j > i:
            out[first + i : first + j] = phis[i:j] @ s + gams[i:j] @ b
        if k < last:
            s = phis[m + k] @ s + gams[m + k] @ b
    return out


def _run_state_sensitivity_stepwise(run: Run, f: np.ndarray, mechanization: str,
                                    columns: _Columns = _CORE_COLUMNS, lat_rad: float = 0.0,
                                    alt_m: float = 0.0) -> np.ndarray:
    """State sensitivity of one run to the base parameters of ``columns`` in SI: shape
    (samples, 7, bases), each column per SI unit of its parameter (m/s², rad/s, rad, …).
    Propagated exactly between samples and the segments of :func:`run_segments` (table
    positions, and sub-steps through a moving table), never by Euler steps: one
    :func:`~faultiso.model.error_model.transition` (scipy's expm) per step.  The reference
    route: the faster ones are held to it by property tests
    (tests/model/test_propagation_routes.py).
    """
    t = run.time_s
    n = len(t)
    nb = len(columns.bases)
    out = np.empty((n, N_STATES, nb))
    s = np.zeros((N_STATES, nb))
    starts, poses, pose0 = run_segments(run, mechanization, lat_rad, alt_m)
    s[I_PSI_N : I_PSI_D + 1, :] = columns.initial_tilt(pose0)
    inputs = _segment_inputs(columns, poses, run.track is not None)
    k_pos = 0
    # Advance to the first position in force at time 0 (positions may start before 0).
    while k_pos + 1 < len(starts) and starts[k_pos + 1] <= 0.0:
        k_pos += 1
    t_now = 0.0
    for i in range(n):
        t_target = float(t[i])
        while t_now < t_target:
            t_next = t_target
            if k_pos + 1 < len(starts) and starts[k_pos + 1] < t_target:
                t_next = max(starts[k_pos + 1], t_now)
            h = t_next - t_now
            if h > 0:
                phi, gamma = transition(f, h)
                s = phi @ s
                s += gamma @ inputs[k_pos]
            t_now = t_next
            if k_pos + 1 < len(starts) and starts[k_pos + 1] <= t_now:
                k_pos += 1
        out[i] = s
    return out


def sensitivity_matrix(
    protocol: Protocol,
    parameters: tuple[str, ...] | None = None,
    channels: tuple[str, ...] = ("vn", "ve"),
    terms: EarthTerms = ALL_TERMS,
) -> Sensitivity:
    """Build the stacked sensitivity system A of ``protocol``.

    Parameters
    ----------
    protocol : Protocol — runs, sample times, table attitude, latitude
    parameters : sequence of str — canonical names, or ``<name>@<run_id>`` for a
        run-level copy (alignment errors re-made at every initialisation);
        default the 9 unit-level parameters
    channels : sequence of str — any of "vn", "ve" [m/s], "north", "east" [m],
        "roll", "pitch", "heading" [rad] (indicated minus table attitude)
    terms : EarthTerms — which couplings the model keeps (all by default)

    Returns
    -------
    Sensitivity
    """
    parameters = tuple(PARAMETER_NAMES if parameters is None else parameters)
    unknown = [c for c in channels if c not in ALL_CHANNELS]
    if unknown:
        raise ValueError(f"The 'channels' of sensitivity_matrix must be among {ALL_CHANNELS}. "
                         f"Got {unknown} instead.")
    run_ids = protocol.run_ids
    for name in parameters:
        spec_of(name)  # KeyError listing the valid names
    columns = _CORE_COLUMNS if set(_bases_for(parameters)) == set(PARAMETER_NAMES) else _Columns(_bases_for(parameters))
    col_index: list[tuple[int, int | None, int]] = []  # (base index, run index or None, column)
    for j, name in enumerate(parameters):
        base, run_id = split_name(name)
        if run_id is not None and run_id not in run_ids:
            raise ValueError(f"parameter {name!r} names run {run_id!r}, which is not in the protocol "
                             f"(runs: {', '.join(run_ids)})")
        col_index.append((columns.index[base], None if run_id is None else run_ids.index(run_id), j))
    si = np.array([spec_of(p).si_per_unit for p in parameters])

    lat_rad = protocol.lat_deg * DEG
    f = dynamics_matrix(lat_rad, protocol.alt_m, terms)
    blocks, rr, rc, rs, rt = [], [], [], [], []
    states = sorted({i for ch in channels for i in _CHANNEL_STATES[ch]})
    at = {state: k for k, state in enumerate(states)}     # error state → row of the stack
    for k, run in enumerate(protocol.runs):
        st = _run_state_sensitivity(run, f, protocol.mechanization, tuple(states), columns, lat_rad,
                                    protocol.alt_m)  # (m, states, bases)
        m = run.samples
        run_cols = np.zeros((m, len(states), len(parameters)))
        for base, run_idx, j in col_index:
            if run_idx is None or run_idx == k:
                run_cols[:, :, j] = st[:, :, base]
        run_cols *= si
        for c, ch in enumerate(channels):
            blocks.append(_channel_rows(run, run_cols, ch, at))
            rr.append(np.full(m, k))
            rc.append(np.full(m, c))
            rs.append(np.arange(m))
            rt.append(run.time_s)
    a = np.vstack(blocks) if blocks else np.zeros((0, len(parameters)))
    return Sensitivity(
        matrix=a, parameters=parameters, channels=tuple(channels),
        row_run=np.concatenate(rr) if rr else np.zeros(0, int),
        row_channel=np.concatenate(rc) if rc else np.zeros(0, int),
        row_sample=np.concatenate(rs) if rs else np.zeros(0, int),
        row_time_s=np.concatenate(rt) if rt else np.zeros(0),
        protocol=protocol,
    )


#: The error states each output channel reads.
_CHANNEL_STATES = {"vn": (I_DV_N,), "ve": (I_DV_E,), "north": (I_DR_N,), "east": (I_DR_E,),
                   "roll": tuple(range(I_PSI_N, I_PSI_D + 1)), "pitch": tuple(range(I_PSI_N, I_PSI_D + 1)),
                   "heading": tuple(range(I_PSI_N, I_PSI_D + 1))}


def _channel_rows(run: Run, run_cols: np.ndarray, channel: str, at: dict) -> np.ndarray:
    """The rows of one output channel from the run's state sensitivities (``at`` maps an
    error state to its row in ``run_cols``)."""
    if channel in ("vn", "ve", "north", "east"):
        return run_cols[:, at[_CHANNEL_STATES[channel][0]], :]
    # Attitude outputs: indicated minus table Euler angles, from ψ_n through the
    # inverse of the Euler-error map at each sample's table attitude (the body, for
    # both mechanizations: a platform unit reads body attitude off its gimbals).
    axis = {"roll": 0, "pitch": 1, "heading": 2}[channel]
    pos_idx = run.position_index()
    out = np.empty((run.samples, run_cols.shape[2]))
    psi = [at[i] for i in range(I_PSI_N, I_PSI_D + 1)]
    on_track = np.zeros(run.samples, dtype=bool)
    if run.track is not None:
        t = run.time_s
        on_track = (t >= run.track.start_s) & (t <= run.track.end_s)
        if on_track.any():
            rph = run.track.at(t[on_track])
            inv = np.linalg.inv(euler_error_to_tilt_n(rph[:, 2] * DEG, rph[:, 1] * DEG))
            out[on_track] = np.einsum("mj,mjp->mp", inv[:, axis, :], run_cols[on_track][:, psi, :])
    for k, pos in enumerate(run.positions):
        mask = (pos_idx == k) & ~on_track
        if not mask.any():
            continue
        inv = np.linalg.inv(euler_error_to_tilt_n(pos.heading_deg * DEG, pos.pitch_deg * DEG))
        out[mask] = np.einsum("j,mjp->mp", inv[axis], run_cols[mask][:, psi, :])
    return out
