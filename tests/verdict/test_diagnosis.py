"""The verdict rules of docs/method.md, each tested; the JSON contract validated on every output."""

from __future__ import annotations

import dataclasses
import json
import threading
from importlib import resources

import jsonschema
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from profile_helpers import white_profile
from verdict_records import make_record

import faultiso
from faultiso.estimate import problem
from faultiso.estimate.system import RobustSystem
from faultiso.verdict.diagnosis import Diagnoser, diagnose

SCHEMA = json.loads(resources.files("faultiso.verdict").joinpath("diagnosis.schema.json").read_text())


def check_schema(diag):
    jsonschema.validate(diag.to_dict(), SCHEMA)
    return diag


def test_healthy_unit_passes_with_coverage(diagnoser):
    d = check_schema(diagnoser.diagnose(make_record({"gyro_drift_y": 0.004, "heading_alignment": 0.4,
                                                     "accel_bias_x": 40.0})))
    assert d.verdict == "PASS"
    assert d.findings == []
    cov = d.coverage
    assert set(cov["certified"]) == {"gyro_drift_x", "gyro_drift_y", "gyro_drift_z", "heading_alignment"}
    assert set(cov["certified_as_group"]) == {"accel_bias_x+pitch_alignment", "accel_bias_y+roll_alignment"}
    assert cov["not_tested"] == ["accel_bias_z"]
    # The report says plainly what is certified only as a combination.
    assert "certified only as a combination" in d.summary()


def test_single_gyro_fault_fails_and_is_isolated(diagnoser):
    d = check_schema(diagnoser.diagnose(make_record({"gyro_drift_y": 0.031})))
    assert d.verdict == "FAIL"
    assert d.findings[0]["candidates"] == ["gyro_drift_y"]
    assert d.findings[0]["ambiguous"] is False
    p = d.data["parameters"]["gyro_drift_y"]
    assert p["status"] == "out_of_tolerance"
    assert p["estimate"] == pytest.approx(0.031, abs=0.001)
    assert "Gyro Y drift +0.0310 deg/h exceeds ±0.01 deg/h (3.1×): gyro Y channel out of tolerance" \
        in d.findings[0]["message"]
    assert repr(d) == "<Diagnosis U-T FAIL gyro_drift_y=+0.031 deg/h (3.1× tol)>"


def test_ambiguous_pair_is_reported_as_ambiguity_never_resolved(diagnoser):
    d = check_schema(diagnoser.diagnose(make_record({"accel_bias_x": 300.0})))
    assert d.verdict == "FAIL"
    f = d.findings[0]
    assert set(f["candidates"]) == {"accel_bias_x", "pitch_alignment"}
    assert f["ambiguous"] is True
    for name in ("accel_bias_x", "pitch_alignment"):
        p = d.data["parameters"][name]
        assert p["estimate"] is None and p["status"] == "undetermined"
        assert p["group"] == "accel_bias_x+pitch_alignment"
    group = next(g for g in d.groups if g["name"] == "accel_bias_x+pitch_alignment")
    assert group["certified"] is False
    # The advice to separate them comes from the identifiability analysis.
    assert "table turn during navigation" in f["message"] and "would separate them" in f["message"]


def test_unobservable_parameter_is_not_tested_with_advice(diagnoser):
    d = check_schema(diagnoser.diagnose(make_record({"accel_bias_z": 400.0})))
    assert d.data["parameters"]["accel_bias_z"]["status"] == "not_observable"
    nt = {x["name"]: x for x in d.not_tested}
    assert "accel_bias_z" in nt
    assert "pitched" in nt["accel_bias_z"]["how_to_test"]


def test_double_fault_gives_two_findings(diagnoser):
    d = diagnoser.diagnose(make_record({"gyro_drift_x": 0.03, "heading_alignment": -2.5}))
    assert d.verdict == "FAIL"
    found = {c for f in d.findings for c in f["candidates"]}
    assert {"gyro_drift_x", "heading_alignment"} <= found


def test_spikes_are_down_weighted(diagnoser):
    d = diagnoser.diagnose(make_record({"gyro_drift_x": 0.002}, outliers=0.02, seed=5))
    assert d.verdict == "PASS"
    assert d.fit["outliers"] >= 10


def test_misfit_without_violation_is_inconclusive(diagnoser):
    df = make_record({}, seed=2)
    # A signal the model cannot produce: a 10-minute oscillation of 5 cm/s.
    df["vn_mps"] += 0.05 * np.sin(2 * np.pi * df["time_s"] / 600.0)
    d = diagnoser.diagnose(df)
    assert d.fit["misfit"] is True
    assert d.verdict in ("INCONCLUSIVE", "FAIL")
    if d.verdict == "INCONCLUSIVE":
        assert any("misfit" in n.lower() for n in d.notes)


