"""The estimation pipeline of one diagnosis: from a protocol and its observations to
estimates, intervals, the FAIL test and the isolated faults.

The data's path (docs/method.md):

1. A: the sensitivity matrix of the protocol (``faultiso.model.sensitivity``).
2. σ: the noise of every run and channel from third differences, independent of the fit.
3. Identifiability: groups and unobservable parameters at that noise.
4. The scaled system (tolerance units, noise units) and its best robust fit within the
   physical bounds: f*.  σ is then inflated by the model's relative fidelity times each
   run and channel's fitted signal (the linear model is only 0.1–0.5 % exact), and the
   fit is redone.
5. The FAIL test: the best fit with every parameter within tolerance, f_tol;
   FAIL when f_tol − f* > Δ, with Δ = c_M · χ²_k(confidence), k the number of
   identifiable directions and c_M Huber's correction.
6. Intervals at the same Δ, for every identifiable parameter and group combination.
7. Isolation, when the test fails.
8. Residual checks (misfit, whiteness).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

# scipy.special, not scipy.stats: the same functions scipy.stats.norm.cdf and chi2.ppf evaluate
# (ndtr, gammaincinv), without the 1.5-2.5 s import of scipy.stats in every CLI run (issue 13 §2).
from scipy import special

from faultiso.estimate.fit_quality import FitQuality, fit_quality
from faultiso.estimate.intervals import Interval, profile_intervals
from faultiso.estimate.isolate import RawFinding, exact_min, isolate
from faultiso.estimate.newton import FrozenModel, newton_polish, solve_psd
from faultiso.estimate.noise import NoiseEstimate, estimate_noise_rows
from faultiso.estimate.noise_levels import NoiseLevels, estimate_levels
from faultiso.estimate.problem import Attempt, LadderExhausted, compare_min, fit
from faultiso.estimate.system import RobustSystem
from faultiso.model.identifiability import Identifiability, identifiability, tolerance_vector
from faultiso.model.sensitivity import Sensitivity
from faultiso.model.stochastic import NO_PROCESS_NOISE, ProcessNoise, whiten

VELOCITY = ("vn", "ve")
POSITION = ("north", "east")
ATTITUDE = ("roll", "pitch", "heading")


@functools.lru_cache(maxsize=64)
def huber_correction(m: float) -> float:
    """c_M = E[min(r², M²)] / P(|r| ≤ M) for standard normal r: the factor by which a
    drop in Huber loss exceeds the χ² it would be under least squares (docs/method.md)."""
    p_in = 2.0 * special.ndtr(m) - 1.0                  # P(|r| ≤ M) = 2Φ(M) − 1
    phi_m = np.exp(-m * m / 2.0) / np.sqrt(2.0 * np.pi)  # φ(M), the standard normal density
    e_in = p_in - 2.0 * m * phi_m                       # ∫_{|r|≤M} r² φ(r) dr
    e = e_in + m * m * (1.0 - p_in)
    return float(e / p_in)


@functools.lru_cache(maxsize=256)
def chi2_quantile(confidence: float, dof: int) -> float:
    """The χ² quantile χ²_k(confidence), cached: a diagnosis asks for few distinct ones.

    χ²_k is the Gamma(k/2, scale 2) distribution, so its quantile is 2·P⁻¹(k/2, confidence)
    with P⁻¹ the inverse regularised lower incomplete gamma function (Abramowitz & Stegun
    26.4.19; scipy.stats.chi2.ppf computes exactly this)."""
    return float(2.0 * special.gammaincinv(dof / 2.0, confidence))


@dataclass(frozen=True)
class EngineSettings:
    """What the engine needs from a profile.

    Attributes
    ----------
    tolerances, bounds : dict — per parameter [reporting units]
    confidence : float — of the FAIL test and intervals [-]
    huber_m : float — Huber threshold [noise σ]
    model_fidelity : float — relative model error added to σ [-]
    fidelity_floor : float — ambiguity threshold (column-normalised singular value) [-]
    noise_floors : dict — smallest σ per channel [SI]
    process_noise : ProcessNoise — the unit's process noises (faultiso.model.stochastic); with
        any of them non-zero each run is whitened with its coloured-noise covariance
    level_range : (float, float) or None — the process-noise levels are estimated by REML
        within this range × the datasheet (faultiso.estimate.noise_levels); None: the
        datasheet's levels as they are
    nuisances : frozenset of str — parameters fitted within their physical bound but never
        judged (docs/method.md §10): ``tolerances`` and ``bounds`` give each its bound, so
        that it spans ±1 in the scaled system, in the tolerance test's box as in the fit's;
        it is never an isolation candidate, and the test's degrees of freedom are the
        judged parameters' identifiable directions
    l1_weight : float — weight of the L1 penalty on the excess over tolerance [-]
    route : str — "gram" (fast) or "cvxpy" (reference)
    """

    tolerances: dict
    bounds: dict
    confidence: float = 0.99
    huber_m: float = 3.0
    model_fidelity: float = 0.003
    fidelity_floor: float = 0.01
    noise_floors: dict = field(default_factory=dict)
    l1_weight: float = 4.0
    route: str = "gram"
    process_noise: ProcessNoise = NO_PROCESS_NOISE
    nuisances: frozenset = frozenset()
    level_range: tuple[float, float] | None = None


@dataclass(frozen=True)
class EngineResult:
    """Everything the verdict needs; see :class:`faultiso.verdict.diagnosis.Diagnosis`.

    z-values are in tolerance units; ``status`` says whether the solves succeeded.
    """

    parameters: tuple[str, ...]
    tolerances: np.ndarray
    bounds: np.ndarray
    analysis: Identifiability
    noise: dict                       # (run index, channel) → NoiseEstimate
    sigma_rows: np.ndarray
    z_best: np.ndarray | None
    f_best: float | None
    f_tol: float | None
    delta: float
    dof_test: int
    intervals: dict                   # parameter index → Interval
    group_intervals: dict             # group name → Interval
    findings: tuple[RawFinding, ...]
    l1_selected: tuple[int, ...]
    quality: FitQuality | None
    residual_si: np.ndarray | None    # unscaled residual y − A x [SI], row order of A
    outlier_rows: np.ndarray
    trail: tuple[Attempt, ...]
    solver_ok: bool
    failure: str = ""
    f_tol_exact: bool = True              # False: f_tol is a certified bound (lower when FAIL, upper else)
    z_estimate: np.ndarray | None = None  # reported estimate: identifiable parameterisation (see identifiable_estimate)
    estimate_basis: str = "full"
    process_noise: ProcessNoise = NO_PROCESS_NOISE  # the coloured-noise model the runs were whitened with
    nuisances: frozenset = frozenset()              # fitted within their bounds, never judged
    noise_levels: NoiseLevels | None = None         # the REML levels × datasheet, when estimated
    fit_gram: np.ndarray | None = None              # ÃᵀÃ of the system fitted (at the estimated levels)

    @property
    def fail(self) -> bool:
        return bool(self.solver_ok and self.f_tol is not None and self.f_tol - self.f_best > self.delta)


def _group_rows(row_group: np.ndarray, count: int) -> list[np.ndarray]:
    """The row indices of each run-channel group g = run·channels + channel, g < count, in
    time order (empty for a group without rows)."""
    order = np.argsort(row_group, kind="stable")
    starts = np.searchsorted(row_group[order], np.arange(count + 1))
    return [order[starts[g]:starts[g + 1]] for g in range(count)]


def _by_length(groups: list) -> dict:
    """Group positions by row count, so that equal-length run-channels are processed together."""
    out: dict = {}
    for g, idx in enumerate(groups):
        out.setdefault(idx.size, []).append(g)
    return out


#: Samples of each end of a run-channel that its robust end line is fitted to [-].
END_WINDOW = 7


def _end_line(end: np.ndarray, at: np.ndarray) -> np.ndarray:
    """A robust line through ``end`` (last axis: w ≥ 5 samples at positions 0 … w−1),
    evaluated at positions ``at``: the Theil–Sen slope (the median of the slopes of all pairs;
    Sen 1968, JASA 63(324)) and the median of the detrended samples.  One glitch among the
    w moves neither (w − 1 of the w(w − 1)/2 pair slopes involve it)."""
    w = end.shape[-1]
    j, k = np.triu_indices(w, 1)
    slope = np.median((end[..., k] - end[..., j]) / (k - j), axis=-1)
    level = np.median(end - slope[..., None] * np.arange(w), axis=-1)
    return level[..., None] + slope[..., None] * np.asarray(at, dtype=float)


def running_median5(v: np.ndarray) -> np.ndarray:
    """The 5-point running median along the last axis of v (v itself if shorter than 5).

    At the two samples of each end, where a centred window does not fit, the reference is a
    robust line through the end's :data:`END_WINDOW` samples (:func:`_end_line`).  Padding
    the window with the edge sample instead makes the first sample its own median (the
    window [v0, v0, v0, v1, v2]), so a bus glitch there was never seen and the whitening
    spread it over its run (a −7.35 m/s spike at the start of a run of datasets/benchmark
    B-0123).  The line is fitted to detrended samples, so a steep signal keeps its ranks.
    Simulated with white noise of σ on sloped lines (4,000 run-channels of 5–60 samples,
    slopes up to 5 σ per sample): a genuine end sample was at most 4.4 σ from its
    reference (beyond 5 σ with probability 2e-5 in 200,000 pure-noise draws), and with a
    1–10 m/s glitch on an end sample the reference stayed within 10.2 σ of the signal, so
    the 5 σ screen takes the glitch.
    """
    n = v.shape[-1]
    if n < 5:
        return v
    window = np.lib.stride_tricks.sliding_window_view(v, 5, axis=-1)
    out = np.empty_like(v, dtype=float)
    out[..., 2 : n - 2] = np.partition(window, 2, axis=-1)[..., 2]
    w = min(n, END_WINDOW)
    out[..., :2] = _end_line(v[..., :w], (0, 1))
    out[..., n - 2 :] = _end_line(v[..., n - w :], (w - 2, w - 1))
    return out


def _smooth_groups(y: np.ndarray, groups: list) -> list:
    """The 5-point running median of every run-channel group of y."""
    out: list = [None] * len(groups)
    for _, members in _by_length(groups).items():
        med = running_median5(np.stack([y[groups[g]] for g in members]))
        for g, row in zip(members, med, strict=True):
            out[g] = row
    return out


def _noise(sens: Sensitivity, y: np.ndarray, floors: dict, groups: list):
    """σ of every run and channel (third differences, faultiso.estimate.noise), as a dict
    (run index, channel) → NoiseEstimate and per row; ``groups`` from :func:`_group_rows`."""
    n_ch = len(sens.channels)
    noise = {}
    sig = np.empty(len(y))
    for _, members in _by_length(groups).items():
        chans = [sens.channels[g % n_ch] for g in members]
        ests = estimate_noise_rows(np.stack([y[groups[g]] for g in members]),
                                   [floors.get(ch, 0.0) for ch in chans])
        for g, ch, est in zip(members, chans, ests, strict=True):
            if est.sigma <= 0:
                # A constant channel with no floor: fall back to the channel's floor or a tiny σ.
                est = NoiseEstimate(max(floors.get(ch, 0.0), 1e-9), est.sigma_white, est.quantum, est.samples)
            noise[(g // n_ch, ch)] = est
            sig[groups[g]] = est.sigma
    return noise, sig


def _with_fidelity(sig0: np.ndarray, y_smooth: list, groups: list, fidelity: float) -> np.ndarray:
    """σ with the model's relative error added: √(σ² + (ε · rms_signal)²) per run and channel.

    The signal's RMS is taken from the data through a 5-point running median
    (``y_smooth``, per group), so that bus glitches do not inflate it (the linear model
    is only 0.1–0.5 % exact, seed digest).
    """
    if fidelity <= 0:
        return sig0
    sig = sig0.copy()
    for idx, v in zip(groups, y_smooth, strict=True):
        rms = float(np.sqrt(np.mean(v**2))) if v.size else 0.0
        sig[idx] = np.sqrt(sig0[idx] ** 2 + (fidelity * rms) ** 2)
    return sig


def _robust_start(sysm: RobustSystem, y: np.ndarray, sig: np.ndarray, y_smooth: list, groups: list, lo, hi):
    """A starting point for the best fit that bus glitches have not dragged away.

    Samples more than 5 σ from their run-channel's 5-point running median are set aside,
    and the least-squares fit of the rest (clipped to the bounds) starts the robust fit:
    from there the glitches are already far outliers, and the active set settles in a
    round or two instead of growing from a least-squares fit the glitches distorted.
    """
    keep = np.ones(len(y), dtype=bool)
    for idx, med in zip(groups, y_smooth, strict=True):
        if idx.size >= 5:
            keep[idx] = np.abs(y[idx] - med) <= 5.0 * sig[idx]
    if keep.sum() < sysm.n:
        return None
    # Normal equations from the Gram form, less the rows set aside; columns absent from the
    # data (an unobservable parameter) are left at 0.
    a_out = sysm.a[~keep]
    gram = sysm.gram - a_out.T @ a_out
    rhs = sysm.aty - a_out.T @ sysm.y[~keep]
    live = np.diag(gram) > 0
    z = np.zeros(sysm.n)
    try:
        z[live] = np.linalg.solve(gram[np.ix_(live, live)], rhs[live])
    except np.linalg.LinAlgError:
        z[live] = np.linalg.lstsq(gram[np.ix_(live, live)], rhs[live], rcond=1e-12)[0]
    if not np.all(np.isfinite(z)):
        return None
    return np.clip(z, lo, hi)


def _screen_glitches(y: np.ndarray, sig: np.ndarray, y_smooth: list, groups: list) -> np.ndarray:
    """Rows more than 5 σ from their run-channel's 5-point running median: bus glitches.

    Whitening spreads a sample over the rest of its run (the filter's state takes it in), so
    a glitch must be set aside *before*: screened rows do not update the filter and are
    reported as outliers.  A running median follows the slow Schuler-band signal and keeps
    the edges of genuine steps; only isolated spikes leave it.
    """
    out = np.zeros(len(y), dtype=bool)
    for idx, med in zip(groups, y_smooth, strict=True):
        if idx.size >= 5:
            out[idx] = np.abs(y[idx] - med) > 5.0 * sig[idx]
    return out


def identifiable_estimate(sysm: RobustSystem, model: FrozenModel, projector: np.ndarray, lo, hi,
                          f_best: float, delta: float) -> tuple[np.ndarray, str]:
    """The point estimate in the identifiable parameterisation; (z, how it was obtained).

    The best fit z* moves freely along the ambiguous directions (the span of the
    identifiability projector: group null directions, unobservable columns), which the
    data hardly constrain: noise drags them to many tolerances within the physical bounds,
    and, through weak correlations, drags the estimates of identifiable parameters with
    them (measured on the benchmark's T_s/4 + 1 min records: errors of 1.3 tolerance
    units from a null component of 16).  The estimate reported is therefore the robust fit
    with those directions held at zero — the parameterisation whose standard errors the
    identifiability analysis states, "an ambiguity group counted as one direction"
    (diagnosis issue §7).  It is kept only if it lies within the bounds and within the
    confidence region (loss ≤ f* + Δ), so it always lies inside every reported interval;
    otherwise z* is reported.  The FAIL test and the intervals use the full model.
    """
    z_best = model.z_star
    lam, vec = np.linalg.eigh(0.5 * (projector + projector.T))
    q = vec[:, lam <= 0.5]                     # orthonormal basis of the identifiable directions
    if q.shape[1] == sysm.n:
        return z_best, "full"
    if q.shape[1] == 0:
        return z_best, "full"
    # First the closed form with every row's class frozen at z*: w = (QᵀHQ)⁻¹Qᵀb.  Where the
    # classes at z = Qw are those at z*, the restricted loss's gradient Qᵀ∇f(z) = 2(QᵀHQw − Qᵀb)
    # is zero there: z is the restricted optimum (it is convex), and no iteration is needed.
    r_best, h, b = model.r_star, model.h, model.q
    w = solve_psd(q.T @ h @ q, q.T @ b)
    z = q @ w
    r = sysm.residual(z)
    out0, out1 = np.abs(r_best) > sysm.m, np.abs(r) > sysm.m
    if not (np.array_equal(out0, out1) and np.array_equal(np.sign(r[out1]), np.sign(r_best[out0]))):
        red = sysm.restricted(q)
        # Any z within the box has |qᵀz| ≤ ‖z‖ ≤ √n max|bound|: a box for w that excludes nothing.
        w_max = np.sqrt(sysm.n) * float(max(np.max(np.abs(lo)), np.max(np.abs(hi))))
        w, _ = newton_polish(red, w, -w_max * np.ones(q.shape[1]), w_max * np.ones(q.shape[1]), max_iter=100)
        if w is None:
            return z_best, "full"
        z = q @ w
    if np.any(z < lo) or np.any(z > hi) or sysm.objective(z) > f_best + delta:
        return z_best, "full"
    return z, "identifiable"


def _quantized_groups(sens: Sensitivity, noise: dict, floors: dict) -> list[int]:
    """Run-channel groups (run × channels + channel) whose σ is not white noise measured in
    them: set by the output step (q/√12 ≥ the white σ), or by the profile's floor on a near
    noise-free output.  Their residual is dominated by correlated terms (the quantisation
    error follows the slow signal), so they are exempt from the whiteness check and left
    out of the noise levels' likelihood."""
    return [k * len(sens.channels) + c for k in range(len(sens.protocol.runs))
            for c, ch in enumerate(sens.channels)
            if (noise[(k, ch)].quantum is not None
                and noise[(k, ch)].quantum / np.sqrt(12.0) >= noise[(k, ch)].sigma_white)
            or noise[(k, ch)].sigma_white < floors.get(ch, 0.0)]


def run_engine(sens: Sensitivity, y: np.ndarray, settings: EngineSettings) -> EngineResult:
    """Estimate, test and isolate; never raises on solver failure (``solver_ok`` is False)."""
    params = sens.parameters
    n = len(params)
    tol = tolerance_vector(params, settings.tolerances)
    bnd = tolerance_vector(params, settings.bounds)
    lo, hi = -bnd / tol, bnd / tol
    trail: list[Attempt] = []
    row_group = sens.row_run * len(sens.channels) + sens.row_channel
    groups = _group_rows(row_group, len(sens.protocol.runs) * len(sens.channels))
    noise, sig0 = _noise(sens, y, settings.noise_floors, groups)

    y_smooth = _smooth_groups(y, groups)
    sig = _with_fidelity(sig0, y_smooth, groups, settings.model_fidelity)
    coloured = not settings.process_noise.is_zero
    screened = _screen_glitches(y, sig, y_smooth, groups) if coloured else np.zeros(len(y), dtype=bool)
    # The one pass over the data: Ã, ỹ and the Gram form ÃᵀÃ, Ãᵀỹ.  White noise: rows scaled
    # by 1/σ.  Coloured noise: each run whitened by its covariance Σ_k = B_k Q B_kᵀ + R_k.
    # The process-noise levels may be estimated first (REML within the profile's range), on
    # the same screened rows; the pass at the estimate is the one the fit uses.
    # What the protocol can identify is judged at the datasheet's levels, those of the unit's
    # class (a unit quieter than its datasheet does not make a combination a separate
    # parameter); the fit, the test and the intervals use the estimated levels.
    process_noise, levels, gram_sheet = settings.process_noise, None, None
    quantized = _quantized_groups(sens, noise, settings.noise_floors)
    if coloured:
        cols = np.column_stack([sens.matrix * tol[None, :], y])
        if settings.level_range is not None:
            likelihood = ~np.isin(row_group, quantized)
            levels, w, w_sheet = estimate_levels(sens, cols, sig**2, process_noise, settings.level_range,
                                                 skip_rows=screened, likelihood_rows=likelihood)
            if levels is not None:
                process_noise = levels.process_noise
            gram_sheet = w_sheet.columns[:, :n].T @ w_sheet.columns[:, :n]
        else:
            w = whiten(sens, cols, sig**2, process_noise, skip_rows=screened)
        sysm = RobustSystem(w.columns[:, :n], w.columns[:, n], settings.huber_m)
    else:
        sysm = RobustSystem(sens.matrix * (tol[None, :] / sig[:, None]), y / sig, settings.huber_m)
    if screened.any():
        groups = [idx[~screened[idx]] for idx in groups]
    analysis = identifiability(sens, settings.tolerances, sig, fidelity_floor=settings.fidelity_floor,
                               gram=sysm.gram if gram_sheet is None else gram_sheet, bounds=settings.bounds,
                               nuisances=settings.nuisances)
    # Degrees of freedom of the tolerance test: the judged parameters' identifiable
    # directions.  A nuisance spans the same ±bound in both programs of the test, so it adds
    # none; a group's null directions are taken from its judged members first.
    nuisance = settings.nuisances
    judged = [i for i, p in enumerate(params) if p not in nuisance]
    k_dirs = len(judged) - len([p for p in analysis.unobservable if p not in nuisance])
    for g in analysis.groups:
        if g.name.split("#")[0] == g.name or g.name.endswith("#1"):
            k_dirs -= min(g.null_dimension, sum(m not in nuisance for m in g.members))
    k_dirs = max(k_dirs, 1)
    delta = huber_correction(settings.huber_m) * chi2_quantile(settings.confidence, k_dirs)
    empty = dict(parameters=params, tolerances=tol, bounds=bnd, noise=noise, delta=delta, dof_test=k_dirs,
                 intervals={}, group_intervals={}, findings=(), l1_selected=(), quality=None,
                 outlier_rows=np.zeros(0, int))
    try:
        # White noise: a start the bus glitches have not dragged.  Coloured: the glitches are
        # already screened out of the whitened system; the fit starts from its least squares.
        start = None if coloured else _robust_start(sysm, y, sig, y_smooth, groups, lo, hi)
        best = fit(sysm, lo, hi, route=settings.route, start=start)
        trail += best.trail
        lo_t, hi_t = np.maximum(lo, -1.0), np.minimum(hi, 1.0)
        f_best = best.objective
        # The loss's frozen-class quadratic at the best fit, shared by the estimate, the
        # intervals and the isolation.
        at_best = FrozenModel(sysm, best.z)
        z_est, est_basis = identifiable_estimate(sysm, at_best, analysis.projector, lo, hi, f_best, delta)
        # The FAIL test, certified by bounds: f_tol − f* > Δ?
        test = compare_min(sysm, lo_t, hi_t, f_best + delta, start=best.z, route=settings.route)
        trail += test.trail
        f_tol = test.upper if not test.above else test.lower

        # Intervals.  A parameter or group combination entangled with an ambiguous direction
        # (a group's, or an unobservable parameter's, see identifiability) is bounded on
        # condition that the parameters along those directions are within tolerance (their
        # bound, for a nuisance): the assumption under which a group is certified as its
        # combination.  A group's own members stay within their physical bounds.  Every other
        # parameter: within the physical bounds.  Nuisances have no interval: they are never
        # judged, and every interval ranges over them within their bounds.
        # A group of one judged parameter and nuisances bounds that parameter on its own (the
        # verdict widens the combination's interval by the nuisances' bounds): it is not an
        # ambiguity among judged parameters, and conditions never hold its member in tolerance.
        judged_groups = [g for g in analysis.groups if any(m not in nuisance for m in g.members)]
        solo = {g.name for g in judged_groups if "#" not in g.name
                and sum(m not in nuisance for m in g.members) == 1}
        grouped = {m for g in analysis.groups if g.name not in solo for m in g.members}
        ambiguous = grouped | set(analysis.unobservable)
        in_solo = {m for g in analysis.groups if g.name in solo for m in g.members}
        cond = [i for i in judged if params[i] not in ambiguous | in_solo and params[i] in analysis.entangled]
        plain = [i for i in judged if params[i] not in ambiguous | in_solo and params[i] not in analysis.entangled]
        amb_all = [params.index(p) for p in ambiguous]
        conditions: dict[tuple, tuple] = {}

        def on_condition(free: tuple):
            """Box, best fit, loss and model with the ambiguous parameters not in ``free`` within ±1."""
            nonlocal trail
            if free not in conditions:
                idx = np.array([i for i in amb_all if i not in free], dtype=int)
                lo_c, hi_c = lo.copy(), hi.copy()
                lo_c[idx], hi_c[idx] = np.maximum(lo[idx], -1.0), np.minimum(hi[idx], 1.0)
                if np.all(best.z >= lo_c) and np.all(best.z <= hi_c):
                    conditions[free] = (lo_c, hi_c, best.z, f_best, at_best)
                else:
                    # The best fit on the condition: the confidence region is taken relative to it.
                    best_c = exact_min(sysm, lo_c, hi_c, np.clip(best.z, lo_c, hi_c), settings.route)
                    trail += best_c.trail
                    conditions[free] = (lo_c, hi_c, best_c.z, best_c.upper, FrozenModel(sysm, best_c.z))
            return conditions[free]

        def solve(rows, box):
            lo_c, hi_c, z_c, f_c, model_c = box
            out = profile_intervals(sysm, np.array(rows).reshape(len(rows), n), f_c, delta, lo_c, hi_c,
                                    start=z_c, route=settings.route, model=model_c) if len(rows) else []
            for iv in out:
                trail.extend(iv.trail)
            return out

        intervals: dict[int, Interval] = dict(zip(plain, solve([np.eye(n)[i] for i in plain],
                                                               (lo, hi, best.z, f_best, at_best)), strict=True))
        group_intervals: dict[str, Interval] = {}
        for g in judged_groups:
            c = np.zeros(n)
            for m, w in zip(g.members, g.weights, strict=True):
                c[params.index(m)] = w
            members = tuple(params.index(m) for m in g.members)
            group_intervals[g.name] = solve([c], on_condition(members))[0]
        if cond:
            box = on_condition(())
            intervals.update(zip(cond, solve(np.eye(n)[cond], box), strict=True))
            # Their estimates on the same condition, so that each lies inside its interval.
            lo_c, hi_c, z_c, f_c, model_c = box
            z_est_c, _ = identifiable_estimate(sysm, model_c, analysis.projector, lo_c, hi_c, f_c, delta)
            z_est = z_est.copy()
            z_est[cond] = z_est_c[cond]

        findings: tuple[RawFinding, ...] = ()
        selected: tuple[int, ...] = ()
        if test.above:
            # Every parameter the records excite may be released, including those too weak
            # to be seen on their own at this noise: a large fault of a weak parameter can
            # still be what explains a FAIL.  Only signatures absent from the data are left out.
            norms = analysis.column_norms
            present = norms > 1e-9 * max(float(norms.max()), 1e-300)
            # A nuisance is never a candidate: it stays free within its bound in every refit.
            observable = [i for i in judged if present[i]]
            groups_idx = [tuple(params.index(m) for m in g.members if m not in nuisance) for g in judged_groups]
            found, selected, trails = isolate(sysm, lo, hi, f_best, delta, observable, groups_idx,
                                              start=best.z, base_start=test.z, l1_weight=settings.l1_weight,
                                              route=settings.route, model=at_best)
            findings = tuple(found)
            for t in trails:
                trail += t

        r = at_best.r_star
        # The run-channels of _quantized_groups are exempt from the whiteness check.
        share = {}
        for g, idx in enumerate(groups):
            if idx.size == 0:
                continue
            # σ is one value per run-channel group.
            s_eff, s_0 = float(sig[idx[0]]), float(sig0[idx[0]])
            share[g] = max(0.0, 1.0 - (s_0 / s_eff) ** 2) if s_eff > 0 else 0.0
        quality = fit_quality(r, settings.huber_m, row_group, n - len(analysis.unobservable), quantized, share,
                              group_rows=groups)
        residual_si = y - sens.matrix @ (best.z * tol)
        return EngineResult(
            parameters=params, tolerances=tol, bounds=bnd, analysis=analysis, noise=noise, sigma_rows=sig,
            z_best=best.z, f_best=f_best, f_tol=f_tol, delta=delta, dof_test=k_dirs,
            f_tol_exact=test.exact, z_estimate=z_est, estimate_basis=est_basis,
            intervals=intervals, group_intervals=group_intervals, findings=findings, l1_selected=selected,
            process_noise=process_noise, nuisances=frozenset(nuisance), noise_levels=levels,
            fit_gram=sysm.gram, quality=quality, residual_si=residual_si,
            outlier_rows=np.nonzero((np.abs(r) > settings.huber_m) | screened)[0],
            trail=tuple(trail), solver_ok=True)
    except LadderExhausted as exc:
        trail += exc.trail
        return EngineResult(analysis=analysis, sigma_rows=sig0, z_best=None, f_best=None, f_tol=None,
                            process_noise=process_noise, nuisances=frozenset(settings.nuisances),
                            noise_levels=levels,
                            residual_si=None, trail=tuple(trail), solver_ok=False, failure=str(exc), **empty)
