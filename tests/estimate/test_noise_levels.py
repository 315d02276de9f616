"""REML levels of the process noises (faultiso.estimate.noise_levels; issue 14 §1).

Reference: python-ins 1.0.1 units simulated with the totem3000 datasheet's noises, their
gyro terms (ARW, rate random walk, turn-on repeatability) scaled by a known level; the
estimate must follow the level the unit was simulated with, never the model's own world.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import faultiso
from faultiso.estimate.noise_levels import estimate_levels
from faultiso.model.sensitivity import sensitivity_matrix
from faultiso.model.stochastic import ProcessNoise, whiten
from faultiso.protocol import Protocol
from faultiso.verdict.diagnosis import Diagnoser

PROTOCOL = Protocol.plan(duration_s=5060.0, step_s=30.0, lat_deg=45.0)


def _unit(gyro_level: float, seed: int):
    """A healthy python-ins unit (no constant error) with the datasheet's noises, gyro × level."""
    from faultiso.sim.error_budget import SensorErrorBudget
    from faultiso.sim.imperfections import WORD16_VELOCITY_LSB_MPS, Imperfections
    from faultiso.sim.simulate import simulate

    base = SensorErrorBudget.from_datasheet(faultiso.load_profile("totem3000").noise)
    budget = dataclasses.replace(base, gyro_arw_deg_rth=base.gyro_arw_deg_rth * gyro_level,
                                 gyro_rrw_deg_h_rth=base.gyro_rrw_deg_h_rth * gyro_level,
                                 gyro_turn_on_deg_h=base.gyro_turn_on_deg_h * gyro_level)
    return simulate(PROTOCOL, {}, engine="pyins", seed=seed, budget=budget, attitude=False,
                    imperfections=Imperfections(noise_mps=0.002, quantization_mps=WORD16_VELOCITY_LSB_MPS),
                    system="TOTEM-3000").record


@pytest.fixture(scope="module")
def units():
    return {level: [_unit(level, seed) for seed in (1, 2)] for level in (0.5, 1.0, 1.5)}


def test_the_gyro_level_follows_the_unit(units):
    d = Diagnoser("totem3000")
    got = {level: [d.diagnose(df).fit["process_noise_levels"] for df in dfs] for level, dfs in units.items()}
    for level, fits in got.items():
        for f in fits:
            assert f["method"] == "REML" and f["level_range"] == [0.5, 2.0]
            assert 0.5 <= f["gyro"] <= 2.0 and 0.5 <= f["accel"] <= 2.0
            # Within 20 % of the level simulated (0.5 is the range's end: at or just above it).
            assert f["gyro"] == pytest.approx(level, rel=0.2), (level, f)
            # Away from the datasheet, the likelihood-ratio test rejects its levels.
            if level != 1.0:
                assert f["significant"] and f["reml_gain"] >= 5.99 and f["estimate"][0] == f["gyro"]
    assert max(f["gyro"] for f in got[0.5]) < min(f["gyro"] for f in got[1.0]) < min(f["gyro"] for f in got[1.5])


def test_a_quieter_unit_gets_narrower_intervals(units):
    """The point of the estimate: at 0.5 × the datasheet, the gyro intervals are narrower than
    at the datasheet's levels pinned (level_range = [1, 1])."""
    prof = faultiso.load_profile("totem3000")
    pinned = dataclasses.replace(prof, noise=dataclasses.replace(prof.noise, level_range=(1.0, 1.0)))
    df = units[0.5][0]
    est, fixed = Diagnoser(prof).diagnose(df), Diagnoser(pinned).diagnose(df)
    assert fixed.fit["process_noise_levels"] is None
    for p in ("gyro_drift_x", "gyro_drift_y"):
        w_est = np.diff(est.data["parameters"][p]["interval"])[0]
        w_fixed = np.diff(fixed.data["parameters"][p]["interval"])[0]
        assert w_est < 0.9 * w_fixed, (p, w_est, w_fixed)


def test_a_bus_glitch_does_not_move_the_levels(units):
    """Glitches are screened before the whitening and the estimate (running-median screen)."""
    d = Diagnoser("totem3000")
    df = units[1.0][0]
    clean = d.diagnose(df).fit["process_noise_levels"]
    spiked = df.copy()
    rows = spiked.index[[40, 300, 520]]
    spiked.loc[rows, "vn_mps"] += 0.5                     # three 0.5 m/s spikes on the bus [m/s]
    got = d.diagnose(spiked).fit["process_noise_levels"]
    assert got["gyro"] == pytest.approx(clean["gyro"], rel=0.05)
    assert got["accel"] == pytest.approx(clean["accel"], rel=0.1)


