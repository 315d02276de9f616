"""``faultiso bench whitening``: the coloured-noise likelihood against a python-ins Monte-Carlo.

Issue 14 §1's cross-check, never tuned on faultiso's own model: a healthy unit whose
sensors have only the profile's process noises (angle and velocity random walk, rate
random walk, bias walk, turn-on repeatability drawn per run), every constant parameter
zero, is simulated by python-ins (the independent nonlinear strapdown integrator,
:mod:`faultiso.sim.pyins_harness`) for many seeds, with white output noise and a bus
LSB on top, and diagnosed with the profile.  Two things must hold:

* **whiteness**: the whitened residuals of each run-channel pass both residual checks
  (χ² ratio and lag-1 autocorrelation within their limits, docs/method.md §7) in at
  least 98 % of run-channels;
* **spread**: for each parameter the diagnosis estimates on its own, the Monte-Carlo
  standard deviation of the estimates agrees with the standard error the whitened
  system predicts (the median over seeds of ``identifiability``'s standard error) within
  15 %.

Each seed reuses the runs' error-free IMU (``PreparedRun``), so a seed costs one
python-ins integration per run.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

#: Share of run-channels whose whitened residuals must pass both checks [-] (issue 14 §1).
WHITE_SHARE_TARGET = 0.98
#: Largest relative gap between the Monte-Carlo spread and the predicted standard error [-].
SPREAD_TOLERANCE = 0.15


@dataclass(frozen=True)
class WhiteningCheck:
    """The outcome of the Monte-Carlo cross-check.

    Attributes
    ----------
    seeds : int — units simulated
    run_channels : int — run-channels checked
    white_share : float — share of them that pass both residual checks [-]
    chi2_share, lag1_share : float — shares passing each check alone [-]
    spread : dict — parameter → (Monte-Carlo SD, median predicted SE, ratio − 1), in
        reporting units
    verdicts : dict — verdict → count
    elapsed_s : float — wall time [s]
    settings : dict — what was simulated
    levels : dict — the diagnosis's estimated process-noise levels × the datasheet
        (fit.process_noise_levels): "gyro" and "accel" → (median, 5th, 95th percentile)
        over the units; empty when the profile does not estimate them
    """

    seeds: int
    run_channels: int
    white_share: float
    chi2_share: float
    lag1_share: float
    spread: dict
    verdicts: dict
    elapsed_s: float
    settings: dict
    levels: dict = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Both targets met."""
        return (self.white_share >= WHITE_SHARE_TARGET
                and all(abs(r) <= SPREAD_TOLERANCE for _, _, r in self.spread.values()))

    def summary(self) -> str:
        s = self.settings
        lines = [f"whitening cross-check: {self.seeds} python-ins units, profile {s['profile']}, "
                 f"{len(s['headings_deg'])} runs × {s['duration_s']:.0f} s at {s['lat_deg']}° N, "
                 f"output σ {s['noise_mps']} m/s; {self.elapsed_s:.0f} s",
                 f"  white run-channels (χ² and lag-1 within limits): {self.white_share:.1%} of "
                 f"{self.run_channels} (target ≥ {WHITE_SHARE_TARGET:.0%}); χ² alone {self.chi2_share:.1%}, "
                 f"lag-1 alone {self.lag1_share:.1%}",
                 "  spread of the estimates, Monte-Carlo SD against the predicted standard error "
                 f"(target within ±{SPREAD_TOLERANCE:.0%}):"]
        for name, (sd, se, rel) in self.spread.items():
            lines.append(f"    {name:18s} MC SD {sd:.4g}  predicted SE {se:.4g}  {rel:+.1%}")
        for name, (med, p5, p95) in self.levels.items():
            lines.append(f"  estimated {name} level (× datasheet; units at {s.get('level', 1.0):g}): median {med:.3f}, "
                         f"5-95 % {p5:.3f}-{p95:.3f}")
        lines.append("  verdicts: " + ", ".join(f"{k} {v}" for k, v in sorted(self.verdicts.items())))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"seeds": self.seeds, "run_channels": self.run_channels, "white_share": self.white_share,
                "chi2_share": self.chi2_share, "lag1_share": self.lag1_share,
                "spread": {k: {"mc_sd": a, "predicted_se": b, "relative_gap": c}
                           for k, (a, b, c) in self.spread.items()},
                "verdicts": self.verdicts, "elapsed_s": self.elapsed_s, "settings": self.settings, "ok": self.ok,
                "levels": {k: {"median": a, "p5": b, "p95": c} for k, (a, b, c) in self.levels.items()}}


