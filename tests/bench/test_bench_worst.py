"""``faultiso bench worst``: the shapes are what they say, and a run renders on the page."""

from __future__ import annotations

import json

import numpy as np
import pytest

from faultiso.bench import worst as wst
from faultiso.bench.page import render_page


def test_turning_shape_has_a_jittered_time_base_and_a_measured_turn():
    record, df = wst.make_shape("turns_jitter_5k", seed=3)
    assert len(df) == 5000
    run = record.protocol.runs[0]
    assert run.track is not None
    step = np.diff(run.time_s)
    # Jittered: the steps spread over ±JITTER of the nominal step, almost all of them distinct.
    assert step.min() < 0.7 * np.median(step) and step.max() > 1.3 * np.median(step)
    assert len(np.unique(np.round(step, 9))) > 0.95 * len(step)
    # A 180° turn at TURN_RATE_DEG_S, recorded sample by sample.
    heading = run.track.heading_deg
    assert heading[-1] - heading[0] == pytest.approx(180.0)
    rate = np.diff(heading) / np.diff(run.track.time_s)
    assert rate.max() == pytest.approx(wst.TURN_RATE_DEG_S, rel=1e-6)


def test_level_shape_is_the_issue_case():
    record, df = wst.make_shape("level_75N_1s", seed=0)
    assert len(df) == 5308 and record.protocol.lat_deg == pytest.approx(75.0)
    assert all(np.all(np.diff(r.time_s) == 1.0) and r.track is None for r in record.protocol.runs)


def test_a_short_run_renders_on_the_page():
    raw = wst.run_worst(("turns_jitter_5k",), repeat=1, fresh_process=False)
    json.dumps(raw, allow_nan=False)
    (row,) = raw["rows"]
    assert row["samples"] == 5000 and row["limit_s"] == 1.0 and sum(row["verdicts"].values()) == 1
    assert row["wall_max_s"] > 0 and row["cpu_max_s"] > 0 and row["met"] == (row["wall_max_s"] <= 1.0)
    raw = {**raw, "command": "faultiso bench worst --json docs/benchmarks/worst.json",
           "json_path": "docs/benchmarks/worst.json"}
    page = render_page(None, None, worst_raw=raw)
    assert "## Worst-case record shapes" in page and wst.render(raw, markdown=True) in page
    assert "faultiso bench page - - --worst docs/benchmarks/worst.json" in page


def test_an_unknown_shape_says_which_exist():
    with pytest.raises(ValueError, match="level_75N_1s"):
        wst.make_shape("level_80N")
