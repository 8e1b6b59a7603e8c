"""The controller's translational disturbance observer: estimate, clamp, anti-windup.

The controller is fed a velocity that obeys exactly its own model (level attitude, its own
collective thrust, the sih_quadx linear drag) plus a known input disturbance on one NWU axis,
integrated with the observer's own forward-Euler step: what the observer should estimate is then
known exactly. Figures measured at 562ea4e (2026-12-18) with the sih_quadx gains (observer
bandwidth 6 rad/s, clamp ``max_disturbance_accel_m_s2`` = 5 m/s^2) at 250 Hz.
"""

import math

import pytest

from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.types import Reference, State

SIH = load_vehicle(vehicle_path("sih_quadx"))
GAINS = load_gains(gains_path("sih_quadx"))
LIMITS = load_limits(gains_path("sih_quadx"))
DMAX = LIMITS.max_disturbance_accel_m_s2
DT = 0.004
LEVEL = (0.0, 0.0, 0.0)


def feed(axis: int, d_m_s2: float, on_s: float, off_s: float,
         limits=LIMITS) -> list[tuple[float, ...]]:
    """The estimate at every step: ``d_m_s2`` on ``axis`` for ``on_s``, then none."""
    ctl = DynamicInversionController(SIH, GAINS, limits)
    m, g, kdv = SIH.mass_kg, SIH.gravity_m_s2, SIH.linear_drag_n_s_m / SIH.mass_kg
    v = [0.0, 0.0, 0.0]
    ref = Reference((0.0, 0.0, 5.0))
    n_on = round(on_s / DT)
    history = []
    for k in range(n_on + round(off_s / DT)):
        out = ctl.update(k * DT, State((0.0, 0.0, 5.0), tuple(v), LEVEL, LEVEL), ref)
        history.append(ctl.disturbance_estimate_nwu_m_s2)
        acc = [-kdv * v[0], -kdv * v[1], out.thrust_n / m - g - kdv * v[2]]
        acc[axis] += d_m_s2 if k < n_on else 0.0
        v = [v[i] + DT * acc[i] for i in range(3)]
    return history


AXES = [(axis, sign) for axis in range(3) for sign in (1.0, -1.0)]


@pytest.mark.parametrize(("axis", "sign"), AXES)
def test_a_disturbance_within_the_clamp_is_estimated_on_its_own_axis(axis, sign):
    d = sign * 0.6 * DMAX
    h = feed(axis, d, on_s=3.0, off_s=0.0)
    # a triple pole at 6 rad/s: 1.2e-5 m/s^2 off the 3 m/s^2 after 3 s (measured); bound 3x
    assert h[-1][axis] == pytest.approx(d, abs=3 * 1.2e-5)
    assert all(abs(x[j]) < 1e-9 for x in h for j in range(3) if j != axis)
    assert h[0] == (0.0, 0.0, 0.0)  # the first call only initialises the velocity estimate


@pytest.mark.parametrize(("axis", "sign"), AXES)
def test_the_estimate_is_clamped_per_axis_and_does_not_wind_up(axis, sign):
    """3 x the clamp for 3 s: the estimate stops exactly at the clamp (it would reach 15 m/s^2,
    18.8 at its overshoot, without it) and its rate is held at zero, so once the disturbance
    is gone the estimate falls below 0.5 m/s^2 within 0.296 s (measured; bound 3x, 0.9 s);
    with the rate left to wind up it stays at the clamp for the whole 2 s."""
    h = feed(axis, sign * 3.0 * DMAX, on_s=3.0, off_s=2.0)
    n_on = round(3.0 / DT)
    assert max(abs(x[axis]) for x in h) == DMAX
    assert h[n_on - 1][axis] == sign * DMAX
    recovered = [k for k in range(n_on, len(h)) if abs(h[k][axis]) < 0.5]
    assert recovered and (recovered[0] - n_on) * DT <= 3 * 0.296
    assert abs(h[-1][axis]) < 0.05  # measured 0.005 m/s^2 after 2 s
    # the clamp of one axis leaves the others alone (they see no disturbance)
    assert all(abs(x[j]) < 1e-9 for x in h for j in range(3) if j != axis)


