"""The MAVSDK backend (`fly --backend mavsdk`): the same controller through MAVSDK 4.1.

``mavsdk.asyncio`` (the ctypes binding of MAVSDK's C++ core: ``Mavsdk(Configuration)``,
``first_autopilot()``, plugins built from the System: ``TelemetryAsync``, ``OffboardAsync``,
``ActionAsync``, ``ParamAsync``). MAVSDK owns the link, heartbeat and its 20 Hz setpoint
re-send; we stream ``Offboard.set_attitude_rate`` (deg/s body FRD, normalized thrust) from the
control loop, on the wall clock (MAVSDK has no lockstep: run the emulator in real time).
Telemetry comes from the ``position_velocity_ned``, ``attitude_quaternion`` and
``attitude_angular_velocity_body`` subscriptions, converted by the same tracker code paths
(``quadinv_mav.frames``). Identity: MAVSDK's companion computer (1/195).

The rules are the pymavlink backend's: the same sequence table (``offboard/sequence.py``) and
tick (``offboard/sequencer.py``: supervisors, mission monitor, control pipeline) and the same
reporting listeners; only the actions that talk to the autopilot are MAVSDK's here (Hold and
Land through the Action plugin, offboard start, arming).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.errors import FlightError, LinkError
from quadinv_mav.mavlink.connection import ConnectionSpec
from quadinv_mav.offboard.clock import WallClock
from quadinv_mav.offboard.deadline import DeadlineMonitor
from quadinv_mav.offboard.output import RatesMapper, Setpoint
from quadinv_mav.offboard.pipeline import ControlPipeline
from quadinv_mav.offboard.preflight import (
    FLOAT_PARAMS,
    check_params,
    mission_extent_of,
    params_for,
    parse_version,
)
from quadinv_mav.offboard.preflight_link import gate
from quadinv_mav.offboard.rate_loop import rate_loop_bandwidth
from quadinv_mav.offboard.record import FlightRecord
from quadinv_mav.offboard.reporting import EventLog, StepReporter
from quadinv_mav.offboard.result import FlightConfig, FlightResult, summarize
from quadinv_mav.offboard.sequence import (
    Action,
    ArmAccepted,
    Event,
    LandingFinished,
    OperatorLand,
    PrestreamDone,
    Px4LandAccepted,
    State,
    StreamStarted,
)
from quadinv_mav.offboard.sequencer import Sequencer
from quadinv_mav.offboard.telemetry import TelemetryTracker

log = logging.getLogger(__name__)

Progress = Callable[[Mapping[str, Any]], None]


class _Telemetry(TelemetryTracker):
    """The tracker fed from MAVSDK subscription objects instead of MAVLink messages."""

    def __init__(self, now: Callable[[], float]) -> None:
        super().__init__(now)
        self.flight_mode = "UNKNOWN"
        """MAVSDK's flight mode name (OFFBOARD, HOLD, POSCTL, RETURN_TO_LAUNCH, ...)."""
        self._arrivals: dict[str, tuple[int, float, float]] = {}
        """Stream (the MAVLink message behind it) -> (count, first, last arrival, wall s)."""

    @property
    def mode_name(self) -> str:
        return self.flight_mode

    def _arrived(self, stream: str) -> None:
        t = time.monotonic()
        n, first, _last = self._arrivals.get(stream, (0, t, t))
        self._arrivals[stream] = (n + 1, first, t)

    def achieved_rates_hz(self) -> dict[str, float]:
        """Arrival rate of each subscription, Hz (MAVSDK's objects carry no message time)."""
        return {k: round((n - 1) / (last - first), 2) if n > 1 and last > first else 0.0
                for k, (n, first, last) in self._arrivals.items()}

    def position_velocity(self, pv: Any) -> None:
        p, v = pv.position, pv.velocity
        if math.isfinite(p.north_m):
            self.pos_ned_m = (p.north_m, p.east_m, p.down_m)
            self.vel_ned_m_s = (v.north_m_s, v.east_m_s, v.down_m_s)
            self.t_pos_s = self._now()
            self._arrived("LOCAL_POSITION_NED")
            self._ready()

    def quaternion(self, q: Any) -> None:
        if math.isfinite(q.w):
            if q.timestamp_us:  # ATTITUDE_QUATERNION.time_boot_ms: the autopilot's own time
                self.time_boot_s = q.timestamp_us * 1e-6
            self._set_attitude((q.w, q.x, q.y, q.z), self.omega_frd_rad_s)
            self.t_pacing_mono = time.monotonic()
            self._arrived("ATTITUDE_QUATERNION")
            self._ready()

    def angular_velocity(self, w: Any) -> None:
        if math.isfinite(w.roll_rad_s):
            self.omega_frd_rad_s = (w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s)

    def _ready(self) -> None:
        if self.has_state and not self.state_ready.is_set():
            self.state_ready.set()


