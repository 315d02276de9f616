"""The Euler-error map E (faultiso.conventions.euler_error_to_tilt_n), scalar and vectorised.

Reference: the definition itself, ψ_n with dcm_nb_ind = (I + [ψ_n×]) dcm_nb (docs/theory.md),
evaluated by central finite differences of :func:`faultiso.conventions.dcm_nb_from_euler`,
an independent construction from the one the code uses (closed-form axes).
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from faultiso.conventions import dcm_nb_from_euler, euler_error_to_tilt_n

angle = st.floats(-np.pi, np.pi, allow_nan=False)
pitch = st.floats(-1.4, 1.4, allow_nan=False)     # away from the ±90° singularity [rad]


def _tilt_by_differences(heading, pitch_, roll, axis, h=1e-6):
    """ψ_n of a unit error of Euler angle ``axis`` (0 roll, 1 pitch, 2 heading) [rad/rad]."""
    e = np.zeros(3)
    e[axis] = h
    c = dcm_nb_from_euler(heading, pitch_, roll)
    cp = dcm_nb_from_euler(heading + e[2], pitch_ + e[1], roll + e[0])
    cm = dcm_nb_from_euler(heading - e[2], pitch_ - e[1], roll - e[0])
    skew = (cp - cm) / (2 * h) @ c.T                  # d(dcm)/dθ · dcmᵀ = [ψ×]
    return np.array([skew[2, 1], skew[0, 2], skew[1, 0]])


@settings(max_examples=50, deadline=None)
@given(angle, pitch, angle)
def test_the_map_is_the_first_order_tilt_of_each_euler_error(heading, pitch_, roll):
    e = euler_error_to_tilt_n(heading, pitch_)
    for axis in range(3):
        np.testing.assert_allclose(e[:, axis], _tilt_by_differences(heading, pitch_, roll, axis), atol=1e-8)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(angle, pitch), min_size=1, max_size=12))
def test_the_vectorised_map_is_the_scalar_one_element_by_element(pairs):
    h = np.array([p[0] for p in pairs])
    t = np.array([p[1] for p in pairs])
    many = euler_error_to_tilt_n(h, t)
    assert many.shape == (len(pairs), 3, 3)
    for k, (hk, tk) in enumerate(pairs):
        np.testing.assert_array_equal(many[k], euler_error_to_tilt_n(hk, tk))
    assert euler_error_to_tilt_n(0.3, 0.1).shape == (3, 3)

