"""The tick both backends share: the sequence machine, the mission's parts, one control step.

:class:`Sequencer` owns the :class:`~quadinv_mav.offboard.sequence.SequenceMachine`, the
flight's :class:`~quadinv_mav.offboard.result.Outcome` and, from the mission's first tick, a
:class:`MissionRun` (safety supervisor, reference stage, lift-off detector). ``compute(t)``
is one control period: the supervisors read the estimate and post their events, then the
control pipeline runs if the state flies the controller. ``post(event)`` applies an event and
carries out the actions that need no I/O (failsafe, completion, the mission's start, the
controller's reset); the others go to the backend's ``on_action`` (PX4 Hold, the stream hold,
the landing's start), so ``offboard/flight.py`` (pymavlink) and ``offboard/mavsdk_backend.py``
(MAVSDK) fly the same rules. No clock is read here: ``now`` is the backend's clock, passed in.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

from quadinv_mav.control.mission import Mission
from quadinv_mav.control.trajectory import Trajectory, goto_trajectory
from quadinv_mav.errors import QuadinvError
from quadinv_mav.offboard.estimate import latest_estimate
from quadinv_mav.offboard.ground import LiftoffDetector
from quadinv_mav.offboard.hover import HoverThrustStage
from quadinv_mav.offboard.output import RatesMapper, Setpoint
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.pipeline import ControlPipeline, StepOutput
from quadinv_mav.offboard.predict import LatencyPredictor
from quadinv_mav.offboard.rate_id import RateLoopIdentifier
from quadinv_mav.offboard.reference import ReferenceStage
from quadinv_mav.offboard.result import Outcome
from quadinv_mav.offboard.safety import SafetySupervisor
from quadinv_mav.offboard.sequence import (
    Action,
    ControllerFault,
    Event,
    LiftedOff,
    MissionStartDue,
    SequenceMachine,
    State,
)
from quadinv_mav.offboard.supervisor import Supervisor, mission_event
from quadinv_mav.offboard.telemetry import TelemetryTracker

log = logging.getLogger(__name__)

_ARMING, _PX4_LANDING = State.ARMING, State.PX4_LANDING
Tick = tuple[Setpoint, StepOutput | None, bool]
"""(the setpoint, the pipeline's output when the controller ran, an in-mission sample)."""


@dataclass
class MissionRun:
    """The parts of the mission being flown (from its first tick on)."""

    supervisor: Supervisor
    reference: ReferenceStage
    liftoff: LiftoffDetector
    t0_s: float
    """Flight-clock time of the mission's first tick (the law's time counts from it)."""
    expected_since_s: float
    """When we last asked PX4 for a mode (the mission monitor gives it time to show it)."""


class Sequencer:
    def __init__(self, mission: Mission, params: OffboardParams, tracker: TelemetryTracker,
                 idle: Setpoint, hover: Setpoint, *, lockstep: bool,
                 now: Callable[[], float], on_action: Callable[[Action, Event], None]) -> None:
        self.mission = mission
        self.p = params
        self.tracker = tracker
        self.idle, self.hover = idle, hover
        self.lockstep = lockstep
        self.now = now
        self.on_action = on_action
        self.machine = SequenceMachine()
        self.outcome = Outcome()
        self.pipeline: ControlPipeline | None = None
        """The control pipeline (its law is built at arming)."""
        self.predictor: LatencyPredictor | None = None
        """Latency compensation (offboard/predict.py), built with the pipeline; None = off."""
        self.hover_thrust: HoverThrustStage | None = None
        """Hover thrust estimation (offboard/hover.py); None = the config's."""
        self._last_thrust_norm: float | None = None
        self.rate_id: RateLoopIdentifier | None = None
        """Rate-loop identification (offboard/rate_id.py); None = the mapping's bandwidth."""
        self._rid_t_att = -1.0
        self.run: MissionRun | None = None
        self.mission_t0_s: float | None = None
        """Flight-clock time from which the control loop starts the mission (after arming)."""

    @property
    def state(self) -> State:
        return self.machine.state

    def post(self, event: Event) -> None:
        for a in self.machine.handle(event, self.now()):
            if a is Action.RECORD_FAILSAFE:
                if not getattr(event, "planned", False) and not self.outcome.failsafe:
                    self.outcome.failsafe = getattr(event, "reason", event.text)
            elif a is Action.MARK_COMPLETED:
                self.outcome.mission_completed = True
            elif a is Action.START_MISSION:
                if not self._start_mission(self.now()):
                    continue  # no mission to fly: the backend has nothing to start
            elif a is Action.REQUEST_PX4_HOLD and self.run is not None:
                self.run.expected_since_s = self.now()
            elif a is Action.RESET_CONTROLLER:
                if self.pipeline is not None:
                    self.pipeline.reset()
                continue
            self.on_action(a, event)

    def _start_mission(self, t: float) -> bool:
        """At a control tick after arming: the mission's trajectory from the state now."""
        tr = self.tracker
        here = tr.pos_ned_m
        assert here is not None
        psi = tr.state().eta_rad[2]
        try:
            traj = self.mission.trajectory(here, psi)
        except QuadinvError as exc:
            self.mission_t0_s = None  # not again at the next tick
            self.post(ControllerFault(f"mission: {exc}"))
            return False
        self.run = MissionRun(
            Supervisor(SafetySupervisor(self.p, here)),
            ReferenceStage(traj, t, is_mission=True, lockstep=self.lockstep),
            LiftoffDetector(here[2], tr.on_ground), t, self.now())
        return True

    def set_trajectory(self, traj: Trajectory) -> None:
        """Fly ``traj`` from now (a remote command's, the landing descent)."""
        assert self.run is not None
        self.run.reference = ReferenceStage(traj, self.now(), is_mission=False,
                                            lockstep=self.lockstep)

    def descend_to(self, ground_z_ned_m: float) -> None:
        """Our landing: a 0.7 m/s descent from here to the mission's ground height (flown
        until PX4 takes AUTO.LAND, or all the way if it does not)."""
        here = self.tracker.pos_ned_m
        if here is None or self.run is None or ground_z_ned_m <= here[2] + 0.05:
            return
        self.set_trajectory(goto_trajectory(here, (here[0], here[1], ground_z_ned_m),
                                            speed_m_s=0.7,
                                            start_yaw_rad=self.tracker.state().eta_rad[2]))

    @property
    def trajectory(self) -> Trajectory | None:
        return self.run.reference.trajectory if self.run is not None else None

    def compute(self, t: float) -> Tick:
        """One control period at flight time ``t`` (never raises); the setpoint it gives is
        the one sent (the predictor integrates it over the next samples' age)."""
        tick = self._compute(t)
        if self.predictor is not None:
            self.predictor.sent(t, tick[0])
        self._last_thrust_norm = tick[0].thrust_norm
        if self.rate_id is not None:
            self._identify(tick[0])
        return tick

    def _identify(self, sp: Setpoint) -> None:
        """Feed the rate-loop identifier (airborne, controlled ticks) and give the mapping
        what it identified."""
        tr, run, rid = self.tracker, self.run, self.rate_id
        assert rid is not None
        new = tr.t_att_s != self._rid_t_att
        self._rid_t_att = tr.t_att_s
        if run is None or run.liftoff.grounded or not self.machine.state.controlled \
                or self.pipeline is None:
            return
        rid.step(tr.omega_frd_rad_s, new, sp.omega_cmd_frd_rad_s)
        mapper = self.pipeline.mapper
        if isinstance(mapper, RatesMapper):
            mapper.set_bandwidth(rid.bandwidth())

    def _compute(self, t: float) -> Tick:
        m = self.machine
        if m.state is _ARMING and self.mission_t0_s is not None and t >= self.mission_t0_s:
            self.post(MissionStartDue())
        state = m.state
        if not state.flying:
            return self.idle, None, False
        tr, run, pipeline = self.tracker, self.run, self.pipeline
        if state is _PX4_LANDING or run is None or pipeline is None:
            # PX4 flies the landing (or a landing came before the mission's first tick):
            # keep-alive setpoints it ignores outside offboard
            return (self.idle if tr.on_ground else self.hover), None, False
        est = latest_estimate(tr, t)
        if self.predictor is not None:
            lo = run.liftoff
            est = self.predictor.estimate(tr, est, lo.home_z_ned_m if lo.grounded else None)
        if self.hover_thrust is not None:
            h = self.hover_thrust.step(tr, self._last_thrust_norm, not run.liftoff.grounded)
            pipeline.mapper.thrust.hover_override = h
        event, fly = run.supervisor.check(est)
        if event is not None:
            self.post(event)
        if not fly:
            return self.hover, None, False
        reference = run.reference
        t_traj = reference.elapsed(t)
        if m.state.in_mission:  # the mission's last setpoint still flies its trajectory
            event = mission_event(t, tr, m.state.expected_mode, run.expected_since_s,
                                  reference, t_traj)
            if event is not None:
                self.post(event)
        assert est.pos_ned_m is not None
        if run.liftoff.lifted_off(est.pos_ned_m):
            # Lift-off: forget what the integrators and the observer learnt while the ground
            # held the vehicle (its commands had no effect there; PX4 does the same with
            # its landed state).
            self.post(LiftedOff())
        if not m.state.controlled:
            return self.hover, None, False
        d = t - run.t0_s  # the law's time: the mission's (whole ms in lockstep, as reference)
        out = pipeline.step(t, round(d * 1e3) * 1e-3 if self.lockstep else d, est,
                            reference, t_traj)
        if isinstance(out, str):
            self.post(ControllerFault(out))
            return self.hover, None, False
        in_mission = (reference.is_mission and state.in_mission
                      and t_traj <= reference.trajectory.duration_s)
        return out.setpoint, out, in_mission
