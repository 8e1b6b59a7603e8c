"""PX4's auto-mode trajectory for a multicopter (``src/lib/motion_planning/PositionSmoothing.cpp``,
``TrajectoryConstraints.hpp``, as driven by ``FlightTaskAuto::update``), reduced. Pure.

Each step, from the navigator's triplet (previous, current target, next waypoint):

- the speed allowed now (``PositionSmoothing::_getMaxXYSpeed`` ->
  ``computeXYSpeedFromWaypoints<3>``): braking with MPC_ACC_HOR and MPC_JERK_AUTO
  (``computeMaxSpeedFromDistance``) to the speed at the target, which is 0 unless the next
  waypoint differs from it; then the corner speed ``sqrt(MPC_XY_TRAJ_P * MPC_ACC_HOR * R *
  tan(alpha / 2))`` (``computeMaxSpeedInWaypoint``; R the target's acceptance radius, alpha the
  angle at the target between the leg flown and the next): the trajectory reaches the
  acceptance radius slowly enough to round the corner inside it, and the navigator switches to
  the next waypoint as soon as the *vehicle* is inside it;
- the vertical speed allowed (``_getMaxZSpeed``, NAV_MC_ALT_RAD, MPC_Z_V_AUTO_UP/DN);
- the direction (``_generateVelocitySetpoint``): to the target, or, while turning
  (``_isTurning``: the trajectory's velocity more than ~10 deg off the target, outside the
  acceptance radius), to the L1 point 5 m (or the acceptance radius) ahead on the leg
  (``_getL1Point``); the speed is locked during the turn (``_max_speed_previous``);
- the trajectory (``_generateTrajectory``): each axis follows that velocity with the
  acceleration limit (MPC_ACC_HOR; MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX vertically) and the jerk
  limit MPC_JERK_AUTO, time stretched while the vehicle lags behind it by up to MPC_XY_ERR_MAX.

Reduced: PX4's ``VelocitySmoothing`` plans a time-optimal jerk-limited profile per axis and
synchronises the axes (``timeSynchronization``); here each axis tracks the velocity setpoint
with its acceleration bounded by ``sqrt(2 * jerk * |dv|)`` (no overshoot) and moved at most
``jerk * dt`` per step, and the axes are not synchronised. FlightTaskAuto's internal waypoint
substitution (``_getCurrentState``: target behind, previous in front, off track) is not
reproduced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
_EPS = 1.1920929e-07  # FLT_EPSILON


@dataclass(frozen=True)
class TrajLimits:
    cruise_m_s: float
    acc_xy_m_s2: float
    jerk_m_s3: float
    xy_traj_p: float
    z_up_m_s: float
    z_down_m_s: float
    acc_up_m_s2: float
    acc_down_m_s2: float
    xy_err_max_m: float
    z_accept_m: float


def max_speed_from_distance(jerk: float, accel: float, distance: float, final: float) -> float:
    """TrajMath.hpp ``computeMaxSpeedFromDistance``."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * distance - final * final
    return 0.5 * (-b + math.sqrt(max(b * b - 4.0 * c, 0.0)))


def max_speed_in_waypoint(alpha: float, accel: float, d: float) -> float:
    """TrajMath.hpp ``computeMaxSpeedInWaypoint``."""
    return math.sqrt(max(accel * d * math.tan(alpha / 2.0), 0.0))


