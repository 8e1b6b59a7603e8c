"""Limits: a 1 kg SIH-like vehicle on a 2.5 m circle degrades gracefully instead of flipping.

Simulated with the paper's model (eqs 15-16) and the sih_quadx vehicle's mass, inertia, rotor
limits (5 N each), linear drag and rotor lag, at 250 Hz like the offboard loop.
"""

import math

import pytest

from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import ControlInputError, DynamicInversionController
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import Limits, load_limits
from quadinv_mav.control.types import Reference
from quadinv_mav.model.quadrotor import PaperQuadrotor
from quadinv_mav.paper.simulate import state_of

SIH = load_vehicle(vehicle_path("sih_quadx"))
GAINS = load_gains(gains_path("sih_quadx"))
LIMITS = load_limits(gains_path("sih_quadx"))
R, H = 2.5, 5.0


def circle(t, w):
    c, s = math.cos(w * t), math.sin(w * t)
    return Reference((R * c, R * s, H), (-R * w * s, R * w * c, 0.0),
                     (-w * w * R * c, -w * w * R * s, 0.0), (R * w**3 * s, -R * w**3 * c, 0.0),
                     (R * w**4 * c, R * w**4 * s, 0.0))


def fly_circle(speed_m_s, limits, seconds=10.0, rate_hz=250.0):
    """Start hovering on the circle, command the full speed at once; return a summary."""
    w = speed_m_s / R
    ctl = DynamicInversionController(SIH, GAINS, limits)
    model = PaperQuadrotor(SIH)
    s = (R, 0.0, H, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    h = 1.0 / rate_hz
    worst = {"tilt_deg": 0.0, "tilt_cmd_deg": 0.0, "z_err_m": 0.0, "xy_err_late_m": 0.0,
             "saturated_steps": 0}
    for i in range(int(seconds * rate_hz)):
        t = i * h
        ref = circle(t, w)
        try:
            out = ctl.update(t, state_of(s), ref)
        except ControlInputError:
            return {**worst, "flipped": True}
        worst["saturated_steps"] += out.thrust_saturated or out.tilt_saturated
        phi_d, theta_d, _ = out.eta_d_rad
        tilt_cmd = math.degrees(math.acos(min(1.0, math.cos(phi_d) * math.cos(theta_d))))
        worst["tilt_cmd_deg"] = max(worst["tilt_cmd_deg"], tilt_cmd)
        model.set_command(out.thrust_n, out.tau_nm, h)
        for k in range(4):
            s = model.rk4_step(t + k * h / 4, s, h / 4)
        tilt = math.degrees(math.acos(min(1.0, math.cos(s[6]) * math.cos(s[7]))))
        if tilt > 85.0 or not all(map(math.isfinite, s)):
            return {**worst, "flipped": True}
        worst["tilt_deg"] = max(worst["tilt_deg"], tilt)
        worst["z_err_m"] = max(worst["z_err_m"], abs(s[2] - H))
        if t > 6.0:
            xy = math.dist(s[:2], ref.pos_nwu_m[:2])
            worst["xy_err_late_m"] = max(worst["xy_err_late_m"], xy)
    return {**worst, "flipped": False}


@pytest.fixture(scope="module")
def runs():
    return {v: fly_circle(v, LIMITS) for v in (4.5, 6.5, 8.0)}


# Measured at 562ea4e (2026-12-18), pure and compiled builds alike: the run is deterministic, so
# a bound only has to absorb rounding; MARGIN = 1.2 x the measured figure flags a regression of
# 20 %. (xy error after 6 s, max altitude error, max actual tilt), m, m, deg.
MEASURED = {4.5: (0.0197, 0.254, 48.89), 6.5: (0.770, 0.195, 59.57), 8.0: (1.835, 0.423, 65.58)}
MARGIN = 1.2


def test_circle_at_4_5_m_s_is_tracked_within_2_5_cm(runs):
    r = runs[4.5]
    xy, z, tilt = MEASURED[4.5]
    assert not r["flipped"]
    assert r["xy_err_late_m"] < MARGIN * xy and r["z_err_m"] < MARGIN * z
    assert r["tilt_deg"] < MARGIN * tilt < LIMITS.max_tilt_deg


@pytest.mark.parametrize("speed", [4.5, 6.5, 8.0])
def test_max_tilt_bounds_the_commanded_tilt_exactly(runs, speed):
    """``max_tilt_deg`` limits the tilt of the thrust demand, hence of (phi_d, theta_d)
    (docs/CONTROLLER.md, "Demand first"): never above it; reached where the demand is cut."""
    r = runs[speed]
    assert r["tilt_cmd_deg"] <= LIMITS.max_tilt_deg + 1e-9
    if speed > 4.5:
        assert r["tilt_cmd_deg"] == pytest.approx(LIMITS.max_tilt_deg, abs=1e-6)


@pytest.mark.parametrize("speed", [6.5, 8.0])
def test_circle_beyond_the_thrust_limit_degrades_without_flipping(runs, speed):
    r = runs[speed]
    xy, z, tilt = MEASURED[speed]
    assert not r["flipped"]
    assert r["saturated_steps"] > 0  # the limits are really acting
    # the actual tilt follows the limited demand with the attitude loop's error: within the
    # limit at 6.5 m/s (59.6 deg), 5.6 deg beyond it at 8 m/s while the rotors saturate
    overshoot = max(0.0, tilt - LIMITS.max_tilt_deg)
    assert r["tilt_deg"] < LIMITS.max_tilt_deg + MARGIN * overshoot
    assert r["z_err_m"] < MARGIN * z  # altitude is kept first: it flies a wider circle
    assert r["xy_err_late_m"] < MARGIN * xy


def test_attitude_first_projection_beats_per_rotor_clipping(runs):
    clip = Limits(max_tilt_deg=LIMITS.max_tilt_deg, inversion_tilt_deg=LIMITS.inversion_tilt_deg,
                  thrust_max_fraction=1.0, attitude_priority=False)
    r = fly_circle(8.0, clip)
    assert r["flipped"] or r["xy_err_late_m"] > 1.2 * runs[8.0]["xy_err_late_m"]
