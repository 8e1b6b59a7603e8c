"""PX4's multicopter attitude controller (``AttitudeControl``: quaternion P with yaw de-weighting).

Input: attitude ``q_ned_frd`` and setpoint ``q_sp`` (w, x, y, z), optional yaw-rate feed-forward
(rad/s about world down). Output: body-rate setpoint in FRD (rad/s), limited per axis. The
reduced (tilt-only) attitude is tracked with full gain and the yaw remainder with
MC_YAW_WEIGHT, exactly as PX4 does, so roll/pitch are prioritised over yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from quadinv_mav.frames import rotmat_to_quat

Quat = tuple[float, float, float, float]
if TYPE_CHECKING:
    from sim_bridge.params import ParamStore

Vec3 = tuple[float, float, float]


def qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def qconj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def dcm_z(q: Quat) -> Vec3:
    """Body z axis in world (third column of R)."""
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def quat_between(u: Vec3, v: Vec3) -> Quat:
    """Shortest rotation taking unit vector u to unit vector v (PX4 Quatf(u, v))."""
    cx = u[1] * v[2] - u[2] * v[1]
    cy = u[2] * v[0] - u[0] * v[2]
    cz = u[0] * v[1] - u[1] * v[0]
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if d < -1.0 + 1e-6:
        # 180 deg: any perpendicular axis
        ax = (0.0, -u[2], u[1]) if abs(u[0]) < 0.9 else (-u[1], u[0], 0.0)
        n = math.sqrt(ax[0] ** 2 + ax[1] ** 2 + ax[2] ** 2)
        return (0.0, ax[0] / n, ax[1] / n, ax[2] / n)
    w = d + math.sqrt((u[0] ** 2 + u[1] ** 2 + u[2] ** 2) * (v[0] ** 2 + v[1] ** 2 + v[2] ** 2))
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def canonical(q: Quat) -> Quat:
    return q if q[0] >= 0 else (-q[0], -q[1], -q[2], -q[3])


@dataclass(frozen=True)
class AttitudeGains:
    p: Vec3
    yaw_weight: float
    rate_max: Vec3

    @classmethod
    def from_params(cls, prm: ParamStore) -> AttitudeGains:
        g = prm.__getitem__
        return cls(p=(g("MC_ROLL_P"), g("MC_PITCH_P"), g("MC_YAW_P")),
                   yaw_weight=g("MC_YAW_WEIGHT"),
                   rate_max=(math.radians(g("MC_ROLLRATE_MAX")),
                             math.radians(g("MC_PITCHRATE_MAX")),
                             math.radians(g("MC_YAWRATE_MAX"))))


def attitude_rate_setpoint(g: AttitudeGains, q: Quat, qd: Quat,
                           yawspeed_ff: float = 0.0) -> Vec3:
    """Body-rate setpoint (FRD, rad/s) driving ``q`` to ``qd`` (PX4 AttitudeControl::update)."""
    yw = min(max(g.yaw_weight, 0.0), 1.0)
    kp = (g.p[0], g.p[1], g.p[2] / yw if yw > 1e-4 else g.p[2])
    ez = dcm_z(q)
    ezd = dcm_z(qd)
    qd_red = quat_between(ez, ezd)
    qd_red = qd if abs(qd_red[1]) > 1 - 1e-05 or abs(qd_red[2]) > 1 - 1e-05 else qmul(qd_red, q)
    q_mix = canonical(qmul(qconj(qd_red), qd))
    w0 = min(max(q_mix[0], -1.0), 1.0)
    w3 = min(max(q_mix[3], -1.0), 1.0)
    qd = qmul(qd_red, (math.cos(yw * math.acos(w0)), 0.0, 0.0, math.sin(yw * math.asin(w3))))
    qe = canonical(qmul(qconj(q), qd))
    r = [2.0 * qe[1] * kp[0], 2.0 * qe[2] * kp[1], 2.0 * qe[3] * kp[2]]
    if yawspeed_ff != 0.0:
        # world-z yaw rate expressed in the body frame: R^T e_z * yaw rate
        w, x, y, z = q
        r[0] += 2 * (x * z - w * y) * yawspeed_ff
        r[1] += 2 * (y * z + w * x) * yawspeed_ff
        r[2] += (1 - 2 * (x * x + y * y)) * yawspeed_ff
    for i in range(3):
        lim = g.rate_max[i]
        r[i] = -lim if r[i] < -lim else (lim if r[i] > lim else r[i])
    return (r[0], r[1], r[2])


def bodyz_to_attitude(body_z_ned: Vec3, yaw_rad: float) -> Quat:
    """Attitude whose body z axis is ``body_z_ned`` (unit) with heading ``yaw_rad`` (PX4
    ControlMath::bodyzToAttitude)."""
    bz = body_z_ned
    # y_C: heading direction's perpendicular in the horizontal plane
    yc = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
    bx = (yc[1] * bz[2] - yc[2] * bz[1], yc[2] * bz[0] - yc[0] * bz[2],
          yc[0] * bz[1] - yc[1] * bz[0])
    if bz[2] < 0.0:
        bx = (-bx[0], -bx[1], -bx[2])
    n = math.sqrt(bx[0] ** 2 + bx[1] ** 2 + bx[2] ** 2)
    bx = (1.0, 0.0, 0.0) if n < 1e-06 else (bx[0] / n, bx[1] / n, bx[2] / n)
    by = (bz[1] * bx[2] - bz[2] * bx[1], bz[2] * bx[0] - bz[0] * bx[2],
          bz[0] * bx[1] - bz[1] * bx[0])
    # R columns = bx, by, bz
    r = ((bx[0], by[0], bz[0]), (bx[1], by[1], bz[1]), (bx[2], by[2], bz[2]))
    return rotmat_to_quat(r)
