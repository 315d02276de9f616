"""Linear error model of an inertial unit standing still on a table.

States (7), all in the navigation frame n (NED) and SI:

====  ==========  =====================================================
 i    name        meaning
====  ==========  =====================================================
 0    dr_n_m      north position error, (L̂ − L)(R_M + h) [m]
 1    dr_e_m      east position error, (λ̂ − λ)(R_N + h) cos L [m]
 2    dv_n_mps    north velocity error [m/s]
 3    dv_e_mps    east velocity error [m/s]
 4    psi_n_rad   attitude error about north [rad]
 5    psi_e_rad   attitude error about east [rad]
 6    psi_d_rad   attitude error about down [rad]
====  ==========  =====================================================

The attitude error ψ_n is defined by ``dcm_nb_indicated = (I + [ψ_n×]) dcm_nb``
(indicated minus true, first order).  For a unit at rest (v = 0) at latitude L
the phi-angle error equations are (Groves, *Principles of GNSS, Inertial, and
Multisensor Integrated Navigation Systems*, 2nd ed., 2013, §14.2.4, the
local-navigation-frame error equations, specialised to v = 0; derived again in
docs/theory.md):

    δṙ_N = δv_N
    δṙ_E = δv_E
    δv̇_N = −g ψ_E − 2Ω sinL δv_E + δf_N                         (specific force, Coriolis)
    δv̇_E = +g ψ_N + 2Ω sinL δv_N + δf_E
    ψ̇   = −ω_ie × ψ − δω_ie(δL) − δω_en(δv) + δω_n               (Earth rate, transport rate)

with ω_ie = Ω (cos L, 0, −sin L), δω_ie = Ω (−sin L, 0, −cos L) δr_N/R_M and
δω_en = (δv_E/R_N, −δv_N/R_M, −δv_E tan L/R_N).  The terms −g ψ_E and
−δv_N/R_M … close the Schuler loop (seed eq. (1)); Ω cos L ψ_D in ψ̇_E is the
azimuth coupling the seed paper writes ΔψΩ.  The vertical channel is left out:
it is unstable and a ground test does not use it (python-ins is run with
``with_altitude=False`` for the same reason).

δf_n = dcm_np δf_p and δω_n = dcm_np δω_p are the sensor errors resolved in n
through the attitude of the sensor axes: the table attitude for a strapdown
unit (p = b), the platform azimuth for a gimballed one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg

from faultiso.constants import (
    EARTH_RATE_RADPS,
    meridian_radius_m,
    normal_gravity_mps2,
    transverse_radius_m,
)

N_STATES = 7
STATE_NAMES = ("dr_n_m", "dr_e_m", "dv_n_mps", "dv_e_mps", "psi_n_rad", "psi_e_rad", "psi_d_rad")
I_DR_N, I_DR_E, I_DV_N, I_DV_E, I_PSI_N, I_PSI_E, I_PSI_D = range(N_STATES)


@dataclass(frozen=True)
class EarthTerms:
    """Which coupling terms the model keeps; all on by default.

    Attributes
    ----------
    earth_rate : bool — −ω_ie × ψ and −δω_ie(δr_N) in ψ̇ (includes the ΔψΩ coupling)
    coriolis : bool — ∓2Ω sinL δv in δv̇
    transport_rate : bool — the δv_E tanL/R_N term in ψ̇_D (the Schuler terms
        δv/R always stay: without them there is no Schuler loop)
    """

    earth_rate: bool = True
    coriolis: bool = True
    transport_rate: bool = True


ALL_TERMS = EarthTerms()


def dynamics_matrix(lat_rad: float, alt_m: float = 0.0, terms: EarthTerms = ALL_TERMS) -> np.ndarray:
    """The 7 × 7 state matrix F of ``ẋ = F x + G u`` for a unit at rest.

    Parameters
    ----------
    lat_rad : float — geodetic latitude [rad]
    alt_m : float — height above the ellipsoid [m]
    terms : EarthTerms — which couplings to keep

    Returns
    -------
    ndarray, shape (7, 7) — units consistent with the SI states of this module
    """
    r_m = float(meridian_radius_m(lat_rad, alt_m))
    r_n = float(transverse_radius_m(lat_rad, alt_m))
    g = float(normal_gravity_mps2(lat_rad, alt_m))
    sl, cl = np.sin(lat_rad), np.cos(lat_rad)
    om = EARTH_RATE_RADPS if terms.earth_rate else 0.0
    om_c = EARTH_RATE_RADPS if terms.coriolis else 0.0

    f = np.zeros((N_STATES, N_STATES))
    f[I_DR_N, I_DV_N] = 1.0
    f[I_DR_E, I_DV_E] = 1.0
    # Velocity: ψ × f_n with f_n = (0, 0, −g), and the Coriolis term −2 ω_ie × δv.
    f[I_DV_N, I_PSI_E] = -g
    f[I_DV_E, I_PSI_N] = g
    f[I_DV_N, I_DV_E] = -2.0 * om_c * sl
    f[I_DV_E, I_DV_N] = 2.0 * om_c * sl
    # Attitude: −ω_ie × ψ.
    f[I_PSI_N, I_PSI_E] = -om * sl
    f[I_PSI_E, I_PSI_N] = om * sl
    f[I_PSI_E, I_PSI_D] = om * cl
    f[I_PSI_D, I_PSI_E] = -om * cl
    # Attitude: −δω_ie from the latitude error δL = δr_N / R_M.
    f[I_PSI_N, I_DR_N] = om * sl / r_m
    f[I_PSI_D, I_DR_N] = om * cl / r_m
    # Attitude: −δω_en from the velocity error (Schuler terms, and the tan L term).
    f[I_PSI_N, I_DV_E] = -1.0 / r_n
    f[I_PSI_E, I_DV_N] = 1.0 / r_m
    if terms.transport_rate:
        f[I_PSI_D, I_DV_E] = np.tan(lat_rad) / r_n
    return f


def input_matrix_n(dcm_np: np.ndarray) -> np.ndarray:
    """Input matrix G (7 × 6) for the sensor errors u = (δf_p [m/s²], δω_p [rad/s]).

    ``dcm_np`` resolves sensor axes in n: the body attitude of a strapdown unit,
    the platform azimuth of a gimballed one.  Only the horizontal rows of the
    specific-force error enter (no vertical channel).
    """
    g = np.zeros((N_STATES, 6))
    g[I_DV_N : I_DV_E + 1, 0:3] = dcm_np[0:2, :]
    g[I_PSI_N : I_PSI_D + 1, 3:6] = dcm_np
    return g


def _balancing(f: np.ndarray) -> np.ndarray:
    """Diagonal state scaling D that makes D F D⁻¹ well balanced.

    Positions are scaled by 1/R and velocities by 1/√(gR), so that every coupling of
    the Schuler loop becomes ≈ ω_s; the matrix exponential then needs no squaring.
    R and g are read back from F itself (F[v_N, ψ_E] = −g, F[ψ_E, v_N] = 1/R_M).
    """
    g = abs(f[I_DV_N, I_PSI_E]) or 1.0
    inv_r = abs(f[I_PSI_E, I_DV_N]) or 1.0
    r = 1.0 / inv_r
    v_scale = 1.0 / np.sqrt(g * r)
    return np.array([inv_r, inv_r, v_scale, v_scale, 1.0, 1.0, 1.0])


@lru_cache(maxsize=256)
def _transition_cached(f_bytes: bytes, h_s: float) -> tuple[np.ndarray, np.ndarray]:
    f = np.frombuffer(f_bytes).reshape(N_STATES, N_STATES)
    d = _balancing(f)
    fb = (d[:, None] * f) / d[None, :]
    aug = np.zeros((2 * N_STATES, 2 * N_STATES))
    aug[:N_STATES, :N_STATES] = fb * h_s
    aug[:N_STATES, N_STATES:] = np.eye(N_STATES)
    e = scipy.linalg.expm(aug)
    # Undo the balancing: Φ = D⁻¹ Φ_b D, and Γ = h D⁻¹ Γ_b D (Γ_b from the unit block).
    phi = e[:N_STATES, :N_STATES] / d[:, None] * d[None, :]
    gamma = h_s * e[:N_STATES, N_STATES:] / d[:, None] * d[None, :]
    phi.setflags(write=False)
    gamma.setflags(write=False)
    return phi, gamma


def transition(f: np.ndarray, h_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation over a step of ``h_s`` seconds with a constant input.

    Returns Φ = exp(F h) and Γ = ∫₀ʰ exp(F s) ds, from the matrix exponential of
    the augmented system [[F, I], [0, 0]] (Van Loan 1978, *Computing integrals
    involving the matrix exponential*, IEEE TAC 23(3)), so that
    ``x(t+h) = Φ x(t) + Γ G u`` for u constant over the step.  Cached by (F, h).
    """
    return _transition_cached(np.ascontiguousarray(f, dtype=float).tobytes(), round(float(h_s), 9))


