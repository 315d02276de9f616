"""The verdict under the coloured-noise likelihood (issue 14 §1): real units' process noise,
the FAIL precedence over a misfit, and the two logic defects the issue reports.

Records: python-ins (pyins 1.0.1) units with the totem3000 profile's noise datasheet drawn
by faultiso.sim.error_budget (seeded), and linear-model records where the test needs an
exact construction (a deviation the model does not produce, a cancelling pair).
"""

from __future__ import annotations

import numpy as np
import pytest
from profile_helpers import white_profile
from verdict_records import make_record

import faultiso
from faultiso.protocol import Protocol
from faultiso.verdict.diagnosis import Diagnoser


@pytest.fixture(scope="module")
def coloured():
    return Diagnoser("totem3000")


@pytest.fixture(scope="module")
def noisy_units():
    """Healthy python-ins units (every constant parameter within 0.4 tolerance) with the
    profile's process noises, and one with a dead gyro (gyro X drift at 15 tolerances)."""
    from faultiso.sim.error_budget import SensorErrorBudget
    from faultiso.sim.imperfections import WORD16_VELOCITY_LSB_MPS, Imperfections
    from faultiso.sim.simulate import simulate

    prof = faultiso.load_profile("totem3000")
    budget = SensorErrorBudget.from_datasheet(prof.noise)
    protocol = Protocol.plan(duration_s=5060.0, step_s=30.0, lat_deg=52.0)
    rng = np.random.default_rng(14)
    out = []
    for k in range(4):
        values = {n: float(rng.uniform(-0.4, 0.4)) * t for n, t in prof.tolerances.items()}
        if k == 3:
            values["gyro_drift_x"] = 15 * prof.tolerances["gyro_drift_x"]
        sim = simulate(protocol, values, engine="pyins", seed=100 + k, budget=budget, attitude=False,
                       imperfections=Imperfections(noise_mps=0.005, quantization_mps=WORD16_VELOCITY_LSB_MPS),
                       unit_id=f"C-{k}", system="TOTEM-3000")
        out.append(sim.record)
    return out


@pytest.mark.slow
def test_healthy_units_with_process_noise_never_fail(coloured, noisy_units):
    """The coloured likelihood explains a real unit's random walks: no FAIL, no misfit, the
    noise model reported in fit (issue 14 §1); the white-noise model FAILs at least one of
    them — the false alarms the issue measured."""
    white = Diagnoser(white_profile())
    white_fails = 0
    for df in noisy_units[:3]:
        d = coloured.diagnose(df)
        assert d.verdict in ("PASS", "INCONCLUSIVE"), d.summary()
        assert d.fit["misfit"] is False
        assert d.fit["noise_model"] == "coloured"
        # The levels are the REML estimate (the units were drawn at the datasheet's): the
        # process noise reported is the datasheet's × the estimated level.
        levels = d.fit["process_noise_levels"]
        assert levels["method"] == "REML" and 0.7 <= levels["gyro"] <= 1.3 and "gyro" not in levels["at_bound"]
        assert d.fit["process_noise"]["gyro_arw_deg_rth"] == pytest.approx(0.002 * levels["gyro"])
        assert d.fit["process_noise"]["accel_vrw_ug_rthz"] == pytest.approx(10.0 * levels["accel"])
        white_fails += white.diagnose(df).verdict == "FAIL"
    assert white_fails >= 1


@pytest.mark.slow
def test_a_dead_gyro_still_fails_under_coloured_noise(coloured, noisy_units):
    d = coloured.diagnose(noisy_units[3])
    assert d.verdict == "FAIL"
    assert d.findings[0]["candidates"] == ["gyro_drift_x"] and d.findings[0]["substantiated"]


def test_fail_needs_a_finding_the_intervals_do_not_contradict():
    """Issue 14, defect 1: a FAIL whose only finding is a fidelity group certified as its
    combination is INCONCLUSIVE.  An accelerometer Y bias of +3 tolerances cancelled by a
    roll error of −3 tolerances (their combination ≈ 0) with little noise on the linear
    model: the tolerance test rejects through the pair's sub-fidelity Earth-rate signature,
    which the model cannot be trusted to resolve (column-normalised singular value < 0.01).
    The same on B-0351 of the benchmark (python-ins 1.0.1: accelerometer Y bias 2.5
    tolerances, roll −0.7, two Schuler periods), which used to FAIL."""
    from pathlib import Path

    d = Diagnoser(white_profile())
    bench = Path(__file__).resolve().parents[2] / "datasets" / "benchmark" / "records" / "B-0351.csv.gz"
    for diag in (d.diagnose(make_record({"accel_bias_y": 300.0, "roll_alignment": -0.3}, noise=0.001)),
                 d.diagnose(bench)):
        assert diag.fit["test_statistic"] > diag.fit["test_threshold"]     # the tolerance test rejects
        group = next(g for g in diag.groups if g["name"] == "accel_bias_y+roll_alignment")
        assert group["certified"] and group["column_normalized_sv"] < 0.01
        assert diag.findings and all(not f["substantiated"] for f in diag.findings)
        assert diag.verdict == "INCONCLUSIVE"
        assert any("no parameter is shown out of tolerance" in n for n in diag.notes)