def _check_realtime(wall_s: float, autopilot_s: float) -> None:
    """MAVSDK flies on the wall clock: an autopilot whose own clock does not keep wall time
    over the pre-stream (sim_bridge in --lockstep, advanced by our setpoints) is refused."""
    if wall_s <= 0.2 or autopilot_s <= 0.0:
        return  # too short to judge, or MAVSDK gave no timestamps
    ratio = autopilot_s / wall_s
    if not 0.85 <= ratio <= 1.15:
        raise FlightError(
            f"the autopilot's clock ran {ratio:.2f}x wall time while we streamed: it is "
            "sim_bridge in --lockstep; MAVSDK has no lockstep: run the emulator in real time "
            "(--speed 1), or fly with --backend pymavlink --lockstep")


async def _version(info: Any) -> str:
    """The flight software version through MAVSDK's Info plugin ("unknown" when it fails)."""
    try:
        async with asyncio.timeout(3.0):
            v = await info.get_version()
    except Exception as exc:  # MAVSDK raises its own InfoError; a timeout
        log.info("MAVSDK Info.get_version: %s", exc or "timeout")
        return "unknown"
    if not (v.flight_sw_major or v.flight_sw_minor or v.flight_sw_patch):
        return "unknown"
    return f"{v.flight_sw_major}.{v.flight_sw_minor}.{v.flight_sw_patch}"


async def _preflight(param: Any, version: str, cfg: FlightConfig, *, force: bool) -> None:
    """fly's preflight through MAVSDK's Param plugin (preflight.py's rules; the radio counts as
    not reported): a failing finding refuses the flight before it arms, unless ``force``."""
    v = parse_version(version)
    values: dict[str, float | int | None] = {}
    for name in params_for(v):
        try:  # no timeout of ours: a cancelled MAVSDK call leaves its worker thread blocked
            values[name] = (await param.get_param_float(name) if name in FLOAT_PARAMS
                            else await param.get_param_int(name))
        except Exception as exc:  # MAVSDK's ParamError (unknown name: its own timeout)
            log.info("MAVSDK get_param %s: %s", name, exc)
            values[name] = None
    gate(check_params(values, v, extent=mission_extent_of(cfg.mission)), force=force)


async def _bandwidth(param: Any, cfg: FlightConfig) -> tuple[float, float, float]:
    if cfg.params.rate_loop_bandwidth_rad_s > 0:
        b = cfg.params.rate_loop_bandwidth_rad_s
        return (b, b, b)
    try:
        vals = {}
        for axis in ("ROLLRATE", "PITCHRATE", "YAWRATE"):
            for g in ("P", "D", "K"):
                vals[f"{axis}_{g}"] = float(await param.get_param_float(f"MC_{axis}_{g}"))
    except Exception as exc:  # MAVSDK raises its own ParamError
        f = cfg.params.fallback_bandwidth_rad_s
        log.warning("rate gains not readable through MAVSDK (%s): assuming %.1f rad/s", exc, f)
        return (f, f, f)

    def trio(g: str) -> tuple[float, float, float]:
        return (vals[f"ROLLRATE_{g}"], vals[f"PITCHRATE_{g}"], vals[f"YAWRATE_{g}"])

    return rate_loop_bandwidth(cfg.vehicle, trio("P"), trio("D"), trio("K"))


class MavsdkFlight:
    """A running MAVSDK flight as the CLI's Ctrl-C handler sees an ``offboard.Flight``:
    ``phase`` (connect, prestream, arming, mission, hold, landing, done), ``tracker.armed``
    and ``request_land(reason)`` (ends the mission: MAVSDK's land, then wait for disarm)."""

    def __init__(self, sequencer: Sequencer, tracker: TelemetryTracker) -> None:
        self._seq = sequencer
        self.tracker = tracker

    @property
    def phase(self) -> str:
        return self._seq.machine.phase

    def request_land(self, reason: str) -> None:
        self._seq.post(OperatorLand(reason))


async def fly_mavsdk(spec: ConnectionSpec, cfg: FlightConfig, *, progress: Progress | None = None,
                     discover_timeout_s: float = 10.0,
                     tap: Callable[[str, bytes], None] | None = None,
                     on_flight: Callable[[MavsdkFlight], None] | None = None,
                     ) -> tuple[FlightResult, FlightRecord]:
    """Fly ``cfg.mission`` through MAVSDK (rates output only). With ``tap``, MAVSDK talks to
    the vehicle through a recording relay (``mavlink/relay.py``) so the tlog has both ways.
    ``on_flight`` receives the :class:`MavsdkFlight` before the autopilot is searched for
    (the CLI's Ctrl-C handler lands through it)."""
    if cfg.output != "rates":
        raise FlightError("--backend mavsdk flies --output rates (Offboard.set_attitude_rate)")
    if tap is not None:
        from quadinv_mav.mavlink.connection import parse_connection
        from quadinv_mav.mavlink.relay import TapRelay

        async with TapRelay(spec, tap) as relay:
            return await fly_mavsdk(parse_connection(relay.client_url), cfg, progress=progress,
                                    discover_timeout_s=discover_timeout_s, on_flight=on_flight)
    with _mavsdk_log_to_logging():
        return await _fly_mavsdk(spec, cfg, progress, discover_timeout_s, on_flight)


