"""The propagation routes of the state sensitivities (faultiso.model.sensitivity), each against
the exact sample-by-sample propagation (``_run_state_sensitivity_stepwise``, Φ and Γ of every
interval by the matrix exponential; docs/theory.md "Exact discretisation")."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-300.0, 6000.0), st.sampled_from([0.0, 90.0, 180.0, 270.0, 45.0]),
                          st.sampled_from([0.0, 15.0, -20.0])), min_size=1, max_size=5),
       st.sampled_from([1.0, 10.0, 30.0]), st.floats(0.0, 50.0))
def test_several_positions_by_cached_stacks_equal_the_sample_by_sample_propagation(moves, step_s, t0):
    """An evenly sampled run with table moves, position by position through the cached
    stacks of Φ(kh), Γ(kh), is the exact sample-by-sample propagation (the reference
    route, faultiso.model.sensitivity._run_state_sensitivity_stepwise) to rounding."""
    from faultiso.model import sensitivity as S
    from faultiso.model.error_model import dynamics_matrix
    from faultiso.protocol import Position, Run

    positions = [Position(min(0.0, t0), 0.0, 0.0, 0.0)] + [Position(t, hd, p, 0.0) for t, hd, p in moves]
    time_s = t0 + step_s * np.arange(int(5400.0 / step_s))
    run = Run("r1", time_s, tuple(positions))
    lat = 52.0 * np.pi / 180.0
    f = dynamics_matrix(lat, 0.0)
    ref = S._run_state_sensitivity_stepwise(run, f, "strapdown", S._CORE_COLUMNS, lat, 0.0)
    got = S._run_state_sensitivity(run, f, "strapdown", tuple(range(7)), S._CORE_COLUMNS, lat, 0.0)
    scale = np.max(np.abs(ref), axis=(0, 1), keepdims=True) + 1e-300
    np.testing.assert_allclose(got / scale, ref / scale, rtol=0, atol=1e-9)