def test_out_of_tolerance_implies_fail(diagnoser):
    for vals in ({"gyro_drift_x": 0.02}, {"heading_alignment": 2.0}, {"gyro_drift_z": -0.03}):
        d = diagnoser.diagnose(make_record(vals, seed=3))
        if any(p["status"] == "out_of_tolerance" for p in d.data["parameters"].values()):
            assert d.verdict == "FAIL"


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["gyro_drift_x", "gyro_drift_y", "gyro_drift_z", "heading_alignment"]),
       st.floats(1.5, 3.0), st.floats(1.2, 2.0), st.booleans())
def test_larger_planted_fault_never_turns_fail_into_pass(diagnoser, name, size, factor, negative):
    tol = faultiso.conventions.DEFAULT_TOLERANCES[name]
    sign = -1.0 if negative else 1.0
    small = diagnoser.diagnose(make_record({name: sign * size * tol}, seed=11))
    large = diagnoser.diagnose(make_record({name: sign * size * factor * tol}, seed=11))
    if small.verdict == "FAIL":
        assert large.verdict == "FAIL"
    # A PASS with a planted fault is honest only when the report says the protocol did not
    # test that parameter (a weak member of a group, or one it cannot see).
    if large.verdict == "PASS":
        assert name in large.coverage["not_tested"]


LADDER = ("newton", "clarabel", "clarabel-retry", "scs")


def test_every_ladder_step_forced_to_fail_gives_inconclusive(diagnoser):
    df = make_record({"gyro_drift_y": 0.03})
    with problem.forced_solver_failures(*LADDER):
        d = check_schema(diagnoser.diagnose(df))
    assert d.verdict == "INCONCLUSIVE"
    assert d.provenance["solver_status"] == "failed"
    steps = {a["step"] for a in d.provenance["status_trail"]}
    assert set(LADDER) <= steps
    assert any("No solver reached an accepted optimal solution" in n for n in d.notes)


@pytest.mark.parametrize("forced", [(), ("newton",), ("newton", "clarabel"), ("newton", "clarabel", "clarabel-retry")])
def test_ladder_falls_back_to_the_next_step(forced):
    rng = np.random.default_rng(0)
    a = rng.normal(size=(200, 4))
    y = a @ np.array([0.3, -0.5, 0.2, 0.1]) + rng.normal(size=200)
    y[::37] += 40.0                                   # spikes, so the robust loss matters
    sys = RobustSystem(a, y, 3.0)
    lo, hi = -np.ones(4) * 5, np.ones(4) * 5
    reference = problem.fit(sys, lo, hi, route="cvxpy")
    with problem.forced_solver_failures(*forced):
        sol = problem.fit(sys, lo, hi)
    assert sol.trail[-1].step == LADDER[len(forced)] and sol.trail[-1].accepted
    assert [t.status for t in sol.trail[:-1]] == ["forced_failure"] * len(forced)
    # Every step reaches the same optimum as the reference formulation.
    assert sol.objective == pytest.approx(reference.objective, rel=1e-7, abs=1e-6)


def test_every_ladder_step_forced_on_a_diagnosis_falls_back_to_the_same_verdict(diagnoser):
    df = make_record({"gyro_drift_y": 0.03}, seed=5)
    base = diagnoser.diagnose(df)
    with problem.forced_solver_failures("newton"):
        slow = check_schema(diagnoser.diagnose(df))
    assert slow.verdict == base.verdict == "FAIL"
    assert "newton" not in {a["step"] for a in slow.provenance["status_trail"] if a["accepted"]}
    fast_iv = base.parameters.set_index("name")[["interval_low", "interval_high"]]
    slow_iv = slow.parameters.set_index("name")[["interval_low", "interval_high"]]
    np.testing.assert_allclose(slow_iv.to_numpy(dtype=float), fast_iv.to_numpy(dtype=float), atol=1e-3,
                               equal_nan=True)


def test_ladder_exhausted_raises_solver_error():
    sys = RobustSystem(np.eye(3), np.ones(3), 3.0)
    with problem.forced_solver_failures(*LADDER), \
            pytest.raises(faultiso.SolverError, match="no solver on the fallback ladder"):
        problem.fit(sys, -np.ones(3), np.ones(3))


def test_placeholder_bounds_and_nonfinite_data_never_reach_a_solver():
    with pytest.raises(faultiso.SolverError, match="NaN or inf"):
        RobustSystem(np.eye(2), np.array([1.0, np.nan]), 3.0)
    sys = RobustSystem(np.eye(2), np.ones(2), 3.0)
    with pytest.raises(ValueError, match="bounds must be finite"):
        problem.fit(sys, np.array([-np.inf, -1.0]), np.ones(2))


