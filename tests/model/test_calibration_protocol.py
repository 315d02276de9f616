"""Protocol files and the shipped system-level calibration protocol (issue 14 §3).

Reference: the linear model's identifiability of datasets/calibration/calibration16.toml,
cross-checked against python-ins in tests/sim/test_families_pyins.py for the families'
columns and the finite-rate moves.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from faultiso.model.family_report import family_contributions
from faultiso.model.identifiability import identifiability
from faultiso.model.sensitivity import sensitivity_matrix
from faultiso.protocol_file import read_protocol_file as load_protocol_file
from faultiso.verdict.profiles import load_profile

REPO = Path(__file__).resolve().parents[2]
CALIBRATION = REPO / "datasets" / "calibration" / "calibration16.toml"


def test_the_calibration_protocol_loads_with_its_moves_as_tracks():
    pf = load_protocol_file(CALIBRATION)
    run = pf.protocol.runs[0]
    assert pf.title.startswith("System-level calibration") and pf.move_rate_dps == 5.0 and pf.step_s == 1.0
    assert len(run.positions) == 17 and run.samples == 3500 and run.track is not None
    assert run.track.max_rate_dps() == pytest.approx(5.0, rel=0.01)  # the minimum-jerk peak rate
    assert "track" in pf.protocol.to_dict()["runs"][0]


@pytest.fixture(scope="module")
def calibration_analysis():
    pf = load_protocol_file(CALIBRATION)
    prof = load_profile("totem3000")
    names = tuple(n for n in prof.fit_parameters(pf.protocol) if "@" not in n)
    sens = sensitivity_matrix(pf.protocol, names, ("vn", "ve"))
    return pf, prof, names, identifiability(sens, {n: prof.scale_of(n) for n in names}, {"vn": 0.003, "ve": 0.003})


@pytest.mark.slow
def test_calibration_separates_the_nine_the_gyro_scale_factors_and_every_misalignment(calibration_analysis):
    """All 9 judged parameters, the gyro scale factors and the 9 misalignments are separately
    identifiable at 3 mm/s with standard errors below 0.3 of their tolerance or bound; the
    accelerometer scale factors are identified as their two differences only: their common
    part scales the reaction to gravity, vertical at rest, which the horizontal channels
    do not see (the only ambiguity)."""
    pf, prof, names, an = calibration_analysis
    accel_sf = {"accel_scale_factor_x", "accel_scale_factor_y", "accel_scale_factor_z"}
    assert an.unobservable == ()
    assert all(set(g.members) == accel_sf for g in an.groups) and len(an.groups) == 2
    for n in names:
        if n in accel_sf:
            continue
        se = an.standard_error[n]
        assert math.isfinite(se) and se < 0.3 * prof.scale_of(n), (n, se)
    # The null direction is the common accelerometer scale factor: every group's
    # identifiable combination is orthogonal to (1, 1, 1).
    for g in an.groups:
        assert abs(sum(g.weights)) < 1e-6


@pytest.mark.slow
def test_faultiso_protocol_reports_a_protocol_file_with_its_families():
    env = {**os.environ, "NO_COLOR": "1", "COLUMNS": "150",
           "PYTHONPATH": os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    out = subprocess.run([sys.executable, "-c", "from faultiso.cli import app; app(prog_name='faultiso')", "protocol",
                          str(CALIBRATION), "--noise-mps", "0.003"], capture_output=True, text=True, timeout=600,
                         cwd=REPO, env=env)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert text.startswith(f"Protocol file {CALIBRATION}: System-level calibration")
    assert "gyro_misalignment_zy      150 µrad" in text and "std. error" in text
    assert "What each family adds" in text
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("gyro_misalignment ") and "nuisance" in ln)
    assert line.split()[2] == "6/6" and "separable from the nine" in line
    # turn_on is off in the built-in (the likelihood carries it): not a family of its fit
    assert "folds into accel_bias_x" not in text


def test_family_contributions_on_a_level_test():
    """On a level four-heading test the accelerometer misalignments of the accelerometer-
    defined body frame (yx, zx, zy) read components of a specific force that is vertical:
    not seen at all; the gyro x and y scale factors read the horizontal Earth rate, which
    the headings turn: separable; the turn-on copies fold into the biases."""
    from faultiso.model.family_report import render_family_table
    from faultiso.protocol import Protocol

    p = Protocol.plan((0.0, 90.0, 180.0, 270.0), duration_s=1800.0, step_s=60.0)
    # With the turn-on copies in the fit (the built-in keeps them in the likelihood instead).
    prof = load_profile("totem3000").override(families={"turn_on": "nuisance"})
    base, contributions = family_contributions(p, prof, {"vn": 0.01, "ve": 0.01})
    by = {c.family: c for c in contributions}
    assert list(by) == ["accel_scale_factor", "gyro_scale_factor", "accel_misalignment", "gyro_misalignment",
                        "turn_on"]
    assert all(c.role == "nuisance" for c in contributions)
    assert set(by["accel_misalignment"].unobservable) == {"accel_misalignment_yx", "accel_misalignment_zx",
                                                         "accel_misalignment_zy"}
    assert {"gyro_scale_factor_x", "gyro_scale_factor_y"} <= set(by["gyro_scale_factor"].separable)
    assert "gyro_drift_x" in by["turn_on"].folds_into and by["turn_on"].separable == ()
    text = render_family_table(contributions, prof)
    assert "not seen by this protocol: yx, zx, zy" in text and "folds into gyro_drift_x" in text


def test_move_rate_gives_the_runs_their_planned_moves_and_round_trips(tmp_path):
    from faultiso.errors import RecordError
    from faultiso.protocol_file import read_protocol_file

    text = CALIBRATION.read_text(encoding="utf-8")
    pf = read_protocol_file(CALIBRATION)
    saved = tmp_path / "copy.toml"
    saved.write_text(pf.to_toml(), encoding="utf-8")
    again = read_protocol_file(saved)
    assert again.move_rate_dps == 5.0 and again.protocol.shape_key() == pf.protocol.shape_key()
    instant = tmp_path / "instant.toml"
    instant.write_text(text.replace("move_rate_dps = 5.0", ""), encoding="utf-8")
    assert read_protocol_file(instant).protocol.runs[0].track is None
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("move_rate_dps = 5.0", "move_rate_dps = 500.0"), encoding="utf-8")
    with pytest.raises(RecordError, match=r"move_rate_dps"):
        read_protocol_file(bad)


def test_a_track_runs_states_are_built_once_and_shared_between_channel_sets(monkeypatch):
    """A run with a measured table attitude is propagated through every sub-step once; a
    second system of the same runs (another channel set, as the advice builds) reuses it,
    exactly, and a new Run is built afresh."""
    import numpy as np

    from faultiso.model import sensitivity as S
    from faultiso.protocol import Protocol

    pf = load_protocol_file(CALIBRATION)
    names = tuple(n for n in load_profile("totem3000").fit_parameters(pf.protocol) if "@" not in n)
    calls = []
    real = S._run_state_sensitivity_segmentwise
    monkeypatch.setattr(S, "_run_state_sensitivity_segmentwise", lambda *a, **k: calls.append(1) or real(*a, **k))
    S._TRACK_STATES.clear()
    vel = sensitivity_matrix(pf.protocol, names, ("vn", "ve"))
    att = sensitivity_matrix(pf.protocol, names, ("vn", "ve", "roll", "pitch", "heading"))
    assert len(calls) == len(pf.protocol.runs)
    np.testing.assert_array_equal(att.matrix[att.row_channel < 2], vel.matrix)   # vn, ve rows alike
    fresh = Protocol(pf.protocol.lat_deg, tuple(type(r)(r.run_id, r.time_s, r.positions, r.track)
                                                for r in pf.protocol.runs), pf.protocol.alt_m,
                     pf.protocol.mechanization)
    again = sensitivity_matrix(fresh, names, ("vn", "ve"))
    assert len(calls) == 2 * len(pf.protocol.runs)
    np.testing.assert_array_equal(again.matrix, vel.matrix)
