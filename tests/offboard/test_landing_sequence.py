"""The sequencer's landing on a scripted vehicle (no link, no emulator): the mission's land
segment meets a ground the mission did not expect, the contact idles the setpoints and stops
the controller, touchdown waits for the disarm; vertical motion ends a contact and our descent
resumes from there."""

from __future__ import annotations

import pytest

from quadinv_mav import frames
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.mission import mission_from_mapping
from quadinv_mav.offboard.output import RatesMapper
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.pipeline import ControlPipeline
from quadinv_mav.offboard.sequence import (
    Action,
    ArmAccepted,
    Event,
    PrestreamDone,
    State,
    StreamStarted,
)
from quadinv_mav.offboard.sequencer import Sequencer
from quadinv_mav.offboard.telemetry import PX4_MAIN_OFFBOARD, TelemetryTracker

TICK_S = 0.004
VEHICLE = load_vehicle(vehicle_path("sih_quadx"))
MISSION = mission_from_mapping({"mission": {"name": "t", "segment": [
    {"hover_s": 0.5}, {"land": True, "speed_m_s": 0.5}]}})
"""From 1 m up (NED z = -1): hover, then land towards the expected ground z = 0."""


class Scripted:
    """A vehicle that follows its reference vertically and stops on a ground at
    ``ground_z_ned_m`` (or falls at ``fall_m_s`` once told to), seen through a tracker."""

    def __init__(self, ground_z_ned_m: float) -> None:
        self.t = 100.0
        self.ground_z = ground_z_ned_m
        self.fall_m_s: float | None = None
        self.tracker = TelemetryTracker(lambda: self.t)
        tr = self.tracker
        tr.pos_ned_m, tr.vel_ned_m_s, tr.q_ned_frd = (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (
            1.0, 0.0, 0.0, 0.0)
        tr.armed, tr.heartbeat_seen, tr.main_mode = True, True, PX4_MAIN_OFFBOARD
        tr.t_pos_s = tr.t_att_s = self.t
        self.actions: list[tuple[Action, Event]] = []
        mapper = RatesMapper(VEHICLE, OffboardParams())
        self.seq = Sequencer(MISSION, OffboardParams(), tr, mapper.hold(0.0),
                             mapper.hold(mapper.thrust.hover_norm), lockstep=True,
                             now=lambda: self.t,
                             on_action=lambda a, e: self.actions.append((a, e)))
        gp = gains_path("sih_quadx")
        self.seq.pipeline = ControlPipeline(
            DynamicInversionController(VEHICLE, load_gains(gp), load_limits(gp)), mapper)
        for ev in (StreamStarted(), PrestreamDone(), ArmAccepted()):
            self.seq.post(ev)
        self.seq.mission_t0_s = self.t
        self.idle = mapper.hold(0.0)

    def tick(self) -> bool:
        """One control period; True if the setpoint was the controller's."""
        self.t = round(self.t + TICK_S, 6)
        tr = self.tracker
        sp, step, _ = self.seq.compute(self.t)
        z = tr.pos_ned_m[2]  # type: ignore[index]
        if self.fall_m_s is not None:
            vz = self.fall_m_s
        elif step is not None:
            vz = frames.nwu_to_ned(step.reference.ref.vel_nwu_m_s)[2]
        else:
            vz = 0.0
        z = min(z + vz * TICK_S, self.ground_z) if self.fall_m_s is None else z + vz * TICK_S
        tr.pos_ned_m = (0.0, 0.0, z)
        tr.vel_ned_m_s = (0.0, 0.0, 0.0 if z >= self.ground_z and self.fall_m_s is None else vz)
        tr.t_pos_s = tr.t_att_s = self.t
        return sp is not self.idle and step is not None

    def until(self, state: State, limit_s: float = 20.0) -> float:
        t0 = self.t
        while self.seq.state is not state:
            assert self.t - t0 < limit_s, f"still {self.seq.state} after {limit_s} s"
            self.tick()
        return self.t - t0


def texts(v: Scripted) -> list[str]:
    return [r.event.text for r in v.seq.machine.history]


def test_the_land_segment_lands_on_a_ground_half_a_metre_above_the_expected_one() -> None:
    v = Scripted(ground_z_ned_m=-0.5)  # the estimate's ground is 0.5 m above its zero
    v.until(State.GROUND_CONTACT)
    assert v.tracker.pos_ned_m == (0.0, 0.0, -0.5)
    assert v.seq.outcome.mission_completed  # the land segment met the ground
    # idle at once, and the controller no longer runs on the ground: its integrators and its
    # disturbance observer keep what they had at the contact
    law = v.seq.pipeline.law  # type: ignore[union-attr]
    frozen = (law.integrals, law.disturbance_estimate_nwu_m_s2)  # type: ignore[attr-defined]
    assert any(x != 0.0 for x in frozen[0])
    assert all(not v.tick() for _ in range(10))
    assert (law.integrals, law.disturbance_estimate_nwu_m_s2) == frozen  # type: ignore[attr-defined]
    held = v.until(State.LANDED)
    assert 0.25 < held < 0.31  # TOUCHDOWN_HOLD_MS after the contact
    assert texts(v)[-2:] == ["ground contact: thrust idle, controller frozen",
                             "touchdown: no vertical motion at idle thrust for 300 ms after "
                             "ground contact"]
    assert [a for a, _e in v.actions][-1] is Action.WAIT_DISARM
    assert not v.tick()  # landed: idle until the flight's landing wait ends it


def test_a_ground_below_the_expected_one_is_reached_at_the_land_speed() -> None:
    v = Scripted(ground_z_ned_m=0.5)
    v.until(State.LANDED)
    assert v.tracker.pos_ned_m[2] == 0.5  # type: ignore[index]
    assert v.seq.outcome.mission_completed and not v.seq.outcome.failsafe


def test_vertical_motion_in_contact_resumes_our_descent_from_where_the_vehicle_is() -> None:
    v = Scripted(ground_z_ned_m=-0.5)
    v.until(State.GROUND_CONTACT)
    v.fall_m_s = 1.0  # it was not the ground (a table's edge)
    v.until(State.LANDING, limit_s=0.1)
    assert texts(v)[-1] == "ground contact lost (vertical motion): descending again"
    assert [a for a, _e in v.actions][-1] is Action.START_LANDING  # AUTO.LAND asked for
    traj = v.seq.trajectory
    assert traj is not None and traj.phases == ("land",)
    start = frames.nwu_to_ned(traj.start_nwu_m)
    assert start == pytest.approx(v.tracker.pos_ned_m, abs=2 * TICK_S)  # a tick ago
    # straight down past the expected ground (z = 0) by LAND_BEYOND_M
    assert frames.nwu_to_ned(traj.end_nwu_m)[2] == 2.0
