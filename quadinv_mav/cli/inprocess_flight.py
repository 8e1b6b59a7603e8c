"""An offboard flight against the emulator in this process: one synchronous loop, no sockets.

The controller side is the real flight logic: the :class:`~quadinv_mav.offboard.sequencer.
Sequencer` tick (the sequence machine, the supervisors, the control pipeline), the
:class:`~quadinv_mav.offboard.telemetry.TelemetryTracker`, the lockstep clock, the setpoint
encoding and the flight record, exactly as ``Flight`` (``offboard/flight.py``) drives them over
MAVLink in strict lockstep. Each iteration of :meth:`InProcessFlight._tick` is one iteration of
``ControlLoops.control_loop``: the step at the clock's time (or the held setpoint between
steps), the setpoint sent, its quantum run by the emulator, the telemetry and the tick
acknowledgement that came with it handed to the listeners in order. The steps of the flight
(discovery, version, rate gains, preflight, pre-stream, OFFBOARD, ARM, the mission, AUTO.LAND,
landed and disarmed) go through the same MAVLink requests as ``Flight`` does, answered by the
emulator's own handlers through :class:`~quadinv_mav.cli.inprocess_link.InProcessLink`; a
command sent while the stream flows reaches the emulator between two quanta, after the
quantum of the setpoint sent with it, as over loopback UDP. Waiting for an answer advances
simulated time (quanta of the stream, or of the emulator's idle clock before the stream), and
retries are in simulated time: a flight under link faults stays deterministic.

The mission-relative record (``record.array()[:, 1:]``) is the one the same flight gives over
MAVLink (``tests/offboard/test_inprocess_flight.py`` compares them bit for bit); what may differ is
how many idle quanta the pre-stream and the landing's end take (over UDP they depend on
wall-clock scheduling), which no mission row depends on.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import Any

from quadinv_mav.cli.inprocess_requests import ACCEPTED, SimTimeRequests
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.errors import FlightError, LinkError, QuadinvError
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.intervals import RateMeter, StreamRate
from quadinv_mav.offboard import px4
from quadinv_mav.offboard import sequence as sq
from quadinv_mav.offboard.clock import LockstepClock
from quadinv_mav.offboard.deadline import DeadlineMonitor
from quadinv_mav.offboard.flight import ARM_SETTLE_S
from quadinv_mav.offboard.hover import HoverThrustStage
from quadinv_mav.offboard.landing import DISARM_AFTER_GROUND_S
from quadinv_mav.offboard.output import ActuatorsMapper, RatesMapper, Setpoint, make_mapper
from quadinv_mav.offboard.pipeline import ControlPipeline
from quadinv_mav.offboard.predict import predictor_for
from quadinv_mav.offboard.preflight import check_params, mission_extent_of, params_for
from quadinv_mav.offboard.preflight_link import gate, rc_present_from_health
from quadinv_mav.offboard.prestream import check_clock_kind, check_lockstep_rate, stream_rates_hz
from quadinv_mav.offboard.rate_id import RateLoopIdentifier
from quadinv_mav.offboard.rate_loop import AXES, rate_loop_bandwidth
from quadinv_mav.offboard.reporting import EventLog, StepReporter
from quadinv_mav.offboard.result import FlightConfig, FlightResult, summarize
from quadinv_mav.offboard.sequencer import Sequencer
from quadinv_mav.offboard.stream import wire
from quadinv_mav.offboard.telemetry import TelemetryTracker

log = logging.getLogger(__name__)

_HEARTBEAT = 0
_AUTOPILOT_INVALID = 8
_CLIENT_HEARTBEAT = [18, 8, 0, 0, 4, 3]
"""MavLink.heartbeat(): ONBOARD_CONTROLLER, AUTOPILOT_INVALID, ACTIVE, MAVLink 2."""
_ARM, _SET_INTERVAL, _REQUEST_MESSAGE = 400, 511, 512
DISCOVER_TIMEOUT_S = 10.0
MEASURE_TIMEOUT_S = 3.0

Listener = Callable[[Any], None]


class InProcessFlight(SimTimeRequests):
    """One flight of ``config`` against ``link`` (an InProcessLink); :meth:`run` flies it.
    ``listeners`` see every decoded message (after the flight's own)."""

    def __init__(self, link: Any, config: FlightConfig) -> None:
        self.cfg = config
        p = self.p = config.params
        self.clock = LockstepClock()
        self.mapper: RatesMapper | ActuatorsMapper = make_mapper(config.output, config.vehicle, p)
        super().__init__(link, TelemetryTracker(self.clock.now, config.target_sysid), self.clock)
        self.monitor = DeadlineMonitor(1.0 / p.rate_hz, p.deadline_factor, wall_jitter=False)
        self.idle = self.mapper.hold(0.0)
        self.hover = self.mapper.hold(self.mapper.thrust.hover_norm)
        self.seq = Sequencer(config.mission, p, self.tracker, self.idle, self.hover,
                             lockstep=True, now=self.clock.now, on_action=self._act)
        self.event_log = EventLog(None)
        self.seq.machine.listeners.append(self.event_log)
        self.report = StepReporter(self.tracker, self.monitor, (), None,
                                   lambda: self.seq.machine.phase)
        self.listeners: list[Listener] = []
        self.version: tuple[int, int, int] | None = None
        self.rates: list[StreamRate] = []
        self.disturbance_case = 0
        self._period_s = 1.0 / p.rate_hz
        self._next_control_t = -math.inf
        self._last_sp: Setpoint = self.idle
        self._after_quantum: list[Callable[[], None]] = []
        """What the flight's other tasks send once the quantum of this tick's setpoint ran."""
        self._landing = False
        self._land_event = False
        self._land_hold = False
        self._meter: RateMeter | None = None
        self._next_heartbeat_us = 0

    # --- the record and the result -------------------------------------------------------------
    @property
    def record(self) -> Any:
        return self.report.record

    @property
    def machine(self) -> sq.SequenceMachine:
        return self.seq.machine

    @property
    def events(self) -> list[tuple[float, str]]:
        return self.event_log.events

    # --- receiving -----------------------------------------------------------------------------
    def _deliver(self) -> None:  # SimTimeRequests
        tgt = self.target
        tracker, waiting, listeners, meter = (self.tracker, self._waiting, self.listeners,
                                              self._meter)
        for msg in self.link.receive():
            if tgt is not None and msg._sysid != tgt.sysid:
                continue  # MavLink: locked on the target
            tracker(msg)
            name = msg._type
            if name == "SYSTEM_TIME":
                self.clock.on_message(msg)
            elif name == "COMMAND_ACK":
                self._on_command_ack(msg)
            if meter is not None:
                meter(msg)
            for pred, box in waiting:
                if not box and pred(msg):
                    box.append(msg)
            for listener in listeners:
                listener(msg)

    def _on_command_ack(self, msg: Any) -> None:
        """Flight._on_command_ack: the simulated instant of arming."""
        if (msg.get_type() == "COMMAND_ACK" and msg.command == _ARM
                and msg.result == ACCEPTED and self.machine.state is sq.State.ARMING
                and self.seq.mission_t0_s is None):
            self.seq.post(sq.ArmAccepted())

    # --- time ----------------------------------------------------------------------------------
    def _advance(self) -> None:  # SimTimeRequests
        """One quantum: a control loop iteration once the stream runs, else the emulator's
        idle clock (the controller's heartbeat goes out once per simulated second)."""
        self._loop_first = False
        ap = self.link.autopilot
        if ap.time_us >= self._next_heartbeat_us:
            self._next_heartbeat_us = ap.time_us + 1_000_000
            self.link.send(_HEARTBEAT, _CLIENT_HEARTBEAT)
            self._deliver()
        if self._streaming:
            self._tick()
        else:
            self.link.idle_quantum()
            self._deliver()

    # --- the control loop ----------------------------------------------------------------------
    def _tick(self) -> None:
        """One iteration of ControlLoops.control_loop in lockstep (see the module docstring)."""
        clock = self.clock
        t = clock.now()
        if clock.acks == 0:
            sp, pace = self.idle, False
        elif t >= self._next_control_t - 1e-9:
            nxt = self._next_control_t
            self._next_control_t = (t + self._period_s if nxt == -math.inf
                                    or t - nxt > self._period_s else nxt + self._period_s)
            c0 = time.perf_counter()
            sp, step, in_mission = self.seq.compute(t)
            self.report.on_step(t, sp, step, in_mission, time.perf_counter() - c0)
            pace = True
        else:
            sp, pace = self._last_sp, False
        if self._landing:
            # Flight._land_and_disarm starts as soon as the sequence task runs: before this
            # tick's setpoint is answered (unless our own descent already touched down)
            self._landing = False
            if self.seq.state is not sq.State.LANDED:
                self.seq.descend(self.cfg.mission.header.ground_z_ned_m)
        assert self.target is not None
        self.link.send(*wire(self.mapper.mode, sp, t, self.target))
        self.monitor.record_send(t, time.monotonic(), None, pace=pace)
        self._last_sp = sp
        self._deliver()
        if self._after_quantum:
            todo, self._after_quantum = self._after_quantum, []
            for f in todo:
                f()

    def _act(self, a: sq.Action, event: sq.Event) -> None:
        """Flight._act, with the tasks it spawns run after this tick's quantum."""
        if a is sq.Action.SCHEDULE_MISSION:
            self.seq.mission_t0_s = self.clock.now() + ARM_SETTLE_S
        elif a is sq.Action.START_MISSION and self.disturbance_case:
            self._after_quantum.append(self._start_disturbance)
        elif a is sq.Action.REQUEST_PX4_HOLD:
            self._after_quantum.append(lambda: self._try_mode("hold"))
        elif a is sq.Action.HOLD_STREAM:
            self._land_hold = True  # no setpoint until AUTO.LAND is answered
        elif (a is sq.Action.START_LANDING or a is sq.Action.ABORT
              or a is sq.Action.WAIT_DISARM) and not self._land_event:
            self._land_event = True
            self._landing = a is sq.Action.START_LANDING and self.seq.run is not None

    def _try_mode(self, mode: str) -> None:
        try:
            self._set_mode(mode)
        except QuadinvError as exc:
            log.warning("%s", exc)

    def _start_disturbance(self) -> None:
        """Flight._start_disturbance: with the stream held (it takes effect at this instant)."""
        case = self.disturbance_case
        self._held += 1
        try:
            got = self.set_param("SIM_DIST_CASE", case)
        finally:
            self._held -= 1
        if got is None or int(got) != case:
            self.seq.post(sq.ControllerFault(f"SIM_DIST_CASE: set {case}, got {got}"))
        else:
            self.seq.post(sq.DisturbanceOn(case))

    # --- the flight ----------------------------------------------------------------------------
    def run(self) -> FlightResult:
        cfg = self.cfg
        self._connect()
        self._command(_REQUEST_MESSAGE, 148)  # AUTOPILOT_VERSION comes before the ACK
        self.version = self.tracker.autopilot_version
        if cfg.output == "actuators":
            px4.check_actuator_output_supported(self.target, self.version)  # type: ignore[arg-type]
        if isinstance(self.mapper, RatesMapper) and self.p.rate_loop_bandwidth_rad_s <= 0:
            self._configure_rate_mapping(self.mapper)
        self._preflight()
        t_start = self.clock.now()
        self.event_log.t_start = self.report.t_start = t_start
        self._streaming = True
        self._until(lambda: self.clock.acks > 0)
        self.event_log.t_start = self.report.t_start = t_start = self.clock.now()
        self.seq.post(sq.StreamStarted())
        self._prestream()
        self.seq.post(sq.PrestreamDone())
        self.seq.pipeline = ControlPipeline(
            DynamicInversionController(cfg.vehicle, cfg.gains, cfg.limits), self.mapper)
        # the tick's optional stages, as Flight._sequence builds them
        p = self.p
        self.seq.predictor = predictor_for(cfg.vehicle, self.mapper, p.predict_max_horizon_s,
                                           True)
        if p.rate_loop_identification and isinstance(self.mapper, RatesMapper):
            self.seq.rate_id = RateLoopIdentifier(self.mapper.bandwidth_rad_s, 1.0 / p.rate_hz)
        if p.hover_thrust_estimation:
            v = cfg.vehicle
            self.seq.hover_thrust = HoverThrustStage(
                self.mapper.thrust.hover_norm,
                (v.linear_drag_n_s_m / v.mass_kg, v.quadratic_drag_n_s2_m2 / v.mass_kg))
        self._set_mode("offboard")
        # the sequence task sends ARM when the ACK wakes it: after the control loop's next
        # setpoint (over UDP, arming comes one quantum after the mode)
        self._loop_first = True
        try:
            ack = self._command(_ARM, 1)
        except LinkError:
            self.seq.post(sq.ArmFailed("no answer to ARM"))
            raise
        if ack.result != ACCEPTED:
            raise FlightError(f"arming refused: result {ack.result}"
                              f"{px4.autopilot_said(self.tracker)}")
        if self.seq.mission_t0_s is None:
            self.seq.mission_t0_s = self.clock.now() + ARM_SETTLE_S
        self._until(lambda: self._land_event)
        self._land_and_disarm()
        s = self.monitor
        return summarize(cfg, lockstep=True, monitor=s, record=self.record,
                         tracker=self.tracker, outcome=self.seq.outcome,
                         duration_s=self.clock.now() - t_start,
                         telemetry_rates_hz={r.name: round(r.achieved_hz, 2) for r in self.rates},
                         autopilot_version=(".".join(map(str, self.version)) if self.version
                                            else "unknown"),
                         events=self.events)

    def _connect(self) -> None:
        """discover(): the autopilot's HEARTBEAT."""
        heard: list[Any] = []

        def autopilot_heartbeat(m: Any) -> bool:
            return m.get_type() == "HEARTBEAT" and m.autopilot != _AUTOPILOT_INVALID

        self._waiting.append((autopilot_heartbeat, heard))
        found = self._until(lambda: bool(heard), DISCOVER_TIMEOUT_S)
        self._waiting.clear()
        if not found:
            raise LinkError(f"in-process emulator: no autopilot heartbeat within "
                            f"{DISCOVER_TIMEOUT_S:g} s")
        hb = heard[0]
        self.target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb.autopilot, hb.type)
        self.tracker.target_sysid = self.target.sysid

    def _configure_rate_mapping(self, mapper: RatesMapper) -> None:
        """rate_loop.configure_rate_mapping: the bandwidth from MC_*RATE_P/D/K (read until
        the first missing one), else the fallback."""
        vals: dict[str, float] = {}
        for name in (f"MC_{axis}_{g}" for axis in AXES for g in ("P", "D", "K")):
            v = self.read_param(name)
            if v is None:
                break
            vals[name] = float(v)
        if len(vals) == 9:
            def trio(g: str) -> tuple[float, float, float]:
                return (vals[f"MC_ROLLRATE_{g}"], vals[f"MC_PITCHRATE_{g}"],
                        vals[f"MC_YAWRATE_{g}"])
            b = rate_loop_bandwidth(self.cfg.vehicle, trio("P"), trio("D"), trio("K"))
        else:
            b = (0.0, 0.0, 0.0)
        if not all(v > 0 for v in b):
            f = self.p.fallback_bandwidth_rad_s
            b = (f, f, f)
        mapper.set_bandwidth(b)

    def _preflight(self) -> None:
        values = {name: self.read_param(name) for name in params_for(self.version)}
        findings = check_params(values, self.version,
                                rc_present=rc_present_from_health(self.tracker.health),
                                extent=mission_extent_of(self.cfg.mission))
        gate(findings, force=self.cfg.preflight_force)
        got = self.set_param("SIM_DIST_CASE", 0)
        dist = self.cfg.mission.disturbance
        self.disturbance_case = 3 if dist == "paper_case3" and got is not None else 0

    def _prestream(self) -> None:
        """offboard/prestream.py prestream, on simulated time."""
        p, clock, tr = self.p, self.clock, self.tracker
        t0 = clock.now()
        wanted = stream_rates_hz(p)
        results: dict[str, str] = {}
        for name, hz in wanted.items():
            mid = self.link.codec.msgid(name)
            try:
                ack = self._command(_SET_INTERVAL, mid, 1e6 / hz)
                results[name] = "ACCEPTED" if ack.result == ACCEPTED else str(ack.result)
            except LinkError as exc:
                results[name] = f"NO_ACK ({exc})"
        meter = self._meter = RateMeter(set(wanted))
        span_s = max(0.5, p.prestream_s * 0.5)
        self._until(lambda: min(meter.last.get(n, 0.0) - meter.first.get(n, 0.0)
                                for n in wanted) >= span_s, max(MEASURE_TIMEOUT_S, 5 * span_s))
        self._meter = None
        self.rates = [StreamRate(n, hz, results[n], meter.rate_hz(n)) for n, hz in wanted.items()]
        if not self._until(lambda: tr.has_state, 5.0):
            got = ", ".join(sorted(tr.counts)) or "nothing"
            raise FlightError(f"no position/attitude telemetry within 5 s (got {got})")
        boot0, acks0 = tr.time_boot_s, clock.acks
        self._until(lambda: clock.now() >= t0 + p.prestream_s)
        self._until(lambda: tr.time_boot_s - boot0 >= p.prestream_s, 5.0)
        span = tr.time_boot_s - boot0
        check_clock_kind(clock, p, span, span)
        check_lockstep_rate(clock, p, acks0)

    def _land_and_disarm(self) -> None:
        """Flight._land_and_disarm and landing.wait_landed, on simulated time."""
        tr, p = self.tracker, self.p
        if not tr.armed and self.seq.run is None:
            self.seq.post(sq.LandingFinished())
            return
        deadline = self.clock.now() + p.land_timeout_s
        if self.seq.state is not sq.State.LANDED:  # else our descent touched down
            held = self._land_hold
            self._held += held
            released = [False]

            def release() -> None:  # Flight: the held stream flows once AUTO.LAND is sent
                if not released[0]:
                    released[0] = True
                    self._held -= held
                    self._land_hold = False

            try:
                self._set_mode("land", on_sent=release)
                self.seq.post(sq.Px4LandAccepted())
            except QuadinvError as exc:
                log.warning("AUTO.LAND not taken (%s): descending in offboard", exc)
            finally:
                release()
        t_ground: float | None = None
        while self.clock.now() < deadline:
            if not tr.armed and tr.heartbeat_seen:
                break
            if tr.on_ground or self.seq.state is sq.State.LANDED:
                now = self.clock.now()
                t_ground = t_ground if t_ground is not None else now
                if now - t_ground > DISARM_AFTER_GROUND_S:
                    try:
                        self._command(_ARM, 0)
                    except QuadinvError as exc:
                        log.warning("disarm: %s", exc)
                    t_ground = self.clock.now()
            self._sleep(0.02)
        else:
            log.error("not disarmed %.0f s after landing started", p.land_timeout_s)
        self._sleep(0.2)
        if self._loop_first:
            self._advance()  # the control loop's iteration at this tick goes first
        self.seq.post(sq.LandingFinished())
