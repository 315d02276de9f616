"""``faultiso.bench.realistic``: the figures of the realistic set by protocol (issue 14 §5).

The outcomes are written out by hand in the shape of ``faultiso bench accuracy --json``
(faultiso.bench.accuracy.evaluate_record), so that every count below is known."""

from __future__ import annotations

import pytest

from faultiso.bench import realistic as rea
from faultiso.bench.page import render_page


def _outcome(file, protocol, kind, verdict, *, fault=None, detectable=True, named=(), elapsed=1.0, length="long",
             undetermined=(), groups=()):
    faults = {} if fault is None else {fault: {"detectable": detectable, "tol_units": 2.5}}
    return {"file": file, "protocol": protocol, "kind": kind, "faults": list(faults), "condition": [length, 0.0, False],
            "analysis": {"faults": faults, "groups": [], "unobservable": []},
            "methods": {"faultiso": {"verdict": verdict, "findings": [{"candidates": list(named), "ambiguous": False}]
                                     if named else [], "elapsed_s": elapsed, "misfit": False,
                                     "undetermined": list(undetermined), "groups": list(groups)}},
            "lat_deg": 41.0}


RAW = {"schema": "faultiso.bench.accuracy/1", "dataset": "datasets/benchmark/realistic", "profile": "totem3000",
       "methods": ["faultiso"], "records": 8, "workers": 1, "elapsed_s": 9.0, "machine": "test", "date": "today",
       "load_before": [1.25, 2.0, 3.0], "load_after": [1.5, 2.0, 3.0],
       "outcomes": [
           _outcome("R-1", "level", "healthy", "PASS", elapsed=1.0),
           _outcome("R-2", "turning", "healthy", "FAIL", named=("gyro_drift_z",), elapsed=2.0),
           _outcome("R-3", "level", "healthy", "INCONCLUSIVE", elapsed=3.0, undetermined=("gyro_drift_x",),
                    groups=({"name": "g", "members": ["accel_bias_y", "roll_alignment"], "certified": False},
                            {"name": "h", "members": ["accel_bias_x", "pitch_alignment"], "certified": True})),
           _outcome("R-4", "level_2ts", "healthy", "PASS", elapsed=4.0, length="2 T_s"),
           _outcome("R-5", "level", "single", "FAIL", fault="gyro_drift_x", named=("gyro_drift_x",), elapsed=5.0),
           _outcome("R-6", "turning", "single", "FAIL", fault="gyro_drift_y", named=("heading_alignment",)),
           _outcome("R-7", "level", "single", "PASS", fault="accel_bias_y", detectable=False),
           _outcome("R-8", "level_2ts", "single", "PASS", fault="gyro_drift_x", length="2 T_s"),
       ]}


def test_figures_by_protocol_and_targets():
    s = rea.summarize(RAW)
    assert list(s["protocols"]) == ["level", "turning", "level_2ts"]
    o = s["overall"]
    assert o["false_alarm"] == (0.25, 1, 4) and o["healthy_pass"] == (0.5, 2, 4)
    assert o["inconclusive"] == (0.125, 1, 8) and o["missed"] == (0.5, 2, 4)
    assert o["isolation"] == (1 / 3, 1, 3)  # R-5 isolated; R-6 named the wrong one; R-8 PASSed; R-7 not detectable
    assert s["one_period"]["healthy_pass"] == (1 / 3, 1, 3)  # R-4 (two periods) left out
    assert s["protocols"]["level"]["time_s"]["max"] == 5.0 and s["protocols"]["level"]["time_s"]["p50"] == 2.0  # 1, 1, 3, 5 s
    assert [t["status"] for t in s["targets"]] == ["MISS", "MISS", "MISS"]
    f = s["failing"]
    assert [r["file"] for r in f["healthy_fail"]] == ["R-2"]
    assert [r["file"] for r in f["not_isolated"]] == ["R-6", "R-8"]
    assert [r["file"] for r in f["missed"]] == ["R-7", "R-8"]


def test_page_section_lists_the_failing_records():
    page = render_page(None, None, realistic_raw=RAW)
    assert "## Accuracy on a real unit's error budget" in page and "--realistic docs/benchmarks/realistic.json.gz" in page
    assert "9 s in all; load average (1/5/15 min) before 1.2 / 2.0 / 3.0, after 1.5 / 2.0 / 3.0" in page
    assert "| false alarm (healthy FAIL) | 0.0 % (0/2) | 100.0 % (1/1) | 0.0 % (0/1) |" in page
    assert "- `R-2` (turning, 41° N): FAIL naming gyro_drift_z" in page
    assert ("- `R-3` (level, 41° N): INCONCLUSIVE — interval across the tolerance: gyro_drift_x; group "
            "accel_bias_y + roll_alignment not certified") in page
    assert "- `R-7` (level, 41° N, faults accel_bias_y): PASS — not detectable" in page
    assert "- `R-8` (level_2ts, 41° N, faults gyro_drift_x): PASS — a detectable fault" in page


@pytest.mark.parametrize("raw, message", [
    ({**RAW, "methods": ["ols"]}, "needs a 'faultiso bench accuracy' result with the faultiso method"),
    ({**RAW, "outcomes": [{k: v for k, v in RAW["outcomes"][0].items() if k != "protocol"}]},
     "carry no 'protocol': it is not a result on datasets/benchmark/realistic"),
])
def test_a_result_of_another_set_is_refused(raw, message):
    with pytest.raises(ValueError, match=message):
        rea.summarize(raw)


def test_a_fault_a_nuisance_within_its_bound_can_imitate_is_not_detectable():
    """R-0039 of the shipped realistic set (python-ins, a 180° turn at 5 deg/s mid-run):
    accelerometer Y bias at −1.52 tolerance units.  The turn flips the bias's effect in the
    navigation frame, and a gyro Y misalignment toward Z within its 150 µrad bound tilts
    the platform by m × π ≈ 0.47 mrad in the turn: the two jumps look alike.  With the
    nuisance families in the model (the diagnosis's), the fault is not detectable; with the
    nine alone it is."""
    import json
    from pathlib import Path

    from faultiso.bench.accuracy import fault_analysis
    from faultiso.records import read_record
    from faultiso.verdict.profiles import load_profile

    root = Path(__file__).resolve().parents[2] / "datasets" / "benchmark" / "realistic"
    entry = next(r for r in json.loads((root / "truth.json").read_text())["records"]
                 if r["file"] == "records/R-0039.csv.gz")
    record = read_record(root / entry["file"])
    profile = load_profile("totem3000")
    with_nuisances = fault_analysis(entry, record, profile)["faults"]["accel_bias_y"]
    nine_only = fault_analysis(entry, record, profile.nine_only())["faults"]["accel_bias_y"]
    assert nine_only["detectable"] and "group" not in nine_only
    assert not with_nuisances["detectable"]
    assert with_nuisances["group"] == "accel_bias_y+roll_alignment"
    # The span counts the nuisance members at their bounds: more than the judged members give.
    assert with_nuisances["span_tol"] > abs(with_nuisances["combination_tol"]) + 0.5
