"""The control pipeline's pure stages and the supervisors, without a link or a clock."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import pytest

from quadinv_mav import frames
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.trajectory import goto_trajectory
from quadinv_mav.control.types import ControlOutput, Reference, State
from quadinv_mav.errors import QuadinvError
from quadinv_mav.offboard import sequence as seq
from quadinv_mav.offboard.estimate import StateEstimate, latest_estimate
from quadinv_mav.offboard.ground import LiftoffDetector
from quadinv_mav.offboard.law import control
from quadinv_mav.offboard.output import RatesMapper
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.pipeline import ControlPipeline
from quadinv_mav.offboard.reference import ReferenceStage, since
from quadinv_mav.offboard.safety import SafetySupervisor
from quadinv_mav.offboard.supervisor import Supervisor, mission_event
from quadinv_mav.offboard.telemetry import TelemetryTracker

SIH = load_vehicle(vehicle_path("sih_quadx"))
GP = gains_path("sih_quadx")
HOME = (0.0, 0.0, -2.0)


def Msg(kind: str, **fields: Any) -> Any:
    """A MAVLink message as the tracker sees one (type, source system 1, fields)."""
    return SimpleNamespace(get_type=lambda: kind, get_srcSystem=lambda: 1, **fields)


def tracker_at(pos_ned_m: tuple[float, float, float], q: tuple[float, ...], t_s: float,
               omega: tuple[float, float, float] = (0.1, -0.2, 0.05)) -> TelemetryTracker:
    now = [t_s]
    tr = TelemetryTracker(lambda: now[0])
    tr(Msg("LOCAL_POSITION_NED", x=pos_ned_m[0], y=pos_ned_m[1], z=pos_ned_m[2],
           vx=0.5, vy=0.0, vz=-0.1))
    tr(Msg("ATTITUDE_QUATERNION", time_boot_ms=1000, q1=q[0], q2=q[1], q3=q[2], q4=q[3],
           rollspeed=omega[0], pitchspeed=omega[1], yawspeed=omega[2]))
    return tr


def test_the_estimate_is_the_newest_state_in_both_frames() -> None:
    tr = tracker_at((1.0, 2.0, -3.0), (1.0, 0.0, 0.0, 0.0), 5.0)
    est = latest_estimate(tr, 5.25)
    assert est.t_s == 5.25 and est.age_s == pytest.approx(0.25)
    assert est.pos_ned_m == (1.0, 2.0, -3.0) and est.tilt_rad == 0.0
    assert est.omega_frd_rad_s == (0.1, -0.2, 0.05)
    assert est.state is not None
    assert est.state.pos_nwu_m == (1.0, -2.0, 3.0)  # NED -> NWU
    assert est.state.vel_nwu_m_s == (0.5, -0.0, 0.1)
    empty = latest_estimate(TelemetryTracker(lambda: 0.0), 1.0)
    assert empty.state is None and empty.pos_ned_m is None and math.isinf(empty.age_s)


def test_reference_time_is_whole_milliseconds_in_lockstep() -> None:
    assert since(1.0004999, 0.0, lockstep=True) == 1.0
    assert since(1.0004999, 0.0, lockstep=False) == 1.0004999
    traj = goto_trajectory(HOME, (4.0, 0.0, -2.0), duration_s=4.0)
    stage = ReferenceStage(traj, 10.0, is_mission=True, lockstep=True)
    r = stage.at(12.0002)
    assert r.t_traj_s == 2.0 and r.within and not stage.ended(13.9)
    assert r.ref == traj.reference_at(2.0)
    assert r.ref_ned_m == pytest.approx((2.0, 0.0, -2.0))  # half-way, NED
    assert stage.ended(14.0) and not stage.at(14.5).within


def test_liftoff_is_reported_once_and_only_when_it_started_on_the_ground() -> None:
    d = LiftoffDetector(0.0, on_ground=True)
    assert not d.lifted_off((0.0, 0.0, -0.05))  # 5 cm: not yet (strictly above)
    assert d.lifted_off((0.0, 0.0, -0.06))
    assert not d.lifted_off((0.0, 0.0, -1.0))
    assert not LiftoffDetector(0.0, on_ground=False).lifted_off((0.0, 0.0, -1.0))


class Refusing:
    def __init__(self, result: Any) -> None:
        self.result = result

    def update(self, t_s: float, state: State, ref: Reference) -> ControlOutput:
        if isinstance(self.result, Exception):
            raise self.result
        return self.result  # type: ignore[no-any-return]

    def reset(self) -> None:
        pass


def test_the_law_stage_turns_refusals_and_nan_into_fault_reasons() -> None:
    st = State((0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)  # type: ignore[arg-type]
    ref = Reference((0.0, 0.0, 0.0))
    assert control(Refusing(QuadinvError("state not finite")), 0.0, st, ref) \
        == "controller refused its input: state not finite"
    z = (0.0, 0.0, 0.0)
    nan = ControlOutput(math.nan, z, z, z, z, z, (0.0,) * 4, (0.0, 0.0), (0.0, 0.0), 0.0)
    assert control(Refusing(nan), 0.0, st, ref) == "controller output not finite"


def test_the_pipeline_equals_its_stages_composed_by_hand() -> None:
    p = OffboardParams(rate_loop_bandwidth_rad_s=12.0)
    tr = tracker_at((0.1, -0.1, -1.9), frames.quat_normalize((0.999, 0.02, -0.01, 0.03)), 3.0)
    est = latest_estimate(tr, 3.004)
    traj = goto_trajectory(HOME, (2.0, 1.0, -3.0), duration_s=5.0)
    stage = ReferenceStage(traj, 1.0, is_mission=True, lockstep=True)
    pipe = ControlPipeline(DynamicInversionController(SIH, load_gains(GP), load_limits(GP)),
                           RatesMapper(SIH, p))
    out = pipe.step(3.004, 2.004, est, stage)
    assert not isinstance(out, str)
    ctl = DynamicInversionController(SIH, load_gains(GP), load_limits(GP))
    assert est.state is not None
    want = ctl.update(2.004, est.state, traj.reference_at(2.004))
    assert out.output == want
    assert out.setpoint == RatesMapper(SIH, p).map(want, est.state.eta_rad,
                                                   est.omega_frd_rad_s)
    assert out.reference.t_traj_s == 2.004 and out.estimate is est and out.t_s == 3.004


def estimate(t: float, age: float, pos: tuple[float, float, float] | None,
             tilt_deg: float = 0.0) -> StateEstimate:
    return StateEstimate(t, age, pos, (0.0, 0.0, 0.0), math.radians(tilt_deg), None)


def test_the_supervisor_emits_edges_not_levels() -> None:
    p = OffboardParams()
    sup = Supervisor(SafetySupervisor(p, HOME))
    assert sup.check(estimate(1.0, 0.01, HOME)) == (None, True)
    stale = 2 * p.telemetry_timeout_s
    ev, fly = sup.check(estimate(2.0, stale, HOME))
    assert isinstance(ev, seq.TelemetryLost) and not fly
    assert ev.reason == f"telemetry stale ({stale:.2f} s > {p.telemetry_timeout_s:g} s)"
    assert sup.check(estimate(2.1, stale, HOME)) == (None, False)  # once
    ev, fly = sup.check(estimate(2.2, 0.01, HOME))
    assert isinstance(ev, seq.TelemetryBack) and fly
    assert sup.check(estimate(2.3, 0.01, HOME)) == (None, True)
    # stale beyond the hold time: land, and hover meanwhile (the state is not trusted)
    sup.check(estimate(3.0, stale, HOME))
    ev, fly = sup.check(estimate(3.0 + p.stale_land_after_s, stale, HOME))
    assert isinstance(ev, seq.SafetyLimit) and ev.reason.startswith("telemetry") and not fly
    # a tilt limit lands, and the controller flies on meanwhile
    sup2 = Supervisor(SafetySupervisor(p, HOME))
    ev, fly = sup2.check(estimate(1.0, 0.01, HOME, tilt_deg=p.max_tilt_deg + 1.0))
    assert isinstance(ev, seq.SafetyLimit) and fly
    assert ev.reason == f"tilt {p.max_tilt_deg + 1.0:.0f} deg (> {p.max_tilt_deg:g} deg)"


def test_the_mission_monitor() -> None:
    tr = tracker_at(HOME, (1.0, 0.0, 0.0, 0.0), 0.0)
    traj = goto_trajectory(HOME, HOME, duration_s=2.0)
    mission = ReferenceStage(traj, 0.0, is_mission=True, lockstep=False)
    # disarmed by the autopilot, after the 1.5 s PX4 may take to show a mode
    tr(Msg("HEARTBEAT", type=2, autopilot=12, base_mode=0, custom_mode=6 << 16))
    assert mission_event(1.0, tr, "OFFBOARD", 0.0, mission) is None
    assert isinstance(mission_event(1.6, tr, "OFFBOARD", 0.0, mission),
                      seq.AutopilotDisarmed)
    armed_posctl = Msg("HEARTBEAT", type=2, autopilot=12, base_mode=128, custom_mode=3 << 16)
    tr(armed_posctl)
    ev = mission_event(1.6, tr, "OFFBOARD", 0.0, mission)
    assert isinstance(ev, seq.ModeChanged)
    assert ev.reason == "the autopilot left OFFBOARD (mode POSCTL)"
    tr(Msg("HEARTBEAT", type=2, autopilot=12, base_mode=128, custom_mode=6 << 16))
    assert mission_event(1.9, tr, "OFFBOARD", 0.0, mission) is None
    assert isinstance(mission_event(2.0, tr, "OFFBOARD", 0.0, mission), seq.MissionComplete)
    hold_cmd = ReferenceStage(traj, 0.0, is_mission=False, lockstep=False)
    assert mission_event(2.0, tr, "OFFBOARD", 0.0, hold_cmd) is None  # held at its end


class Tick:
    def __init__(self, ms: int) -> None:
        self.time_boot_ms = ms

    def get_type(self) -> str:
        return "SYSTEM_TIME"


def test_the_quantum_rate_leaves_out_the_emulators_own_grants() -> None:
    from quadinv_mav.offboard.clock import LockstepClock
    from quadinv_mav.offboard.prestream import check_lockstep_rate, quantum_rate_hz

    clock = LockstepClock()
    ms = 1000
    for i in range(300):  # 250 Hz quanta; our process stalled twice: the emulator's own
        ms += 4 + (20 if i in (100, 200) else 0)  # grants add time without a tick
        clock.on_message(Tick(ms))
    assert clock.acks == 300 and len(clock.steps_s) == 299
    assert 299 / (clock.now() - 1.004) < 247.0  # what counting every step measured
    assert quantum_rate_hz(clock, 299) == pytest.approx(250.0)
    check_lockstep_rate(clock, OffboardParams(rate_hz=250.0), 1)  # not refused
    from quadinv_mav.errors import FlightError
    with pytest.raises(FlightError, match=r"--rate 500 Hz is faster .* \(250 Hz"):
        check_lockstep_rate(clock, OffboardParams(rate_hz=500.0), 1)
    assert quantum_rate_hz(LockstepClock(), 0) is None
