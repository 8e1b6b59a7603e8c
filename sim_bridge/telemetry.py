"""Telemetry: PX4's default stream rates and the field values of each message.

Values are returned in pymavlink's field order (``fieldnames``) for the codec. Positions are
local NED around home (z = 0 at home), GLOBAL_POSITION_INT uses a flat-earth offset from the
configured home. ODOMETRY follows PX4's mavlink stream: frame_id LOCAL_NED, pose in NED, rates
FRD; velocity in NED with child_frame_id LOCAL_NED on PX4 >= 1.14 (EKF2 publishes NED
velocity), in body FRD with child_frame_id BODY_FRD on older versions. The reported state is
the truth plus the optional fault-injection noise (the "estimate").

Typed for mypyc and compiled by setup.py (the builders run for every streamed message);
quadinv_mav/native.py chooses the twin. The bridge is duck-typed (``Any``): it is an asyncio
protocol owner, not compiled, and imports this module.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

from quadinv_mav import native
from quadinv_mav.frames import q_ned_frd_to_euler_zyx
from sim_bridge.autopilot import Autopilot

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Estimate = tuple[Vec3, Vec3, Quat, Vec3]
"""(position NED m, velocity NED m/s, q_ned_frd, omega FRD rad/s)."""

# msgid -> Hz: PX4's onboard (API) link defaults (PX4_EMULATION.md)
API_RATES_HZ: dict[int, float] = {
    0: 1.0,      # HEARTBEAT
    30: 100.0,   # ATTITUDE
    31: 50.0,    # ATTITUDE_QUATERNION
    33: 50.0,    # GLOBAL_POSITION_INT
    105: 50.0,   # HIGHRES_IMU
    32: 30.0,    # LOCAL_POSITION_NED
    331: 30.0,   # ODOMETRY
    111: 10.0,   # TIMESYNC
    141: 10.0,   # ALTITUDE
    83: 10.0,    # ATTITUDE_TARGET
    85: 10.0,    # POSITION_TARGET_LOCAL_NED
    74: 10.0,    # VFR_HUD
    1: 5.0,      # SYS_STATUS
    245: 5.0,    # EXTENDED_SYS_STATE
    2: 1.0,      # SYSTEM_TIME
    242: 0.5,    # HOME_POSITION
    147: 0.5,    # BATTERY_STATUS
    36: 10.0,    # SERVO_OUTPUT_RAW (PX4 sends ACTUATOR_OUTPUT_STATUS; QGC reads this one)
}
# PX4's "normal" (GCS) link: lower rates
GCS_RATES_HZ: dict[int, float] = {
    0: 1.0, 30: 20.0, 31: 10.0, 33: 5.0, 32: 5.0, 74: 4.0, 1: 1.0, 245: 1.0, 2: 1.0,
    242: 0.5, 147: 0.5, 141: 1.0, 36: 1.0, 83: 2.0,
}
STREAMABLE: frozenset[int] = frozenset(API_RATES_HZ) | {115}  # + HIL_STATE_QUATERNION (truth)

# MAV_SYS_STATUS_SENSOR bits
_GYRO, _ACCEL, _MAG, _BARO, _GPS = 0x1, 0x2, 0x4, 0x8, 0x20
_RATE, _ATT, _YAW, _Z, _XY, _MOTORS = 0x400, 0x800, 0x1000, 0x2000, 0x4000, 0x8000
_AHRS, _GEOFENCE, _LOGGING, _BATTERY, _PREARM = 0x200000, 0x100000, 0x1000000, 0x2000000, \
    0x10000000
_SENSORS = (_GYRO | _ACCEL | _MAG | _BARO | _GPS | _RATE | _ATT | _YAW | _Z | _XY | _MOTORS
            | _AHRS | _GEOFENCE | _BATTERY | _PREARM)

_EARTH_R_M = 6371000.0
_NAN = float("nan")
# MAVLink: NaN first element = covariance unknown
_COV_UNKNOWN: tuple[float, ...] = (_NAN, *([0.0] * 20))
# ODOMETRY on the wire: time_usec, x y z, q[4], vx vy vz, rates (13 floats), the two
# covariances (constant: precompiled), then frame_id, child_frame_id, reset_counter,
# estimator_type, quality
_ODOM_HEAD = struct.Struct("<Q13f").pack
_ODOM_COV_BYTES = struct.pack("<42f", *_COV_UNKNOWN, *_COV_UNKNOWN)
_ODOM_TAIL = struct.Struct("<BBBBb").pack


def odometry_payload(v: list[Any]) -> bytes | None:
    """ODOMETRY values (:meth:`TelemetryBuilder.odometry`) -> the full payload, with the
    constant covariances precompiled; None if they are not the constant ones."""
    if v[13] is not _COV_UNKNOWN or v[14] is not _COV_UNKNOWN:
        return None
    q = v[6]
    return (_ODOM_HEAD(v[0], v[3], v[4], v[5], q[0], q[1], q[2], q[3], v[7], v[8], v[9],
                       v[10], v[11], v[12])
            + _ODOM_COV_BYTES + _ODOM_TAIL(v[1], v[2], v[15], v[16], v[17]))


class TelemetryBuilder:
    """Builds the field values of each streamed message from the bridge's current state."""

    def __init__(self, bridge: Any) -> None:
        self.b: Any = bridge
        """The SimBridge (autopilot, faults, config, battery(), prearm_failure())."""
        self.ap: Autopilot = bridge.autopilot
        """Typed, so that the compiled builders read its state as C fields."""
        self.faults: Any = bridge.faults
        self.model: Any = bridge.estimate_model
        """The reported-estimate model (sim_bridge/estimator.py), off by default."""
        home = bridge.config.home
        self.home: tuple[float, float, float] = (float(home[0]), float(home[1]),
                                                 float(home[2]))
        self._ned_velocity: bool = bridge.config.px4_version >= (1, 14, 0)
        """ODOMETRY: PX4 >= 1.14 reports velocity in NED (EKF2), older ones in body FRD."""
        self.builders: dict[int, Callable[[], list[Any]]] = {
            0: self.heartbeat, 1: self.sys_status, 2: self.system_time, 30: self.attitude,
            31: self.attitude_quaternion, 32: self.local_position_ned,
            33: self.global_position_int, 36: self.servo_output_raw, 74: self.vfr_hud,
            83: self.attitude_target, 85: self.position_target_local_ned, 105: self.highres_imu,
            111: self.timesync, 115: self.hil_state_quaternion, 141: self.altitude,
            147: self.battery_status, 242: self.home_position, 245: self.extended_sys_state,
            331: self.odometry,
        }
        self._est_t_us = -1
        self._est: Estimate = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                               (0.0, 0.0, 0.0))
        self._eul_t_us = -1
        self._eul: Vec3 = (0.0, 0.0, 0.0)

    # --- the estimate (truth + optional noise), computed once per time step ----------------

    def estimate(self) -> Estimate:
        """(pos NED, vel NED, q, omega FRD) as the vehicle reports them now."""
        ap = self.ap
        if self._est_t_us == ap.time_us:
            return self._est
        f = self.faults
        model = self.model
        pos: Vec3
        vel: Vec3
        q: Quat
        om: Vec3
        if model.enabled:  # what PX4's estimator reports (sim_bridge/estimator.py)
            if not model.started:
                model.update(ap)
            out: Estimate = model.output
            pos, vel, q, om = out
        else:
            bd = ap.body
            pos = (bd.px, bd.py, bd.pz)
            vel = (bd.vx, bd.vy, bd.vz)
            q = (bd.qw, bd.qx, bd.qy, bd.qz)
            om = (bd.wx, bd.wy, bd.wz)
        if f.noisy:
            sp: float = f.noise_position_m
            sv: float = f.noise_velocity_m_s
            sa: float = f.noise_attitude_rad
            sg: float = f.noise_gyro_rad_s
            n = f.noise
            pos = (pos[0] + n(sp), pos[1] + n(sp), pos[2] + n(sp))
            vel = (vel[0] + n(sv), vel[1] + n(sv), vel[2] + n(sv))
            om = (om[0] + n(sg), om[1] + n(sg), om[2] + n(sg))
            if sa:
                ex: float = n(sa) / 2
                ey: float = n(sa) / 2
                ez: float = n(sa) / 2
                w, x, y, z = q
                q = (w - x * ex - y * ey - z * ez, x + w * ex + y * ez - z * ey,
                     y + w * ey - x * ez + z * ex, z + w * ez + x * ey - y * ex)
                # the sum in order, as sum() adds: the same double in both builds
                nn = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
                q = (q[0] / nn, q[1] / nn, q[2] / nn, q[3] / nn)
        self._est_t_us = ap.time_us
        self._est = (pos, vel, q, om)
        return self._est

    def euler(self) -> Vec3:
        """(roll, pitch, yaw) rad of the estimate's attitude (ATTITUDE, GLOBAL_POSITION_INT and
        VFR_HUD share it when due at the same step)."""
        q = self.estimate()[2]
        if self._eul_t_us != self._est_t_us:
            self._eul = q_ned_frd_to_euler_zyx(q)
            self._eul_t_us = self._est_t_us
        return self._eul

    # --- messages (pymavlink field order) ----------------------------------------------------

    def heartbeat(self) -> list[Any]:
        cmd = self.ap.commander
        base = 1 | 4 | 16 | 8  # custom mode, auto, stabilize, guided enabled (PX4's flags)
        if cmd.armed:
            base |= 128
        status = 4 if cmd.armed else 3
        return [2, 12, base, cmd.mode.custom_mode, status, 3]

    def sys_status(self) -> list[Any]:
        b = self.b
        health = _SENSORS
        if b.prearm_failure() is not None:
            health &= ~_PREARM
        v_mv, cur_ca, rem = b.battery()
        return [_SENSORS, _SENSORS, health, 250, v_mv, cur_ca, rem, 0, 0, 0, 0, 0, 0, 0, 0, 0]

    def system_time(self) -> list[Any]:
        b = self.b
        t = b.autopilot.time_us
        return [b.boot_unix_us + t, t // 1000]

    def attitude(self) -> list[Any]:
        om = self.estimate()[3]
        r, p, y = self.euler()
        return [self.ap.time_us // 1000, r, p, y, om[0], om[1], om[2]]

    def attitude_quaternion(self) -> list[Any]:
        _, _, q, om = self.estimate()
        if self.faults.bad_left > 0:  # SIM_FI_BAD_N: a corrupted sample
            c = self.faults.corrupt((*q, *om), "attitude")
            return [self.ap.time_us // 1000, *c, [0.0, 0.0, 0.0, 0.0]]
        return [self.ap.time_us // 1000, q[0], q[1], q[2], q[3], om[0], om[1], om[2],
                [0.0, 0.0, 0.0, 0.0]]

    def local_position_ned(self) -> list[Any]:
        pos, vel, _, _ = self.estimate()
        if self.faults.bad_left > 0:  # SIM_FI_BAD_N: a corrupted sample
            return [self.ap.time_us // 1000, *self.faults.corrupt((*pos, *vel), "position")]
        return [self.ap.time_us // 1000, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2]]

    def odometry(self) -> list[Any]:
        pos, vel, q, om = self.estimate()
        if self.faults.bad_left > 0:  # SIM_FI_BAD_N: a corrupted sample
            c = self.faults.corrupt((*pos, *vel), "position")
            pos, vel = (c[0], c[1], c[2]), (c[3], c[4], c[5])
            self.faults.bad_left += 1  # one sample: position and attitude corrupted together
            a = self.faults.corrupt((*q, *om), "attitude")
            q, om = (a[0], a[1], a[2], a[3]), (a[4], a[5], a[6])
        cov = _COV_UNKNOWN
        t = self.ap.time_us
        if self._ned_velocity:
            # PX4 >= 1.14 forwards EKF2's odometry: velocity in NED, child frame LOCAL_NED
            return [t, 1, 1, pos[0], pos[1], pos[2], list(q), vel[0], vel[1], vel[2],
                    om[0], om[1], om[2], cov, cov, 0, 8, 100]
        w, x, y, z = q
        # velocity NED -> body FRD: R^T v
        vb = ((1 - 2 * (y * y + z * z)) * vel[0] + 2 * (x * y + w * z) * vel[1]
              + 2 * (x * z - w * y) * vel[2],
              2 * (x * y - w * z) * vel[0] + (1 - 2 * (x * x + z * z)) * vel[1]
              + 2 * (y * z + w * x) * vel[2],
              2 * (x * z + w * y) * vel[0] + 2 * (y * z - w * x) * vel[1]
              + (1 - 2 * (x * x + y * y)) * vel[2])
        return [t, 1, 12, pos[0], pos[1], pos[2], [w, x, y, z],
                vb[0], vb[1], vb[2], om[0], om[1], om[2], cov, cov, 0, 8, 100]

    def _latlon(self, north: float, east: float) -> tuple[int, int]:
        lat0, lon0, _ = self.home
        lat = lat0 + math.degrees(north / _EARTH_R_M)
        lon = lon0 + math.degrees(east / (_EARTH_R_M * math.cos(math.radians(lat0))))
        return round(lat * 1e7), round(lon * 1e7)

    def global_position_int(self) -> list[Any]:
        pos, vel, _, _ = self.estimate()
        lat, lon = self._latlon(pos[0], pos[1])
        alt0 = self.home[2]
        yaw = math.degrees(self.euler()[2]) % 360.0
        return [self.ap.time_us // 1000, lat, lon, round((alt0 - pos[2]) * 1000),
                round(-pos[2] * 1000), _i16(vel[0] * 100), _i16(vel[1] * 100),
                _i16(vel[2] * 100), int(yaw * 100) % 36000]

    def highres_imu(self) -> list[Any]:
        bd = self.ap.body
        _, _, _, om = self.estimate()
        alt = self.home[2] - bd.pz
        pres = 1013.25 * (1 - 2.25577e-5 * alt) ** 5.25588
        sf = bd.specific_force_frd()
        return [self.ap.time_us, sf[0], sf[1], sf[2], om[0], om[1], om[2],
                0.21, 0.0, 0.42, pres, 0.0, alt, 25.0, 0x1FFF, 0]

    def attitude_target(self) -> list[Any]:
        ap = self.ap
        q = ap.q_sp
        r = ap.rate_sp
        return [ap.time_us // 1000, 0, list(q), r[0], r[1], r[2], ap.thrust_sp]

    def position_target_local_ned(self) -> list[Any]:
        ap = self.ap
        hp = ap._hold_pos
        return [ap.time_us // 1000, 1, 0xDF8, hp[0], hp[1], hp[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                ap._hold_yaw, 0.0]

    def vfr_hud(self) -> list[Any]:
        pos, vel, _, _ = self.estimate()
        gs = math.hypot(vel[0], vel[1])
        yaw = int(math.degrees(self.euler()[2]) % 360)
        return [gs, gs, yaw, round(self.ap.thrust_sp * 100),
                self.home[2] - pos[2], -vel[2]]

    def servo_output_raw(self) -> list[Any]:
        ap = self.ap
        u = ap.motor_cmd
        pw = [int(1000 + 1000 * x) if ap.commander.armed else 900 for x in u]
        return [ap.time_us & 0xFFFFFFFF, 0, *pw, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]

    def timesync(self) -> list[Any]:
        return [0, self.ap.time_us * 1000]

    def altitude(self) -> list[Any]:
        pos, _, _, _ = self.estimate()
        amsl = self.home[2] - pos[2]
        return [self.ap.time_us, amsl, amsl, -pos[2], -pos[2], _NAN, _NAN]

    def battery_status(self) -> list[Any]:
        v_mv, cur_ca, rem = self.b.battery()
        cells = [v_mv // 4] * 4 + [65535] * 6
        return [0, 1, 3, 2500, cells, cur_ca, -1, -1, rem, 0, 1, [0, 0, 0, 0], 0, 0]

    def home_position(self) -> list[Any]:
        lat0, lon0, alt0 = self.home
        return [round(lat0 * 1e7), round(lon0 * 1e7), round(alt0 * 1000),
                0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.ap.time_us]

    def extended_sys_state(self) -> list[Any]:
        ap = self.ap
        cmd = ap.commander
        if cmd.landed:
            state = 1
        elif cmd.mode.name == "TAKEOFF":
            state = 3
        elif cmd.mode.name == "LAND" or (cmd.mode.name == "RTL" and ap._rtl_phase == 2):
            state = 4
        else:
            state = 2
        return [0, state]

    def hil_state_quaternion(self) -> list[Any]:
        bd = self.ap.body
        lat, lon = self._latlon(bd.px, bd.py)
        alt = self.home[2] - bd.pz
        sf = bd.specific_force_frd()
        return [0, [bd.qw, bd.qx, bd.qy, bd.qz], bd.wx, bd.wy, bd.wz, lat, lon,
                int(alt * 1000), _i16(bd.vx * 100), _i16(bd.vy * 100), _i16(bd.vz * 100), 0, 0,
                _i16(sf[0] * 1000 / 9.81), _i16(sf[1] * 1000 / 9.81), _i16(sf[2] * 1000 / 9.81)]


def _i16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), ("TelemetryBuilder", "odometry_payload"))
