"""PX4 telemetry -> the controller's :class:`~quadinv_mav.control.types.State`, with staleness.

Sources: position and velocity from LOCAL_POSITION_NED, attitude and body rates from
ATTITUDE_QUATERNION (the streams requested at the loop rate); ODOMETRY (position, velocity,
attitude), HIGHRES_IMU's gyro and ATTITUDE only stand in while those are missing or older than
``PRIMARY_STALE_S``. ODOMETRY velocities in a body child frame are rotated to NED. Every
conversion from NED/FRD to NWU/FLU and the paper's angles goes through ``quadinv_mav.frames``.
Receive times are on the flight's clock (simulated time in lockstep).

The tracker also follows the target's HEARTBEAT (armed, PX4 main/sub mode), EXTENDED_SYS_STATE
(landed state), SYS_STATUS (battery, sensor health bits), BATTERY_STATUS (battery),
AUTOPILOT_VERSION and STATUSTEXT.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from typing import Any

from quadinv_mav import frames
from quadinv_mav.control.types import State
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.offboard.estimate import state_from_ned
from quadinv_mav.offboard.gate import TelemetryGate

log = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO = 4
PX4_SUB_LOITER = 3
PX4_SUB_LAND = 6
_BODY_FRAMES = {mavlink2.MAV_FRAME_BODY_FRD, mavlink2.MAV_FRAME_BODY_NED}
PRIMARY_STALE_S = 0.1
"""ODOMETRY and HIGHRES_IMU stand in for LOCAL_POSITION_NED / ATTITUDE_QUATERNION (the streams
requested at the loop rate) only when those are older than this (flight clock, s): mixing in
lower-rate sources whenever they happen to arrive made the state depend on their phase (and
on the rounding of ODOMETRY's body-frame velocity), so lockstep runs were not repeatable."""
_UINT16_MAX = 0xFFFF
_SENSOR_NAMES: tuple[tuple[int, str], ...] = tuple(
    (bit, e.name.removeprefix("MAV_SYS_STATUS_").removeprefix("SENSOR_").lower())
    for bit, e in sorted(mavlink2.enums["MAV_SYS_STATUS_SENSOR"].items())
    if bit > 0 and bit & (bit - 1) == 0 and not e.name.endswith("_ENUM_END"))
_MODE_NAMES = {(6, 0): "OFFBOARD", (4, 3): "HOLD", (4, 6): "LAND", (4, 5): "RTL",
               (4, 4): "MISSION", (4, 2): "TAKEOFF", (3, 0): "POSCTL", (2, 0): "ALTCTL",
               (1, 0): "MANUAL", (7, 0): "STABILIZED", (5, 0): "ACRO"}
"""PX4 (main mode, sub mode of AUTO) -> its name."""
_ATTITUDE_MSGS = {"ATTITUDE_QUATERNION", "ODOMETRY", "ATTITUDE"}


def px4_version(flight_sw_version: int) -> tuple[int, int, int]:
    """(major, minor, patch) of AUTOPILOT_VERSION.flight_sw_version (PX4 packs 0xMMmmpptt)."""
    v = int(flight_sw_version)
    return ((v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF)


class TelemetryTracker:
    """A link listener keeping the newest vehicle state and status of one target system."""

    def __init__(self, now: Callable[[], float], target_sysid: int | None = None,
                 on_pacing: Callable[[], None] | None = None,
                 pacing: str = "ATTITUDE_QUATERNION") -> None:
        self._now = now
        self.target_sysid = target_sysid
        self.on_pacing = on_pacing
        self.pacing = pacing
        self.pos_ned_m: Vec3 | None = None
        self.vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
        self.q_ned_frd: Quat | None = None
        self.omega_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
        self.t_pos_s = -math.inf
        self.t_att_s = -math.inf
        self.pos_sample_s = math.nan
        """The autopilot's time of the position sample in use (time_boot_ms), s; NaN when the
        source carries none."""
        self.att_sample_s = math.nan
        """The autopilot's time of the attitude sample in use, s."""
        self.accel_frd_m_s2: Vec3 = (0.0, 0.0, 0.0)
        """Specific force FRD (HIGHRES_IMU xacc..zacc), m/s^2: about (0, 0, -g) in hover."""
        self.t_imu_s = -math.inf
        """Flight time of the newest finite HIGHRES_IMU."""
        self.t_primary_pos_s = -math.inf
        """Receive time of the newest LOCAL_POSITION_NED (the primary position source)."""
        self.t_primary_att_s = -math.inf
        """Receive time of the newest ATTITUDE_QUATERNION (the primary attitude source)."""
        self.t_pacing_mono = 0.0
        """time.monotonic() at the newest pacing message (telemetry-to-setpoint latency)."""
        self.armed = False
        self.main_mode = 0
        self.sub_mode = 0
        self.heartbeat_seen = False
        self.landed_state = mavlink2.MAV_LANDED_STATE_UNDEFINED
        self.autopilot_version: tuple[int, int, int] | None = None
        self.battery_v: float | None = None
        """Battery voltage, V (BATTERY_STATUS id 0: the sum of the cells; else SYS_STATUS)."""
        self.battery_remaining_pct: float | None = None
        self.health: dict[str, bool] | None = None
        """SYS_STATUS: each present sensor/subsystem (MAV_SYS_STATUS_SENSOR name, lower case,
        e.g. ``3d_gyro``, ``prearm_check``) -> its health bit."""
        self._health_bits: tuple[int, int] | None = None
        self.statustext: list[str] = []
        self.counts: dict[str, int] = {}
        self.time_boot_s = 0.0
        """The autopilot's own time of the newest ATTITUDE_QUATERNION."""
        self.gate = TelemetryGate()
        """Checks every position and attitude sample before it reaches the state."""
        self._update_waiters: list[asyncio.Future[None]] = []
        self.state_ready = asyncio.Event()
        """Set once both a position and an attitude arrived."""

    # --- listener ----------------------------------------------------------------------------
    def __call__(self, msg: Any) -> None:
        if self.target_sysid is not None and msg.get_srcSystem() != self.target_sysid:
            return
        name = msg.get_type()
        handler = _HANDLERS.get(name)
        if handler is None:
            return
        self.counts[name] = self.counts.get(name, 0) + 1
        handler(self, msg)
        if not self.state_ready.is_set() and self.has_state:
            self.state_ready.set()
        if name == self.pacing:
            self.t_pacing_mono = time.monotonic()
            if self.on_pacing is not None:
                self.on_pacing()

    def _local_position(self, m: Any) -> None:
        now = self._now()
        pos, vel = (m.x, m.y, m.z), (m.vx, m.vy, m.vz)
        if self.gate.position(now, pos, vel, getattr(m, "time_boot_ms", None)) is not None:
            return  # counted by the gate; the state keeps the last good sample
        self.pos_ned_m = pos
        self.vel_ned_m_s = vel
        self.t_pos_s = self.t_primary_pos_s = now
        boot_ms = getattr(m, "time_boot_ms", None)
        self.pos_sample_s = boot_ms * 1e-3 if boot_ms is not None else math.nan

    def _attitude_quaternion(self, m: Any) -> None:
        self.time_boot_s = m.time_boot_ms * 1e-3
        if self._update_waiters:
            for fut in self._update_waiters:
                if not fut.done():
                    fut.set_result(None)
            self._update_waiters.clear()
        if self._set_attitude((m.q1, m.q2, m.q3, m.q4), (m.rollspeed, m.pitchspeed, m.yawspeed),
                              getattr(m, "time_boot_ms", None)):
            self.t_primary_att_s = self.t_att_s

    def _attitude(self, m: Any) -> None:
        if self.counts.get("ATTITUDE_QUATERNION") or self.counts.get("ODOMETRY"):
            return  # euler only as a fallback source
        if not all(map(math.isfinite, (m.roll, m.pitch, m.yaw))):
            self.gate.attitude(self._now(), (math.nan,) * 4, (0.0, 0.0, 0.0))  # counted
            return
        self._set_attitude(frames.euler_zyx_to_q_ned_frd(m.roll, m.pitch, m.yaw),
                           (m.rollspeed, m.pitchspeed, m.yawspeed),
                           getattr(m, "time_boot_ms", None))

    def _set_attitude(self, q: Quat, omega_frd: Vec3, boot_ms: int | None = None) -> bool:
        """Take an attitude sample through the gate; False when it was rejected."""
        now = self._now()
        if self.gate.attitude(now, q, omega_frd, boot_ms) is not None:
            return False  # counted by the gate; the state keeps the last good sample
        self.q_ned_frd = frames.quat_normalize(q)
        self.omega_frd_rad_s = omega_frd
        self.t_att_s = now
        self.att_sample_s = boot_ms * 1e-3 if boot_ms is not None else math.nan
        return True

    def _odometry(self, m: Any) -> None:
        q = (m.q[0], m.q[1], m.q[2], m.q[3])
        if m.frame_id not in (mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_FRD, 0):
            return  # a vision/mocap odometry in another frame: not ours to fuse
        now = self._now()
        if now - self.t_primary_att_s > PRIMARY_STALE_S \
                and self._set_attitude(q, (m.rollspeed, m.pitchspeed, m.yawspeed)):
            self.att_sample_s = getattr(m, "time_usec", math.nan) * 1e-6
        if now - self.t_primary_pos_s <= PRIMARY_STALE_S:
            return
        if self.q_ned_frd is None:
            return
        v = (m.vx, m.vy, m.vz)
        body = m.child_frame_id in _BODY_FRAMES
        vel = frames.frd_to_ned(self.q_ned_frd, v) if body and all(map(math.isfinite, v)) else v
        if self.gate.position(now, (m.x, m.y, m.z), vel) is not None:
            return  # counted by the gate
        self.pos_ned_m = (m.x, m.y, m.z)
        self.vel_ned_m_s = vel
        self.t_pos_s = now
        self.pos_sample_s = getattr(m, "time_usec", math.nan) * 1e-6

    def _highres_imu(self, m: Any) -> None:
        acc = (m.xacc, m.yacc, m.zacc)
        if all(map(math.isfinite, acc)):
            self.accel_frd_m_s2 = acc
            self.t_imu_s = self._now()
        if self.t_att_s == -math.inf:
            return  # rates without an attitude are of no use
        if self._now() - self.t_primary_att_s <= PRIMARY_STALE_S:
            return  # the attitude stream's own rates
        w = (m.xgyro, m.ygyro, m.zgyro)
        if self.gate.rates(w) is None:
            self.omega_frd_rad_s = w

    def _heartbeat(self, m: Any) -> None:
        if m.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            return  # another client's heartbeat
        self.heartbeat_seen = True
        self.armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        self.main_mode = (m.custom_mode >> 16) & 0xFF
        self.sub_mode = (m.custom_mode >> 24) & 0xFF

    def note_accepted(self, *, armed: bool | None = None,
                      mode: tuple[int, int] | None = None) -> None:
        """The autopilot accepted ARM/DISARM or a mode (its COMMAND_ACK): the state it shows
        from now until a heartbeat says otherwise. Under loss the next heartbeat may be
        seconds away, and the mission monitor must not read the one before the command as a
        disarm or a mode change."""
        if armed is not None:
            self.armed = armed
        if mode is not None:
            self.main_mode, self.sub_mode = mode

    def _extended_sys_state(self, m: Any) -> None:
        self.landed_state = m.landed_state

    def _sys_status(self, m: Any) -> None:
        if m.voltage_battery != _UINT16_MAX:
            self.battery_v = m.voltage_battery * 1e-3
        if m.battery_remaining >= 0:
            self.battery_remaining_pct = float(m.battery_remaining)
        bits = (m.onboard_control_sensors_present, m.onboard_control_sensors_health)
        if bits != self._health_bits:  # names only when the bits change (1 Hz message)
            self._health_bits = bits
            present, healthy = bits
            self.health = {name: bool(healthy & bit) for bit, name in _SENSOR_NAMES
                           if present & bit}

    def _battery_status(self, m: Any) -> None:
        if m.id != 0:
            return  # the first battery only
        cells = [v for v in m.voltages if v != _UINT16_MAX]
        if cells:
            self.battery_v = sum(cells) * 1e-3
        if m.battery_remaining >= 0:
            self.battery_remaining_pct = float(m.battery_remaining)

    def _autopilot_version(self, m: Any) -> None:
        self.autopilot_version = px4_version(m.flight_sw_version)

    def _statustext(self, m: Any) -> None:
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode(errors="replace")
        self.statustext.append(text)
        del self.statustext[:-20]
        log.info("autopilot: %s", text)

    async def wait_update(self) -> None:
        """Until the next ATTITUDE_QUATERNION."""
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._update_waiters.append(fut)
        await fut

    # --- queries -----------------------------------------------------------------------------
    @property
    def has_state(self) -> bool:
        return self.pos_ned_m is not None and self.q_ned_frd is not None

    def age_s(self, now: float) -> float:
        """Age of the older of position and attitude (inf before both arrived)."""
        return now - min(self.t_pos_s, self.t_att_s)

    @property
    def in_offboard(self) -> bool:
        return self.main_mode == PX4_MAIN_OFFBOARD

    @property
    def mode_name(self) -> str:
        return _MODE_NAMES.get((self.main_mode, self.sub_mode if self.main_mode == 4 else 0),
                         f"{self.main_mode}/{self.sub_mode}")

    @property
    def on_ground(self) -> bool:
        return self.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND

    def state(self) -> State:
        """The controller's state (NWU, paper angles); requires :attr:`has_state`."""
        assert self.pos_ned_m is not None and self.q_ned_frd is not None
        return state_from_ned(self.pos_ned_m, self.vel_ned_m_s, self.q_ned_frd,
                              self.omega_frd_rad_s)

    def tilt_rad(self) -> float:
        """Angle between body z and world z (0 level)."""
        if self.q_ned_frd is None:
            return 0.0
        _w, x, y, _z = self.q_ned_frd
        return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


_HANDLERS: dict[str, Callable[[TelemetryTracker, Any], None]] = {
    "LOCAL_POSITION_NED": TelemetryTracker._local_position,
    "ATTITUDE_QUATERNION": TelemetryTracker._attitude_quaternion,
    "ATTITUDE": TelemetryTracker._attitude,
    "ODOMETRY": TelemetryTracker._odometry,
    "HIGHRES_IMU": TelemetryTracker._highres_imu,
    "HEARTBEAT": TelemetryTracker._heartbeat,
    "EXTENDED_SYS_STATE": TelemetryTracker._extended_sys_state,
    "SYS_STATUS": TelemetryTracker._sys_status,
    "BATTERY_STATUS": TelemetryTracker._battery_status,
    "AUTOPILOT_VERSION": TelemetryTracker._autopilot_version,
    "STATUSTEXT": TelemetryTracker._statustext,
}
