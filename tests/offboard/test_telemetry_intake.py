"""The telemetry intake (quadinv_mav/offboard/telemetry.py) message by message: what a new
tracker knows, which messages it takes from whom, the fallback sources and their staleness
boundary, the status fields. Real pymavlink messages, a hand-driven clock, no network."""

from __future__ import annotations

import asyncio
import logging
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from quadinv_mav import frames
from quadinv_mav.offboard.telemetry import PRIMARY_STALE_S, TelemetryTracker

NAN21 = [math.nan] * 21


def _msg(encode: str, *args: object, sysid: int = 1) -> object:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    m = getattr(mav, encode)(*args)
    m.pack(mav)
    return m


def _att_q(q, rates=(0.0, 0.0, 0.0), t_ms=10, sysid=1):
    return _msg("attitude_quaternion_encode", t_ms, *q, *rates, sysid=sysid)


def _pos(x=1.0, y=2.0, z=-3.0, sysid=1):
    return _msg("local_position_ned_encode", 10, x, y, z, 0.1, 0.2, -0.3, sysid=sysid)


def _odom(pos=(4.0, -1.0, -6.0), q=(1.0, 0.0, 0.0, 0.0), frame=mavlink2.MAV_FRAME_LOCAL_NED,
          child=mavlink2.MAV_FRAME_LOCAL_NED, rates=(0.3, 0.2, 0.1)):
    return _msg("odometry_encode", 1, frame, child, *pos, list(q), 0.5, 0.0, -0.2, *rates,
                NAN21, NAN21)


def _imu(gyro=(-0.01, 0.02, 0.03)):
    return _msg("highres_imu_encode", 2, 0, 0, -9.8, *gyro, 0, 0, 0, 0, 0, 0, 0, 0)


def _heartbeat(base_mode, main, sub=0, autopilot=mavlink2.MAV_AUTOPILOT_PX4):
    return _msg("heartbeat_encode", 2, autopilot, base_mode, (sub << 24) | (main << 16), 4)


def _tracker(clock: list[float] | None = None, **kw) -> TelemetryTracker:
    c = clock if clock is not None else [0.0]
    return TelemetryTracker(lambda: c[0], **kw)


def test_a_new_tracker_knows_nothing_and_says_so() -> None:
    tr = _tracker()
    assert tr.pos_ned_m is None and tr.q_ned_frd is None and not tr.has_state
    assert tr.vel_ned_m_s == (0.0, 0.0, 0.0) and tr.omega_frd_rad_s == (0.0, 0.0, 0.0)
    assert tr.t_pos_s == -math.inf and tr.t_att_s == -math.inf
    assert tr.age_s(5.0) == math.inf
    assert tr.t_pacing_mono == 0.0 and tr.time_boot_s == 0.0
    assert tr.armed is False and tr.heartbeat_seen is False
    assert (tr.main_mode, tr.sub_mode, tr.mode_name) == (0, 0, "0/0") and not tr.in_offboard
    assert tr.landed_state == mavlink2.MAV_LANDED_STATE_UNDEFINED and not tr.on_ground
    assert tr.autopilot_version is None and tr.health is None
    assert tr.battery_v is None and tr.battery_remaining_pct is None
    assert tr.statustext == [] and tr.counts == {} and not tr.state_ready.is_set()
    assert tr.tilt_rad() == 0.0
    with pytest.raises(AssertionError):
        tr.state()


def test_only_the_target_system_is_listened_to_and_each_message_counted_once() -> None:
    tr = _tracker(target_sysid=1)
    tr(_pos(sysid=2))
    tr(_att_q((1.0, 0.0, 0.0, 0.0), sysid=2))
    assert tr.counts == {} and tr.pos_ned_m is None
    tr(_pos())
    tr(_pos())
    tr(_msg("system_time_encode", 0, 0))  # not a message the tracker reads: not counted
    assert tr.counts == {"LOCAL_POSITION_NED": 2}
    anyone = _tracker()  # no target: every system
    anyone(_pos(sysid=7))
    assert anyone.counts == {"LOCAL_POSITION_NED": 1} and anyone.pos_ned_m == (1.0, 2.0, -3.0)


