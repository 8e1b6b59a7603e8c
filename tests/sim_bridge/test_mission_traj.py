"""PX4's auto-mode trajectory (sim_bridge/mission_traj.py): the speed rules of
TrajectoryConstraints.hpp / TrajMath.hpp with their figures, and the trajectory's limits."""

from __future__ import annotations

import itertools
import math

import pytest

from sim_bridge.mission_traj import (
    TrajLimits,
    WaypointTrajectory,
    max_speed_from_distance,
    max_speed_in_waypoint,
    xy_speed_from_waypoints,
)

# PX4 defaults: MPC_XY_CRUISE 5, MPC_ACC_HOR 3, MPC_JERK_AUTO 4, MPC_XY_TRAJ_P 0.5,
# MPC_Z_V_AUTO_UP 3 / _DN 1.5, MPC_ACC_UP_MAX 4 / _DOWN_MAX 3, MPC_XY_ERR_MAX 2, NAV_MC_ALT_RAD 0.8
LIM = TrajLimits(5.0, 3.0, 4.0, 0.5, 3.0, 1.5, 4.0, 3.0, 2.0, 0.8)
DT = 0.004


def test_corner_speed_is_the_tangent_circle_speed_inside_the_acceptance_radius() -> None:
    # 90 deg corner, NAV_ACC_RAD 2 m: sqrt(MPC_XY_TRAJ_P * MPC_ACC_HOR * 2 * tan(45 deg))
    assert max_speed_in_waypoint(math.pi / 2, 0.5 * 3.0, 2.0) == pytest.approx(math.sqrt(3.0))
    # straight on (alpha = pi): no corner limit, the cruise speed
    far = (-100.0, 0.0, -10.0)
    assert xy_speed_from_waypoints(far, (0.0, 0.0, -10.0), (100.0, 0.0, -10.0), 2.0, LIM) == 5.0
    # 2 m before a 90 deg corner: braking towards the corner speed; computeMaxSpeedFromDistance
    # allows for the jerk delay (2 * accel / jerk), so it is below it there already
    near = (-2.0, 0.0, -10.0)
    corner = xy_speed_from_waypoints(near, (0.0, 0.0, -10.0), (0.0, 50.0, -10.0), 2.0, LIM)
    assert corner == pytest.approx(max_speed_from_distance(4.0, 3.0, 2.0, math.sqrt(3.0)))
    assert corner == pytest.approx(1.4372, abs=1e-4)
    # 10 m before it: faster than a stop at the corner would allow
    before = xy_speed_from_waypoints((-10.0, 0.0, -10.0), (0.0, 0.0, -10.0),
                                     (0.0, 50.0, -10.0), 2.0, LIM)
    tgt = (0.0, 0.0, -10.0)
    assert before > xy_speed_from_waypoints((-10.0, 0.0, -10.0), tgt, tgt, 2.0, LIM)


def test_without_a_next_waypoint_the_speed_brakes_to_zero_at_the_target() -> None:
    tgt = (0.0, 0.0, -10.0)
    assert xy_speed_from_waypoints((-2.0, 0.0, -10.0), tgt, tgt, 2.0, LIM) == pytest.approx(
        1.1789, abs=1e-4)  # computeMaxSpeedFromDistance(4, 3, 2, 0)
    assert xy_speed_from_waypoints(tgt, tgt, tgt, 2.0, LIM) == 0.0


def fly(traj: WaypointTrajectory, target: tuple[float, float, float], seconds: float
        ) -> list[tuple[tuple[float, float, float], ...]]:
    out = []
    for _ in range(round(seconds / DT)):
        pos = (traj.pos[0], traj.pos[1], traj.pos[2])  # a vehicle on the trajectory
        out.append(traj.step(DT, pos, (0.0, 0.0, -10.0), target, target, 2.0, LIM))
    return out


def test_a_single_target_is_reached_within_the_acceleration_and_jerk_limits() -> None:
    traj = WaypointTrajectory((0.0, 0.0, -10.0), (0.0, 0.0, 0.0))
    out = fly(traj, (30.0, 0.0, -10.0), 20.0)
    pos, vel, _ = out[-1]
    assert pos[0] == pytest.approx(30.0, abs=0.01) and abs(vel[0]) < 0.01
    assert max(p[0] for p, _, _ in out) < 30.05  # no overshoot worth the name
    assert max(v[0] for _, v, _ in out) == pytest.approx(5.0, abs=0.01)  # MPC_XY_CRUISE
    acc = [a[0] for _, _, a in out]
    assert max(abs(a) for a in acc) <= 3.0 + 1e-9  # MPC_ACC_HOR
    jerk = max(abs(b - a) / DT for a, b in itertools.pairwise(acc) if b != 0.0)
    assert jerk <= 4.0 + 1e-6  # MPC_JERK_AUTO (except the step back to 0 on arrival)