@contextlib.contextmanager
def _mavsdk_log_to_logging() -> Iterator[None]:
    """MAVSDK's C++ log (its own coloured lines on stderr, Debug included) through this
    package's logger instead: debug/info/warning/error by MAVSDK's level (``-v`` shows it)."""
    from mavsdk.logging import LogLevel, log_subscribe, log_unsubscribe

    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO,
              LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}
    sdk_log = logging.getLogger(f"{__name__}.mavsdk")

    def on_log(level: LogLevel, message: str, file: str | None, line: int) -> bool:
        sdk_log.log(levels.get(level, logging.INFO), "%s", message)
        return True  # handled: not printed by MAVSDK itself

    log_subscribe(on_log)
    try:
        yield
    finally:
        log_unsubscribe()


async def _fly_mavsdk(spec: ConnectionSpec, cfg: FlightConfig, progress: Progress | None,
                      discover_timeout_s: float,
                      on_flight: Callable[[MavsdkFlight], None] | None,
                      ) -> tuple[FlightResult, FlightRecord]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.info import InfoAsync
    from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    p = cfg.params
    clock = WallClock()
    tr = _Telemetry(clock.now)
    period = 1.0 / p.rate_hz
    monitor = DeadlineMonitor(period, p.deadline_factor)
    mapper = RatesMapper(cfg.vehicle, p)
    land = asyncio.Event()
    stop = asyncio.Event()
    was_armed = asyncio.Event()
    disarmed = asyncio.Event()
    side_tasks: list[asyncio.Task[None]] = []
    plugins: dict[str, Any] = {}

    async def hold() -> None:
        try:
            await plugins["action"].hold()
        except Exception as exc:  # MAVSDK's ActionError: we keep sending hover setpoints
            log.warning("MAVSDK hold: %s", exc)

    def on_action(a: Action, _event: Event) -> None:
        """The sequence's actions that need MAVSDK (the same table as ``offboard.Flight``)."""
        if a is Action.SCHEDULE_MISSION:
            seq.mission_t0_s = clock.now()  # the mission starts at the next tick
        elif a is Action.REQUEST_PX4_HOLD:
            side_tasks.append(asyncio.get_running_loop().create_task(hold(), name="mavsdk hold"))
        elif a is Action.START_LANDING or a is Action.ABORT or a is Action.WAIT_DISARM:
            land.set()

    seq = Sequencer(cfg.mission, p, tr, mapper.hold(0.0), mapper.hold(mapper.thrust.hover_norm),
                    lockstep=False, now=clock.now, on_action=on_action)
    event_log = EventLog(progress)
    seq.machine.listeners.append(event_log)
    report = StepReporter(tr, monitor, (), progress, lambda: seq.machine.phase)
    if on_flight is not None:
        on_flight(MavsdkFlight(seq, tr))
    conf = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
    async with Mavsdk(conf) as sdk:
        try:
            await sdk.add_any_connection(spec.mavsdk())
        except Exception as exc:
            raise LinkError(f"{spec}: MAVSDK cannot open the connection: {exc}") from None
        system = await sdk.first_autopilot(timeout_s=discover_timeout_s)
        if system is None:
            raise LinkError(f"{spec}: MAVSDK found no autopilot within {discover_timeout_s:g} s")
        tel, off = TelemetryAsync(system), OffboardAsync(system)
        act, prm = ActionAsync(system), ParamAsync(system)
        plugins["action"] = act
        mapper.set_bandwidth(await _bandwidth(prm, cfg))
        version = await _version(InfoAsync(system))
        await _preflight(prm, version, cfg, force=cfg.preflight_force)
        for setter in (tel.set_rate_position_velocity_ned, tel.set_rate_attitude_quaternion):
            try:
                await setter(min(p.rate_hz, 250.0))
            except Exception as exc:
                log.warning("MAVSDK set_rate: %s", exc)

        async def follow(gen: Any, fn: Callable[[Any], None]) -> None:
            async for item in gen:
                fn(item)

        async def follow_armed() -> None:
            async for a in tel.subscribe_armed():
                tr.armed = bool(a)
                tr.heartbeat_seen = True
                if tr.armed:
                    was_armed.set()
                elif was_armed.is_set():
                    disarmed.set()

        async def follow_landed() -> None:
            async for ls in tel.subscribe_landed_state():
                tr.landed_state = 1 if ls.name == "ON_GROUND" else 2

        async def follow_mode() -> None:
            async for fm in tel.subscribe_flight_mode():
                tr.flight_mode = fm.name  # OFFBOARD, HOLD, POSCTL, RETURN_TO_LAUNCH, ...

        async def send(sp: Setpoint, pace: bool) -> None:
            w = sp.omega_cmd_frd_rad_s
            await off.set_attitude_rate(AttitudeRate(math.degrees(w[0]), math.degrees(w[1]),
                                                     math.degrees(w[2]), sp.thrust_norm))
            now = time.monotonic()
            lat = now - tr.t_pacing_mono if pace and tr.t_pacing_mono else None
            monitor.record_send(clock.now(), now, lat, pace=pace)

        def step(t: float) -> Setpoint:
            c0 = time.perf_counter()
            sp, out, in_mission = seq.compute(t)
            report.on_step(t, sp, out, in_mission, time.perf_counter() - c0)
            return sp

        async def control_loop() -> None:
            next_t = time.monotonic()
            while not stop.is_set():
                await send(step(clock.now()), True)
                next_t += period
                delay = next_t - time.monotonic()
                if delay < -period:
                    next_t = time.monotonic()  # fell behind: restart the schedule
                await asyncio.sleep(max(delay, 0.0))

        async def sequence() -> None:
            try:
                async with asyncio.timeout(5.0):
                    await tr.state_ready.wait()
            except TimeoutError:
                raise FlightError("no position/attitude telemetry through MAVSDK in 5 s") from None
            seq.post(StreamStarted())
            wall0, boot0 = time.monotonic(), tr.time_boot_s
            await asyncio.sleep(p.prestream_s)
            _check_realtime(time.monotonic() - wall0, tr.time_boot_s - boot0)
            if seq.state is State.ABORTED:  # a land request before takeoff: do not arm
                raise FlightError(f"flight aborted before takeoff: {seq.outcome.failsafe}")
            seq.pipeline = ControlPipeline(
                DynamicInversionController(cfg.vehicle, cfg.gains, cfg.limits), mapper)
            seq.post(PrestreamDone())
            try:
                await off.start()
            except Exception as exc:
                raise FlightError(f"switch to offboard refused (MAVSDK): {exc}") from None
            try:
                await act.arm()
            except Exception as exc:
                raise FlightError(f"arming refused (MAVSDK): {exc}") from None
            seq.post(ArmAccepted())  # the control loop starts the mission at its next tick
            try:
                await land.wait()  # the mission flies in the control loop's ticks
            finally:
                if seq.state is not State.LANDED:  # else our descent touched down
                    seq.descend(cfg.mission.header.ground_z_ned_m)
                    try:
                        await act.land()
                        seq.post(Px4LandAccepted())
                    except Exception as exc:
                        log.warning("MAVSDK land: %s", exc)
                try:
                    async with asyncio.timeout(p.land_timeout_s):
                        await disarmed.wait()
                except TimeoutError:
                    log.error("not disarmed %.0f s after landing started", p.land_timeout_s)
                seq.post(LandingFinished())
                stop.set()

        t_start = event_log.t_start = report.t_start = clock.now()
        try:
            async with asyncio.TaskGroup() as tg:
                subs = [
                    tg.create_task(follow(tel.subscribe_position_velocity_ned(),
                                          tr.position_velocity), name="mavsdk position"),
                    tg.create_task(follow(tel.subscribe_attitude_quaternion(), tr.quaternion),
                                   name="mavsdk attitude"),
                    tg.create_task(follow(tel.subscribe_attitude_angular_velocity_body(),
                                          tr.angular_velocity), name="mavsdk rates"),
                    tg.create_task(follow_armed(), name="mavsdk armed"),
                    tg.create_task(follow_landed(), name="mavsdk landed"),
                    tg.create_task(follow_mode(), name="mavsdk flight mode"),
                ]
                loop_task = tg.create_task(control_loop(), name="control loop")
                try:
                    await sequence()
                finally:
                    stop.set()
                    await loop_task
                    for s in subs + side_tasks:
                        s.cancel()
        except* FlightError as eg:
            raise eg.exceptions[0] from None
    return summarize(cfg, lockstep=False, monitor=monitor, record=report.record, tracker=tr,
                     outcome=seq.outcome, duration_s=clock.now() - t_start,
                     telemetry_rates_hz=tr.achieved_rates_hz(), autopilot_version=version,
                     events=event_log.events), report.record
