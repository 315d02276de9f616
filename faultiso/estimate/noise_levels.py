"""Maximum-likelihood levels of the process noises, within the profile's ``level_range``.

A unit's datasheet gives the ceiling of its sensor noises; the unit on the table is
usually quieter, sometimes noisier.  The diagnosis whitens each run with
Σ_k(s) = B_k Q(s) B_kᵀ + R_k (faultiso.model.stochastic), where Q(s) is the datasheet's Q
with every gyro term × s_g and every accelerometer term × s_a (ProcessNoise.scaled: the
levels are 1σ values, so the variances scale with s²).  The two scalars are chosen by
restricted maximum likelihood (REML; Patterson & Thompson 1971, Harville 1977), which
accounts for the parameters fitted to the same data:

    −2 log L_R(s) = log det Σ(s) + log det(Ã(s)ᵀ Ã(s)) + ‖ỹ(s) − Ã(s) x̂(s)‖² + const,

with Ã(s) = L(s)⁻¹ A V and ỹ(s) = L(s)⁻¹ y the whitened system (V an orthonormal basis of
the directions the record identifies, fixed across s so that every log det is over the
same space) and x̂(s) its generalised least squares.  The plain likelihood would take the
part of the noise the fitted parameters absorb as evidence of a quieter unit; REML does
not.  log det Σ is the Kalman pass's Σ log s_t (the innovations' prediction-error
decomposition: Schweppe 1965), so each evaluation is one whitening pass, O(m) per run.

The search: the five points (0, 0), (±h, 0), (0, ±h) in (ln s_g, ln s_a) about the
datasheet, h = ln √2, a separable parabola per axis through them, and one evaluation at
its minimiser within the range; the best point evaluated is the estimate (six passes in
all, the datasheet's among them; the first five in one call of
:func:`~faultiso.model.stochastic.whiten_levels`, whose filters advance together).  It is used only when a likelihood-ratio test rejects
the datasheet's levels at 95 % (:data:`LR_THRESHOLD`).  Bus glitches were screened before (their rows are skipped), so
a spike does not inflate the levels.  What the estimate cannot see: a level the record
does not excite (an accelerometer walk on a record too short to show it) stays where the
likelihood is flat, near the datasheet.

Measured on python-ins units drawn at the datasheet's levels (tests/estimate/
test_noise_levels.py, datasets/benchmark/realistic): the gyro level comes out at 0.8–1.0,
and the accelerometer level at or near the range's lower end.  The reason for the
second: the white σ is measured from third differences of the outputs
(faultiso.estimate.noise), and the third difference of a velocity random walk of spectral
density q holds 6 q h of variance per output step h (20 R of the white noise), so R
already carries part of the VRW at coarse steps, and the likelihood credits the
accelerometers less.  The total (R plus the process noise) is what the data show.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from faultiso.model.stochastic import ProcessNoise, Whitened, whiten, whiten_levels

#: Half-step of the search in ln(level): levels × 1/√2 and × √2 about the datasheet.
LOG_STEP = 0.5 * math.log(2.0)
#: The estimate replaces the datasheet's levels only when the data reject them: a
#: likelihood-ratio test of H0 "the datasheet's levels", −2 log L_R(datasheet) − (−2 log
#: L_R(estimate)) ≥ χ²₂(0.95) = 5.99 (two levels; Wilks 1938).  A unit the data cannot tell
#: from its class keeps its class's levels, and the verdict does not move with noise in the
#: estimate.
LR_THRESHOLD = 5.991464547107979
#: Singular values of Ã below this share of the largest are left out of V [-]: the
#: directions the record cannot identify (their log det would be noise).
BASIS_RCOND = 1e-7


@dataclass(frozen=True)
class NoiseLevels:
    """The estimated process-noise levels of one record.

    Attributes
    ----------
    gyro, accel : float — the levels used × the datasheet [-] (1σ values: ARW, rate random
        walk and turn-on repeatability of the gyros × ``gyro``; VRW, bias walk and
        turn-on of the accelerometers × ``accel``): the REML estimate when the data reject
        the datasheet's (``significant``), else 1
    significant : bool — the likelihood-ratio test rejected the datasheet's levels
        (``reml_gain`` ≥ :data:`LR_THRESHOLD`)
    estimate : (float, float) — the REML estimate (gyro, accel), used or not [-]
    level_range : (float, float) — the range they were estimated within [-]
    process_noise : ProcessNoise — the datasheet's levels so scaled [SI]
    at_bound : tuple of str — "gyro" and/or "accel" where the estimate is at an end of
        the range (the data would go further)
    reml_gain : float — −2 log L_R at the datasheet minus at the estimate [-], ≥ 0: how
        much better the estimated levels explain the record
    evaluations : int — whitening passes spent
    """

    gyro: float
    accel: float
    level_range: tuple[float, float]
    process_noise: ProcessNoise
    at_bound: tuple[str, ...]
    reml_gain: float
    evaluations: int
    significant: bool = True
    estimate: tuple[float, float] = (1.0, 1.0)

    def to_dict(self) -> dict:
        """JSON-ready, as in a diagnosis's ``fit.process_noise_levels``."""
        return {"method": "REML", "gyro": self.gyro, "accel": self.accel,
                "level_range": list(self.level_range), "at_bound": list(self.at_bound),
                "reml_gain": self.reml_gain, "evaluations": self.evaluations,
                "significant": self.significant, "estimate": list(self.estimate)}


