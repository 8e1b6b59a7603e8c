"""One offboard flight over MAVLink: the PX4 sequence, the control loop, safety, the result.

``Flight(link, config, clock)`` runs inside an open :class:`~quadinv_mav.mavlink.link.MavLink`.
``await flight.run()`` does, with every loop a named task of one ``asyncio.TaskGroup``:

1. discover the autopilot, read AUTOPILOT_VERSION (refuse ``actuators`` on PX4 >= 1.14);
2. start the **control loop** (it streams from here on, never stopping until the end) with idle
   setpoints (zero rates, zero thrust), request LOCAL_POSITION_NED and ATTITUDE_QUATERNION at
   the loop rate (SET_MESSAGE_INTERVAL) and measure the achieved rates while pre-streaming for
   ``prestream_s`` (> 1 s, PX4's rule);
3. DO_SET_MODE(offboard), check the ACK (refusal -> :class:`FlightError`), arm;
4. fly the mission: each tick takes the newest state, the reference, runs the controller and
   maps its output (rates or actuators); the safety supervisor turns stale telemetry into a
   hold (PX4 Hold) and then a landing, and geofence, altitude or tilt violations into a landing;
5. at the end of the mission, on ``request_land()`` (Ctrl-C, MQTT) or on an error: AUTO.LAND
   while the controller keeps flying a descent in case the mode change is not taken, wait for
   landed and disarmed (disarm ourselves if PX4 does not), then stop the stream.

A **watchdog** task sends a hold setpoint when the control loop has not sent one within its
deadline (a stalled step never silently stops the stream) and the deadline monitor counts the
missed periods. The clock is injected: wall time, or the emulator's simulated time in lockstep.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from quadinv_mav import frames
from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.gains import Gains
from quadinv_mav.control.limits import Limits
from quadinv_mav.control.mission import Mission, mission_from_mapping
from quadinv_mav.control.trajectory import Trajectory, goto_trajectory
from quadinv_mav.control.types import ControlOutput, Reference
from quadinv_mav.errors import FlightError, LinkError, QuadinvError
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target, discover
from quadinv_mav.mavlink.intervals import StreamRate, set_message_intervals
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.params import set_param
from quadinv_mav.mqtt.payloads import control_payload, state_payload, stats_payload
from quadinv_mav.offboard import px4
from quadinv_mav.offboard.clock import LockstepClock, WallClock
from quadinv_mav.offboard.deadline import DeadlineMonitor
from quadinv_mav.offboard.interfaces import (
    AbortCommand,
    Command,
    CommandResult,
    GotoCommand,
    HoldCommand,
    LandCommand,
    MissionCommand,
    TelemetrySink,
)
from quadinv_mav.offboard.output import RatesMapper, Setpoint, finite_output, make_mapper
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.preflight import Finding
from quadinv_mav.offboard.preflight_link import flight_preflight
from quadinv_mav.offboard.rate_loop import read_rate_loop_bandwidth
from quadinv_mav.offboard.record import FlightRecord
from quadinv_mav.offboard.safety import SafetySupervisor
from quadinv_mav.offboard.telemetry import TelemetryTracker
from quadinv_mav.offboard.watchdog import StallWatchdog

log = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]
Progress = Callable[[Mapping[str, Any]], None]

ARM_SETTLE_S = 0.001
"""The mission starts at the first control tick this long after the autopilot armed, s (less
than a lockstep quantum: the first tick strictly after the arming instant)."""
PUBLISH_INTERVAL_S = 0.05
"""Wall time between two offers of the telemetry payloads to the sinks (at most 20 Hz)."""
LIFTOFF_HEIGHT_M = 0.05
"""Height above the mission's start at which the vehicle counts as lifted off, m."""
STREAM_HOLD_GUARD_S = 3.0
"""Lockstep: the longest wall time the stream waits for a command's answer (the command layer
re-sends every 0.5 s, 4 tries)."""
TILT_MARGIN = 0.8
"""A commanded trajectory may need at most this share of ``max_tilt_deg`` (tracking adds)."""
THRUST_MARGIN = 0.8
"""... and at most this share of the motors' thrust (the attitude loop needs the rest)."""

MSG_SET_ATTITUDE_TARGET = mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
MSG_SET_ACTUATOR_CONTROL_TARGET = mavlink2.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET

PHASES = ("connect", "prestream", "arming", "mission", "hold", "landing", "done")


_RAMP_SAMPLES = 24
"""Samples of each speed ramp of a circle piece for the speed check."""
_MINJERK_ACCEL_PEAKS = (0.5 - math.sqrt(3.0) / 6.0, 0.5 + math.sqrt(3.0) / 6.0)
"""Where a min-jerk move's acceleration peaks, as fractions of its duration."""


def _fence_points(traj: Trajectory, center_nwu_m: Vec3) -> list[Vec3]:
    """Points (NWU, m) whose being inside a convex fence centred on ``center_nwu_m`` means
    ``traj`` is: a straight piece's two ends; for a circle piece, the points of its horizontal
    circle nearest to and farthest from the centre."""
    home = center_nwu_m
    pts: list[Vec3] = []
    for p in traj.pieces:
        c = p.circle
        if c is None:
            pts += [p.p0_nwu_m, p.p1_nwu_m]
            continue
        dx, dy = c.center_nwu_m[0] - home[0], c.center_nwu_m[1] - home[1]
        d = math.hypot(dx, dy)
        ux, uy = (dx / d, dy / d) if d > 0.0 else (1.0, 0.0)
        for k in (-1.0, 1.0):
            pts.append((c.center_nwu_m[0] + k * c.radius_m * ux,
                        c.center_nwu_m[1] + k * c.radius_m * uy, c.center_nwu_m[2]))
    return pts


def _accel_peak_times(traj: Trajectory) -> list[float]:
    """Times (s) at which ``traj``'s acceleration is largest: each straight piece's two
    peaks; a circle piece's speed ramps (sampled) and its cruise (centripetal, constant)."""
    out: list[float] = []
    for p in traj.pieces:
        c = p.circle
        if c is None:
            out += [p.t0_s + p.duration_s * f for f in _MINJERK_ACCEL_PEAKS]
            continue
        ramp = min(c.ramp_s, p.duration_s / 2.0)
        for i in range(_RAMP_SAMPLES + 1):
            f = ramp * i / _RAMP_SAMPLES
            out += [p.t0_s + f, p.t1_s - f]
        out.append(p.t0_s + p.duration_s / 2.0)
    return out