#: Largest ‖F_b‖₁·h [-] for which :func:`transitions` sums the Taylor series; a longer step
#: goes to :func:`transition` (scipy's Padé expm).
TAYLOR_THETA = 1.0
#: Relative size of the first Taylor term left out [-]: below double precision's rounding.
TAYLOR_TAIL = 1e-17


def _series_balanced(fb: np.ndarray, norm: float, h_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Φ_b(h) and Γ_b(h) of the balanced F_b [1/s] by their Taylor series, for step lengths
    ``h_s`` [s] with ‖F_b h‖₁ ≤ TAYLOR_THETA (``norm`` = ‖F_b‖₁ [1/s])."""
    h = h_s
    theta = norm * float(h.max()) if len(h) else 0.0
    order, term = 1, theta
    while term > TAYLOR_TAIL:
        order += 1
        term *= theta / order
    f_pow = np.empty((order + 1, N_STATES, N_STATES))
    f_pow[0] = np.eye(N_STATES)
    for k in range(1, order + 1):
        f_pow[k] = fb @ f_pow[k - 1]
    k = np.arange(order + 1)
    fact = np.cumprod(np.maximum(k, 1)).astype(float)                 # k!
    coef_phi = np.power(h[:, None], k[None, :]) / fact[None, :]       # h^k/k!
    coef_gamma = coef_phi * (h[:, None] / (k + 1)[None, :])           # h^{k+1}/(k+1)!
    return np.tensordot(coef_phi, f_pow, axes=(1, 0)), np.tensordot(coef_gamma, f_pow, axes=(1, 0))


def transitions(f: np.ndarray, h_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`transition` over many step lengths at once: Φ and Γ, shapes (K, 7, 7).

    F is constant, so Φ(h) = Σ_k h^k/k! F^k and Γ(h) = Σ_k h^{k+1}/(k+1)! F^k: the powers of F
    are formed once and every step is a weighted sum of them, one product for all the
    steps (an unevenly sampled run has a different length at almost every step).  In the
    balanced coordinates of :func:`_balancing` ‖F_b‖₁ ≈ 3 ω_s, so a 10-s step has
    ‖F_b h‖₁ ≈ 0.03; the series is summed until its first term left out,
    θ^N/N!, is below :data:`TAYLOR_TAIL` (θ = max ‖F_b h‖₁ ≤ :data:`TAYLOR_THETA`, where
    it agrees with a 40-digit expm to 3e-16; tests/model/test_propagation_routes.py holds
    it to scipy's).  A longer step h = jΔ + r is composed from a grid of Δ (θ = 1/2):
    Φ(h) = Φ(Δ)^j Φ(r) and Γ(h) = Γ(jΔ) + Φ(jΔ) Γ(r), Γ(jΔ) = Γ((j−1)Δ) + Φ((j−1)Δ) Γ(Δ) —
    the flow property of the exact solution, in balanced coordinates.
    """
    h = np.asarray(h_s, dtype=float).ravel()
    d = _balancing(f)
    fb = (d[:, None] * f) / d[None, :]
    phi = np.empty((len(h), N_STATES, N_STATES))
    gamma = np.empty((len(h), N_STATES, N_STATES))
    norm = float(np.abs(fb).sum(axis=0).max()) or 1.0
    series = norm * h <= TAYLOR_THETA
    if series.any():
        phi[series], gamma[series] = _series_balanced(fb, norm, h[series])
    if not series.all():
        hl = h[~series]
        grid = 0.5 * TAYLOR_THETA / norm                            # Δ [s]
        j = np.floor(hl / grid).astype(np.int64)
        rest = np.clip(hl - j * grid, 0.0, grid)
        (phi_d,), (gam_d,) = _series_balanced(fb, norm, np.array([grid]))
        n_grid = int(j.max()) + 1
        phi_g = np.empty((n_grid, N_STATES, N_STATES))
        gam_g = np.empty((n_grid, N_STATES, N_STATES))
        phi_g[0], gam_g[0] = np.eye(N_STATES), 0.0
        for k in range(1, n_grid):
            phi_g[k] = phi_d @ phi_g[k - 1]
            gam_g[k] = gam_g[k - 1] + phi_g[k - 1] @ gam_d
        phi_r, gam_r = _series_balanced(fb, norm, rest)
        phi[~series] = phi_g[j] @ phi_r
        gamma[~series] = gam_g[j] + phi_g[j] @ gam_r
    # Undo the balancing: Φ = D⁻¹ Φ_b D, Γ = D⁻¹ Γ_b D.
    scale = d[None, None, :] / d[None, :, None]
    return phi * scale, gamma * scale


def tilt_to_euler_error(heading_rad: float, pitch_rad: float) -> np.ndarray:
    """Matrix mapping ψ_n [rad] to Euler-angle errors (roll, pitch, heading) [rad].

    Inverse of :func:`faultiso.conventions.euler_error_to_tilt_n`.  Singular at
    pitch ±90°.
    """
    from faultiso.conventions import euler_error_to_tilt_n

    return np.linalg.inv(euler_error_to_tilt_n(heading_rad, pitch_rad))