@pytest.mark.parametrize(("axis", "sign"), [(0, 1.0), (1, 1.0), (2, 1.0), (0, -1.0)])
def test_a_clamp_below_one_keeps_the_estimates_sign(axis, sign):
    """max_disturbance_accel_m_s2 = 0.5 and 1.5 m/s^2 of disturbance: the estimate stops at
    +-0.5 with the disturbance's sign."""
    from quadinv_mav.control.limits import Limits

    lim = Limits(**{**LIMITS.__dict__, "max_disturbance_accel_m_s2": 0.5})
    h = feed(axis, sign * 1.5, on_s=2.0, off_s=0.0, limits=lim)
    assert h[-1][axis] == sign * 0.5
    assert max(abs(x[axis]) for x in h) == 0.5


def test_the_observer_is_the_documented_third_order_eso_on_every_axis():
    """Velocity ESO per NWU axis with the triple pole w (gains 3w, 3w^2, w^3), forward Euler,
    driven by the last step's model acceleration: the estimate equals that recursion, computed
    here, on all three axes at once with a different disturbance on each (within the clamp)."""
    w = GAINS.observer_bandwidth_rad_s
    l1, l2, l3 = 3 * w, 3 * w * w, w**3
    ctl = DynamicInversionController(SIH, GAINS, LIMITS)
    m, g, kdv = SIH.mass_kg, SIH.gravity_m_s2, SIH.linear_drag_n_s_m / SIH.mass_kg
    dist = (1.5, -2.5, 0.8)
    v = [0.0, 0.0, 0.0]
    vh, dh, ddh, inn, am = [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3
    ref = Reference((0.0, 0.0, 5.0))
    # a fixed tilt, so that the thrust's model acceleration has x and y parts too
    phi, th = 0.05, -0.04
    b3 = (-math.sin(th), math.cos(th) * math.sin(phi), math.cos(th) * math.cos(phi))
    for k in range(500):
        out = ctl.update(k * DT, State((0.0, 0.0, 5.0), tuple(v), (phi, th, 0.0), LEVEL), ref)
        for i in range(3):
            if k == 0:
                vh[i] = v[i]
            else:
                vh[i] += DT * (am[i] + dh[i] + l1 * inn[i])
                dh[i] += DT * (ddh[i] + l2 * inn[i])
                ddh[i] += DT * l3 * inn[i]
            inn[i] = v[i] - vh[i]
        assert ctl.disturbance_estimate_nwu_m_s2 == pytest.approx(dh, rel=1e-9, abs=1e-12), k
        am = [out.thrust_n / m * b3[i] - (g if i == 2 else 0.0) - kdv * v[i] for i in range(3)]
        v = [v[i] + DT * (am[i] + dist[i]) for i in range(3)]
    assert dh == pytest.approx(dist, rel=0.05)  # and it has converged after 2 s


def test_a_time_jump_restarts_the_velocity_estimate_and_keeps_the_disturbance():
    ctl = DynamicInversionController(SIH, GAINS, LIMITS)
    ref = Reference((0.0, 0.0, 5.0))
    v = 0.0
    for k in range(750):
        ctl.update(k * DT, State((0.0, 0.0, 5.0), (v, 0.0, 0.0), LEVEL, LEVEL), ref)
        v += DT * (-SIH.linear_drag_n_s_m * v + 2.0)
    before = ctl.disturbance_estimate_nwu_m_s2
    assert before[0] == pytest.approx(2.0, rel=0.01)
    # 5 s later (> max_dt_s): no propagation across the gap, the estimate is kept, and the
    # velocity estimate restarts at the measurement, whatever the velocity is now
    t = 750 * DT + 5.0
    ctl.update(t, State((0.0, 0.0, 5.0), (v + 3.0, 0.0, 0.0), LEVEL, LEVEL), ref)
    assert ctl.disturbance_estimate_nwu_m_s2 == before
    ctl.update(t + DT, State((0.0, 0.0, 5.0), (v + 3.0, 0.0, 0.0), LEVEL, LEVEL), ref)
    # one step on from the restart: innovation zero, so only the estimate's own rate moved it
    assert ctl.disturbance_estimate_nwu_m_s2[0] == pytest.approx(before[0], abs=0.01)
