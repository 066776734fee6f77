import math

import numpy as np
from hypothesis import given, strategies as st

from headcheck import angles

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(finite)
def test_wrap180_range_and_congruence(a):
    w = angles.wrap180(a)
    assert -180.0 < w <= 180.0
    # same angle: the difference is a multiple of 360 (to rounding of the input's magnitude)
    k = (a - w) / 360.0
    assert abs(k - round(k)) < 1e-9 * max(1.0, abs(a))


@given(finite, finite)
def test_wrapped_difference_is_shortest_arc(a, b):
    d = angles.wrap180(a - b)
    # no other representative of the same angle is shorter
    assert abs(d) <= 180.0
    assert abs(math.cos(math.radians(d)) - math.cos(math.radians(a - b))) < 1e-6


def test_wrap180_edges():
    assert angles.wrap180(180.0) == 180.0
    assert angles.wrap180(-180.0) == 180.0
    assert angles.wrap180(540.0) == 180.0
    assert angles.wrap180(359.0) == -1.0
    np.testing.assert_array_equal(angles.wrap360(np.array([-1e-300, 360.0, 720.5])), [0.0, 0.0, 0.5])


def test_circular_interp_across_north():
    t = np.array([0.0, 1.0, 2.0])
    h = np.array([359.0, 1.0, 3.0])
    out = angles.circular_interp(np.array([0.5, 1.5]), t, h)
    np.testing.assert_allclose(out, [0.0, 2.0], atol=1e-12)
    # a naive interpolation would give 180 at t = 0.5
    assert abs(np.interp(0.5, t, h) - 180.0) < 1e-12


@given(st.sampled_from(list(angles.UNITS)), st.floats(min_value=-1e4, max_value=1e4, allow_nan=False))
def test_unit_round_trip(unit, v):
    assert math.isclose(angles.from_deg(angles.to_deg(v, unit), unit), v, rel_tol=1e-12, abs_tol=1e-12)


def test_unit_values():
    assert angles.to_deg(60.0, "arcmin") == 1.0
    assert angles.to_deg(3600.0, "arcsec") == 1.0
    assert math.isclose(angles.to_deg(math.pi, "rad"), 180.0)
    assert math.isclose(angles.to_deg(1000 * math.pi, "mrad"), 180.0)
