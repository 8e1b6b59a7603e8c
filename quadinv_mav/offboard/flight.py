"""One offboard flight over MAVLink: the asyncio part that owns the link, the clock and the tasks.

``Flight(link, config, clock)`` runs inside an open :class:`~quadinv_mav.mavlink.link.MavLink`.
``await flight.run()`` does, with every loop a named task of one ``asyncio.TaskGroup``:

1. discover the autopilot, read AUTOPILOT_VERSION (refuse ``actuators`` on PX4 >= 1.14), the
   rate-loop gains and the failsafe parameters (the preflight step);
2. start the **control loop** (it streams from here on, never stopping until the end) with idle
   setpoints, and pre-stream (``offboard/prestream.py``);
3. DO_SET_MODE(offboard), check the ACK (refusal -> :class:`FlightError`), arm;
4. fly the mission: each tick builds the state estimate, lets the supervisors post their
   events to the sequence, then runs the control pipeline (``offboard/pipeline.py``);
5. land (AUTO.LAND while our descent flies in case it is not taken), wait for landed and
   disarmed (``offboard/landing.py``), then stop the stream.

What happens when is decided by the sequence's transition table (``offboard/sequence.py``);
this class carries out its actions (:meth:`_act`). Reporting listens to the machine and to the
pipeline (``offboard/reporting.py``). A **watchdog** task sends a hold setpoint when the control
loop has not sent one within its deadline and the deadline monitor counts the missed periods.
The clock is injected: wall time, or the emulator's simulated time in lockstep.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from operator import attrgetter
from typing import Any

from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.trajectory import Trajectory
from quadinv_mav.errors import FlightError, LinkError, QuadinvError
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target, discover
from quadinv_mav.mavlink.intervals import StreamRate
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.params import read_param_type, set_param
from quadinv_mav.offboard import px4
from quadinv_mav.offboard import sequence as sq
from quadinv_mav.offboard.clock import LockstepClock, WallClock
from quadinv_mav.offboard.commands import _accel_peak_times as _accel_peak_times
from quadinv_mav.offboard.commands import _fence_points as _fence_points
from quadinv_mav.offboard.commands import command_trajectory, outside_fence, too_fast
from quadinv_mav.offboard.deadline import DeadlineMonitor
from quadinv_mav.offboard.hover import HoverThrustStage
from quadinv_mav.offboard.interfaces import (
    AbortCommand,
    Command,
    CommandResult,
    LandCommand,
    TelemetrySink,
)
from quadinv_mav.offboard.landing import wait_landed
from quadinv_mav.offboard.loops import ControlLoops
from quadinv_mav.offboard.output import ActuatorsMapper, RatesMapper, Setpoint, make_mapper
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.pipeline import ControlPipeline
from quadinv_mav.offboard.predict import predictor_for
from quadinv_mav.offboard.preflight import Finding
from quadinv_mav.offboard.preflight_link import flight_preflight
from quadinv_mav.offboard.prestream import prestream
from quadinv_mav.offboard.rate_id import RateLoopIdentifier
from quadinv_mav.offboard.rate_loop import configure_rate_mapping
from quadinv_mav.offboard.record import FlightRecord
from quadinv_mav.offboard.reporting import EventLog, StepReporter
from quadinv_mav.offboard.result import FlightConfig as FlightConfig
from quadinv_mav.offboard.result import FlightResult as FlightResult
from quadinv_mav.offboard.result import Outcome, summarize
from quadinv_mav.offboard.retry import RetryPolicy, armed_is, custom_mode_is
from quadinv_mav.offboard.sequencer import Sequencer
from quadinv_mav.offboard.stream import SetpointStream
from quadinv_mav.offboard.telemetry import TelemetryTracker

log = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]
Progress = Callable[[Mapping[str, Any]], None]

ARM_SETTLE_S = 0.001
"""The mission starts at the first control tick this long after the autopilot armed, s (less
than a lockstep quantum: the first tick strictly after the arming instant)."""
PHASES = ("connect", "prestream", "arming", "mission", "hold", "landing", "done")


def _view(path: str, doc: str = "") -> Any:
    """A read-only attribute of the flight that lives in one of its parts."""
    return property(attrgetter(path), doc=doc or f"``{path}``")


class Flight:
    """The flight (module docstring); also the :class:`VehicleCommander` of remote adapters."""

    def __init__(self, link: MavLink, config: FlightConfig, clock: WallClock | LockstepClock,
                 *, sinks: tuple[TelemetrySink, ...] = (), progress: Progress | None = None,
                 vehicle_id: str | None = None) -> None:
        self.link = link
        self.cfg = config
        self.clock = clock
        self._vehicle_id = vehicle_id
        p = config.params
        mapper = make_mapper(config.output, config.vehicle, p)
        self.tracker = TelemetryTracker(clock.now, config.target_sysid,
                                        on_pacing=None if clock.lockstep else self._on_pacing)
        self.monitor = DeadlineMonitor(1.0 / p.rate_hz, p.deadline_factor,
                                       wall_jitter=not clock.lockstep)
        self.stream = SetpointStream(link, mapper, self.monitor, self.tracker,
                                     lockstep=clock.lockstep)
        self.seq = Sequencer(config.mission, p, self.tracker, self.stream.idle,
                             self.stream.hover, lockstep=clock.lockstep, now=clock.now,
                             on_action=self._act)
        self.event_log = EventLog(progress)
        self.machine.listeners.append(self.event_log)
        self.report = StepReporter(self.tracker, self.monitor, sinks, progress,
                                   lambda: self.machine.phase)
        self.autopilot = _Autopilot()
        self.loops = ControlLoops(self)
        self._land_event = asyncio.Event()
        """Set when the sequence is to stop waiting: a landing began, or the flight aborted."""
        link.add_listener(self.tracker)
        link.add_listener(clock.on_message)
        link.add_listener(self._on_command_ack)

    # --- views for the CLI, MQTT and tests ----------------------------------------------------
    machine: sq.SequenceMachine = _view("seq.machine")
    outcome: Outcome = _view("seq.outcome")
    phase: str = _view("seq.machine.phase", "connect, prestream, arming, mission, hold, "
                       "landing, done (sequence.State.phase)")
    target: Target | None = _view("autopilot.target")
    p: OffboardParams = _view("cfg.params")
    mapper: RatesMapper | ActuatorsMapper = _view("stream.mapper")
    events: list[tuple[float, str]] = _view(
        "event_log.events", "(flight clock s, what): the sequence's transitions")
    failsafe: str = _view("seq.outcome.failsafe")
    mission_completed: bool = _view("seq.outcome.mission_completed")
    record: FlightRecord = _view("report.record")
    progress: Progress | None = _view("report.progress")
    _traj: Trajectory | None = _view("seq.trajectory")

    @property
    def sinks(self) -> tuple[TelemetrySink, ...]:
        """Where the telemetry payloads go (the CLI and MQTT set them after construction)."""
        return self.report.sinks

    @sinks.setter
    def sinks(self, sinks: tuple[TelemetrySink, ...]) -> None:
        self.report.sinks = sinks

    @property
    def _t_start(self) -> float:
        return self.event_log.t_start

    @_t_start.setter
    def _t_start(self, t: float) -> None:
        self.event_log.t_start = self.report.t_start = t

    # --- the sequence's events and actions ----------------------------------------------------
    def _post(self, event: sq.Event) -> None:
        self.seq.post(event)

    def _act(self, a: sq.Action, event: sq.Event) -> None:
        """The sequence's actions that need the link, the clock or the tasks."""
        if a is sq.Action.SCHEDULE_MISSION:
            self.seq.mission_t0_s = self.clock.now() + ARM_SETTLE_S
            if isinstance(self.clock, LockstepClock):
                self.clock.resync()
        elif a is sq.Action.START_MISSION and self.autopilot.disturbance_case:
            self.stream.hold()  # lockstep: the disturbance starts at this very quantum
            self._spawn(self._start_disturbance(), "emulator disturbance")
        elif a is sq.Action.REQUEST_PX4_HOLD:
            self._spawn(self._request_mode("hold"), "px4 hold")
        elif a is sq.Action.HOLD_STREAM:
            # the hand-over to PX4's land at the very tick of the decision: simulated time
            # stands still (no setpoint) until the land command is sent
            if self.clock.lockstep and not self.autopilot.land_hold:
                self.autopilot.land_hold = True
                self.stream.hold()
        elif a is sq.Action.START_LANDING or a is sq.Action.ABORT or a is sq.Action.WAIT_DISARM:
            self._land_event.set()

    def _on_command_ack(self, msg: Any) -> None:
        """The flight-clock time at which the autopilot accepted ARM or AUTO.LAND (parsed in
        order with the lockstep tick acknowledgements, so it is the simulated instant): its
        COMMAND_ACK, or the first heartbeat showing it done when the ACKs were lost."""
        ap = self.autopilot
        if ap.target is None or msg.get_srcSystem() != ap.target.sysid:
            return
        kind = msg.get_type()
        state = self.machine.state
        if kind == "COMMAND_ACK":
            if msg.result != mavlink2.MAV_RESULT_ACCEPTED:
                return
            arm = (msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
                   and state is sq.State.ARMING and "arm" in ap.asked)
            mode = ap.mode_asked if msg.command == mavlink2.MAV_CMD_DO_SET_MODE else ""
            if arm or mode:
                self.tracker.note_accepted(armed=True if arm else None,
                                           mode=px4.MODES[mode] if mode else None)
            land = mode == "land"
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == ap.target.compid:
            arm, land = armed_is(True)(msg), custom_mode_is(*px4.MODES["land"])(msg)
        else:
            return
        if arm and "arm" in ap.asked and state is sq.State.ARMING and self.seq.mission_t0_s is None:
            # Handled here, in the listener, not when the sequence task resumes: in lockstep
            # this is the simulated instant of arming (the autopilot answers commands without
            # advancing time, in order with the tick acknowledgements), so the mission's first
            # tick does not depend on wall-clock scheduling.
            self._post(sq.ArmAccepted())
        elif land and "land" in ap.asked and state is sq.State.LANDING:
            self._post(sq.Px4LandAccepted())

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
        run = self.seq.run
        if self.machine.state is not sq.State.MISSION or run is None or not self.tracker.has_state:
            return CommandResult(False, f"not flying a mission (phase {self.phase})")
        here = self.tracker.pos_ned_m
        assert here is not None
        try:
            traj = command_trajectory(command, here, self.tracker.state().eta_rad[2])
        except QuadinvError as exc:
            return CommandResult(False, str(exc))
        if traj is None:
            return CommandResult(False, f"unknown command {type(command).__name__}")
        reason = (outside_fence(traj, run.supervisor.home, self.p)
                  or too_fast(traj, self.cfg.vehicle, self.p))
        if reason:
            return CommandResult(False, reason)
        self.seq.set_trajectory(traj)
        return CommandResult(True)

    def request_land(self, reason: str, *, planned: bool = False) -> None:
        """End the mission now and land (idempotent; first reason wins). A landing that is
        not ``planned`` (the mission's end, reason "mission complete", is) is a failsafe."""
        if reason == "mission complete":
            self._post(sq.MissionComplete())
        else:
            self._post(sq.OperatorLand(reason, planned=planned))

    # --- run ---------------------------------------------------------------------------------
    async def connect(self) -> Target:
        """Discover the autopilot (done by :meth:`run` when not called before)."""
        if self.target is None:
            self.autopilot.target = self.stream.target = await discover(
                self.link, sysid=self.cfg.target_sysid, timeout_s=self.cfg.discover_timeout_s)
            t = self.autopilot.target
            self.tracker.target_sysid = t.sysid
            log.info("target %d/%d autopilot %d", t.sysid, t.compid, t.autopilot)
        return self.autopilot.target  # type: ignore[return-value]

    @property
    def preflight(self) -> list[Finding]:
        """The preflight step's findings (empty before it ran)."""
        return self.autopilot.preflight

    async def run(self) -> FlightResult:
        cfg, ap = self.cfg, self.autopilot
        target = await self.connect()
        ap.version = await px4.request_autopilot_version(self.link, target)
        if ap.version is None and self.tracker.autopilot_version is not None:
            ap.version = self.tracker.autopilot_version
        if cfg.output == "actuators":
            px4.check_actuator_output_supported(target, ap.version)
        if isinstance(self.mapper, RatesMapper):
            await configure_rate_mapping(self.link, target, cfg.vehicle, self.p, self.mapper)
        await self._preflight()
        self._t_start = self.clock.now()
        stall_watchdog = self.loops.start_stall_watchdog()
        try:
            async with asyncio.TaskGroup() as tg:
                self.loops.tasks = [
                    tg.create_task(self.loops.control_loop(), name="control loop"),
                    tg.create_task(self.loops.watchdog(), name="setpoint watchdog"),
                ]
                try:
                    await self._sequence()
                finally:
                    self.loops.stop = True
                    self.stream.gate.set()
        except* FlightError as eg:
            raise eg.exceptions[0] from None
        except* QuadinvError as eg:
            raise eg.exceptions[0] from None
        finally:
            if stall_watchdog is not None:
                stall_watchdog.stop()
        return self._result()

    async def _preflight(self) -> None:
        """The preflight step: refuse a failsafe finding (unless forced); the mission's
        disturbance."""
        target = self.autopilot.target
        assert target is not None
        self.autopilot.preflight = await flight_preflight(
            self.link, target, self.autopilot.version, self.tracker.health, self.cfg.mission,
            force=self.cfg.preflight_force)
        # The emulator's input disturbance: off now, switched on when the mission starts so
        # that sin(5 t) is in mission time (as in the paper) and lockstep runs repeat exactly.
        dist = self.cfg.mission.disturbance
        got = await set_param(self.link, target, "SIM_DIST_CASE", 0)
        self.autopilot.disturbance_case = 3 if dist == "paper_case3" and got is not None else 0
        if self.autopilot.disturbance_case:
            # known now, so that at the mission's start the PARAM_SET is the first thing sent
            # and the stream held for it flows again while its answer comes (lockstep latency)
            self.autopilot.disturbance_type = await read_param_type(self.link, target,
                                                                    "SIM_DIST_CASE")
        if got is None and dist == "paper_case3":
            log.warning("mission disturbance %s: the autopilot has no SIM_DIST_CASE (not the "
                        "bundled emulator); flying without it", dist)

    async def _sequence(self) -> None:
        link, target, p, ap = self.link, self.autopilot.target, self.p, self.autopilot
        assert target is not None
        if isinstance(self.clock, LockstepClock) and self.clock.acks == 0:
            # Lockstep time is known from the first tick acknowledgement of our stream (the
            # emulator's idle grants before it send none): until then now() is 0, not the
            # emulator's time, and the flight's times (events, record, duration) and the
            # pre-stream would count from 0 instead of the stream's start.
            await self.clock.sleep(1e-6, wall_timeout_s=2.0)
            self._t_start = self.clock.now()
        self._post(sq.StreamStarted())
        ap.rates = await prestream(link, target, self.tracker, self.clock, p, self._land_event)
        if self.machine.state is sq.State.ABORTED:
            raise FlightError(f"flight aborted before takeoff: {self.failsafe}")
        self._post(sq.PrestreamDone())
        self.seq.pipeline = ControlPipeline(
            DynamicInversionController(self.cfg.vehicle, self.cfg.gains, self.cfg.limits),
            self.mapper)
        self.seq.predictor = predictor_for(self.cfg.vehicle, self.mapper,
                                           p.predict_max_horizon_s, self.clock.lockstep)
        if p.rate_loop_identification and isinstance(self.mapper, RatesMapper):
            self.seq.rate_id = RateLoopIdentifier(self.mapper.bandwidth_rad_s, 1.0 / p.rate_hz)
        if p.hover_thrust_estimation:
            v = self.cfg.vehicle
            self.seq.hover_thrust = HoverThrustStage(
                self.mapper.thrust.hover_norm,
                (v.linear_drag_n_s_m / v.mass_kg, v.quadratic_drag_n_s2_m2 / v.mass_kg))
        retry = RetryPolicy.from_params(p)
        ap.mode_asked = "offboard"
        await px4.set_mode(link, target, "offboard", self.tracker, clock=self.clock,
                           policy=retry)
        try:
            ap.asked.add("arm")
            await px4.arm(link, target, self.tracker, clock=self.clock, policy=retry)
        except LinkError:
            # no ACK and no armed heartbeat until the deadline: the vehicle may have armed
            # all the same; it is still on the ground, so disarm (harmless if it did not arm)
            log.error("no answer to ARM: disarming in case it armed")
            self._post(sq.ArmFailed("no answer to ARM"))  # idle; a late ARM ACK starts nothing
            with contextlib.suppress(QuadinvError):
                await px4.disarm(link, target, clock=self.clock, policy=retry)
            raise
        # The control loop starts the mission at its first tick after the autopilot armed
        # (_on_command_ack posted the instant); a fallback if that ACK was not seen.
        if self.seq.mission_t0_s is None:
            self.seq.mission_t0_s = self.clock.now() + ARM_SETTLE_S
        try:
            await self._land_event.wait()  # the mission flies in the control loop's ticks
        finally:
            await self._land_and_disarm()  # releases a stream hold of request_land

    async def _start_disturbance(self) -> None:
        target, case = self.autopilot.target, self.autopilot.disturbance_case
        assert target is not None
        held = [True]

        def release() -> None:
            if held[0]:
                held[0] = False
                self.stream.release()
        try:
            got = await set_param(self.link, target, "SIM_DIST_CASE", case,
                                  param_type=self.autopilot.disturbance_type, on_sent=release)
        finally:
            release()
        if got is None or int(got) != case:
            self._post(sq.ControllerFault(f"SIM_DIST_CASE: set {case}, got {got}"))
        else:
            self._post(sq.DisturbanceOn(case))

    async def _land_and_disarm(self) -> None:
        target = self.autopilot.target
        assert target is not None
        if not self.tracker.armed and self.seq.run is None:
            self._release_land_hold()
            self._post(sq.LandingFinished())
            return
        deadline = self.clock.now() + self.p.land_timeout_s
        if self.machine.state is not sq.State.LANDED:  # else our descent touched down
            self.seq.descend(self.cfg.mission.header.ground_z_ned_m)
            try:
                # the stream held at the decision's tick (lockstep) flows again once the
                # command is out: it takes effect at that tick, and time moves while its
                # answer comes
                self.autopilot.asked.add("land")
                self.autopilot.mode_asked = "land"
                await px4.set_mode(self.link, target, "land", self.tracker, clock=self.clock,
                                   policy=RetryPolicy.from_params(self.p),
                                   on_sent=self._release_land_hold)
                self._post(sq.Px4LandAccepted())
            except QuadinvError as exc:
                log.warning("AUTO.LAND not taken (%s): descending in offboard", exc)
            finally:
                self._release_land_hold()
        await wait_landed(self.link, target, self.tracker, self.clock, self.p, deadline,
                          landed=lambda: self.machine.state is sq.State.LANDED)
        # a little more stream so the final state (disarmed, landed) comes back in lockstep
        await self.clock.sleep(0.2, wall_timeout_s=2.0)
        self._post(sq.LandingFinished())

    def _release_land_hold(self) -> None:
        if self.autopilot.land_hold:
            self.autopilot.land_hold = False
            self.stream.release()

    # --- the control step --------------------------------------------------------------------
    def _on_pacing(self) -> None:
        self.loops.on_pacing()

    def _send(self, sp: Setpoint, t: float, *, pace: bool, fresh: bool = False) -> None:
        self.stream.send(sp, t, pace=pace, fresh=fresh)

    def _step(self, t: float) -> Setpoint:
        """One control period: the setpoint for the state (never raises), then the reports."""
        c0 = time.perf_counter()
        sp, step, in_mission = self.seq.compute(t)
        self.report.on_step(t, sp, step, in_mission, time.perf_counter() - c0)
        return sp

    def _spawn(self, coro: Any, name: str) -> None:
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self.loops.tasks.append(task)

    async def _request_mode(self, mode: str) -> None:
        assert self.target is not None
        self.autopilot.mode_asked = mode
        try:
            await px4.set_mode(self.link, self.target, mode, self.tracker, clock=self.clock,
                               policy=RetryPolicy.from_params(self.p))
        except QuadinvError as exc:
            log.warning("%s", exc)

    def _result(self) -> FlightResult:
        ap = self.autopilot
        return summarize(
            self.cfg, lockstep=self.clock.lockstep, monitor=self.monitor, record=self.record,
            tracker=self.tracker, outcome=self.outcome,
            duration_s=self.clock.now() - self._t_start,
            telemetry_rates_hz={r.name: round(r.achieved_hz, 2) for r in ap.rates},
            autopilot_version=".".join(map(str, ap.version)) if ap.version else "unknown",
            events=self.events)


@dataclass
class _Autopilot:
    """What the flight learnt from and set up on the autopilot."""

    target: Target | None = None
    version: tuple[int, int, int] | None = None
    rates: list[StreamRate] = field(default_factory=list)
    preflight: list[Finding] = field(default_factory=list)
    disturbance_case: int = 0
    disturbance_type: int | None = None
    """MAV_PARAM_TYPE of SIM_DIST_CASE (read at the preflight step)."""
    land_hold: bool = False
    """Lockstep: the stream is held until AUTO.LAND is sent."""
    asked: set[str] = field(default_factory=set)
    """Commands sent whose acceptance the listener posts ("arm", "land")."""
    mode_asked: str = ""
    """The mode of the newest DO_SET_MODE of the flight's tasks (its ACK names no mode)."""

