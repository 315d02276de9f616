"""Identifiability of test protocols (foundation issue §9).

Reference facts: seed digest, "Facts measured while preparing this project" (level
four-heading protocol: ΔP_X with ΔΘ and ΔP_Y with ΔΦ are ambiguity groups with a
column-normalised singular value of about 0.003; ΔP_Z is invisible).  The tests never
rely on parameter order: they permute it, and they use random headings.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from faultiso.conventions import DEFAULT_TOLERANCES, PARAMETER_NAMES
from faultiso.model.identifiability import (
    detection_multiplier,
    identifiability,
    min_column_normalized_sv,
    separation_advice,
)
from faultiso.model.sensitivity import default_parameters, sensitivity_matrix
from faultiso.protocol import Protocol
from faultiso.units import DEG

PAIRS = ({"accel_bias_x", "pitch_alignment"}, {"accel_bias_y", "roll_alignment"})


def _groups(analysis):
    return {frozenset(g.members) for g in analysis.groups}


@pytest.mark.parametrize("seed", range(4))
def test_level_four_heading_groups_independent_of_parameter_order(seed):
    rng = np.random.default_rng(seed)
    order = tuple(rng.permutation(PARAMETER_NAMES))
    sens = sensitivity_matrix(Protocol.plan(), order)
    analysis = identifiability(sens, DEFAULT_TOLERANCES, 0.01)
    assert _groups(analysis) == {frozenset(p) for p in PAIRS}
    assert analysis.unobservable == ("accel_bias_z",)
    for g in analysis.groups:
        # Digest: about 0.003 over whole time series.
        assert 0.001 < g.column_normalized_sv < 0.01
        assert max(abs(w) for w in g.weights) == pytest.approx(1.0)


@settings(max_examples=12, deadline=None)
@given(st.floats(0, 359.9), st.lists(st.floats(-20, 20), min_size=4, max_size=4),
       st.randoms(use_true_random=False))
def test_level_random_headings_give_same_groups(h0, jitter, rnd):
    """Four headings spread round the compass (a random cross, each arm jittered ±20°)."""
    headings = [(h0 + 90.0 * k + j) % 360.0 for k, j in enumerate(jitter)]
    order = list(PARAMETER_NAMES)
    rnd.shuffle(order)
    sens = sensitivity_matrix(Protocol.plan(headings), tuple(order))
    analysis = identifiability(sens, DEFAULT_TOLERANCES, 0.01)
    assert _groups(analysis) == {frozenset(p) for p in PAIRS}
    assert analysis.unobservable == ("accel_bias_z",)


def test_mid_run_turn_separates_pairs():
    sens = sensitivity_matrix(Protocol.plan(turn_deg=180.0))
    analysis = identifiability(sens, DEFAULT_TOLERANCES, 0.01)
    assert analysis.groups == ()
    for pair in PAIRS:
        sv_c, _ = min_column_normalized_sv(sens, sorted(pair), DEFAULT_TOLERANCES)
        assert sv_c > 0.1  # issue §9: rises above 0.1 (measured 0.33)


def test_attitude_channel_separates_pairs():
    sens = sensitivity_matrix(Protocol.plan(), channels=("vn", "ve", "roll", "pitch", "heading"))
    noise = {"vn": 0.01, "ve": 0.01, "roll": 0.005 * DEG, "pitch": 0.005 * DEG, "heading": 0.005 * DEG}
    analysis = identifiability(sens, DEFAULT_TOLERANCES, noise)
    assert analysis.groups == ()
    assert analysis.unobservable == ("accel_bias_z",)


def test_tilt_reported_as_measured():
    """Issue §9 asks to report what tilts achieve.  Measured with this model: a constant
    20°/−15° tilt of every run leaves the bias/tilt pairs ambiguous (column-normalised
    singular value ≈ 0.003), because a tilt common to all runs only relabels which body
    combinations are horizontal; accel_bias_z joins the group."""
    sens = sensitivity_matrix(Protocol.plan(pitch_deg=20.0, roll_deg=-15.0))
    analysis = identifiability(sens, DEFAULT_TOLERANCES, 0.01)
    members = set().union(*(set(g.members) for g in analysis.groups))
    assert {"accel_bias_x", "pitch_alignment", "accel_bias_y", "roll_alignment"} <= members
    assert all(g.column_normalized_sv < 0.01 for g in analysis.groups)


def test_platform_north_slaved_gains_nothing_from_headings():
    one = sensitivity_matrix(Protocol.plan((0.0,), mechanization="platform"))
    four = sensitivity_matrix(Protocol.plan(mechanization="platform"))
    a1 = identifiability(one, DEFAULT_TOLERANCES, 0.01)
    a4 = identifiability(four, DEFAULT_TOLERANCES, 0.01)
    # Four identical runs: same rank, same groups, singular values only scale by √4.
    assert a1.rank == a4.rank
    assert _groups(a1) == _groups(a4)
    # Singular values come from the Gram matrix, which resolves them down to √ε ≈ 1.5e-8
    # of the largest: below that (the null directions) they are numerically zero.
    resolution = 1e-7 * a4.singular_values_noise.max()
    np.testing.assert_allclose(a4.singular_values_noise, 2.0 * a1.singular_values_noise, rtol=1e-9,
                               atol=resolution)


def test_free_azimuth_platform_gains_from_azimuth_diversity():
    runs = []
    for k, az in enumerate((0.0, 90.0, 180.0, 270.0)):
        runs.append(Protocol.plan((0.0,), mechanization="platform", platform_azimuth_deg=az).runs[0])
        runs[-1] = type(runs[-1])(f"r{k + 1}", runs[-1].time_s, runs[-1].positions)
    proto = Protocol(52.0, tuple(runs), mechanization="platform")
    a = identifiability(sensitivity_matrix(proto), DEFAULT_TOLERANCES, 0.01)
    one = identifiability(sensitivity_matrix(Protocol.plan((0.0,), mechanization="platform")), DEFAULT_TOLERANCES, 0.01)
    assert len(a.grouped) + len(a.unobservable) < len(one.grouped) + len(one.unobservable)


def test_min_detectable_follows_noise():
    sens = sensitivity_matrix(Protocol.plan())
    a1 = identifiability(sens, DEFAULT_TOLERANCES, 0.01)
    a2 = identifiability(sens, DEFAULT_TOLERANCES, 0.02)
    k = detection_multiplier()
    for p in a1.identifiable:
        assert a1.min_detectable[p] == pytest.approx(k * a1.standard_error[p])
        assert a2.min_detectable[p] == pytest.approx(2 * a1.min_detectable[p], rel=1e-9)


def test_unobservable_has_infinite_min_detectable():
    analysis = identifiability(sensitivity_matrix(Protocol.plan()), DEFAULT_TOLERANCES, 0.01)
    assert analysis.min_detectable["accel_bias_z"] == np.inf


def test_run_level_alignment_names_and_groups():
    proto = Protocol.plan()
    params = default_parameters(proto, run_level_alignment=True)
    assert "pitch_alignment@r1" in params and "accel_bias_x" in params
    analysis = identifiability(sensitivity_matrix(proto, params), DEFAULT_TOLERANCES, 0.01)
    # A run-level tilt can mimic the per-heading projection of a horizontal bias.
    grouped = set(analysis.grouped) | set(analysis.unobservable)
    assert {"accel_bias_x", "accel_bias_y"} <= grouped


def test_advice_recommends_turn_for_level_pairs():
    sens = sensitivity_matrix(Protocol.plan())
    analysis = identifiability(sens, DEFAULT_TOLERANCES, 0.01)
    advice = separation_advice(sens, analysis, DEFAULT_TOLERANCES, 0.01)
    assert advice, "a level protocol's pairs can be separated"
    best = advice[0]
    assert "turn" in best.description
    assert set(best.separates) == {g.name for g in analysis.groups}


def test_summary_mentions_groups_and_unobservable():
    analysis = identifiability(sensitivity_matrix(Protocol.plan()), DEFAULT_TOLERANCES, 0.01)
    text = analysis.summary()
    assert "accel_bias_x+pitch_alignment" in text
    assert "certified only as a combination" in text
    assert "Unobservable: accel_bias_z" in text


def test_bad_noise_rejected():
    sens = sensitivity_matrix(Protocol.plan())
    with pytest.raises(ValueError, match="noise_sigma must be finite and positive"):
        identifiability(sens, DEFAULT_TOLERANCES, -1.0)
    with pytest.raises(ValueError, match="no entry for channel 've'"):
        identifiability(sens, DEFAULT_TOLERANCES, {"vn": 0.01})
    with pytest.raises(ValueError, match="no tolerance for parameter"):
        identifiability(sens, {"accel_bias_x": 1.0}, 0.01)
