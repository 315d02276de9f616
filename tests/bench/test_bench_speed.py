"""Tests of the speed-benchmark machinery (faultiso.bench.speed): correctness only, never a time."""

from __future__ import annotations

import json

import numpy as np
import pytest

from faultiso.bench.speed import (
    STAGES,
    DppRoute,
    StageClock,
    bench_size,
    direct_clarabel,
    gram_ls_clarabel,
    make_record,
    naive_cvxpy,
    render,
    run_speed,
)
from faultiso.verdict.profiles import load_profile


def test_make_record_has_the_asked_rows():
    rec = make_record(170)
    assert rec.observations(("vn", "ve")).size == 170
    assert len(rec.protocol.runs) == 4
    with pytest.raises(ValueError, match="'rows' parameter of make_record must be an even number"):
        make_record(171)


def test_stage_clock_restores_the_engine():
    import faultiso.estimate.engine as eng
    import faultiso.model.sensitivity as sens

    before = (eng.fit, eng.profile_intervals, sens.sensitivity_matrix)
    with StageClock():
        assert eng.fit is not before[0]
    assert (eng.fit, eng.profile_intervals, sens.sensitivity_matrix) == before


def test_the_four_huber_routes_agree():
    """Naive cvxpy, DPP, direct Clarabel and faultiso's Gram route solve one program."""
    from faultiso.estimate.problem import fit
    from faultiso.estimate.system import RobustSystem

    rng = np.random.default_rng(3)
    a = rng.normal(size=(120, 4)) * 5
    y = a @ np.array([2.0, -0.5, 0.3, 0.0]) + rng.normal(size=120)
    y[::17] += 40.0                      # outliers the Huber loss must discount
    lo, hi = -np.full(4, 20.0), np.full(4, 20.0)
    ref = naive_cvxpy(a, y, 3.0, lo, hi)
    assert DppRoute(a, y, 3.0, lo, hi).solve() == pytest.approx(ref, rel=1e-6)
    assert direct_clarabel(a, y, 3.0, lo, hi) == pytest.approx(ref, rel=1e-6)
    assert fit(RobustSystem(a, y, 3.0), lo, hi, l1_weight=4.0).value == pytest.approx(ref, rel=1e-6)
    # The Gram-form LS program has no robust loss: its optimum is not below the Huber one's.
    assert gram_ls_clarabel(a.T @ a, a.T @ y, float(y @ y), lo, hi) >= ref


def test_bench_size_and_rendering():
    res = bench_size(170, load_profile("totem3000"), repeat=3, budget_s=0.01).to_dict()
    assert res["rows"] == 170 and res["verdict"] == "FAIL"
    assert set(res["stages"]) == set(STAGES)
    assert res["diagnosis"]["reps"] >= 3
    total = res["diagnosis"]["median_s"]
    assert all(v["median_s"] <= total * 1.5 + 1e-3 for v in res["stages"].values())
    assert "naive cvxpy (rebuilt each time)" in res["routes"]
    result = {"machine": "test", "date": "today", "profile": "totem3000", "sizes": [res], "audit": None,
              "audit_inputs": None}
    json.dumps(result, allow_nan=False)
    text = render(result)
    assert "full diagnosis" in text and "naive cvxpy" in text and "not measured" in text
    assert "| stage | 170 rows |" in render(result, markdown=True)


def test_run_speed_without_routes_or_audit(monkeypatch):
    import faultiso.bench.speed as sp

    monkeypatch.setattr(sp, "bench_size", lambda rows, prof, repeat, budget_s: sp.SizeResult(
        rows, rows // 2, "PASS", sp.Timing("d", (0.1, 0.1, 0.1)), {s: sp.Timing(s, (0.0,)) for s in STAGES},
        {}, {}, []))
    r = run_speed((170,), audit_inputs="no/such/file")
    assert r["audit"].startswith("n/a")
    assert "targets" in render(r)
