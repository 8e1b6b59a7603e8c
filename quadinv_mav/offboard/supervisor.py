"""The supervisors: they read the tick's estimate and telemetry and emit sequence events.

:class:`Supervisor` turns the pure safety verdicts (``offboard/safety.py``: stale telemetry ->
hold, then land; geofence, altitude, tilt -> land) into events on their edges:
``TelemetryLost`` once when the telemetry goes stale, ``TelemetryBack`` once when it returns,
``SafetyLimit`` while a limit is violated (the machine ignores repeats). :func:`mission_event`
is the mission monitor: PX4 left the mode we asked for, the autopilot disarmed, the trajectory
ended. Neither sets flags on the flight; neither does I/O.
"""

from __future__ import annotations

from quadinv_mav.offboard import px4
from quadinv_mav.offboard.estimate import StateEstimate
from quadinv_mav.offboard.reference import ReferenceStage
from quadinv_mav.offboard.safety import SafetySupervisor
from quadinv_mav.offboard.sequence import (
    AutopilotDisarmed,
    CommandLandComplete,
    Event,
    MissionComplete,
    ModeChanged,
    SafetyLimit,
    TelemetryBack,
    TelemetryLost,
)
from quadinv_mav.offboard.telemetry import TelemetryTracker

Vec3 = tuple[float, float, float]

MODE_GRACE_S = 1.5
"""PX4 may take this long to show the mode we asked for (flight clock, s)."""


class Supervisor:
    """The safety supervisor of one mission (home = where it started)."""

    def __init__(self, safety: SafetySupervisor) -> None:
        self.safety = safety
        self.holding = False
        """The telemetry is stale and TelemetryLost was emitted (until TelemetryBack)."""

    @property
    def home(self) -> Vec3:
        return self.safety.home

    def check(self, est: StateEstimate) -> tuple[Event | None, bool]:
        """(the event to post or None, whether the controller may fly this tick: False ->
        a hover setpoint, the telemetry is not to be trusted)."""
        v = self.safety.check(est.t_s, est.age_s, est.pos_ned_m, est.tilt_rad)
        if v.action == "hold":
            if self.holding:
                return None, False
            self.holding = True
            return TelemetryLost(v.reason), False
        if v.action == "land":
            return SafetyLimit(v.reason), not v.reason.startswith("telemetry")
        if self.holding:
            self.holding = False
            return TelemetryBack(), True
        return None, True


def mission_event(t_s: float, tracker: TelemetryTracker, expected_mode: str,
                  expected_since_s: float, reference: ReferenceStage,
                  t_traj_s: float | None = None) -> Event | None:
    """The mission monitor at a tick: PX4 leaving our mode, a disarm, the trajectory's end
    (``t_traj_s``: ``reference.elapsed(t_s)`` when the caller has it)."""
    tr = tracker
    mode = tr.mode_name
    settled = t_s - expected_since_s > MODE_GRACE_S
    # "UNKNOWN": MAVSDK has not reported a flight mode yet (no evidence of a change)
    if mode not in (expected_mode, "UNKNOWN") and tr.armed and settled:
        return ModeChanged(f"the autopilot left {expected_mode} (mode {mode})"
                           f"{px4.autopilot_said(tr)}")
    if not tr.armed and tr.heartbeat_seen and settled:
        return AutopilotDisarmed()
    tt = reference.elapsed(t_s) if t_traj_s is None else t_traj_s
    if tt < reference.trajectory.duration_s:
        return None
    if reference.is_mission:
        return MissionComplete()
    phases = reference.trajectory.phases
    if phases and phases[-1].startswith("land"):
        # a commanded trajectory is a reference to hold at its end, unless it lands
        return CommandLandComplete()
    return None
