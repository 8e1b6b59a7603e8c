"""The mission monitor's edges (quadinv_mav/offboard/supervisor.py ``mission_event``): the
1.5 s mode grace counted from the instant the mode was asked for and strictly exceeded, MAVSDK's
"UNKNOWN" mode, the autopilot's last words in the reason, the caller's trajectory time, and a
commanded trajectory that ends with a landing. Each test kills mutants `tools/mutation
supervisor` left (docs/TESTING.md)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from quadinv_mav.control.trajectory import Piece, Trajectory, goto_trajectory
from quadinv_mav.offboard import sequence as seq
from quadinv_mav.offboard.reference import ReferenceStage
from quadinv_mav.offboard.supervisor import MODE_GRACE_S, mission_event

HOME = (0.0, 0.0, -2.0)
GOTO = goto_trajectory(HOME, HOME, duration_s=2.0)


def _tracker(mode: str = "OFFBOARD", armed: bool = True, said: tuple[str, ...] = ()) -> Any:
    """The fields of a telemetry tracker the monitor reads (the pymavlink tracker or MAVSDK's)."""
    return SimpleNamespace(mode_name=mode, armed=armed, heartbeat_seen=True,
                           statustext=list(said))


def _mission(t0_s: float = 0.0) -> ReferenceStage:
    return ReferenceStage(GOTO, t0_s, is_mission=True, lockstep=False)


def test_the_mode_grace_is_strictly_longer_than_1_5_s() -> None:
    assert MODE_GRACE_S == 1.5
    tr = _tracker(armed=False)
    assert mission_event(1.5, tr, "OFFBOARD", 0.0, _mission()) is None
    assert isinstance(mission_event(1.504, tr, "OFFBOARD", 0.0, _mission()),
                      seq.AutopilotDisarmed)


def test_the_mode_grace_runs_from_the_instant_the_mode_was_asked_for() -> None:
    tr = _tracker(mode="HOLD")
    mission = _mission(10.0)
    assert mission_event(11.0, tr, "OFFBOARD", 10.0, mission) is None
    ev = mission_event(11.6, tr, "OFFBOARD", 10.0, mission)
    assert isinstance(ev, seq.ModeChanged)
    assert ev.reason == "the autopilot left OFFBOARD (mode HOLD)"


def test_mavsdks_unknown_mode_is_no_mode_change() -> None:
    assert mission_event(1.6, _tracker(mode="UNKNOWN"), "OFFBOARD", 0.0, _mission()) is None
    assert isinstance(mission_event(1.6, _tracker(mode="unknown"), "OFFBOARD", 0.0, _mission()),
                      seq.ModeChanged)


def test_a_mode_change_quotes_the_autopilots_last_three_texts() -> None:
    tr = _tracker(mode="RTL", said=("a", "Failsafe activated", "RC lost", "Return"))
    ev = mission_event(2.0, tr, "OFFBOARD", 0.0, _mission())
    assert isinstance(ev, seq.ModeChanged)
    assert ev.reason == ("the autopilot left OFFBOARD (mode RTL); the autopilot said: "
                         "Failsafe activated / RC lost / Return")


def test_the_callers_trajectory_time_decides_the_end() -> None:
    tr = _tracker()
    # the flight clock says 0.5 s in; the caller's trajectory time says the 2 s are over
    assert mission_event(0.5, tr, "OFFBOARD", 0.0, _mission(), t_traj_s=2.0) is not None
    assert isinstance(mission_event(0.5, tr, "OFFBOARD", 0.0, _mission(), t_traj_s=2.0),
                      seq.MissionComplete)
    assert mission_event(3.0, tr, "OFFBOARD", 0.0, _mission(), t_traj_s=1.9) is None


def test_a_commanded_trajectory_ending_with_a_landing_completes_one_that_holds_does_not(
        ) -> None:
    tr = _tracker()
    land = Trajectory([Piece("goto", 0.0, 1.0, (0.0, 0.0, 2.0), (1.0, 0.0, 2.0), 0.0, 0.0),
                       Piece("land0", 1.0, 1.0, (1.0, 0.0, 2.0), (1.0, 0.0, 0.0), 0.0, 0.0)])
    cmd = ReferenceStage(land, 0.0, is_mission=False, lockstep=False)
    assert mission_event(1.9, tr, "OFFBOARD", 0.0, cmd) is None
    assert isinstance(mission_event(2.0, tr, "OFFBOARD", 0.0, cmd), seq.CommandLandComplete)
    hold = ReferenceStage(GOTO, 0.0, is_mission=False, lockstep=False)
    assert mission_event(2.0, tr, "OFFBOARD", 0.0, hold) is None
