"""The emulator's commander without a flight (sim_bridge/commander.py): the exact answers and
STATUSTEXTs of arming, disarming and mode switches, the limits of the pre-arm checks, the land
detector's and the auto-disarm's timing and switches, the link-loss and geofence checks at
their thresholds, and the failsafe's outcome (cause, mode, disarm). Pure and fast; each test
kills mutants `tools/mutation commander` left (docs/TESTING.md)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from sim_bridge.commander import SEV_CRITICAL, SEV_INFO, Commander, Event
from sim_bridge.failsafe import Action
from sim_bridge.modes import Mode
from sim_bridge.params import ParamStore


def _commander(**params: float) -> Commander:
    return Commander(ParamStore(params))


def _flying(c: Commander, t: float = 1.0) -> None:
    """Armed and in the air at ``t`` (took off)."""
    assert c.arm(t, 0.0, force=False) == (True, "")
    c.update(t, on_ground=False, thrust_low=False)
    assert c.took_off and not c.landed


def _texts(c: Commander) -> list[tuple[str, str, int]]:
    return [(e.kind, e.text, e.severity) for e in c.events]


def test_announce_queues_a_text_event_at_info_by_default() -> None:
    c = _commander()
    c.announce("Takeoff detected")
    c.announce("Geofence warning", 4)
    assert c.events == [Event("text", "Takeoff detected", SEV_INFO),
                        Event("text", "Geofence warning", 4)]
    assert SEV_INFO == 6 and SEV_CRITICAL == 2


def test_arming_answers_and_announces_exactly() -> None:
    c = _commander()
    c.failsafe = "Data link lost"
    c.took_off = True
    assert c.arm(3.25, 0.0, force=False) == (True, "")
    assert (c.armed, c.arm_time_s, c.took_off, c.failsafe) == (True, 3.25, False, None)
    assert _texts(c) == [("arm", "Armed by external command", SEV_INFO)]
    assert c.arm(4.0, 0.0, force=False) == (True, "already armed")
    assert c.arm_time_s == 3.25


def test_a_tilt_of_exactly_45_degrees_may_arm_more_may_not() -> None:
    c = _commander()
    assert c.prearm_failure(0.0, math.radians(45.0)) is None
    assert c.prearm_failure(0.0, math.radians(45.01)) == "Arming denied: attitude not level"
    assert c.arm(0.0, math.radians(46.0), force=False) == (
        False, "Arming denied: attitude not level")
    assert _texts(c) == [("text", "Arming denied: attitude not level", SEV_CRITICAL)]
    assert c.arm(0.0, math.radians(46.0), force=True) == (True, "")


@pytest.mark.parametrize(("mode", "why"), [
    (Mode.LAND, "Arming denied: Land mode not armable"),
    (Mode.RTL, "Arming denied: Return mode not armable"),
    (Mode.OFFBOARD, "Arming denied: offboard setpoints missing"),
    (Mode.HOLD, None), (Mode.POSCTL, None), (Mode.MISSION, None),
])
def test_prearm_checks_of_the_mode(mode: Mode, why: str | None) -> None:
    c = _commander()
    c.mode = mode
    assert c.prearm_failure(5.0, 0.0) == why
    c.landed = False
    assert c.prearm_failure(5.0, 0.0) == "Arming denied: vehicle not landed"


def test_offboard_may_arm_with_a_setpoint_younger_than_com_of_loss_t() -> None:
    c = _commander(COM_OF_LOSS_T=0.5)
    c.mode = Mode.OFFBOARD
    c.setpoint_received(2.0)
    assert c.prearm_failure(2.49, 0.0) is None
    assert c.prearm_failure(2.5, 0.0) == "Arming denied: offboard setpoints missing"


def test_disarming_answers_and_announces_exactly() -> None:
    c = _commander()
    assert c.disarm(0.0, force=False) == (True, "already disarmed")
    assert c.events == []
    _flying(c)
    c.events.clear()
    assert c.disarm(2.0, force=False) == (False, "Disarming denied: not landed")
    assert c.armed
    assert c.disarm(2.0, force=True) == (True, "")
    assert not c.armed
    assert _texts(c) == [("text", "Disarming denied: not landed", SEV_CRITICAL),
                         ("disarm", "Disarmed by external command", SEV_INFO)]


def test_a_landed_vehicle_disarms_without_force() -> None:
    c = _commander()
    assert c.arm(0.0, 0.0, force=False)[0]
    assert c.disarm(0.5, force=False) == (True, "")


@pytest.mark.parametrize(("mode", "label"), [
    (Mode.READY, "Ready"), (Mode.ACRO, "Acro"), (Mode.MISSION, "Mission")])
def test_modes_that_are_not_available_are_refused_by_name(mode: Mode, label: str) -> None:
    c = _commander()
    why = f"Switching to {label} is currently not available"
    assert c.set_mode(0.0, mode) == (False, why)
    assert (c.mode, c.user_mode) == (Mode.HOLD, Mode.HOLD)
    assert _texts(c) == [("text", why, SEV_CRITICAL)]


def test_mission_mode_is_available_with_a_mission() -> None:
    c = _commander()
    c.mission_valid = True
    assert c.set_mode(0.0, Mode.MISSION) == (True, "")
    assert (c.mode, c.user_mode) == (Mode.MISSION, Mode.MISSION)
    assert _texts(c) == [("mode", "Mode: Mission", SEV_INFO)]


def test_offboard_without_setpoints_is_refused() -> None:
    c = _commander()
    why = "Switching to Offboard is currently not available"
    assert c.set_mode(0.0, Mode.OFFBOARD) == (False, why)
    assert _texts(c) == [("text", why, SEV_CRITICAL)]


def test_switching_to_the_mode_already_flown_is_accepted_silently() -> None:
    c = _commander()
    assert c.set_mode(0.0, Mode.HOLD) == (True, "")
    assert c.events == []
    assert c.set_mode(0.0, Mode.POSCTL) == (True, "")
    assert _texts(c) == [("mode", "Mode: Position", SEV_INFO)]


def test_a_disarmed_vehicle_on_the_ground_is_landed_at_once() -> None:
    c = _commander()
    c.landed = False
    c.update(7.0, on_ground=True, thrust_low=False)
    assert c.landed
    assert c.events == []  # no "Landing detected" while disarmed


def test_takeoff_and_landing_are_detected_and_announced() -> None:
    c = _commander(COM_DISARM_LAND=-1.0)
    assert c.arm(1.0, 0.0, force=False)[0]
    c.update(1.0, on_ground=True, thrust_low=True)
    assert c.landed and not c.took_off  # arming does not make a takeoff
    c.update(1.1, on_ground=True, thrust_low=False)  # thrust up, still on the ground
    assert not c.landed and c.took_off
    c.update(2.0, on_ground=False, thrust_low=False)
    c.update(5.0, on_ground=True, thrust_low=True)
    c.update(5.296, on_ground=True, thrust_low=True)
    assert not c.landed
    c.update(5.3, on_ground=True, thrust_low=True)  # 0.3 s on the ground with low thrust
    assert c.landed
    texts = [t for k, t, _ in _texts(c) if k == "text"]
    assert texts == ["Takeoff detected", "Landing detected"]


@pytest.mark.parametrize("value", [0.0, -1.0])
def test_com_disarm_land_zero_or_negative_never_disarms(value: float) -> None:
    c = _commander(COM_DISARM_LAND=value)
    _flying(c)
    for k in range(100):
        c.update(2.0 + 0.5 * k, on_ground=True, thrust_low=True)
    assert c.armed and c.landed


@pytest.mark.parametrize("value", [0.0, -1.0])
def test_com_disarm_prflt_zero_or_negative_never_disarms(value: float) -> None:
    c = _commander(COM_DISARM_PRFLT=value)
    assert c.arm(0.0, 0.0, force=False)[0]
    for k in range(100):
        c.update(0.5 * k, on_ground=True, thrust_low=True)
    assert c.armed and not c.took_off


@pytest.mark.parametrize("limit_s", [1.0, 4.0])
def test_auto_disarm_before_takeoff_after_exactly_com_disarm_prflt(limit_s: float) -> None:
    c = _commander(COM_DISARM_PRFLT=limit_s)
    assert c.arm(10.0, 0.0, force=False)[0]
    c.update(10.0 + limit_s - 0.004, on_ground=True, thrust_low=True)
    assert c.armed
    c.update(10.0 + limit_s, on_ground=True, thrust_low=True)
    assert not c.armed
    assert c.events[-1] == Event("disarm", "Disarmed by auto preflight disarming")


@pytest.mark.parametrize("limit_s", [1.0, 4.0])
def test_auto_disarm_after_landing_after_exactly_com_disarm_land(limit_s: float) -> None:
    c = _commander(COM_DISARM_LAND=limit_s)
    _flying(c)
    c.update(3.0, on_ground=True, thrust_low=True)
    c.update(3.3, on_ground=True, thrust_low=True)
    assert c.landed
    c.update(3.3 + limit_s - 0.004, on_ground=True, thrust_low=True)
    assert c.armed
    c.update(3.3 + limit_s, on_ground=True, thrust_low=True)
    assert not c.armed
    assert c.events[-1] == Event("disarm", "Disarmed by landing")


@pytest.mark.parametrize("loss_t", [0.5, 2.0])
def test_manual_control_is_lost_only_after_more_than_com_rc_loss_t(loss_t: float) -> None:
    c = _commander(COM_RC_LOSS_T=loss_t)
    assert c.manual_control_lost(0.0)  # never any
    c.last_manual_control_s = 1.0
    assert not c.manual_control_lost(1.0 + loss_t)
    assert c.manual_control_lost(1.0 + loss_t + 0.004)


@pytest.mark.parametrize("loss_t", [5, 20])
def test_the_data_link_is_lost_only_after_more_than_com_dl_loss_t(loss_t: int) -> None:
    c = _commander(COM_DL_LOSS_T=loss_t)
    # no GCS since boot: lost (Commander::dataLinkCheck marks every link lost until found)
    assert c.gcs_connection_lost(1000.0)
    c.last_gcs_heartbeat_s = 1.0
    assert not c.gcs_connection_lost(1.0 + loss_t)
    assert c.gcs_connection_lost(1.0 + loss_t + 0.004)


def _at(x: float, y: float, z: float) -> SimpleNamespace:
    return SimpleNamespace(px=x, py=y, pz=z)


def test_the_geofence_is_off_without_a_body_or_disarmed_or_at_zero() -> None:
    c = _commander(GF_MAX_HOR_DIST=5.0, GF_MAX_VER_DIST=5.0)
    assert not c.geofence_breached(0.0)  # no body
    c.body = _at(100.0, 0.0, -100.0)
    assert not c.geofence_breached(0.0)  # disarmed
    c = _commander()  # both limits 0: off
    c.body = _at(100.0, 100.0, -100.0)
    c.armed = True
    assert not c.geofence_breached(0.0)
    assert c.events == []


def test_the_horizontal_geofence_is_beyond_gf_max_hor_dist_from_home() -> None:
    c = _commander(GF_MAX_HOR_DIST=5.0)
    c.armed = True
    c.body = _at(3.0, 4.0, -50.0)  # exactly 5 m
    assert not c.geofence_breached(1.0)
    c.body = _at(3.0, 4.01, -50.0)
    assert c.geofence_breached(1.0)
    assert _texts(c) == [("text", "Maximum distance from home reached (5.00000)", SEV_CRITICAL)]


def test_the_vertical_geofence_is_above_gf_max_ver_dist() -> None:
    c = _commander(GF_MAX_VER_DIST=12.5)
    c.armed = True
    c.body = _at(1000.0, 0.0, -12.5)  # exactly 12.5 m up (no horizontal limit)
    assert not c.geofence_breached(1.0)
    c.body = _at(0.0, 0.0, -12.6)
    assert c.geofence_breached(1.0)
    assert _texts(c) == [("text", "Maximum altitude above home reached (12.50000)",
                          SEV_CRITICAL)]


def test_a_geofence_breach_is_announced_at_most_every_3_s() -> None:
    c = _commander(GF_MAX_HOR_DIST=5.0)
    c.armed = True
    c.body = _at(6.0, 0.0, -2.0)
    # announced at 1.0, then more than 3 s later: at 4.004 (not at 4.0), at 7.008
    for t, n in ((1.0, 1), (2.0, 1), (4.0, 1), (4.004, 2), (7.0, 2), (7.004, 2), (7.008, 3)):
        assert c.geofence_breached(t)
        assert len(c.events) == n, t


def test_a_one_metre_geofence_is_on() -> None:
    c = _commander(GF_MAX_HOR_DIST=1.0, GF_MAX_VER_DIST=1.0)
    c.armed = True
    c.body = _at(1.5, 0.0, -0.5)
    assert c.geofence_breached(1.0)
    c.body = _at(0.0, 0.5, -1.5)
    assert c.geofence_breached(5.0)
    assert [t for _, t, _ in _texts(c)] == ["Maximum distance from home reached (1.00000)",
                                            "Maximum altitude above home reached (1.00000)"]


@pytest.mark.parametrize(("params", "cause", "mode"), [
    ({"COM_OBL_RC_ACT": 4}, "Offboard signal lost", Mode.LAND),
    ({"COM_OBL_RC_ACT": 3}, "Offboard signal lost", Mode.RTL),
])
def test_an_offboard_loss_names_its_cause_and_flies_its_mode(params: dict, cause: str,
                                                             mode: Mode) -> None:
    c = _commander(NAV_RCL_ACT=0, **params)
    c.setpoint_received(1.0)
    assert c.set_mode(1.0, Mode.OFFBOARD) == (True, "")
    _flying(c, 1.0)
    c.update(2.1, on_ground=False, thrust_low=False)  # COM_OF_LOSS_T 1 s passed
    assert (c.failsafe, c.mode, c.user_mode) == (cause, mode, Mode.OFFBOARD)
    assert ("mode", f"Mode: {mode.label}", SEV_INFO) in _texts(c)
    assert ("failsafe", "Failsafe activated", SEV_CRITICAL) in _texts(c)
    # a setpoint again: offboard is back, the failsafe cleared
    c.setpoint_received(2.2)
    c.update(2.2, on_ground=False, thrust_low=False)
    assert (c.failsafe, c.mode) == (None, Mode.OFFBOARD)


def test_a_disarming_failsafe_names_its_cause() -> None:
    c = _commander(NAV_RCL_ACT=0, COM_OBL_RC_ACT=7)  # 7: disarm
    c.setpoint_received(1.0)
    assert c.set_mode(1.0, Mode.OFFBOARD)[0]
    _flying(c, 1.0)
    c.update(2.1, on_ground=False, thrust_low=False)
    assert not c.armed
    assert c.failsafe == "Offboard signal lost"
    assert ("disarm", "Disarmed by failsafe", SEV_INFO) in _texts(c)


def test_a_mode_switch_during_a_hold_failsafe_is_a_user_takeover_announced_once() -> None:
    # the data link is lost in Position: Hold after COM_DL_LOSS_T = 10 s (NAV_DLL_ACT 1; with
    # COM_FAIL_ACT_T 0 its takeover is a mode switch, framework.cpp checkFailsafe)
    c = _commander(NAV_DLL_ACT=1, COM_FAIL_ACT_T=0.0, NAV_RCL_ACT=0)
    assert c.set_mode(0.0, Mode.POSCTL)[0]
    c.last_gcs_heartbeat_s = 0.0
    _flying(c, 0.5)
    c.update(10.0, on_ground=False, thrust_low=False)
    assert (c.mode, c.failsafe) == (Mode.POSCTL, None)
    c.update(10.004, on_ground=False, thrust_low=False)
    assert (c.mode, c.failsafe) == (Mode.HOLD, "Data link lost")
    c.events.clear()
    assert c.set_mode(10.2, Mode.ALTCTL) == (True, "")
    assert (c.mode, c.user_mode, c.failsafe) == (Mode.ALTCTL, Mode.ALTCTL, None)
    assert _texts(c) == [("mode", "Mode: Altitude", SEV_INFO)]


def test_a_switch_under_a_warning_is_flown_at_once_before_the_failsafe_it_starts() -> None:
    # a warning-only geofence (GF_ACTION 1) while the data link is lost in Hold, where
    # COM_DLL_EXCEPT 2 ignores it; switching to Position flies Position, then the data-link
    # failsafe holds (COM_FAIL_ACT_T) before its return
    c = _commander(GF_ACTION=1, GF_MAX_HOR_DIST=5.0, NAV_DLL_ACT=2, COM_DLL_EXCEPT=2,
                   NAV_RCL_ACT=0)
    c.last_gcs_heartbeat_s = 0.0
    _flying(c, 0.5)
    c.body = _at(6.0, 0.0, -2.0)
    c.update(11.0, on_ground=False, thrust_low=False)
    assert (c.mode, c.fs.selected, c.failsafe) == (Mode.HOLD, Action.WARN, None)
    c.events.clear()
    assert c.set_mode(11.004, Mode.POSCTL) == (True, "")
    assert [(k, t) for k, t, _ in _texts(c)] == [
        ("mode", "Mode: Position"),
        ("failsafe", "Failsafe activated: entering Hold for 5 seconds"),
        ("mode", "Mode: Hold")]
    assert (c.user_mode, c.failsafe) == (Mode.POSCTL, "Data link lost")


def test_the_battery_drains_while_armed_and_is_full_again_disarmed() -> None:
    # SIM_BAT_DRAIN 10 s: 8.6 s armed leaves 14 %, below BAT_LOW_THR 15 %: a low warning
    c = _commander(SIM_BAT_DRAIN=10.0, SIM_BAT_MIN_PCT=0.0, COM_LOW_BAT_ACT=0, NAV_RCL_ACT=0)
    _flying(c, 0.0)
    for k in range(1, 87):
        c.update(0.1 * k, on_ground=False, thrust_low=False)
    assert c.battery.remaining == pytest.approx(0.14, abs=1e-9)
    assert c.battery.warning == 1
    assert ("failsafe", "Low battery level, return advised", 4) in _texts(c)
    assert c.disarm(8.7, force=True) == (True, "")
    c.update(8.8, on_ground=False, thrust_low=False)
    assert (c.battery.remaining, c.battery.warning) == (1.0, 0)


def test_reselecting_the_users_mode_during_a_failsafe_takes_over() -> None:
    # the data link is lost in Position: Hold (NAV_DLL_ACT 1, COM_FAIL_ACT_T 0: takeover by a
    # mode switch); asking for Position again is a switch (user_intended_mode updated)
    c = _commander(NAV_DLL_ACT=1, COM_FAIL_ACT_T=0.0, NAV_RCL_ACT=0)
    assert c.set_mode(0.0, Mode.POSCTL)[0]
    c.last_gcs_heartbeat_s = 0.0
    _flying(c, 0.5)
    c.update(10.004, on_ground=False, thrust_low=False)
    assert (c.mode, c.user_mode) == (Mode.HOLD, Mode.POSCTL)
    assert c.set_mode(10.1, Mode.POSCTL) == (True, "")
    assert (c.mode, c.user_mode, c.failsafe) == (Mode.POSCTL, Mode.POSCTL, None)


def test_asking_for_the_mode_the_failsafe_flies_makes_it_the_users() -> None:
    c = _commander(NAV_DLL_ACT=1, COM_FAIL_ACT_T=0.0, NAV_RCL_ACT=0)
    assert c.set_mode(0.0, Mode.POSCTL)[0]
    c.last_gcs_heartbeat_s = 0.0
    _flying(c, 0.5)
    c.update(10.004, on_ground=False, thrust_low=False)
    assert (c.mode, c.user_mode) == (Mode.HOLD, Mode.POSCTL)
    assert c.set_mode(10.1, Mode.HOLD) == (True, "")
    assert (c.mode, c.user_mode, c.failsafe) == (Mode.HOLD, Mode.HOLD, None)


def test_a_new_commander_is_disarmed_landed_in_hold_without_a_failsafe() -> None:
    c = _commander()
    assert (c.mode, c.user_mode, c.armed, c.landed, c.took_off) == (
        Mode.HOLD, Mode.HOLD, False, True, False)
    assert (c.failsafe, c.mission_valid, c.arm_time_s, c.events) == (None, False, 0.0, [])
    assert (c.last_setpoint_s, c.last_manual_control_s, c.last_gcs_heartbeat_s) == (
        -math.inf, -math.inf, -math.inf)


def test_a_data_link_return_holds_com_fail_act_t_then_returns_and_stays() -> None:
    c = _commander(NAV_DLL_ACT=2, COM_FAIL_ACT_T=2.0, NAV_RCL_ACT=0)
    assert c.set_mode(0.0, Mode.POSCTL)[0]
    c.last_gcs_heartbeat_s = 0.0
    _flying(c, 0.5)
    t = 0.5
    while t < 10.0:
        t = round(t + 0.004, 6)
        c.update(t, on_ground=False, thrust_low=False)
    c.update(10.004, on_ground=False, thrust_low=False)  # lost: more than 10 s
    assert (c.mode, c.failsafe) == (Mode.HOLD, "Data link lost")
    assert ("failsafe", "Failsafe activated: entering Hold for 2 seconds", 2) in _texts(c)
    t = 10.004
    while t < 11.996:
        t = round(t + 0.004, 6)
        c.update(t, on_ground=False, thrust_low=False)
        assert c.mode is Mode.HOLD, t
    c.update(12.0, on_ground=False, thrust_low=False)
    t = 12.004  # the 2 s are over (within a quantum of rounding)
    c.update(t, on_ground=False, thrust_low=False)
    assert c.mode is Mode.RTL
    for _ in range(250):  # the return is flown on, 1 s later
        t = round(t + 0.004, 6)
        c.update(t, on_ground=False, thrust_low=False)
    assert (c.mode, c.user_mode, c.failsafe) == (Mode.RTL, Mode.POSCTL, "Data link lost")
