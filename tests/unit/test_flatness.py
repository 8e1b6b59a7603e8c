"""Attitude demand from the thrust vector: angles match eq 15's thrust axis, derivatives exact."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadinv_mav import frames
from quadinv_mav.control.flatness import attitude_from_thrust

c = st.floats(-5, 5)


@given(st.floats(-8, 8), st.floats(-8, 8), st.floats(2, 20))
def test_angles_point_the_thrust_axis_along_the_demand(fx, fy, fz):
    phi, th, *_ = attitude_from_thrust(fx, fy, fz, 0, 0, 0, 0, 0, 0)
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    assert frames.thrust_axis_nwu(phi, th) == pytest.approx((fx / n, fy / n, fz / n), abs=1e-12)
    # PITFALLS 12: the paper's eq 37-38 "theta_d, phi_d" are the sines, not the angles
    assert math.sin(th) == pytest.approx(-fx / n, abs=1e-12)
    assert math.cos(th) * math.sin(phi) == pytest.approx(fy / n, abs=1e-12)


@given(st.tuples(c, c, c), st.tuples(c, c, c), st.tuples(c, c, c), st.floats(-1, 1))
def test_derivatives_match_finite_differences_along_a_polynomial(f1, f2, f3, t):
    def f(t):
        return tuple(a * t + b * t * t / 2 + cc * t**3 / 6 + (9.81 if i == 2 else 0.0)
                     for i, (a, b, cc) in enumerate(zip(f1, f2, f3, strict=True)))

    def df(t):
        return tuple(a + b * t + cc * t * t / 2 for a, b, cc in zip(f1, f2, f3, strict=True))

    def ddf(t):
        return tuple(b + cc * t for b, cc in zip(f2, f3, strict=True))

    def ang(t):
        return attitude_from_thrust(*f(t), *df(t), *ddf(t))

    if f(t)[2] < 1.0:  # keep away from the horizontal-thrust singularity
        return
    h = 1e-5
    lo, mid, hi = ang(t - h), ang(t), ang(t + h)
    for k in range(2):
        assert (hi[k] - lo[k]) / (2 * h) == pytest.approx(mid[2 + k], rel=1e-4, abs=1e-6)
        assert (hi[2 + k] - lo[2 + k]) / (2 * h) == pytest.approx(mid[4 + k], rel=1e-4, abs=1e-5)
