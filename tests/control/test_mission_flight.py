"""The shipped missions flown by the controller on the model (eqs 15-16 with the SIH vehicle:
5 N rotors, linear drag, rotor lag) at the offboard loop's 250 Hz, from the ground to the
touchdown (the land segment's reference goes on down past the ground; the flight ends at the
touchdown it detects, offboard/ground.py, so the model stops once the reference is
``PAST_GROUND_M`` below it)."""

import math

import pytest

from quadinv_mav import frames
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.mission import LAND_BEYOND_M, load_mission, mission_path
from quadinv_mav.model.quadrotor import PaperQuadrotor
from quadinv_mav.paper.simulate import state_of

SIH = load_vehicle(vehicle_path("sih_quadx"))
PAST_GROUND_M = 0.1


def fly(mission_name, rate_hz=250.0, veh=SIH, seconds=None, from_s=0.0):
    """(worst 3D error while the reference is in the air and after ``from_s``, final state,
    trajectory) of ``mission_name`` flown on the model of ``veh`` (for ``seconds``, default
    to the touchdown)."""
    gp = gains_path("sih_quadx")
    ctl = DynamicInversionController(veh, load_gains(gp), load_limits(gp))
    model = PaperQuadrotor(veh)
    tr = load_mission(mission_path(mission_name)).trajectory((0.0, 0.0, 0.0), 0.0)
    s = (*tr.start_nwu_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    h = 1.0 / rate_hz
    worst = 0.0
    n = int((tr.duration_s + 2.0 if seconds is None else seconds) * rate_hz)
    for i in range(n):
        t = i * h
        ref = tr.reference_at(t)
        if ref.pos_nwu_m[2] < -PAST_GROUND_M:
            break
        out = ctl.update(t, state_of(s), ref)
        model.set_command(out.thrust_n, out.tau_nm, h)
        for k in range(2):
            s = model.rk4_step(t + k * h / 2, s, h / 2)
        if s[2] < 0.0:  # the ground (the model has none): stand on it
            s = (s[0], s[1], 0.0, s[3], s[4], max(s[5], 0.0), *s[6:])
        if ref.pos_nwu_m[2] >= 0.0 and t > from_s:  # the error while the reference is in the air
            worst = max(worst, math.dist(s[:3], ref.pos_nwu_m))
    return worst, s, tr


@pytest.mark.parametrize(("name", "tolerance_m"), [("hover", 0.01), ("square", 0.03),
                                                  ("circle", 0.03)])
def test_shipped_mission_is_flown_within_tolerance_and_ends_on_the_ground(name, tolerance_m):
    worst, s, tr = fly(name)
    assert worst < tolerance_m
    end_ned = frames.nwu_to_ned(tr.end_nwu_m)
    assert end_ned[2] == pytest.approx(LAND_BEYOND_M, abs=1e-9)
    assert abs(s[2]) < 0.02 and math.hypot(s[3], s[4]) < 0.02


def _worst_circle_error_m(veh):
    """Worst 3D error of the circle on the model after its 3 s speed ramp, over 12 s."""
    return fly("circle", veh=veh, seconds=12.0, from_s=3.0)[0]


def test_the_closed_loop_does_not_depend_on_the_mass_when_thrust_and_drag_scale_with_it():
    """Thrust and drag in proportion to the mass give the same accelerations, so the same
    flight. Kills the mutant `um = u_prev / inv_m` (controller update 150), which survived
    every test because the SIH quadx weighs 1 kg, where u / m and u * m agree."""
    import dataclasses

    light = dataclasses.replace(SIH, mass_kg=0.5, linear_drag_n_s_m=SIH.linear_drag_n_s_m * 0.5)
    # measured (2026-12-18): 14.032989 mm on both, 1.4e-9 m apart; the mutant: 383 mm on 0.5 kg
    assert _worst_circle_error_m(light) == pytest.approx(_worst_circle_error_m(SIH), abs=1e-6)