@dataclass(frozen=True)
class FlightConfig:
    vehicle: VehicleParams
    gains: Gains
    mission: Mission
    limits: Limits = field(default_factory=Limits)
    params: OffboardParams = field(default_factory=OffboardParams)
    output: str = "rates"
    target_sysid: int | None = None
    discover_timeout_s: float = 10.0
    preflight_force: bool = False
    """Fly despite a preflight finding that ends the flight in a failsafe (``fly --force``)."""


@dataclass
class FlightResult:
    """The summary of a flight (``to_json`` gives the ``fly --json`` object)."""

    mission: str
    output: str
    lockstep: bool
    rms_pos_err_m: Vec3
    max_pos_err_m: Vec3
    loop_rate_hz: float
    missed_deadlines: int
    landed: bool
    disarmed: bool
    mission_completed: bool
    failsafe: str
    duration_s: float
    jitter_p50_ms: float
    jitter_p99_ms: float
    latency_p50_us: float
    latency_p99_us: float
    watchdog_sends: int
    setpoints_sent: int
    telemetry_rates_hz: dict[str, float]
    autopilot_version: str
    events: list[tuple[float, str]] = field(default_factory=list)
    remote: dict[str, Any] = field(default_factory=dict)  # adapters' summaries (mqtt: acks)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON values; a figure that does not exist (no mission sample: the errors
        are NaN) is ``null``, so the object stays strict JSON."""
        d = dict(self.__dict__)
        d["events"] = [[round(t, 3), what] for t, what in self.events]
        d["rms_pos_err_m"] = [_json_float(v, 6) for v in self.rms_pos_err_m]
        d["max_pos_err_m"] = [_json_float(v, 6) for v in self.max_pos_err_m]
        for k in ("loop_rate_hz", "duration_s", "jitter_p50_ms", "jitter_p99_ms",
                  "latency_p50_us", "latency_p99_us"):
            d[k] = _json_float(d[k], 4)
        return d


def _json_float(v: float, digits: int) -> float | None:
    return round(float(v), digits) if math.isfinite(v) else None


class Flight:
    """The flight (module docstring); also the :class:`VehicleCommander` of remote adapters."""

    def __init__(self, link: MavLink, config: FlightConfig, clock: WallClock | LockstepClock,
                 *, sinks: tuple[TelemetrySink, ...] = (), progress: Progress | None = None,
                 vehicle_id: str | None = None) -> None:
        self.link = link
        self.cfg = config
        self.p = config.params
        self.clock = clock
        self.sinks = sinks
        self.progress = progress
        self._vehicle_id = vehicle_id
        self.period_s = 1.0 / self.p.rate_hz
        self.mapper = make_mapper(config.output, config.vehicle, self.p)
        self.tracker = TelemetryTracker(clock.now, config.target_sysid,
                                        on_pacing=None if clock.lockstep else self._on_pacing)
        self.monitor = DeadlineMonitor(self.period_s, self.p.deadline_factor,
                                       wall_jitter=not clock.lockstep)
        self.record = FlightRecord()
        self.phase = "connect"
        self.target: Target | None = None
        self.version: tuple[int, int, int] | None = None
        self.rates: list[StreamRate] = []
        self.failsafe = ""
        self.preflight: list[Finding] = []
        self.mission_completed = False
        self._controller: DynamicInversionController | None = None
        self._traj: Trajectory | None = None
        self._traj_t0 = 0.0
        self._traj_is_mission = False
        self._safety: SafetySupervisor | None = None
        self._land_event = asyncio.Event()
        self._mission_t0_s: float | None = None
        """Flight-clock time from which the control loop starts the mission (after arming)."""
        self._mission_started = asyncio.Event()
        self._mission_clock0 = 0.0
        self._home_z_ned_m = 0.0
        self._stream_gate = asyncio.Event()
        self._stream_gate.set()
        self._stream_holds = 0
        self._land_hold = False
        self._hold_requested = False
        self._expected_mode = "OFFBOARD"
        self._expected_since = 0.0
        self._px4_lands = False
        self._grounded = False
        self._disturbance_case = 0
        self.events: list[tuple[float, str]] = []
        """(flight clock s, what): failsafe and sequence events, for the summary and tests."""
        self._stop = False
        self._last_sp: Setpoint = self.mapper.hold(0.0)
        self._last_send_wall = 0.0
        self._next_control_t = -math.inf
        self._t_start = 0.0
        self._last_progress_wall = 0.0
        self._last_publish_wall = 0.0
        self._last_control: tuple[str, Reference, Vec3, ControlOutput] | None = None
        """(segment, reference, reference NED, output) of the step that ran the controller."""
        self._compute_s = 0.0
        self._compute_n = 0
        self._stats_from = 0
        self._idle = self.mapper.hold(0.0)
        self._hover = self.mapper.hold(self.mapper.thrust.hover_norm)
        self._tasks: list[asyncio.Task[Any]] = []
        self._t_arm_ack: float | None = None
        link.add_listener(self.tracker)
        link.add_listener(clock.on_message)
        link.add_listener(self._on_command_ack)

    def _on_command_ack(self, msg: Any) -> None:
        """The flight-clock time at which the autopilot accepted ARM (parsed in order with
        the lockstep tick acknowledgements, so it is the simulated instant of arming)."""
        if (msg.get_type() == "COMMAND_ACK"
                and msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
                and msg.result == mavlink2.MAV_RESULT_ACCEPTED and self.target is not None
                and msg.get_srcSystem() == self.target.sysid and self.phase == "arming"
                and self._t_arm_ack is None):
            # Set here, in the listener, not when the sequence task resumes: in lockstep this
            # is the simulated instant of arming (the autopilot answers commands without
            # advancing time, in order with the tick acknowledgements), so the mission's first
            # tick does not depend on wall-clock scheduling.
            self._t_arm_ack = self.clock.now()
            self._mission_t0_s = self._t_arm_ack + ARM_SETTLE_S
            if isinstance(self.clock, LockstepClock):
                self.clock.resync()

    # --- VehicleCommander --------------------------------------------------------------------
    @property
    def vehicle_id(self) -> str:
        """The id on MQTT: the one given, else ``sys<the vehicle's sysid>`` (the target's, not
        our own 1/191, so flights of different vehicles differ by default); known after
        :meth:`connect` unless ``target_sysid`` was given."""
        if self._vehicle_id:
            return self._vehicle_id
        sysid = self.target.sysid if self.target else self.cfg.target_sysid
        if sysid is None:
            raise FlightError("the vehicle id sys<sysid> is known only after discovery: "
                              "connect() first, or give a vehicle id (--mqtt-id)")
        return f"sys{sysid}"

    async def submit(self, command: Command) -> CommandResult:
        """Validate a remote command fully, then apply it atomically (or reject, unchanged)."""
        if isinstance(command, LandCommand | AbortCommand):
            if self.phase in ("connect", "done"):
                return CommandResult(False, f"nothing to land: phase {self.phase}")
            self.request_land("remote " + ("abort" if isinstance(command, AbortCommand)
                                           else "land"))
            return CommandResult(True)
        if self.phase != "mission" or not self.tracker.has_state:
            return CommandResult(False, f"not flying a mission (phase {self.phase})")
        here = self.tracker.pos_ned_m
        assert here is not None
        psi = self.tracker.state().eta_rad[2]
        try:
            if isinstance(command, HoldCommand):
                traj = goto_trajectory(here, here, duration_s=1.0, start_yaw_rad=psi)
            elif isinstance(command, GotoCommand):
                if command.speed_m_s is None and command.duration_s is None:
                    speed: float | None = 1.0
                else:
                    speed = command.speed_m_s
                yaw = None if command.yaw_deg is None else math.radians(command.yaw_deg)
                traj = goto_trajectory(here, command.position_ned_m, speed_m_s=speed,
                                       duration_s=command.duration_s, start_yaw_rad=psi,
                                       yaw_rad=yaw)
            elif isinstance(command, MissionCommand):
                traj = mission_from_mapping(command.mission).trajectory(here, psi)
            else:
                return CommandResult(False, f"unknown command {type(command).__name__}")
        except QuadinvError as exc:
            return CommandResult(False, str(exc))
        reason = self._outside_fence(traj) or self._too_fast(traj)
        if reason:
            return CommandResult(False, reason)
        self._set_trajectory(traj, mission=False)
        return CommandResult(True)

    def _outside_fence(self, traj: Trajectory) -> str:
        """Why ``traj`` leaves the geofence or the altitude limit, or "". The fence (a disc
        around home, a ceiling) is convex and a straight min-jerk piece stays on the segment
        between its ends: its two ends decide. A circle piece is sampled."""
        assert self._safety is not None
        home = self._safety.home
        for p in map(frames.nwu_to_ned, _fence_points(traj, frames.ned_to_nwu(home))):
            if math.hypot(p[0] - home[0], p[1] - home[1]) > self.p.geofence_radius_m:
                return f"outside the geofence ({self.p.geofence_radius_m:g} m from the start)"
            if home[2] - p[2] > self.p.max_altitude_m:
                return f"above the altitude limit ({self.p.max_altitude_m:g} m)"
        return ""

    def _too_fast(self, traj: Trajectory) -> str:
        """Why ``traj`` cannot be flown (its reference needs more tilt than TILT_MARGIN of the
        tilt that aborts the mission, or more thrust than THRUST_MARGIN of the motors'), or
        "". Checked at each straight piece's two acceleration peaks (a min-jerk move's
        acceleration peaks at 0.211 and 0.789 of it) and along each circle piece."""
        v = self.cfg.vehicle
        g = v.gravity_m_s2
        tilt_max = math.radians(self.p.max_tilt_deg) * TILT_MARGIN
        acc_max = THRUST_MARGIN * 4.0 * v.motor_max_thrust_n / v.mass_kg
        for t in _accel_peak_times(traj):
            a = traj.reference_at(t).acc_nwu_m_s2
            up = a[2] + g  # the specific force the thrust must give, NWU (z up)
            horiz = math.hypot(a[0], a[1])
            tilt = math.atan2(horiz, up)
            if tilt > tilt_max or math.hypot(horiz, up) > acc_max:
                return (f"too fast to fly: the reference needs a tilt of {math.degrees(tilt):.0f}"
                        f" deg and {math.hypot(horiz, up):.1f} m/s^2 of thrust (limits "
                        f"{math.degrees(tilt_max):.0f} deg, {acc_max:.1f} m/s^2): slow it down")
        return ""

    # --- public control ----------------------------------------------------------------------
    def event(self, what: str) -> None:
        self.events.append((self.clock.now() - self._t_start, what))

    def request_land(self, reason: str, *, planned: bool = False) -> None:
        """End the mission now and land (idempotent; first reason wins). A landing that is
        not ``planned`` (the mission's end, reason "mission complete", is) is a failsafe."""
        planned = planned or reason == "mission complete"
        if not self._land_event.is_set():
            self.event(f"land: {reason}")
            log.log(logging.INFO if planned else logging.WARNING, "landing: %s", reason)
            if not self.failsafe and not planned:
                self.failsafe = reason
            if self.clock.lockstep and self.phase in ("mission", "hold") and not self._land_hold:
                # the hand-over to PX4's land at the very tick of the decision: simulated time
                # stands still (no setpoint) until the land command is answered
                self._land_hold = True
                self._hold_stream()
            self._land_event.set()

    # --- run ---------------------------------------------------------------------------------
    async def connect(self) -> Target:
        """Discover the autopilot (done by :meth:`run` when not called before)."""
        if self.target is None:
            self.target = await discover(self.link, sysid=self.cfg.target_sysid,
                                         timeout_s=self.cfg.discover_timeout_s)
            self.tracker.target_sysid = self.target.sysid
            log.info("target %d/%d autopilot %d", self.target.sysid, self.target.compid,
                     self.target.autopilot)
        return self.target

    def _set_phase(self, phase: str) -> None:
        self.phase = phase
        if self.progress is not None:
            self.progress({"event": f"phase {phase}", "t_s": self.clock.now() - self._t_start})

    async def run(self) -> FlightResult:
        cfg = self.cfg
        self.target = await self.connect()
        self.version = await px4.request_autopilot_version(self.link, self.target)
        if self.version is None and self.tracker.autopilot_version is not None:
            self.version = self.tracker.autopilot_version
        if cfg.output == "actuators":
            px4.check_actuator_output_supported(self.target, self.version)
        if isinstance(self.mapper, RatesMapper):
            await self._configure_rate_mapping(self.mapper)
        await self._preflight()
        self._t_start = self.clock.now()
        stall_watchdog = self._start_stall_watchdog()
        try:
            async with asyncio.TaskGroup() as tg:
                self._tasks = [
                    tg.create_task(self._control_loop(), name="control loop"),
                    tg.create_task(self._watchdog(), name="setpoint watchdog"),
                ]
                try:
                    await self._sequence()
                finally:
                    self._stop = True
                    self._stream_gate.set()
        except* FlightError as eg:
            raise eg.exceptions[0] from None
        except* QuadinvError as eg:
            raise eg.exceptions[0] from None
        finally:
            if stall_watchdog is not None:
                stall_watchdog.stop()
        return self._result()

    async def _preflight(self) -> None:
        """Refuse a failsafe finding (unless forced); apply the mission's disturbance."""
        assert self.target is not None
        self.preflight = await flight_preflight(self.link, self.target, self.version,
                                                self.tracker.health, self.cfg.mission,
                                                force=self.cfg.preflight_force)
        # The emulator's input disturbance: off now, switched on when the mission starts so
        # that sin(5 t) is in mission time (as in the paper) and lockstep runs repeat exactly.
        dist = self.cfg.mission.disturbance
        got = await set_param(self.link, self.target, "SIM_DIST_CASE", 0)
        self._disturbance_case = 3 if dist == "paper_case3" and got is not None else 0
        if got is None and dist == "paper_case3":
            log.warning("mission disturbance %s: the autopilot has no SIM_DIST_CASE (not the "
                        "bundled emulator); flying without it", dist)

    async def _configure_rate_mapping(self, mapper: RatesMapper) -> None:
        assert self.target is not None
        if self.p.rate_loop_bandwidth_rad_s > 0:
            return
        b = await read_rate_loop_bandwidth(self.link, self.target, self.cfg.vehicle)
        if b is None or not all(v > 0 for v in b):
            f = self.p.fallback_bandwidth_rad_s
            log.warning("autopilot rate gains unknown: assuming a %.1f rad/s rate loop", f)
            b = (f, f, f)
        mapper.set_bandwidth(b)
        log.info("rate-loop bandwidth roll/pitch/yaw %.2f / %.2f / %.2f rad/s", *b)

    async def _sequence(self) -> None:
        assert self.target is not None
        link, target, p = self.link, self.target, self.p
        if isinstance(self.clock, LockstepClock) and self.clock.acks == 0:
            # Lockstep time is known from the first tick acknowledgement of our stream (the
            # emulator's idle grants before it send none): until then now() is 0, not the
            # emulator's time, and the flight's times (events, record, duration) and the
            # pre-stream would count from 0 instead of the stream's start.
            await self.clock.sleep(1e-6, wall_timeout_s=2.0)
            self._t_start = self.clock.now()
        self._set_phase("prestream")
        t0 = self.clock.now()
        self.rates = await set_message_intervals(
            link, target, {"LOCAL_POSITION_NED": p.rate_hz, "ATTITUDE_QUATERNION": p.rate_hz},
            measure_s=max(0.5, p.prestream_s * 0.5))
        for r in self.rates:
            log.info("stream %s: requested %.0f Hz (%s), achieved %.1f Hz", r.name,
                     r.requested_hz, r.result, r.achieved_hz)
        await self._wait_state(5.0)
        wall0, boot0 = time.monotonic(), self.tracker.time_boot_s
        ticks0 = (self.clock.now(), self.clock.acks) if isinstance(self.clock, LockstepClock) \
            else None
        await self._clock_sleep_until(t0 + p.prestream_s)
        # PX4 counts the stream in its own time (SITL runs at 0.98-0.99x): wait for that too
        try:
            async with asyncio.timeout(5.0):
                while self.tracker.time_boot_s - boot0 < p.prestream_s:
                    await self.tracker.wait_update()
        except TimeoutError:
            pass
        # judged over the whole window (at least prestream_s of the autopilot's time): the
        # flight-clock sleep alone can be empty when interval measuring took that long
        self._check_clock_kind(time.monotonic() - wall0, self.tracker.time_boot_s - boot0)
        if ticks0 is not None:
            self._check_lockstep_rate(*ticks0)
        if self._land_event.is_set():
            raise FlightError(f"flight aborted before takeoff: {self.failsafe}")
        self._set_phase("arming")
        self._controller = DynamicInversionController(self.cfg.vehicle, self.cfg.gains,
                                                      self.cfg.limits)
        await px4.set_mode(link, target, "offboard", self.tracker)
        try:
            await px4.arm(link, target, self.tracker)
        except LinkError:
            # no ACK at all: the vehicle may have armed all the same (the ACKs were lost);
            # it is still on the ground, so disarm (harmless if it did not arm) and fail
            log.error("no answer to ARM: disarming in case it armed")
            self._mission_t0_s = None
            self._set_phase("done")  # idle setpoints; a late ARM ACK starts nothing
            with contextlib.suppress(QuadinvError):
                await px4.disarm(link, target)
            raise
        # The control loop starts the mission at its first tick after the autopilot armed
        # (_on_command_ack set the instant); a fallback if that ACK was not seen.
        if self._mission_t0_s is None:
            self._mission_t0_s = self.clock.now() + ARM_SETTLE_S
        try:
            await self._fly_mission()
        finally:
            await self._land_and_disarm()  # releases a stream hold of request_land

    def _check_clock_kind(self, wall_s: float, autopilot_s: float) -> None:
        """The autopilot's clock against ours over the pre-stream: a lockstep emulator flown on
        the wall clock (or a real-time autopilot flown with --lockstep) is refused here."""
        if wall_s <= 0.2 or autopilot_s <= 0.0:
            return
        ratio = autopilot_s / wall_s
        if not self.clock.lockstep and not 0.85 <= ratio <= 1.15:
            raise FlightError(
                f"the autopilot's clock ran {ratio:.2f}x wall time while we streamed: it is "
                "sim_bridge in --lockstep (time advances with our setpoints); fly with "
                "--lockstep, or run the emulator with --speed 1")
        if self.clock.lockstep and isinstance(self.clock, LockstepClock) \
                and self.clock.acks < 0.5 * self.p.prestream_s * 50:
            raise FlightError(
                f"only {self.clock.acks} lockstep tick acknowledgements in "
                f"{self.p.prestream_s:g} s: the autopilot is not sim_bridge --lockstep; "
                "fly without --lockstep")

    def _check_lockstep_rate(self, t0: float, acks0: int) -> None:
        """Lockstep: one setpoint grants one quantum, so the loop cannot run faster than the
        emulator's quantum rate (measured from the ticks of the pre-stream); a faster --rate
        would fly at the quantum rate with every period counted as a missed deadline."""
        assert isinstance(self.clock, LockstepClock)
        n, dt = self.clock.acks - acks0, self.clock.now() - t0
        if n < 2 or dt <= 0.0:
            return
        quantum_hz = n / dt
        if self.p.rate_hz > quantum_hz * 1.01:
            raise FlightError(
                f"--rate {self.p.rate_hz:g} Hz is faster than the emulator's lockstep rate "
                f"({quantum_hz:.0f} Hz, one quantum per setpoint): fly at <= {quantum_hz:.0f} "
                f"Hz, or start the emulator with --lockstep-rate {self.p.rate_hz:g}")

    async def _wait_state(self, timeout_s: float) -> None:
        try:
            async with asyncio.timeout(timeout_s):
                await self.tracker.state_ready.wait()
        except TimeoutError:
            raise FlightError(
                f"no position/attitude telemetry within {timeout_s:g} s (got "
                f"{', '.join(sorted(self.tracker.counts)) or 'nothing'}); the controller needs "
                "LOCAL_POSITION_NED or ODOMETRY and ATTITUDE_QUATERNION") from None

    async def _clock_sleep_until(self, t: float) -> None:
        """Sleep on the flight clock until ``t``; a landing request ends it early."""
        dt = t - self.clock.now()
        if dt <= 0 or self._land_event.is_set():
            return
        sleeper = asyncio.ensure_future(self.clock.sleep(dt, wall_timeout_s=max(30.0, 3 * dt)))
        lander = asyncio.ensure_future(self._land_event.wait())
        try:
            await asyncio.wait({sleeper, lander}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            sleeper.cancel()
            lander.cancel()

    async def _fly_mission(self) -> None:
        """Until the mission ends: every decision (start, completion, a mode PX4 left) is taken
        by the control loop at a tick (:meth:`_step`), so lockstep flights repeat exactly."""
        started = asyncio.ensure_future(self._mission_started.wait())
        landing = asyncio.ensure_future(self._land_event.wait())
        try:
            await asyncio.wait({started, landing}, return_when=asyncio.FIRST_COMPLETED)
            await self._land_event.wait()
        finally:
            started.cancel()
            landing.cancel()

    def _start_mission(self, t: float) -> None:
        """At a control tick after arming: the mission's trajectory from the state now."""
        tr = self.tracker
        here = tr.pos_ned_m
        assert here is not None
        psi = tr.state().eta_rad[2]
        self._safety = SafetySupervisor(self.p, here)
        self._home_z_ned_m = here[2]
        self._mission_clock0 = t
        try:
            traj = self.cfg.mission.trajectory(here, psi)
        except QuadinvError as exc:
            self._mission_t0_s = None  # not again at the next tick
            self.request_land(f"mission: {exc}")
            return
        self._grounded = tr.on_ground
        self._set_trajectory(traj, mission=True, t0=t)
        self._set_phase("mission")
        self._expect_mode("OFFBOARD")
        self._mission_started.set()
        if self._disturbance_case:
            self._hold_stream()  # lockstep: the disturbance starts at this very quantum
            self._spawn(self._start_disturbance(), "emulator disturbance")

    def _mission_checks(self, t: float) -> None:
        """Each control tick of the mission: completion, and PX4 leaving our mode."""
        tr = self.tracker
        mode = tr.mode_name
        if (mode != self._expected_mode and tr.armed
                and t - self._expected_since > 1.5):
            self.request_land(f"the autopilot left {self._expected_mode} (mode {mode})"
                              f"{px4.autopilot_said(tr)}")
            return
        if not tr.armed and tr.heartbeat_seen and t - self._expected_since > 1.5:
            self.request_land("the autopilot disarmed the vehicle")  # end the flight
            return
        cur = self._traj
        if cur is None or self._since(t, self._traj_t0) < cur.duration_s:
            return
        if self._traj_is_mission:
            self.mission_completed = True
            self.request_land("mission complete")
        elif cur.phases and cur.phases[-1].startswith("land"):
            # a commanded trajectory is a reference to hold at its end, unless it lands
            self.request_land("commanded mission complete (it ends with a landing)",
                              planned=True)

    def _since(self, t: float, t0: float) -> float:
        """``t - t0``; in lockstep exactly the whole milliseconds between them, so that the
        same mission time gives bit-identical references and controller steps."""
        d = t - t0
        return round(d * 1e3) * 1e-3 if self.clock.lockstep else d

    def _hold_stream(self) -> None:
        """Lockstep: stop granting simulated time (no setpoint) until :meth:`_release_stream`,
        so that a command takes effect at a tick that does not depend on wall-clock round
        trips. Without lockstep it does nothing."""
        if self.clock.lockstep:
            self._stream_holds += 1
            self._stream_gate.clear()

    def _release_stream(self) -> None:
        if self.clock.lockstep and self._stream_holds > 0:
            self._stream_holds -= 1
            if self._stream_holds == 0:
                self._stream_gate.set()

    async def _start_disturbance(self) -> None:
        assert self.target is not None
        try:
            got = await set_param(self.link, self.target, "SIM_DIST_CASE",
                                  self._disturbance_case)
        finally:
            self._release_stream()
        if got is None or int(got) != self._disturbance_case:
            self.request_land(f"SIM_DIST_CASE: set {self._disturbance_case}, got {got}")
        else:
            self.event(f"emulator disturbance case {self._disturbance_case} on")

    def _expect_mode(self, mode: str) -> None:
        """The PX4 mode we asked for; another one (a PX4 failsafe) ends the mission."""
        self._expected_mode = mode
        self._expected_since = self.clock.now()

    def _set_trajectory(self, traj: Trajectory, *, mission: bool, t0: float | None = None
                        ) -> None:
        self._traj = traj
        self._traj_t0 = self.clock.now() if t0 is None else t0
        self._traj_is_mission = mission

    async def _land_and_disarm(self) -> None:
        assert self.target is not None
        if not self.tracker.armed and self.phase != "mission":
            if self._land_hold:
                self._land_hold = False
                self._release_stream()
            return
        self._set_phase("landing")
        here = self.tracker.pos_ned_m
        if here is not None and self._safety is not None:
            psi = self.tracker.state().eta_rad[2]
            ground = (here[0], here[1], self.cfg.mission.header.ground_z_ned_m)
            if ground[2] > here[2] + 0.05:
                self._set_trajectory(goto_trajectory(here, ground, speed_m_s=0.7,
                                                     start_yaw_rad=psi), mission=False)
        deadline = self.clock.now() + self.p.land_timeout_s
        try:
            await px4.set_mode(self.link, self.target, "land", self.tracker)
            self._px4_lands = True
            self.event("AUTO.LAND accepted")
        except QuadinvError as exc:
            log.warning("AUTO.LAND not taken (%s): descending in offboard", exc)
        finally:
            if self._land_hold:
                self._land_hold = False
                self._release_stream()
        t_ground: float | None = None
        frozen = (self.clock.now(), time.monotonic())  # lockstep: the clock may stop for ever
        while self.clock.now() < deadline:
            if not self.tracker.armed and self.tracker.heartbeat_seen:
                break
            if self.clock.now() != frozen[0]:
                frozen = (self.clock.now(), time.monotonic())
            elif time.monotonic() - frozen[1] > self.p.lockstep_silence_s:
                log.error("the flight clock stood still %.1f s of wall time while landing: "
                          "giving up on the landing (the emulator is gone)",
                          self.p.lockstep_silence_s)
                break
            if self.tracker.on_ground:
                t_ground = t_ground if t_ground is not None else self.clock.now()
                if self.clock.now() - t_ground > 3.0:
                    try:
                        await px4.disarm(self.link, self.target)
                    except QuadinvError as exc:
                        log.warning("disarm: %s", exc)
                    t_ground = self.clock.now()
            await self.clock.sleep(0.02, wall_timeout_s=1.0)
        else:
            log.error("not disarmed %.0f s after landing started", self.p.land_timeout_s)
        # a little more stream so the final state (disarmed, landed) comes back in lockstep
        await self.clock.sleep(0.2, wall_timeout_s=2.0)
        self._set_phase("done")

    # --- the control loop --------------------------------------------------------------------
    def _on_pacing(self) -> None:
        """Wall clock: the pacing telemetry message just arrived; step and send right here
        (no task switch between fresh state and setpoint). At most one step per quarter
        period; the control loop task covers late or missing telemetry."""
        if self._stop or self.phase == "connect" or self.target is None:
            return
        if time.monotonic() - self._last_send_wall < 0.25 * self.period_s:
            return
        t = self.clock.now()
        self._send(self._step(t), t, pace=True, fresh=True)

    async def _control_loop(self) -> None:
        if not self.clock.lockstep:
            await self._wall_fallback_loop()
            return
        clock, period = self.clock, self.period_s
        assert isinstance(clock, LockstepClock)
        tick_timeout = self.p.tick_timeout_s
        gate = self._stream_gate
        silent_since, silence_s = 0.0, self.p.lockstep_silence_s
        while not self._stop:
            if not gate.is_set():
                # a command is taking effect at this simulated instant (_hold_stream); a
                # wall-time guard keeps the stream alive if its answer never comes
                try:
                    async with asyncio.timeout(STREAM_HOLD_GUARD_S):
                        await gate.wait()
                except TimeoutError:
                    log.warning("lockstep stream held %.1f s for a command: streaming on",
                                STREAM_HOLD_GUARD_S)
                if self._stop:
                    break
            t = clock.now()
            if clock.acks == 0:
                self._send(self._idle, t, pace=False)  # no simulated time yet
            elif t >= self._next_control_t - 1e-9:
                self._next_control_t = (t + period if self._next_control_t == -math.inf
                                        or t - self._next_control_t > period
                                        else self._next_control_t + period)
                sp = self._step(t)
                self._send(sp, t, pace=True)
            else:
                self._send(self._last_sp, t, pace=False)  # lockstep: hold between control steps
            if not await clock.wait_grant(tick_timeout):
                # a lost setpoint (or a stalled emulator): send again; if it was only late,
                # wait_grant waits for both acknowledgements, so one setpoint stays in flight
                log.debug("no tick acknowledgement within %.2f s: re-sending", tick_timeout)
                now_wall = time.monotonic()
                silent_since = silent_since or now_wall
                if now_wall - silent_since > silence_s:
                    # simulated time would stand still for ever: nothing, staleness
                    # included, could end the flight
                    raise FlightError(
                        f"lockstep: no tick acknowledgement for {silence_s:g} s of wall "
                        "time: the emulator stopped (or is no longer in --lockstep)")
            else:
                silent_since = 0.0

    async def _wall_fallback_loop(self) -> None:
        """Wall clock: steps come from :meth:`_on_pacing`; when the pacing telemetry is late
        by a quarter period, step on the newest (older) state so the stream keeps its rate."""
        period = self.period_s
        while not self._stop:
            due = self._last_send_wall + 1.25 * period
            wait = due - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
                continue
            t = self.clock.now()
            self._send(self._step(t), t, pace=True)
            await asyncio.sleep(0)

    async def _watchdog(self) -> None:
        deadline = self.p.deadline_factor * self.period_s
        while not self._stop:
            await asyncio.sleep(deadline)
            if self._stop or self._last_send_wall == 0.0:
                continue
            late = time.monotonic() - self._last_send_wall
            if late > max(deadline, 0.005) * 2 and not self.clock.lockstep:
                sp = self._hover if self.phase in ("mission", "hold", "landing") else self._idle
                self._send(sp, self.clock.now(), pace=False)
                self.monitor.watchdog_sends += 1
                if self.monitor.watchdog_sends == 1:
                    log.warning("control loop late by %.1f ms: watchdog sent a hold setpoint",
                                late * 1e3)

    def _send(self, sp: Setpoint, t: float, *, pace: bool, fresh: bool = False) -> None:
        """Encode and send; ``fresh``: right after the pacing message (latency sample)."""
        link = self.link
        link.send_values(*self._wire(sp, t))
        # the setpoint left when the transport took it (the tlog tap runs after that)
        now_wall = link.last_tx_mono
        latency = now_wall - self.tracker.t_pacing_mono if fresh else None
        mon = self.monitor
        mon.record_send(t, now_wall, latency, pace=pace)
        note = mon.late_note(now_wall)
        if note is not None:
            log.warning("%s", note)
        self._last_sp = sp
        self._last_send_wall = now_wall

    def _wire(self, sp: Setpoint, t: float) -> tuple[int, tuple[Any, ...]]:
        """(message id, field values) of a setpoint in the output mode, at flight time t."""
        tgt = self.target
        assert tgt is not None
        if self.mapper.mode == "rates":
            w = sp.omega_cmd_frd_rad_s
            return MSG_SET_ATTITUDE_TARGET, (
                int(t * 1000) & 0xFFFFFFFF, tgt.sysid, tgt.compid, 0x80,
                (1.0, 0.0, 0.0, 0.0), w[0], w[1], w[2], sp.thrust_norm)
        c = sp.controls
        return MSG_SET_ACTUATOR_CONTROL_TARGET, (
            int(t * 1e6), 0, tgt.sysid, tgt.compid, (c[0], c[1], c[2], c[3], 0.0, 0.0, 0.0, 0.0))

    def _keepalive_frame(self) -> bytes:
        """The stall watchdog thread's frame: a hold setpoint (hover while flying, idle on
        the ground before and after), encoded with our identity."""
        sp = self._hover if self.phase in ("mission", "hold", "landing") else self._idle
        return self.link.encode_values(*self._wire(sp, self.clock.now()))

    def _start_stall_watchdog(self) -> StallWatchdog | None:
        """Wall clock over UDP: the thread that keeps the stream alive while the event loop
        is blocked (offboard/watchdog.py); None otherwise."""
        udp = None if self.clock.lockstep else self.link.udp_socket()
        if udp is None:
            return None
        sock, peer = udp
        mon = self.monitor

        def counted() -> None:
            mon.watchdog_sends += 1

        wd = StallWatchdog(sock, peer, lambda: self._last_send_wall, self._keepalive_frame,
                           period_s=self.period_s,
                           late_s=2 * max(self.p.deadline_factor * self.period_s, 0.005),
                           on_send=counted)
        wd.start()
        return wd

    def _step(self, t: float) -> Setpoint:
        """One control period: the setpoint for the phase (never raises), then the reports."""
        c0 = time.perf_counter()
        self._last_control = None
        sp = self._compute(t)
        self._compute_s += time.perf_counter() - c0
        self._compute_n += 1
        if self.sinks or self.progress is not None:
            self._report(t, sp)
        return sp

    def _compute(self, t: float) -> Setpoint:
        phase = self.phase
        if phase == "arming" and self._mission_t0_s is not None and t >= self._mission_t0_s:
            self._start_mission(t)
            phase = self.phase
        if phase in ("connect", "prestream", "arming"):
            return self._idle
        tr = self.tracker
        if phase == "done":
            return self._idle
        if self._px4_lands:
            # PX4 flies the landing; ours are keep-alive setpoints it ignores outside offboard
            return self._idle if tr.on_ground else self._hover
        safety = self._safety
        if safety is None:  # landing requested between arming and the mission's first tick
            return self._idle if tr.on_ground else self._hover
        verdict = safety.check(t, tr.age_s(t), tr.pos_ned_m, tr.tilt_rad())
        if verdict.action == "hold":
            if not self._hold_requested:
                self._hold_requested = True
                self.event(f"hold: {verdict.reason}")
                self.failsafe = self.failsafe or verdict.reason
                log.warning("hold: %s", verdict.reason)
                self._expect_mode("HOLD")
                self._spawn(self._request_mode("hold"), "px4 hold")
            return self._hover
        if verdict.action == "land":
            self.request_land(verdict.reason)
            if verdict.reason.startswith("telemetry"):
                return self._hover
        if self._hold_requested and verdict.action == "ok":
            self._hold_requested = False  # telemetry is back; PX4 holds until we land
        traj, ctl = self._traj, self._controller
        if traj is None or ctl is None:
            return self._hover
        if phase == "mission" and not self._land_event.is_set():
            self._mission_checks(t)  # the mission's last setpoint still flies its trajectory
        pos_ned = tr.pos_ned_m
        assert pos_ned is not None
        if self._grounded and self._home_z_ned_m - pos_ned[2] > LIFTOFF_HEIGHT_M:
            # Lift-off: forget what the integrators and the observer learnt while the ground
            # held the vehicle (its commands had no effect there; PX4 does the same with
            # its landed state). Judged on the position (every tick), not on the 5 Hz
            # EXTENDED_SYS_STATE, so the reset comes at the same tick in every lockstep run.
            self._grounded = False
            ctl.reset()
            self.event("lift-off: controller integrators reset")
        state = tr.state()
        t_traj = self._since(t, self._traj_t0)
        ref = traj.reference_at(t_traj)
        try:
            out: ControlOutput = ctl.update(self._since(t, self._mission_clock0), state, ref)
        except QuadinvError as exc:
            self.request_land(f"controller refused its input: {exc}")
            return self._hover
        if not finite_output(out):
            self.request_land("controller output not finite")
            return self._hover
        sp = self.mapper.map(out, state.eta_rad, tr.omega_frd_rad_s)
        ref_ned = frames.nwu_to_ned(ref.pos_nwu_m)
        in_mission = self._traj_is_mission and phase == "mission" and t_traj <= traj.duration_s
        self.record.add(t - self._t_start, ref_ned, pos_ned, sp, out, in_mission)
        self._last_control = (traj.phase_at(t_traj), ref, ref_ned, out)
        return sp

    def _spawn(self, coro: Any, name: str) -> None:
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._tasks.append(task)

    async def _request_mode(self, mode: str) -> None:
        assert self.target is not None
        try:
            await px4.set_mode(self.link, self.target, mode, self.tracker)
        except QuadinvError as exc:
            log.warning("%s", exc)

    def _report(self, t: float, sp: Setpoint) -> None:
        """Progress lines (every 0.5 s of wall time) and the MQTT payloads of docs/MQTT.md
        (offered every PUBLISH_INTERVAL_S of wall time; the adapter sends at its own rates)."""
        now = time.monotonic()
        tr = self.tracker
        ctl = self._last_control
        pos = tr.pos_ned_m
        if (self.progress is not None and ctl is not None and pos is not None
                and now - self._last_progress_wall >= 0.5):
            self._last_progress_wall = now
            self.progress({"t_s": t - self._t_start, "phase": self.phase, "segment": ctl[0],
                           "pos_ned_m": pos, "err_m": math.dist(pos, ctl[2]),
                           "thrust_norm": sp.thrust_norm})
        if not self.sinks or now - self._last_publish_wall < PUBLISH_INTERVAL_S \
                or pos is None or tr.q_ned_frd is None:
            return
        self._last_publish_wall = now
        t_s = t - self._t_start
        try:
            payloads: list[tuple[Any, dict[str, Any]]] = [("state", self._state_payload(t_s))]
            if ctl is not None:
                c = control_payload(t_s=t_s, output=ctl[3], reference=ctl[1],
                                    position_ned_m=pos)
                c["thrust_norm"] = round(sp.thrust_norm, 5)
                c["omega_cmd_frd_rad_s"] = [round(w, 5) for w in sp.omega_cmd_frd_rad_s]
                c["setpoint_saturated"] = bool(sp.saturated)
                payloads.append(("control", c))
            payloads.append(("stats", self._stats_payload(t_s, t)))
        except Exception:  # a report must never break the loop
            log.exception("building the telemetry payloads failed")
            return
        for sink in self.sinks:
            for kind, body in payloads:
                try:
                    sink.publish(kind, body)
                except Exception:  # a sink must never break the loop
                    log.exception("telemetry sink failed")

    def _state_payload(self, t_s: float) -> dict[str, Any]:
        tr = self.tracker
        assert tr.pos_ned_m is not None and tr.q_ned_frd is not None
        body = state_payload(
            t_s=t_s, position_ned_m=tr.pos_ned_m, velocity_ned_m_s=tr.vel_ned_m_s,
            q_ned_frd=tr.q_ned_frd, omega_frd_rad_s=tr.omega_frd_rad_s, mode=tr.mode_name,
            armed=tr.armed, battery_v=tr.battery_v,
            battery_remaining_pct=tr.battery_remaining_pct, health=tr.health)
        body["phase"] = self.phase
        if self._last_control is not None:
            body["segment"] = self._last_control[0]
        body["landed_state"] = landed_state_name(tr.landed_state)
        return body

    def _stats_payload(self, t_s: float, t: float) -> dict[str, Any]:
        """Loop statistics since the previous stats payload (periods on the flight clock in
        lockstep, on the wall clock otherwise; compute time of the steps, wall)."""
        mon = self.monitor
        iv = mon.wall_intervals_since(self._stats_from)
        self._stats_from += len(iv)
        n, self._compute_n = self._compute_n, 0
        comp, self._compute_s = self._compute_s, 0.0
        s = mon.stats_window(iv)
        age = self.tracker.age_s(t)
        return stats_payload(
            t_s=t_s, loop_rate_hz=s["rate_hz"], period_mean_ms=s["period_mean_ms"],
            period_max_ms=s["period_max_ms"], compute_mean_us=comp / n * 1e6 if n else 0.0,
            deadline_misses=mon.missed,
            telemetry_age_ms=age * 1e3 if math.isfinite(age) else None,
            extra={"jitter_p50_ms": round(s["jitter_p50_ms"], 4),
                   "jitter_p99_ms": round(s["jitter_p99_ms"], 4),
                   "setpoints_sent": mon.sent, "watchdog_sends": mon.watchdog_sends})

    # --- result ------------------------------------------------------------------------------
    def _result(self) -> FlightResult:
        s = self.monitor.stats()
        rms, mx = self.record.errors()
        ver = ".".join(map(str, self.version)) if self.version else "unknown"
        return FlightResult(
            mission=self.cfg.mission.name, output=self.cfg.output, lockstep=self.clock.lockstep,
            rms_pos_err_m=rms, max_pos_err_m=mx, loop_rate_hz=s.rate_hz,
            missed_deadlines=s.missed_deadlines, landed=self.tracker.on_ground,
            disarmed=not self.tracker.armed, mission_completed=self.mission_completed,
            failsafe=self.failsafe, duration_s=self.clock.now() - self._t_start,
            jitter_p50_ms=s.jitter_p50_ms, jitter_p99_ms=s.jitter_p99_ms,
            latency_p50_us=s.latency_p50_us, latency_p99_us=s.latency_p99_us,
            watchdog_sends=s.watchdog_sends, setpoints_sent=s.sent,
            telemetry_rates_hz={r.name: round(r.achieved_hz, 2) for r in self.rates},
            autopilot_version=ver, events=list(self.events))


def landed_state_name(v: int) -> str:
    e = mavlink2.enums["MAV_LANDED_STATE"].get(v)
    return e.name.removeprefix("MAV_LANDED_STATE_") if e else str(v)