def _reml(w: Whitened, n: int, basis: np.ndarray) -> float:
    """−2 log L_R (without its constant) of a whitened [A | y] (``n`` columns of A)."""
    a = w.columns[:, :n] @ basis
    y = w.columns[:, n]
    q, r = np.linalg.qr(a)
    d = np.abs(np.diag(r))
    if np.any(d <= 0.0) or not np.all(np.isfinite(d)):
        return math.inf
    qty = q.T @ y
    rss = float(y @ y - qty @ qty)
    return float(w.log_det + 2.0 * np.sum(np.log(d)) + max(rss, 0.0))


def estimate_levels(sens, columns: np.ndarray, r_var_rows: np.ndarray, noise: ProcessNoise,
                    level_range: tuple[float, float], skip_rows: np.ndarray | None = None,
                    likelihood_rows: np.ndarray | None = None
                    ) -> tuple[NoiseLevels | None, Whitened, Whitened]:
    """The REML levels of ``noise`` for one record, and its system whitened at them.

    Parameters
    ----------
    sens : Sensitivity — the record's stacked system (its rows)
    columns : ndarray (rows, n + 1) — [A·tol | y] in the rows of ``sens`` [SI]
    r_var_rows : ndarray (rows,) — white output-noise variance R of each row [SI²]
    noise : ProcessNoise — the datasheet's levels (not zero)
    level_range : (low, high) — the range of the levels × the datasheet [-], low ≤ 1 ≤ high
    skip_rows : ndarray of bool or None — screened rows (bus glitches)
    likelihood_rows : ndarray of bool or None — the rows whose white noise R describes
        them (default all): a run-channel whose output step, not noise, sets its σ
        (q/√12 ≥ the white σ measured) has a quantisation error that follows the slow
        signal, correlated over many samples, which the likelihood would read as process
        noise; those rows are left out of the estimate (not of the fit)

    Returns
    -------
    (NoiseLevels or None, Whitened, Whitened) — the estimate (None when no row is left for
    it: the datasheet's levels are used), [A | y] whitened at it with ``skip_rows`` (the
    diagnosis's one pass over the data), and [A | y] whitened at the datasheet's levels
    (the level of the unit's class, for what the protocol can identify)
    """
    lo, hi = (float(level_range[0]), float(level_range[1]))
    if not (0.0 < lo <= hi) or not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"The 'level_range' of estimate_levels must be two numbers 0 < low <= high. "
                         f"Got {level_range!r} instead.")
    n = columns.shape[1] - 1
    lg_lo, lg_hi = math.log(lo), math.log(hi)
    c = min(max(0.0, lg_lo), lg_hi)          # the datasheet's level, or the range's nearest end

    rows_total = columns.shape[0]
    skip = np.zeros(rows_total, dtype=bool) if skip_rows is None else np.asarray(skip_rows, dtype=bool)
    use = np.ones(rows_total, dtype=bool) if likelihood_rows is None else np.asarray(likelihood_rows, dtype=bool)
    est_skip = skip | ~use
    if not np.any(~est_skip):           # nothing left for the likelihood: the datasheet as is
        w_sheet = whiten(sens, columns, r_var_rows, noise, skip_rows=skip)
        return None, w_sheet, w_sheet

    def noise_at(u: float, v: float) -> ProcessNoise:
        sg, sa = (min(max(math.exp(x), lo), hi) for x in (u, v))
        return noise.scaled(gyro=sg, accel=sa)

    def run(u: float, v: float, skip_now=est_skip) -> Whitened:
        return whiten(sens, columns, r_var_rows, noise_at(u, v), skip_rows=skip_now)

    # The centre and the four stencil points in one pass (whiten_levels: as Python, the five
    # filters advance together), each once where the range clips the stencil.
    um, up = max(c - LOG_STEP, lg_lo), min(c + LOG_STEP, lg_hi)
    flat = lg_hi - lg_lo <= 1e-12 or n == 0
    points = [(c, c)] if flat else [(c, c), (um, c), (up, c), (c, um), (c, up)]
    points = list(dict.fromkeys((round(u, 12), round(v, 12)) for u, v in points))
    passes = whiten_levels(sens, columns, r_var_rows, [noise_at(u, v) for u, v in points], skip_rows=est_skip)
    w0 = passes[0]
    same_rows = np.array_equal(est_skip, skip)
    w_sheet = w0 if (c == 0.0 and same_rows) else whiten(sens, columns, r_var_rows, noise, skip_rows=skip)
    # The fit's pass at the centre: every row not screened.
    w_centre = w0 if same_rows else (w_sheet if c == 0.0 else run(c, c, skip))
    if flat:
        sc = math.exp(c)
        return NoiseLevels(sc, sc, (lo, hi), noise.scaled(gyro=sc, accel=sc), (), 0.0, 1), w_centre, w_sheet
    _, sv, vt = np.linalg.svd(w0.columns[:, :n], full_matrices=False)
    basis = vt[sv > BASIS_RCOND * (sv[0] if sv.size else 0.0)].T
    tried: dict[tuple[float, float], tuple[float, Whitened]] = {
        key: (_reml(w, n, basis), w) for key, w in zip(points, passes, strict=True)}

    def at(u: float, v: float) -> float:
        u, v = min(max(u, lg_lo), lg_hi), min(max(v, lg_lo), lg_hi)
        key = (round(u, 12), round(v, 12))
        if key not in tried:
            w = run(u, v)
            tried[key] = (_reml(w, n, basis), w)
        return tried[key][0]

    def vertex(fm: float, f0: float, fp: float, step_m: float, step_p: float) -> float:
        """The minimiser of the parabola through (−step_m, fm), (0, f0), (step_p, fp)."""
        if not all(map(math.isfinite, (fm, f0, fp))):
            return min(((fm, -step_m), (f0, 0.0), (fp, step_p)))[1]
        # f(x) = f0 + c1 x + c2 x² through the three points (unequal steps at a clipped end).
        c2 = ((fm - f0) / step_m + (fp - f0) / step_p) / (step_m + step_p)
        c1 = (fp - f0) / step_p - c2 * step_p
        if c2 <= 0.0:
            return -step_m if fm < fp else step_p      # no minimum inside: the lower side
        return -c1 / (2.0 * c2)

    f0 = at(c, c)
    target = []
    for axis in (0, 1):
        fm = at(um, c) if axis == 0 else at(c, um)
        fp = at(up, c) if axis == 0 else at(c, up)
        if um >= c or up <= c:        # the datasheet at an end of the range: one side only
            target.append(min(((f0, c), (fm, um), (fp, up)))[1])
        else:
            target.append(c + vertex(fm, f0, fp, c - um, up - c))
    at(target[0], target[1])
    (u_best, v_best), (f_best, w_best) = min(tried.items(), key=lambda kv: kv[1][0])
    sg, sa = (min(max(math.exp(x), lo), hi) for x in (u_best, v_best))   # exp(ln lo) may round below lo
    bound = tuple(name for name, x in (("gyro", u_best), ("accel", v_best))
                  if x <= lg_lo + 1e-9 or x >= lg_hi - 1e-9)
    gain = max(0.0, f0 - f_best)
    if gain < LR_THRESHOLD:                    # the data do not reject the datasheet's levels
        sc = math.exp(c)
        levels = NoiseLevels(sc, sc, (lo, hi), noise.scaled(gyro=sc, accel=sc), (), gain, len(tried),
                             significant=False, estimate=(sg, sa))
        return levels, w_centre, w_sheet
    levels = NoiseLevels(sg, sa, (lo, hi), noise.scaled(gyro=sg, accel=sa), bound, gain, len(tried),
                         significant=True, estimate=(sg, sa))
    if not same_rows:                          # the fit's pass: every row not screened
        w_best = run(u_best, v_best, skip)
    return levels, w_best, w_sheet
