"""PX4's multicopter position/velocity controller (``PositionControl``), scalar, NED.

Position P (MPC_XY_P, MPC_Z_P) -> velocity setpoint (+ feed-forward), limited by
MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / _DN; velocity PID in acceleration units
(MPC_*_VEL_P/I/D_ACC, D on the measured acceleration) -> acceleration setpoint
(+ feed-forward) -> thrust vector via the hover thrust (MPC_THR_HOVER: hover thrust produces
1 g), tilt limit MPC_TILTMAX_AIR, thrust limits MPC_THR_MIN/MAX; anti-windup: the vertical
integrator stops when thrust saturates, the horizontal one is clamped (PX4's ARW is
simplified to a clamp). Output: attitude setpoint ``q_ned_frd`` and normalized collective
thrust.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sim_bridge.attitude_control import bodyz_to_attitude

if TYPE_CHECKING:
    from sim_bridge.params import ParamStore

Vec3 = tuple[float, float, float]
NAN = float("nan")


@dataclass(frozen=True)
class PositionGains:
    xy_p: float
    z_p: float
    xy_vel_p: float
    xy_vel_i: float
    xy_vel_d: float
    z_vel_p: float
    z_vel_i: float
    z_vel_d: float
    xy_vel_max: float
    z_vel_max_up: float
    z_vel_max_dn: float
    tilt_max_rad: float
    thr_min: float
    thr_max: float
    hover_thrust: float
    g: float

    @classmethod
    def from_params(cls, prm: ParamStore, g: float) -> PositionGains:
        p = prm.__getitem__
        return cls(p("MPC_XY_P"), p("MPC_Z_P"), p("MPC_XY_VEL_P_ACC"), p("MPC_XY_VEL_I_ACC"),
                   p("MPC_XY_VEL_D_ACC"), p("MPC_Z_VEL_P_ACC"), p("MPC_Z_VEL_I_ACC"),
                   p("MPC_Z_VEL_D_ACC"), p("MPC_XY_VEL_MAX"), p("MPC_Z_VEL_MAX_UP"),
                   p("MPC_Z_VEL_MAX_DN"), math.radians(p("MPC_TILTMAX_AIR")),
                   p("MPC_THR_MIN"), p("MPC_THR_MAX"), p("MPC_THR_HOVER"), g)


def _fin(v: float) -> bool:
    return v == v


class PositionController:
    """Stateful (velocity integrator). NaN components of a setpoint mean "not controlled"."""

    def __init__(self, gains: PositionGains) -> None:
        self.gains = gains
        self.vel_int = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        self.vel_int = [0.0, 0.0, 0.0]

    def update(self, dt: float, pos: Vec3, vel: Vec3, acc: Vec3, pos_sp: Vec3, vel_sp: Vec3,
               acc_sp: Vec3, yaw_sp: float) -> tuple[tuple[float, float, float, float], float]:
        """(q_sp, collective thrust in [0, 1]) for NED setpoints (m, m/s, m/s^2) and yaw (rad)."""
        g = self.gains
        vsp = [0.0, 0.0, 0.0]
        # an axis with neither a position nor a velocity setpoint has no velocity control
        # (PX4: its NaN velocity error adds nothing, ControlMath::addIfNotNanVector3f): only
        # its acceleration setpoint acts, and its integrator holds
        free = [not _fin(pos_sp[i]) and not _fin(vel_sp[i]) for i in range(3)]
        for i in range(3):
            kp = g.z_p if i == 2 else g.xy_p
            ff = vel_sp[i] if _fin(vel_sp[i]) else 0.0
            vsp[i] = (kp * (pos_sp[i] - pos[i]) if _fin(pos_sp[i]) else 0.0) + ff
        # velocity limits
        h = math.hypot(vsp[0], vsp[1])
        if h > g.xy_vel_max:
            vsp[0] *= g.xy_vel_max / h
            vsp[1] *= g.xy_vel_max / h
        vsp[2] = min(max(vsp[2], -g.z_vel_max_up), g.z_vel_max_dn)
        # velocity PID -> acceleration
        a = [0.0, 0.0, 0.0]
        for i in range(3):
            kp, ki, kd = ((g.z_vel_p, g.z_vel_i, g.z_vel_d) if i == 2
                          else (g.xy_vel_p, g.xy_vel_i, g.xy_vel_d))
            a_ff = acc_sp[i] if _fin(acc_sp[i]) else 0.0
            if free[i]:
                a[i] = a_ff
                continue
            e = vsp[i] - vel[i]
            a[i] = kp * e + self.vel_int[i] - kd * acc[i] + a_ff
        # thrust vector (PX4 _accelerationControl)
        bz = (-a[0], -a[1], g.g)
        n = math.sqrt(bz[0] ** 2 + bz[1] ** 2 + bz[2] ** 2)
        bz = (bz[0] / n, bz[1] / n, bz[2] / n)
        # tilt limit
        cos_t = bz[2]
        if cos_t < math.cos(g.tilt_max_rad):
            hh = math.hypot(bz[0], bz[1])
            st = math.sin(g.tilt_max_rad)
            bz = (bz[0] / hh * st, bz[1] / hh * st, math.cos(g.tilt_max_rad))
        thr = (g.hover_thrust - a[2] * g.hover_thrust / g.g) / bz[2]
        sat_hi = thr > g.thr_max
        sat_lo = thr < g.thr_min
        thr = min(max(thr, g.thr_min), g.thr_max)
        # integrators (vertical: stop winding into saturation)
        for i in range(3):
            if free[i]:
                continue
            ki = g.z_vel_i if i == 2 else g.xy_vel_i
            e = vsp[i] - vel[i]
            if i == 2 and ((sat_hi and e < 0) or (sat_lo and e > 0)):
                continue
            v = self.vel_int[i] + ki * e * dt
            lim = g.g if i == 2 else 0.5 * g.g
            self.vel_int[i] = min(max(v, -lim), lim)
        return bodyz_to_attitude(bz, yaw_sp), thr