def test_state_ready_needs_both_position_and_attitude() -> None:
    tr = _tracker()
    tr(_pos())
    assert not tr.state_ready.is_set()
    tr(_att_q((1.0, 0.0, 0.0, 0.0)))
    assert tr.state_ready.is_set()
    only_att = _tracker()
    only_att(_att_q((1.0, 0.0, 0.0, 0.0)))
    assert not only_att.state_ready.is_set() and not only_att.has_state
    with pytest.raises(AssertionError):
        only_att.state()


@pytest.mark.parametrize("pacing", ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"])
def test_the_pacing_message_alone_calls_on_pacing_and_stamps_its_time(pacing: str) -> None:
    import time

    calls: list[str] = []
    tr = _tracker(on_pacing=lambda: calls.append("tick"), pacing=pacing)
    before = time.monotonic()
    tr(_pos())
    tr(_att_q((1.0, 0.0, 0.0, 0.0)))
    tr(_imu())
    assert calls == ["tick"]
    assert before <= tr.t_pacing_mono <= time.monotonic()
    assert _tracker().pacing == "ATTITUDE_QUATERNION"  # the default: the attitude stream


async def test_wait_update_returns_on_the_next_attitude_quaternion_only() -> None:
    tr = _tracker()
    waiter = asyncio.ensure_future(tr.wait_update())
    gone = asyncio.ensure_future(tr.wait_update())
    await asyncio.sleep(0)
    gone.cancel()  # a waiter given up meanwhile is skipped, not set
    await asyncio.sleep(0)
    tr(_pos())
    await asyncio.sleep(0)
    assert not waiter.done()
    tr(_att_q((1.0, 0.0, 0.0, 0.0), t_ms=1234))
    await asyncio.wait_for(waiter, 1.0)
    assert tr.time_boot_s == pytest.approx(1.234, abs=1e-12)


def test_euler_attitude_is_only_a_fallback() -> None:
    tr = _tracker()
    tr(_msg("attitude_encode", 10, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03))
    assert tr.q_ned_frd == pytest.approx(frames.euler_zyx_to_q_ned_frd(0.1, -0.2, 0.3))
    assert tr.omega_frd_rad_s == pytest.approx((0.01, 0.02, 0.03))
    # (close to the euler sample: the telemetry gate takes no jump between the two sources)
    q = frames.euler_zyx_to_q_ned_frd(0.1, -0.2, 0.33)
    tr(_att_q(q, (0.4, 0.5, 0.6)))
    tr(_msg("attitude_encode", 20, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03))  # ignored from now on
    assert tr.q_ned_frd == pytest.approx(q) and tr.omega_frd_rad_s == pytest.approx((0.4, 0.5, 0.6))
    odo = _tracker()
    odo(_odom(q=q))
    odo(_msg("attitude_encode", 10, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03))
    assert odo.q_ned_frd == pytest.approx(q)


def test_a_degenerate_quaternion_is_rejected_by_the_gate_and_counted() -> None:
    tr = _tracker()
    q = frames.euler_zyx_to_q_ned_frd(0.2, 0.0, 0.0)
    tr(_att_q(q, (0.1, 0.0, 0.0)))
    tr(_att_q((0.0, 0.0, 0.0, 0.0), (9.0, 9.0, 9.0)))
    assert tr.q_ned_frd == pytest.approx(q) and tr.omega_frd_rad_s == pytest.approx((0.1, 0, 0))
    assert tr.gate.rejected == {"not a unit quaternion": 1}


def test_odometry_in_a_frame_not_ours_is_ignored() -> None:
    for frame, taken in ((mavlink2.MAV_FRAME_LOCAL_NED, True), (mavlink2.MAV_FRAME_LOCAL_FRD, True),
                         (0, True), (mavlink2.MAV_FRAME_BODY_FRD, False),
                         (mavlink2.MAV_FRAME_LOCAL_ENU, False)):
        tr = _tracker()
        tr(_odom(frame=frame))
        assert (tr.pos_ned_m == (4.0, -1.0, -6.0)) is taken, frame
        assert (tr.q_ned_frd is not None) is taken, frame


def test_odometry_position_needs_a_usable_attitude_and_a_finite_position() -> None:
    tr = _tracker()
    tr(_odom(q=(0.0, 0.0, 0.0, 0.0)))  # no attitude came of it: its position is not taken
    assert tr.q_ned_frd is None and tr.pos_ned_m is None
    tr(_odom(pos=(math.nan, 0.0, -1.0)))
    assert tr.q_ned_frd is not None and tr.pos_ned_m is None and tr.t_pos_s == -math.inf
    tr(_odom(pos=(1.0, 2.0, math.inf)))
    assert tr.pos_ned_m is None
    clock = [2.5]
    ok = _tracker(clock)
    ok(_odom())
    assert ok.pos_ned_m == (4.0, -1.0, -6.0) and ok.t_pos_s == 2.5 and ok.t_att_s == 2.5


@pytest.mark.parametrize(("dt", "fallback_used"), [(PRIMARY_STALE_S, False),
                                                   (PRIMARY_STALE_S + 1e-6, True)])
def test_fallback_sources_stand_in_only_once_the_primary_is_older_than_0_1_s(
        dt: float, fallback_used: bool) -> None:
    clock = [0.0]
    tr = _tracker(clock)
    q = frames.euler_zyx_to_q_ned_frd(0.0, 0.0, 0.5)
    tr(_pos())
    tr(_att_q(q, (0.4, 0.5, 0.6)))
    clock[0] = dt
    # a stand-in sample the telemetry gate takes (close to the primary's)
    q_odo = frames.euler_zyx_to_q_ned_frd(0.0, 0.0, 0.52)
    tr(_odom(pos=(1.05, 2.0, -3.0), q=q_odo))
    assert (tr.pos_ned_m == (1.05, 2.0, -3.0)) is fallback_used
    assert (tr.q_ned_frd == pytest.approx(q_odo)) is fallback_used
    tr2 = _tracker(clock)
    clock[0] = 0.0
    tr2(_att_q(q, (0.4, 0.5, 0.6)))
    clock[0] = dt
    tr2(_imu((-0.01, 0.02, 0.03)))
    want = (-0.01, 0.02, 0.03) if fallback_used else (0.4, 0.5, 0.6)
    assert tr2.omega_frd_rad_s == pytest.approx(want)


def test_gyro_rates_without_any_attitude_are_not_used() -> None:
    tr = _tracker([100.0])
    tr(_imu())
    assert tr.omega_frd_rad_s == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(("base_mode", "armed"), [
    (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, True),
    (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED, False),
    (0, False)])
def test_heartbeat_armed_bit(base_mode: int, armed: bool) -> None:
    tr = _tracker()
    tr(_heartbeat(base_mode, 4, 3))
    assert tr.armed is armed and tr.heartbeat_seen is True


@pytest.mark.parametrize(("main", "sub", "name"), [
    (6, 0, "OFFBOARD"), (4, 3, "HOLD"), (4, 6, "LAND"), (4, 5, "RTL"), (4, 4, "MISSION"),
    (4, 2, "TAKEOFF"), (3, 0, "POSCTL"), (2, 0, "ALTCTL"), (1, 0, "MANUAL"), (7, 0, "STABILIZED"),
    (5, 0, "ACRO"), (6, 7, "OFFBOARD"), (4, 9, "4/9"), (9, 0xFF, "9/255")])
def test_px4_custom_mode_is_read_from_its_main_and_sub_mode_bytes(main: int, sub: int,
                                                                   name: str) -> None:
    tr = _tracker()
    tr(_heartbeat(0, main, sub))
    assert (tr.main_mode, tr.sub_mode, tr.mode_name) == (main, sub, name)
    assert tr.in_offboard is (main == 6)


def test_a_heartbeat_of_a_non_autopilot_changes_nothing() -> None:
    tr = _tracker()
    tr(_heartbeat(mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, 6, 0,
                  autopilot=mavlink2.MAV_AUTOPILOT_INVALID))
    assert not tr.heartbeat_seen and not tr.armed and tr.main_mode == 0


def test_zero_percent_battery_is_a_value_and_minus_one_is_none() -> None:
    gyro = mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    tr = _tracker()
    tr(_msg("sys_status_encode", gyro, gyro, gyro, 250, 11_000, 120, -1, 0, 0, 0, 0, 0, 0))
    assert tr.battery_remaining_pct is None and tr.battery_v == pytest.approx(11.0)
    tr(_msg("sys_status_encode", gyro, gyro, gyro, 250, 11_000, 120, 0, 0, 0, 0, 0, 0, 0))
    assert tr.battery_remaining_pct == 0.0
    health = tr.health
    tr(_msg("sys_status_encode", gyro, gyro, gyro, 250, 10_900, 120, 0, 0, 0, 0, 0, 0, 0))
    assert tr.health is health  # the same bits: not rebuilt (1 Hz message)
    tr(_msg("sys_status_encode", gyro, gyro, 0, 250, 10_900, 120, 0, 0, 0, 0, 0, 0, 0))
    assert tr.health == {"3d_gyro": False}
    bat = _tracker()
    cells = [3000] + [0xFFFF] * 9
    bat(_msg("battery_status_encode", 0, 1, 3, 2500, cells, 120, -1, -1, 0))
    assert bat.battery_remaining_pct == 0.0 and bat.battery_v == pytest.approx(3.0)
    bat(_msg("battery_status_encode", 0, 1, 3, 2500, [0xFFFF] * 10, 120, -1, -1, -1))
    assert bat.battery_remaining_pct == 0.0 and bat.battery_v == pytest.approx(3.0)


def test_autopilot_version_is_unpacked() -> None:
    tr = _tracker()
    tr(_msg("autopilot_version_encode", 0, (1 << 24) | (15 << 16) | (4 << 8) | 0xFF, 0, 0, 0,
            [0] * 8, [0] * 8, [0] * 8, 0, 0, 0))
    assert tr.autopilot_version == (1, 15, 4)


def test_statustext_keeps_the_last_twenty_and_logs_each(caplog) -> None:
    tr = _tracker()
    with caplog.at_level(logging.INFO, logger="quadinv_mav.offboard.telemetry"):
        for i in range(25):
            tr(_msg("statustext_encode", 6, f"line {i}".encode()))
    assert tr.statustext == [f"line {i}" for i in range(5, 25)]
    assert [r.getMessage() for r in caplog.records][-2:] == ["autopilot: line 23",
                                                             "autopilot: line 24"]


def test_age_is_that_of_the_older_of_position_and_attitude() -> None:
    clock = [1.0]
    tr = _tracker(clock)
    tr(_pos())
    clock[0] = 2.0
    tr(_att_q((1.0, 0.0, 0.0, 0.0)))
    assert tr.age_s(3.5) == 2.5


def test_state_rates_come_from_the_body_rates_at_the_current_attitude() -> None:
    tr = _tracker()
    eta = (0.3, -0.2, 0.5)
    q = frames.paper_angles_to_q_ned_frd(*eta)
    omega = (0.2, -0.1, 0.3)
    tr(_pos())
    tr(_att_q(q, omega))
    s = tr.state()
    assert s.eta_rad == pytest.approx(eta, abs=1e-6)
    assert s.eta_dot_rad_s == pytest.approx(frames.omega_frd_to_paper_rates(*s.eta_rad, omega),
                                            rel=1e-9)


@pytest.mark.parametrize(("roll", "pitch", "tilt"), [(0.0, 0.0, 0.0), (0.5, 0.0, 0.5),
                                                     (0.0, -0.7, 0.7), (math.pi, 0.0, math.pi)])
def test_tilt_is_the_angle_of_body_z_from_vertical(roll: float, pitch: float, tilt: float) -> None:
    tr = _tracker()
    tr(_att_q(frames.euler_zyx_to_q_ned_frd(roll, pitch, 1.0)))
    assert tr.tilt_rad() == pytest.approx(tilt, abs=1e-6)


def test_tilt_upside_down_survives_the_rounding_of_a_normalised_quaternion() -> None:
    """This quaternion normalises to x^2 + y^2 = 1 + 2e-16: 1 - 2 (x^2 + y^2) is just below -1,
    which acos refuses; the clamp makes it pi. (Sent normalised: the telemetry gate refuses
    a quaternion that is not a unit one.)"""
    tr = _tracker()
    tr(_att_q(frames.quat_normalize((0.0, 0.6715302078397394, -0.13446586418989326, 0.0))))
    assert tr.tilt_rad() == math.pi


class _RawStatusText:
    """A STATUSTEXT whose text arrives as bytes (not through pymavlink's str decoding)."""

    def __init__(self, text: bytes) -> None:
        self.text = text

    def get_type(self) -> str:
        return "STATUSTEXT"

    def get_srcSystem(self) -> int:
        return 1


def test_statustext_as_bytes_is_decoded_with_bad_bytes_replaced() -> None:
    tr = _tracker()
    tr(_RawStatusText(b"Preflight Fail: \xffbaro"))
    assert tr.statustext == ["Preflight Fail: \ufffdbaro"]