def _check_findings_agree_with_tables(diag):
    """Each finding's numbers are the tables': a single candidate's value is its estimate in
    the parameter table, or, where the table has none, is quoted as what it takes *alone*;
    a group's combination is the group table's estimate."""
    from faultiso.verdict.diagnosis import _fmt

    checked = 0
    for f in diag.findings:
        names = f["candidates"]
        if len(names) == 1:
            p = diag.data["parameters"][names[0]]
            if p["estimate"] is None:
                assert "explains the deviation alone at" in f["message"], f["message"]
                assert "no estimate in the parameter table" in f["message"]
            else:
                assert _fmt(p["estimate"], p["unit"]) in f["message"], (f["message"], p["estimate"])
            checked += 1
        elif f["groups"] and "combination is" in f["message"]:
            g = next(g for g in diag.groups if g["name"] in f["groups"])
            assert f"combination is {abs(g['estimate']):.1f} tolerance units" in f["message"]
            checked += 1
    return checked


def test_a_finding_never_quotes_an_estimate_the_table_does_not_have(coloured):
    """Issue 14, defect 2: findings and tables agree (see _check_findings_agree_with_tables),
    on FAILs of single parameters, of groups, and of a parameter that only the white-noise
    model sees (gyro Z drift on a T_s/4 test); the "alone" wording is checked directly on a
    candidate whose table estimate is removed."""
    from faultiso.verdict import diagnosis as dmod

    white = Diagnoser(white_profile())
    quarter = Protocol.plan(duration_s=1300.0, step_s=30.0, lat_deg=52.0)
    cases = [coloured.diagnose(make_record({"gyro_drift_z": 0.2}, noise=0.005)),
             coloured.diagnose(make_record({"gyro_drift_y": 0.05}, noise=0.005)),
             white.diagnose(make_record({"gyro_drift_z": 0.1}, noise=0.01, protocol=quarter)),
             white.diagnose(make_record({"accel_bias_x": 400.0}, noise=0.01))]
    assert [d.verdict for d in cases] == ["FAIL"] * 4
    assert sum(_check_findings_agree_with_tables(d) for d in cases) >= 4
    # The wording for a candidate without an estimate of its own (as a weakly observable
    # parameter released by isolation has): rebuild the third case's data without it.
    d = cases[2]
    params = {n: dict(p) for n, p in d.data["parameters"].items()}
    params["gyro_drift_z"]["estimate"] = None
    raw = d.engine.findings[0]
    text = dmod._finding_message(["gyro_drift_z"], raw, d.engine, d.groups, (), params)
    assert text.startswith("Gyro Z drift explains the deviation alone at +0.0997 deg/h (10.0× its tolerance")
    assert "no estimate in the parameter table" in text


def test_an_unmodelled_signal_within_the_misfit_dispersion_is_inconclusive(coloured):
    """FAIL no longer takes precedence over a misfit unconditionally: a gyro Y drift of
    10 tolerances in run r1 only (a broken turn-on, which no unit-level parameter models)
    makes the tolerance test reject, but the deviation is within the misfit's dispersion:
    INCONCLUSIVE, with the residual evidence in a note."""
    diag = coloured.diagnose(make_record({"gyro_drift_y@r1": 0.1}, seed=2, noise=0.005))
    assert diag.fit["misfit"] is True and diag.fit["dispersion"] > 1
    assert diag.fit["test_statistic"] > diag.fit["test_threshold"]
    assert diag.fit["test_statistic"] <= diag.fit["dispersion"] * diag.fit["test_threshold"]
    assert diag.verdict == "INCONCLUSIVE"
    assert any("dispersion" in n and "misfit" in n for n in diag.notes)


def test_a_dead_gyro_fails_despite_a_misfit(coloured):
    """…while a gyro far beyond tolerance (20 tolerances) still FAILs on a record with the
    same kind of unmodelled signal: its deviation exceeds even the dispersion-scaled
    threshold."""
    diag = coloured.diagnose(make_record({"gyro_drift_y": 0.2, "gyro_drift_x@r1": 0.1}, seed=2, noise=0.005))
    assert diag.fit["misfit"] is True
    assert diag.verdict == "FAIL"
    assert diag.fit["test_statistic"] > diag.fit["dispersion"] * diag.fit["test_threshold"]
    assert "gyro_drift_y" in diag.findings[0]["candidates"]
    assert any("dispersion" in n for n in diag.notes)


def test_entangled_parameters_are_certified_on_condition(coloured):
    """Under coloured noise a gyro X drift is dragged by the accelerometer X / pitch group's
    free direction (the tilt's Earth-rate coupling): its interval is taken on condition
    that the group is within tolerance, and the report says so."""
    diag = coloured.diagnose(make_record({"gyro_drift_x": 0.002}, noise=0.005))
    p = diag.data["parameters"]["gyro_drift_x"]
    assert p["certified_assuming"] == ["accel_bias_x+pitch_alignment"]
    lo, hi = p["interval"]
    assert lo <= p["estimate"] <= hi
    assert any(n.startswith("Gyro X drift") and "on condition that Accelerometer X bias and Pitch leveling "
               "error are within tolerance" in n for n in diag.notes)