def _fitted_standard_errors(diagnoser, diag) -> dict:
    """Standard error of each parameter [reporting units] under the system the diagnosis
    fitted (its Gram at the estimated levels), by the same identifiability analysis."""
    from faultiso.model.identifiability import identifiability

    eng = diag.engine
    if eng.fit_gram is None:
        return dict(eng.analysis.standard_error)
    sens = diagnoser.sensitivity(diag.record.protocol, tuple(diag.data["fit"]["channels"]), diagnoser.profile)
    tol = dict(zip(eng.parameters, eng.tolerances, strict=True))
    bnd = dict(zip(eng.parameters, eng.bounds, strict=True))
    an = identifiability(sens, tol, 1.0, gram=eng.fit_gram, bounds=bnd, nuisances=eng.nuisances)
    return dict(an.standard_error)


def run(profile: str = "totem3000", seeds: int = 200, *, headings_deg=(0.0, 90.0, 180.0, 270.0),
        duration_s: float | None = None, step_s: float = 30.0, lat_deg: float = 52.0,
        noise_mps: float = 0.005, lsb_mps: float | None = None, imu_step_s: float = 0.5,
        first_seed: int = 1, level: float = 1.0,
        progress: Callable[[int, int], None] | None = None) -> WhiteningCheck:
    """Run the cross-check (see the module docstring).

    Parameters
    ----------
    profile : str — the profile whose ``[noise]`` datasheet is simulated and diagnosed with
    seeds : int — units simulated (issue 14 asks ≥ 200)
    headings_deg : sequence of float — one run per heading [deg]
    duration_s : float or None — run length [s]; default one Schuler period at ``lat_deg``
    step_s : float — output sample interval [s]
    lat_deg : float — station latitude [deg]
    noise_mps : float — white output noise σ on vn, ve [m/s]
    lsb_mps : float or None — bus LSB [m/s]; default a 16-bit word over ±64 m/s
    imu_step_s : float — python-ins IMU step at rest [s]
    first_seed : int — seed of the first unit; unit i has seed first_seed + i
    level : float — the units' process noises × the datasheet [-] (every random walk and
        turn-on repeatability; the pulse quanta stay): below 1, a fleet quieter than its
        datasheet, whose levels the diagnosis must estimate (faultiso.estimate.noise_levels)
        for the predicted spread to hold
    """
    from faultiso.constants import schuler_period_s
    from faultiso.protocol import Protocol
    from faultiso.sim.error_budget import SensorErrorBudget, budget_rng, draw_budget
    from faultiso.sim.imperfections import WORD16_VELOCITY_LSB_MPS, Imperfections, apply_imperfections
    from faultiso.sim.pyins_harness import HarnessConfig, PreparedRun
    from faultiso.units import DEG
    from faultiso.verdict.diagnosis import Diagnoser

    t0 = time.perf_counter()
    diagnoser = Diagnoser(profile)
    prof = diagnoser.profile
    if prof.noise is None:
        raise ValueError(f"profile {prof.name!r} has no [noise] datasheet: nothing to cross-check. "
                         "Give a profile with a [noise] table (docs/profiles.md).")
    if duration_s is None:
        duration_s = schuler_period_s(lat_deg * DEG)
    lsb = WORD16_VELOCITY_LSB_MPS if lsb_mps is None else lsb_mps
    protocol = Protocol.plan(headings_deg, duration_s=duration_s, step_s=step_s, lat_deg=lat_deg,
                             mechanization=prof.mechanization)
    config = HarnessConfig(imu_step_s=imu_step_s)
    prepared = [PreparedRun(protocol, k, config) for k in range(len(protocol.runs))]
    budget = SensorErrorBudget.from_datasheet(prof.noise)
    if level != 1.0:
        scaled = ("gyro_arw_deg_rth", "accel_vrw_ug_rthz", "gyro_rrw_deg_h_rth", "accel_bias_walk_ug_rth",
                  "gyro_turn_on_deg_h", "accel_turn_on_ug")
        budget = dataclasses.replace(budget, **{k: getattr(budget, k) * level for k in scaled})
    zeros = np.zeros(9)  # every constant parameter zero: only the process noises
    checks, verdicts = [], {}
    estimates: dict[str, list] = {}
    errors: dict[str, list] = {}
    level_draws: dict[str, list] = {}
    for i in range(seeds):
        seed = first_seed + i
        draw = draw_budget(budget, protocol.run_ids, budget_rng(seed))
        frames = [p.frame(p.integrate(zeros, errors=draw.run_errors(p.run.run_id)), unit_id=f"W-{seed:05d}",
                          attitude=False) for p in prepared]
        df = pd.concat(frames, ignore_index=True).drop(columns=["north_m", "east_m"])
        df = apply_imperfections(df, Imperfections(noise_mps=noise_mps, quantization_mps=lsb),
                                 np.random.default_rng(seed))
        diag = diagnoser.diagnose(df)
        verdicts[diag.verdict] = verdicts.get(diag.verdict, 0) + 1
        est = diag.fit.get("process_noise_levels")
        if est:
            for k in ("gyro", "accel"):
                level_draws.setdefault(k, []).append(float(est[k]))
        q = diag.engine.quality
        if q is not None:
            checks.extend(q.per_run_channel)
        # The standard errors of the system fitted: at the estimated process-noise levels
        # (the diagnosis's analysis of what the protocol identifies is at the datasheet's).
        fitted = _fitted_standard_errors(diagnoser, diag)
        for name, p in diag.data["parameters"].items():
            if p["estimate"] is not None:
                estimates.setdefault(name, []).append(p["estimate"])
                se = fitted.get(name)
                if se is not None and math.isfinite(se):
                    errors.setdefault(name, []).append(se)
        if progress is not None:
            progress(i + 1, seeds)
    spread = {}
    for name, xs in estimates.items():
        if len(xs) >= max(10, seeds // 2) and name in errors:
            sd = float(np.std(xs, ddof=1))
            se = float(statistics.median(errors[name]))
            spread[name] = (sd, se, sd / se - 1.0)
    n = len(checks)
    return WhiteningCheck(
        seeds=seeds, run_channels=n,
        white_share=sum(c.ok for c in checks) / n if n else float("nan"),
        chi2_share=sum(c.chi2_ratio <= c.chi2_limit for c in checks) / n if n else float("nan"),
        lag1_share=sum(c.lag1 is None or c.lag1 <= c.lag1_limit for c in checks) / n if n else float("nan"),
        spread=spread, verdicts=verdicts, elapsed_s=time.perf_counter() - t0,
        settings={"profile": prof.name, "headings_deg": list(map(float, headings_deg)), "duration_s": duration_s,
                  "step_s": step_s, "lat_deg": lat_deg, "noise_mps": noise_mps, "lsb_mps": lsb,
                  "imu_step_s": imu_step_s, "first_seed": first_seed, "level": level},
        levels={k: (float(np.median(v)), float(np.percentile(v, 5)), float(np.percentile(v, 95)))
                for k, v in level_draws.items()})