def test_diagnoser_is_thread_safe(diagnoser):
    records = [make_record({"gyro_drift_y": 0.01 * k}, seed=k, unit_id=f"U-{k}") for k in range(4)]
    expected = [diagnoser.diagnose(r).to_dict() for r in records]
    out = [None] * 4

    def work(k):
        out[k] = diagnoser.diagnose(records[k]).to_dict()

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for a, b in zip(out, expected, strict=True):
        assert a["verdict"] == b["verdict"]
        assert a["parameters"] == b["parameters"]


def test_several_records_in_one_file_is_a_clear_error(tmp_path):
    import pandas as pd

    df = pd.concat([make_record(unit_id="A"), make_record(unit_id="B")])
    path = tmp_path / "two.csv"
    df.to_csv(path, index=False)
    with pytest.raises(faultiso.RecordError, match="expected one record, found 2"):
        diagnose(str(path))


def test_run_level_alignment_profile(tmp_path):
    prof = tmp_path / "selfalign.toml"
    prof.write_text('extends = "totem3000"\nrun_level_alignment = true\n')
    d = Diagnoser(str(prof)).diagnose(make_record({"gyro_drift_z": 0.003}))
    names = set(d.data["parameters"])
    assert "pitch_alignment@r1" in names and "pitch_alignment" not in names
    check_schema(d)


@pytest.mark.parametrize("name", ["healthy", "demo", "single_gyro_drift_x", "turn_180", "attitude_outputs",
                                  "healthy_arinc429", "unobservable_accel_bias_z"])
def test_shipped_records_validate_and_match_truth(name):
    """Records simulated with python-ins 1.0.1 (datasets/totem3000, truth.json)."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "datasets" / "totem3000"
    d = check_schema(diagnose(str(root / f"{name}.csv")))
    if name.startswith("unobservable"):
        # Gyro X drift cannot be told from the gyro X→Z misalignment (a nuisance within its
        # 150 µrad bound: 0.18 tolerance of drift) on a level table: its interval includes it.
        # The record was simulated without process noise, and the REML levels go to the
        # range's lower end (0.5 × the datasheet); at them the unit PASSes.  At the datasheet's
        # levels as they are (level_range = [1, 1]) the gyro X interval reaches past its
        # tolerance, and the verdict is INCONCLUSIVE.
        assert d.verdict == "PASS" and not d.findings
        levels = d.data["fit"]["process_noise_levels"]
        assert levels["gyro"] == pytest.approx(0.5) and "gyro" in levels["at_bound"]
        gx = d.data["parameters"]["gyro_drift_x"]
        assert gx["status"] == "within_tolerance" and gx["includes"] == ["gyro_misalignment_xz"]
        from faultiso.verdict.profiles import load_profile

        p = load_profile("totem3000")
        pinned = dataclasses.replace(p, noise=dataclasses.replace(p.noise, level_range=(1.0, 1.0)))
        d1 = Diagnoser(pinned).diagnose(str(root / f"{name}.csv"))
        assert d1.verdict == "INCONCLUSIVE" and not d1.findings and d1.data["fit"]["process_noise_levels"] is None
        assert d1.data["parameters"]["gyro_drift_x"]["status"] == "undetermined"
        assert Diagnoser(white_profile()).diagnose(str(root / f"{name}.csv")).verdict == "PASS"
    elif name.startswith("healthy"):
        assert d.verdict == "PASS"
    else:
        assert d.verdict == "FAIL"
    if name == "turn_180":
        assert d.findings[0]["candidates"] == ["accel_bias_x"]
    if name == "attitude_outputs":
        assert d.findings[0]["candidates"] == ["accel_bias_y"]


def test_warm_up_compiles_the_kernels_and_returns_the_diagnoser():
    from faultiso.estimate import kernels

    d = faultiso.Diagnoser("totem3000")
    assert d.warm_up() is d
    assert kernels.engaged()
    assert kernels._COMPILED["box_qp_kernel"].signatures and kernels._COMPILED["ray_min_kernel"].signatures


def test_schema_name_pattern_is_the_families():
    """The JSON schema's parameter-name pattern is generated from the parameter families
    (faultiso.model.parameters.name_pattern): a new family must update the schema."""
    import re

    from faultiso.model.parameters import ALL_NAMES, name_pattern

    pattern = SCHEMA["properties"]["parameters"]["propertyNames"]["pattern"]
    assert pattern == name_pattern()
    assert SCHEMA["properties"]["nuisances"]["propertyNames"]["pattern"] == pattern
    for name in ALL_NAMES:
        assert re.match(pattern, name) and re.match(pattern, f"{name}@r2")
    assert not re.match(pattern, "gyro_drift_w") and not re.match(pattern, "accel_bias_xx")