def test_a_glitch_at_a_runs_first_or_last_sample_is_screened(units):
    """A spike on the first or the last sample of a run is screened like any other (the
    running median's ends are carried along the end's median step, not padded with the edge
    sample, which made it its own median): the levels stay the clean record's and the rows
    are outliers.  Before, one -7.35 m/s spike at a run's start drove a white-noise record's
    levels to 1.41 × the datasheet (datasets/benchmark B-0123)."""
    d = Diagnoser("totem3000")
    df = units[1.0][0]
    clean = d.diagnose(df)
    spiked = df.copy()
    first = spiked.index[spiked["run_id"] == spiked["run_id"].iloc[0]][0]
    last = spiked.index[spiked["run_id"] == spiked["run_id"].iloc[-1]][-1]
    spiked.loc[first, "vn_mps"] -= 7.0                   # bus glitches at a run's ends [m/s]
    spiked.loc[last, "ve_mps"] += 3.0
    got = d.diagnose(spiked)
    levels, clean_levels = got.fit["process_noise_levels"], clean.fit["process_noise_levels"]
    assert levels["gyro"] == pytest.approx(clean_levels["gyro"], rel=0.05)
    assert levels["accel"] == pytest.approx(clean_levels["accel"], rel=0.1)
    assert levels["reml_gain"] == pytest.approx(clean_levels["reml_gain"], abs=1.0)
    assert got.fit["outliers"] >= clean.fit["outliers"] + 2 and not got.fit["misfit"]
    assert got.verdict == clean.verdict


def _system(seed=0):
    prof = faultiso.load_profile("totem3000")
    sens = sensitivity_matrix(PROTOCOL, tuple(prof.tolerances), ("vn", "ve"))
    tol = np.array([prof.tolerances[p] for p in sens.parameters]) * np.array(
        [1e-6 * 9.80665] * 3 + [np.pi / 180 / 3600] * 3 + [1e-3] * 3)
    rng = np.random.default_rng(seed)
    y = sens.matrix @ (tol * rng.uniform(-0.5, 0.5, len(tol))) + rng.normal(0.0, 0.002, len(sens.row_run))
    return sens, np.column_stack([sens.matrix * tol[None, :], y]), np.full(len(y), 0.002**2)


def test_the_pass_returned_is_the_one_at_the_estimate():
    sens, cols, r_var = _system()
    noise = ProcessNoise.from_datasheet(faultiso.load_profile("totem3000").noise)
    levels, w, w_sheet = estimate_levels(sens, cols, r_var, noise, (0.5, 2.0))
    assert 0.5 <= levels.gyro <= 2.0 and 0.5 <= levels.accel <= 2.0 and levels.reml_gain >= 0.0
    assert levels.process_noise == noise.scaled(gyro=levels.gyro, accel=levels.accel)
    again = whiten(sens, cols, r_var, levels.process_noise)
    np.testing.assert_allclose(w_sheet.columns, whiten(sens, cols, r_var, noise).columns, rtol=1e-9, atol=1e-12)
    # (the kernel may have switched from Python to compiled between the passes: rounding)
    np.testing.assert_allclose(w.columns, again.columns, rtol=1e-9, atol=1e-12)
    assert levels.evaluations <= 6
    # The outputs here are white noise only: the likelihood wants no process noise, and the
    # gyro level goes to the range's lower end.
    assert "gyro" in levels.at_bound and levels.gyro == pytest.approx(0.5)


def test_a_range_of_one_point_is_the_datasheet_and_a_bad_range_is_refused():
    sens, cols, r_var = _system()
    noise = ProcessNoise.from_datasheet(faultiso.load_profile("totem3000").noise)
    levels, w, w_sheet = estimate_levels(sens, cols, r_var, noise, (1.0, 1.0))
    assert (levels.gyro, levels.accel, levels.evaluations) == (1.0, 1.0, 1)
    np.testing.assert_allclose(w.columns, whiten(sens, cols, r_var, noise).columns, rtol=1e-9, atol=1e-12)
    assert w_sheet is w
    # Rows left out of the likelihood (quantisation-dominated run-channels): none left, no estimate.
    none, w2, _ = estimate_levels(sens, cols, r_var, noise, (0.5, 2.0), likelihood_rows=np.zeros(len(cols), bool))
    assert none is None
    np.testing.assert_allclose(w2.columns, whiten(sens, cols, r_var, noise).columns, rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match=r"'level_range' of estimate_levels must be two numbers 0 < low <= high"):
        estimate_levels(sens, cols, r_var, noise, (2.0, 0.5))