def _unit2(x: float, y: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    return (x / n, y / n) if n > _EPS else (0.0, 0.0)


def start_xy_speed(start: Vec3, target: Vec3, nxt: Vec3, exit_speed: float, accept_m: float,
                   lim: TrajLimits) -> float:
    """TrajectoryConstraints.hpp ``computeStartXYSpeedFromWaypoints``."""
    d_next = math.hypot(target[0] - nxt[0], target[1] - nxt[1])
    at_target = 0.0
    if d_next > 0.001 and d_next >= accept_m:
        u1 = _unit2(target[0] - start[0], target[1] - start[1])
        u2 = _unit2(target[0] - nxt[0], target[1] - nxt[1])
        alpha = math.acos(min(max(u1[0] * u2[0] + u1[1] * u2[1], -1.0), 1.0))
        alpha = min(max(alpha, 0.0), math.pi - _EPS)
        turn = max_speed_in_waypoint(alpha, lim.xy_traj_p * lim.acc_xy_m_s2, accept_m)
        at_target = min(turn, exit_speed, lim.cruise_m_s)
    dist = math.hypot(start[0] - target[0], start[1] - target[1])
    return min(lim.cruise_m_s,
               max_speed_from_distance(lim.jerk_m_s3, lim.acc_xy_m_s2, dist, at_target))


def xy_speed_from_waypoints(pos: Vec3, target: Vec3, nxt: Vec3, accept_m: float,
                            lim: TrajLimits) -> float:
    """``computeXYSpeedFromWaypoints<3>`` over (pos, target, next)."""
    exit_speed = start_xy_speed(target, nxt, nxt, 0.0, accept_m, lim)
    return start_xy_speed(pos, target, nxt, exit_speed, accept_m, lim)


def _clamp_norm(v: list[float], idx: tuple[int, ...], max_norm: float) -> None:
    """``clampToXYNorm`` / ``clampToZNorm`` (accuracy 0.5)."""
    norm = math.sqrt(sum(v[i] * v[i] for i in idx))
    scale = max_norm / norm if norm > _EPS else 1.0
    if scale < 1.0:
        which = idx if (max_norm < 0.5 and norm < 0.5) else (0, 1, 2)
        for i in which:
            v[i] *= scale


class WaypointTrajectory:
    """PositionSmoothing's state: the trajectory's position, velocity and acceleration."""

    def __init__(self, pos: Vec3, vel: Vec3) -> None:
        self.pos = list(pos)
        self.vel = list(vel)
        self.acc = [0.0, 0.0, 0.0]
        self._max_speed_previous = 0.0

    def _turning(self, target: Vec3, accept_m: float) -> bool:
        """``_isTurning``."""
        vx, vy = self.vel[0], self.vel[1]
        dx, dy = target[0] - self.pos[0], target[1] - self.pos[1]
        u = _unit2(vx, vy)
        w = _unit2(dx, dy)
        return math.hypot(vx, vy) > 0.2 and u[0] * w[0] + u[1] * w[1] < 0.98 \
            and math.hypot(dx, dy) > accept_m

    def _l1_point(self, prev: Vec3, target: Vec3, accept_m: float) -> Vec3:
        """``_getL1Point``."""
        leg = (target[0] - prev[0], target[1] - prev[1], target[2] - prev[2])
        length = math.sqrt(leg[0] ** 2 + leg[1] ** 2 + leg[2] ** 2)
        u = (leg[0] / length, leg[1] / length, leg[2] / length) if length > _EPS \
            else (0.0, 0.0, 0.0)
        along = sum((self.pos[i] - prev[i]) * u[i] for i in range(3))
        if along >= length:
            return target
        closest = tuple(prev[i] + u[i] * along for i in range(3))
        cross = math.dist(closest, self.pos)
        l1 = max(accept_m, 5.0)
        ahead = math.sqrt(l1 * l1 - cross * cross) if l1 > cross else 0.0
        return (closest[0] + ahead * u[0], closest[1] + ahead * u[1], closest[2] + ahead * u[2])

    def _z_speed(self, target: Vec3, nxt: Vec3, lim: TrajLimits, z_max: float) -> float:
        """``_getMaxZSpeed``."""
        p = self.pos
        acc_z = lim.acc_up_m_s2 if target[2] < p[2] else lim.acc_down_m_s2
        arrival = 0.0
        if abs(target[2] - nxt[2]) > 0.001:
            s = (math.hypot(p[0], p[1]), p[2])
            t = (math.hypot(target[0], target[1]), target[2])
            n = (math.hypot(nxt[0], nxt[1]), nxt[2])
            u1 = _unit2(t[0] - s[0], t[1] - s[1])
            u2 = _unit2(t[0] - n[0], t[1] - n[1])
            alpha = math.acos(min(max(u1[0] * u2[0] + u1[1] * u2[1], -1.0), 1.0))
            alpha = min(max(alpha, 0.0), math.pi - _EPS)
            arrival = min(max_speed_in_waypoint(alpha, acc_z, lim.z_accept_m), z_max)
        return min(z_max, max_speed_from_distance(lim.jerk_m_s3, acc_z, abs(target[2] - p[2]),
                                                  arrival))

    def step(self, dt: float, vehicle_pos: Vec3, prev: Vec3, target: Vec3, nxt: Vec3,
             accept_m: float, lim: TrajLimits, z_max: float = math.nan
             ) -> tuple[Vec3, Vec3, Vec3]:
        """One step: (position, velocity, acceleration) setpoints NED. ``z_max``: the vertical
        speed limit (NaN: MPC_Z_V_AUTO_UP / _DN by direction)."""
        p, v, a = self.pos, self.vel, self.acc
        if not math.isfinite(z_max):
            z_max = lim.z_up_m_s if target[2] < p[2] else lim.z_down_m_s
        turning = self._turning(target, accept_m)
        cross = self._l1_point(prev, target, accept_m) if turning else target
        d = [cross[i] - p[i] for i in range(3)]
        n = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        u = [di / n for di in d] if n > _EPS else [0.0, 0.0, 0.0]
        xy_speed = xy_speed_from_waypoints((p[0], p[1], p[2]), target, nxt, accept_m, lim)
        z_speed = self._z_speed(target, nxt, lim, z_max)
        if turning:
            xy_speed = min(self._max_speed_previous, xy_speed)
        else:
            self._max_speed_previous = xy_speed
        mag = math.sqrt(xy_speed * xy_speed + z_speed * z_speed)
        v_sp = [ui * mag for ui in u]
        _clamp_norm(v_sp, (0, 1), xy_speed)
        _clamp_norm(v_sp, (2,), z_speed)
        # time stretch while the vehicle lags behind the trajectory
        ex, ey = p[0] - vehicle_pos[0], p[1] - vehicle_pos[1]
        stretch = 1.0
        if lim.xy_err_max_m > _EPS and ex * v[0] + ey * v[1] >= 0.0:
            stretch = 1.0 - min(max(math.hypot(ex, ey) / lim.xy_err_max_m, 0.0), 1.0)
        for i in range(3):
            h = dt * (stretch if i < 2 else 1.0)
            if i < 2:
                a_max = lim.acc_xy_m_s2
            else:
                a_max = lim.acc_up_m_s2 if v_sp[2] < v[2] else lim.acc_down_m_s2
            dv = v_sp[i] - v[i]
            a_goal = math.copysign(min(a_max, math.sqrt(2.0 * lim.jerk_m_s3 * abs(dv))), dv)
            step = lim.jerk_m_s3 * h
            a[i] += min(max(a_goal - a[i], -step), step)
            v_new = v[i] + a[i] * h
            if (v_sp[i] - v_new) * dv < 0.0:  # would pass the setpoint: arrive on it
                v_new = v_sp[i]
                a[i] = 0.0
            p[i] += 0.5 * (v[i] + v_new) * h
            v[i] = v_new
        return (p[0], p[1], p[2]), (v[0], v[1], v[2]), (a[0], a[1], a[2])
