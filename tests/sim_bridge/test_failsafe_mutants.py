"""PX4's failsafe framework without a flight (sim_bridge/failsafe.py): the parameter-to-action
tables of failsafe.cpp row by row, and FailsafeState driven pass by pass on simulated time.
Pure and fast; each test kills mutants `tools/mutation failsafe` left (docs/TESTING.md)."""

from __future__ import annotations

import pytest

from sim_bridge.failsafe import (
    Action,
    Cause,
    Clear,
    FailsafeState,
    Flags,
    Takeover,
    from_battery_warning,
    from_gf_action,
    from_nav_dll_or_rcl_act,
    from_offboard_loss_act,
    is_failsafe_ignored,
    mode_from_action,
)
from sim_bridge.modes import Mode
from sim_bridge.params import ParamStore

A, C, T = Action, Clear, Takeover


@pytest.mark.parametrize(("value", "action", "clear", "takeover"), [
    (0, A.NONE, C.WHEN_CONDITION_CLEARS, T.AUTO),
    (1, A.HOLD, C.ON_MODE_CHANGE_OR_DISARM, T.AUTO),
    (2, A.RTL, C.ON_MODE_CHANGE_OR_DISARM, T.AUTO),
    (3, A.LAND, C.ON_MODE_CHANGE_OR_DISARM, T.AUTO),
    (4, A.NONE, C.WHEN_CONDITION_CLEARS, T.AUTO),
    (5, A.TERMINATE, C.NEVER, T.NEVER),
    (6, A.DISARM, C.WHEN_CONDITION_CLEARS, T.NEVER),
    (7, A.NONE, C.WHEN_CONDITION_CLEARS, T.AUTO),
])
def test_nav_rcl_and_dll_act_values_map_to_px4s_action_options(
        value: int, action: Action, clear: Clear, takeover: Takeover) -> None:
    o = from_nav_dll_or_rcl_act(value)
    assert (o.action, o.clear, o.takeover, o.cause) == (action, clear, takeover, Cause.GENERIC)
    assert (o.state_failure, o.activated, o.caller) == (False, False, "")


@pytest.mark.parametrize(("value", "action", "clear", "takeover"), [
    (0, A.NONE, C.WHEN_CONDITION_CLEARS, T.AUTO),
    (1, A.WARN, C.WHEN_CONDITION_CLEARS, T.AUTO),
    (2, A.HOLD, C.ON_MODE_CHANGE_OR_DISARM, T.MODE_SWITCH_ONLY),
    (3, A.RTL, C.ON_MODE_CHANGE_OR_DISARM, T.AUTO),
    (4, A.TERMINATE, C.NEVER, T.NEVER),
    (5, A.LAND, C.ON_MODE_CHANGE_OR_DISARM, T.AUTO),
    (6, A.WARN, C.WHEN_CONDITION_CLEARS, T.AUTO),
    (-1, A.WARN, C.WHEN_CONDITION_CLEARS, T.AUTO),
])
def test_gf_action_values_map_to_px4s_action_options(
        value: int, action: Action, clear: Clear, takeover: Takeover) -> None:
    o = from_gf_action(value)
    assert (o.action, o.clear, o.takeover) == (action, clear, takeover)


@pytest.mark.parametrize(("act", "warning", "action", "cause"), [
    (0, 0, A.NONE, Cause.GENERIC), (3, 0, A.NONE, Cause.GENERIC),
    (0, 1, A.WARN, Cause.BATTERY_LOW), (1, 1, A.WARN, Cause.BATTERY_LOW),
    (2, 1, A.WARN, Cause.BATTERY_LOW), (3, 1, A.WARN, Cause.BATTERY_LOW),
    (0, 2, A.WARN, Cause.BATTERY_CRITICAL), (1, 2, A.RTL, Cause.BATTERY_CRITICAL),
    (2, 2, A.LAND, Cause.BATTERY_CRITICAL), (3, 2, A.RTL, Cause.BATTERY_CRITICAL),
    (0, 3, A.WARN, Cause.BATTERY_EMERGENCY), (1, 3, A.RTL, Cause.BATTERY_EMERGENCY),
    (2, 3, A.LAND, Cause.BATTERY_EMERGENCY), (3, 3, A.LAND, Cause.BATTERY_EMERGENCY),
])
def test_com_low_bat_act_per_warning_level_is_px4s(act: int, warning: int, action: Action,
                                                    cause: Cause) -> None:
    o = from_battery_warning(act, warning)
    assert (o.action, o.cause, o.clear, o.takeover) == (action, cause,
                                                        C.WHEN_CONDITION_CLEARS, T.AUTO)


@pytest.mark.parametrize(("value", "action", "mode"), [
    (0, A.FALLBACK_POSCTL, Mode.POSCTL), (1, A.FALLBACK_ALTCTL, Mode.ALTCTL),
    (2, A.FALLBACK_STAB, Mode.STABILIZED), (3, A.RTL, Mode.RTL), (4, A.LAND, Mode.LAND),
    (5, A.HOLD, Mode.HOLD), (6, A.TERMINATE, None), (7, A.DISARM, None),
    (8, A.FALLBACK_POSCTL, Mode.POSCTL),
])
def test_com_obl_rc_act_values_map_to_an_action_and_an_intended_mode(
        value: int, action: Action, mode: Mode | None) -> None:
    assert from_offboard_loss_act(value) == (action, mode)


@pytest.mark.parametrize(("mode", "bit"), [
    (Mode.MISSION, 1), (Mode.HOLD, 2), (Mode.TAKEOFF, 2), (Mode.LAND, 2), (Mode.RTL, 2),
    (Mode.OFFBOARD, 4), (Mode.POSCTL, 0), (Mode.ALTCTL, 0), (Mode.STABILIZED, 0),
])
def test_each_exception_bit_ignores_the_failsafe_in_its_modes_only(mode: Mode, bit: int
                                                                   ) -> None:
    for exceptions in range(8):
        assert is_failsafe_ignored(mode, exceptions) is bool(exceptions & bit), exceptions


@pytest.mark.parametrize(("action", "mode"), [
    (A.NONE, Mode.OFFBOARD), (A.WARN, Mode.OFFBOARD), (A.FALLBACK_POSCTL, Mode.POSCTL),
    (A.FALLBACK_ALTCTL, Mode.ALTCTL), (A.FALLBACK_STAB, Mode.STABILIZED), (A.HOLD, Mode.HOLD),
    (A.RTL, Mode.RTL), (A.LAND, Mode.LAND), (A.DESCEND, Mode.LAND),
    (A.DISARM, Mode.OFFBOARD), (A.TERMINATE, Mode.OFFBOARD),
])
def test_each_action_flies_px4s_mode(action: Action, mode: Mode) -> None:
    assert mode_from_action(action, Mode.OFFBOARD) is mode


# --- FailsafeState, pass by pass ---------------------------------------------------------------

Q = 0.004  # one lockstep quantum (s)
OK = Flags()
DL_LOST = Flags(gcs_connection_lost=True)
RC_LOST = Flags(manual_control_lost=True)


def _fs(**params: float) -> FailsafeState:
    return FailsafeState(ParamStore(params).live_values)


def _armed(f: FailsafeState, mode: Mode = Mode.POSCTL, t: float = 0.0,
           flags: Flags = OK) -> None:
    """Armed at ``t`` in ``mode`` with ``flags`` (updateArmingState sees them at arming)."""
    assert f.update(t, True, mode, False, flags) is mode
    f.notifications.clear()


def _run(f: FailsafeState, t0: float, t1: float, mode: Mode, flags: Flags) -> Mode:
    """Passes every quantum from ``t0`` to ``t1`` (both included); the last intended mode."""
    n = round((t1 - t0) / Q)
    for k in range(n + 1):
        mode = f.update(round(t0 + k * Q, 6), True, mode, False, flags)
    return mode


@pytest.mark.parametrize(("hold_s", "said"), [(5.0, 5), (2.4, 2), (2.6, 3)])
def test_a_delayed_return_holds_for_com_fail_act_t_and_says_so_rounded(hold_s: float,
                                                                       said: int) -> None:
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=hold_s)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    assert (f.selected, f.delayed, f.selected_caller) == (Action.HOLD, Action.RTL, "dl")
    assert f.nav_mode(Mode.POSCTL) is Mode.HOLD
    assert f.notifications == [(f"Failsafe activated: entering Hold for {said} seconds", 2)]
    _run(f, 1.0 + Q, 1.0 + hold_s - Q, Mode.POSCTL, DL_LOST)
    assert f.selected is Action.HOLD
    _run(f, 1.0 + hold_s, 1.0 + hold_s + Q, Mode.POSCTL, DL_LOST)
    assert (f.selected, f.delayed) == (Action.RTL, Action.NONE)
    assert f.nav_mode(Mode.POSCTL) is Mode.RTL
    assert f.notifications[-1] == ("Failsafe activated", 2)


def test_no_hold_delay_at_a_com_fail_act_t_of_0_1_s_or_less() -> None:
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=0.1)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    assert (f.selected, f.delayed) == (Action.RTL, Action.NONE)
    assert f.notifications == [("Failsafe activated", 2)]


def test_a_second_failsafe_soon_after_holds_for_less_the_delay_recovers_at_a_quarter_rate(
        ) -> None:
    # framework.cpp updateStartDelay: the start delay shrinks by the time spent delaying and
    # grows back at dt / 4 up to COM_FAIL_ACT_T
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=5.0)
    _armed(f)
    _run(f, Q, 1.0, Mode.POSCTL, OK)
    _run(f, 1.004, 3.0, Mode.POSCTL, DL_LOST)  # 2 s of the 5 s hold
    assert (f.selected, f.delayed) == (Action.HOLD, Action.RTL)
    # the user switches to Altitude (a takeover: Warn) with the link back: the return is gone
    assert _run(f, 3.004, 3.008, Mode.ALTCTL, OK) is Mode.ALTCTL
    assert (f.selected, f.actions) == (Action.NONE, {})
    f.notifications.clear()
    _run(f, 3.012, 3.012, Mode.ALTCTL, DL_LOST)
    assert f.notifications == [("Failsafe activated: entering Hold for 3 seconds", 2)]
    # again, then 4 s with the link up: 3 s + 4 s / 4 = 4 s
    _run(f, 3.016, 3.02, Mode.POSCTL, OK)
    assert (f.selected, f.actions) == (Action.NONE, {})
    _run(f, 3.024, 7.02, Mode.POSCTL, OK)
    f.notifications.clear()
    _run(f, 7.024, 7.024, Mode.POSCTL, DL_LOST)
    assert f.notifications == [("Failsafe activated: entering Hold for 4 seconds", 2)]


@pytest.mark.parametrize(("warning", "text", "severity"), [
    (1, "Low battery level, return advised", 4),
    (2, "Critical battery level, land now", 2),
    (3, "Emergency battery level, land immediately", 0),
])
def test_a_battery_warning_is_announced_at_its_level(warning: int, text: str,
                                                     severity: int) -> None:
    f = _fs(COM_LOW_BAT_ACT=0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, Flags(battery_warning=warning))
    assert f.selected is Action.WARN
    assert f.notifications == [(text, severity)]
    assert f.nav_mode(Mode.POSCTL) is Mode.POSCTL


def test_each_worse_battery_level_is_announced_again() -> None:
    f = _fs(COM_LOW_BAT_ACT=0)
    _armed(f)
    for k, w in enumerate((1, 1, 2, 2, 3)):
        f.update(1.0 + k * Q, True, Mode.POSCTL, False, Flags(battery_warning=w))
    assert f.notifications == [("Low battery level, return advised", 4),
                               ("Critical battery level, land now", 2),
                               ("Emergency battery level, land immediately", 0)]


def test_a_battery_warning_already_there_at_arming_takes_no_action() -> None:
    f = _fs(COM_LOW_BAT_ACT=2, COM_FAIL_ACT_T=0.0)
    _armed(f, flags=Flags(battery_warning=2))
    f.update(1.0, True, Mode.POSCTL, False, Flags(battery_warning=2))
    assert f.selected is Action.WARN  # the warning, not the landing
    f.update(1.004, True, Mode.POSCTL, False, Flags(battery_warning=3))
    assert f.selected is Action.LAND  # emergency is worse than at arming
    assert f.nav_mode(Mode.POSCTL) is Mode.LAND


def test_terminate_stays_selected_after_its_condition_clears() -> None:
    f = _fs(NAV_DLL_ACT=5)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    assert f.selected is Action.TERMINATE
    f.update(1.004, True, Mode.ALTCTL, True, OK)
    assert f.selected is Action.TERMINATE


def test_disarmed_selects_nothing_and_arming_again_clears_the_return() -> None:
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=0.0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    assert f.selected is Action.RTL
    f.update(1.004, False, Mode.POSCTL, False, DL_LOST)
    assert f.selected is Action.NONE
    assert f.actions["dl"].state_failure is False  # ignored disarmed: no longer failing
    f.update(1.008, True, Mode.POSCTL, False, OK)
    assert (f.selected, f.actions) == (Action.NONE, {})


@pytest.mark.parametrize("mode", [Mode.LAND, Mode.RTL])
def test_no_return_on_top_of_a_landing_or_a_return(mode: Mode) -> None:
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=0.0, COM_DLL_EXCEPT=0)
    _armed(f, mode=mode)
    f.update(1.0, True, mode, False, DL_LOST)
    assert f.selected is (Action.WARN if mode is Mode.RTL else Action.NONE)
    assert f.nav_mode(mode) is mode


def test_rc_loss_is_ignored_with_com_rc_in_mode_4_and_when_lost_at_arming() -> None:
    f = _fs(NAV_RCL_ACT=3, COM_RC_IN_MODE=4, COM_FAIL_ACT_T=0.0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, RC_LOST)
    assert f.selected is Action.NONE
    f = _fs(NAV_RCL_ACT=3, COM_FAIL_ACT_T=0.0)
    _armed(f, flags=RC_LOST)  # no manual control when armed: no RC-loss failsafe
    f.update(1.0, True, Mode.POSCTL, False, RC_LOST)
    assert f.selected is Action.NONE
    # once manual control was there, its loss counts
    f.update(1.004, True, Mode.POSCTL, False, OK)
    f.update(1.008, True, Mode.POSCTL, False, RC_LOST)
    assert (f.selected, f.selected_caller) == (Action.LAND, "rc")
    assert f.nav_mode(Mode.POSCTL) is Mode.LAND


def test_rc_loss_lost_at_arming_is_forgotten_when_disarmed_with_rc() -> None:
    f = _fs(NAV_RCL_ACT=3, COM_FAIL_ACT_T=0.0)
    f.update(0.0, False, Mode.POSCTL, False, RC_LOST)
    assert f.manual_control_lost_at_arming
    f.update(0.004, False, Mode.POSCTL, False, OK)
    assert not f.manual_control_lost_at_arming
    f.update(0.008, True, Mode.POSCTL, False, OK)
    f.update(0.012, True, Mode.POSCTL, False, RC_LOST)
    assert f.selected is Action.LAND


@pytest.mark.parametrize(("act", "action"), [(1, Action.HOLD), (2, Action.RTL),
                                             (3, Action.LAND), (6, Action.DISARM)])
def test_rc_loss_takes_nav_rcl_act_with_its_cause(act: int, action: Action) -> None:
    f = _fs(NAV_RCL_ACT=act, COM_FAIL_ACT_T=0.0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, RC_LOST)
    assert (f.selected, f.selected_caller) == (action, "rc")
    assert f.actions["rc"].cause is Cause.MANUAL_CONTROL_LOSS


def test_data_link_loss_is_ignored_when_landing_disarmed_or_disabled() -> None:
    f = _fs(NAV_DLL_ACT=0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    assert f.selected is Action.NONE
    f = _fs(NAV_DLL_ACT=3, COM_FAIL_ACT_T=0.0)
    _armed(f, mode=Mode.LAND)
    f.update(1.0, True, Mode.LAND, False, DL_LOST)
    assert f.selected is Action.NONE and "dl" not in f.actions
    f = _fs(NAV_DLL_ACT=3, COM_FAIL_ACT_T=0.0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    assert f.selected is Action.LAND
    assert f.actions["dl"].cause is Cause.GCS_CONNECTION_LOSS


@pytest.mark.parametrize(("bit", "mode"), [(1, Mode.MISSION), (2, Mode.HOLD), (4, Mode.OFFBOARD)])
def test_com_dll_and_rcl_except_bits_ignore_the_loss_in_their_mode(bit: int, mode: Mode) -> None:
    flags = Flags(gcs_connection_lost=True, offboard_lost=False)
    f = _fs(NAV_DLL_ACT=3, COM_FAIL_ACT_T=0.0, COM_DLL_EXCEPT=bit)
    _armed(f, mode=mode, flags=Flags(offboard_lost=False))
    f.update(1.0, True, mode, False, flags)
    assert f.selected is Action.NONE
    f = _fs(NAV_DLL_ACT=3, COM_FAIL_ACT_T=0.0, COM_DLL_EXCEPT=7 & ~bit)
    _armed(f, mode=mode, flags=Flags(offboard_lost=False))
    f.update(1.0, True, mode, False, flags)
    assert f.selected is Action.LAND


@pytest.mark.parametrize(("gf", "action", "mode"), [
    (1, Action.WARN, Mode.POSCTL), (2, Action.HOLD, Mode.HOLD), (3, Action.RTL, Mode.RTL),
    (5, Action.LAND, Mode.LAND), (4, Action.TERMINATE, Mode.POSCTL)])
def test_a_geofence_breach_takes_gf_action(gf: int, action: Action, mode: Mode) -> None:
    f = _fs(GF_ACTION=gf, COM_FAIL_ACT_T=0.0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, Flags(geofence_breached=True))
    assert (f.selected, f.selected_caller) == (action, "gf")
    assert f.nav_mode(Mode.POSCTL) is mode


def test_a_warning_only_geofence_clears_with_its_condition() -> None:
    f = _fs(GF_ACTION=1)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, Flags(geofence_breached=True))
    assert "gf" in f.actions
    f.update(1.004, True, Mode.POSCTL, False, OK)
    assert "gf" not in f.actions and f.selected is Action.NONE


def test_a_return_stays_after_its_condition_clears_until_a_mode_change() -> None:
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=0.0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    f.update(1.004, True, Mode.POSCTL, False, OK)
    assert f.selected is Action.RTL and f.actions["dl"].state_failure is False
    assert f.update(1.008, True, Mode.ALTCTL, True, OK) is Mode.ALTCTL
    assert f.selected is Action.NONE and "dl" not in f.actions


@pytest.mark.parametrize(("act", "action", "mode"), [
    (4, Action.LAND, Mode.LAND), (5, Action.HOLD, Mode.HOLD), (7, Action.DISARM, Mode.OFFBOARD)])
def test_offboard_loss_in_offboard_falls_back_to_com_obl_rc_act(act: int, action: Action,
                                                                mode: Mode) -> None:
    f = _fs(COM_OBL_RC_ACT=act, NAV_RCL_ACT=0)
    _armed(f, mode=Mode.OFFBOARD, flags=Flags(offboard_lost=False))
    f.update(1.0, True, Mode.OFFBOARD, False, Flags(offboard_lost=False))
    assert f.selected is Action.NONE
    f.update(1.004, True, Mode.OFFBOARD, False, Flags(offboard_lost=True))
    assert (f.selected, f.delayed, f.selected_caller) == (action, Action.NONE, "fallback")
    assert f.nav_mode(Mode.OFFBOARD) is mode
    f.update(1.008, True, Mode.OFFBOARD, False, Flags(offboard_lost=False))
    assert f.selected is (Action.DISARM if action is Action.DISARM else Action.NONE) or \
        f.selected is Action.NONE


@pytest.mark.parametrize(("rcl", "action"), [(0, Action.HOLD), (1, Action.HOLD),
                                             (2, Action.RTL), (3, Action.LAND)])
def test_a_position_fallback_without_manual_control_takes_nav_rcl_act(rcl: int,
                                                                      action: Action) -> None:
    # checkModeFallback: no RC for Position / Altitude / Stabilized; NAV_RCL_ACT 0: Hold
    f = _fs(COM_OBL_RC_ACT=0, NAV_RCL_ACT=rcl, COM_FAIL_ACT_T=0.0)
    lost = Flags(offboard_lost=True, manual_control_lost=True)
    _armed(f, mode=Mode.OFFBOARD, flags=Flags(offboard_lost=False, manual_control_lost=True))
    f.update(1.0, True, Mode.OFFBOARD, False, lost)
    assert (f.selected, f.selected_caller) == (action, "fallback")
    # with manual control the fallback is Position itself
    f = _fs(COM_OBL_RC_ACT=0, NAV_RCL_ACT=rcl, COM_FAIL_ACT_T=0.0)
    _armed(f, mode=Mode.OFFBOARD, flags=Flags(offboard_lost=False))
    f.update(1.0, True, Mode.OFFBOARD, False, Flags(offboard_lost=True))
    assert f.selected is Action.FALLBACK_POSCTL
    assert f.nav_mode(Mode.OFFBOARD) is Mode.POSCTL


def test_offboard_loss_outside_offboard_is_nothing() -> None:
    f = _fs(COM_OBL_RC_ACT=4)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, Flags(offboard_lost=True))
    assert f.selected is Action.NONE and f.actions == {}


def test_a_mode_switch_during_the_hold_delay_is_a_user_takeover_that_lasts() -> None:
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=5.0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    assert (f.selected, f.delayed) == (Action.HOLD, Action.RTL)
    # the user switches to Altitude: a takeover (Warn), the return is not flown
    assert f.update(1.004, True, Mode.ALTCTL, True, DL_LOST) is Mode.ALTCTL
    assert (f.selected, f.delayed, f.user_takeover_active) == (Action.WARN, Action.NONE, True)
    mode = _run(f, 1.008, 8.0, Mode.ALTCTL, DL_LOST)
    assert (mode, f.selected, f.user_takeover_active) == (Mode.ALTCTL, Action.WARN, True)
    assert f.nav_mode(Mode.ALTCTL) is Mode.ALTCTL


def test_no_takeover_of_a_disarm_or_terminate() -> None:
    f = _fs(NAV_DLL_ACT=6)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    assert f.selected is Action.DISARM
    f.update(1.004, True, Mode.ALTCTL, True, DL_LOST)
    assert f.selected is Action.DISARM and not f.user_takeover_active


def test_a_half_second_com_fail_act_t_still_holds_before_the_return() -> None:
    # checkFailsafe delays for COM_FAIL_ACT_T > 0.1 s: 0.5 s holds (announced rounded: 1 s)
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=0.5)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    assert (f.selected, f.delayed) == (Action.HOLD, Action.RTL)
    assert f.notifications == [("Failsafe activated: entering Hold for 1 seconds", 2)]
    _run(f, 1.004, 1.496, Mode.POSCTL, DL_LOST)
    assert f.selected is Action.HOLD
    _run(f, 1.5, 1.504, Mode.POSCTL, DL_LOST)
    assert f.selected is Action.RTL


def test_a_warning_starts_no_hold_delay_an_offboard_loss_after_it_lands_at_once() -> None:
    # checkFailsafe starts the delay for a non-warning action only; the offboard fallback
    # (takeover Always) is delayed only by a delay already running
    f = _fs(COM_FAIL_ACT_T=5.0, GF_ACTION=1, COM_OBL_RC_ACT=4, NAV_RCL_ACT=0)
    _armed(f, mode=Mode.OFFBOARD, flags=Flags(offboard_lost=False))
    _run(f, Q, 2.0, Mode.OFFBOARD, Flags(offboard_lost=False, geofence_breached=True))
    assert f.selected is Action.WARN
    _run(f, 2.004, 2.004, Mode.OFFBOARD, Flags(offboard_lost=True, geofence_breached=True))
    assert (f.selected, f.delayed, f.selected_caller) == (Action.LAND, Action.NONE, "fallback")


def test_a_new_hold_failsafe_ends_the_users_takeover() -> None:
    # checkFailsafe: an action of Hold or worse resets user_takeover_active
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=5.0, GF_ACTION=2)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, DL_LOST)
    f.update(1.004, True, Mode.ALTCTL, True, DL_LOST)  # the user takes over
    assert (f.selected, f.user_takeover_active) == (Action.WARN, True)
    f.update(1.008, True, Mode.ALTCTL, False, Flags(gcs_connection_lost=True,
                                                    geofence_breached=True))
    # the data link's return is selected again, in its hold delay: Hold
    assert (f.selected, f.delayed, f.user_takeover_active) == (Action.HOLD, Action.RTL, False)
    assert f.nav_mode(Mode.ALTCTL) is Mode.HOLD


@pytest.mark.parametrize(("bit", "mode"), [(1, Mode.MISSION), (2, Mode.HOLD), (4, Mode.OFFBOARD)])
def test_com_rcl_except_bits_ignore_rc_loss_in_their_mode(bit: int, mode: Mode) -> None:
    flags = Flags(manual_control_lost=True, offboard_lost=False)
    for exceptions, action in ((bit, Action.NONE), (7 & ~bit, Action.LAND)):
        f = _fs(NAV_RCL_ACT=3, COM_FAIL_ACT_T=0.0, COM_RCL_EXCEPT=exceptions)
        _armed(f, mode=mode, flags=Flags(offboard_lost=False))
        f.update(1.0, True, mode, False, flags)
        assert f.selected is action, exceptions


@pytest.mark.parametrize(("warning", "caller", "action"), [
    (1, "bat1", Action.WARN), (2, "bat2", Action.LAND), (3, "bat3", Action.LAND)])
def test_each_battery_level_is_its_own_check(warning: int, caller: str, action: Action) -> None:
    f = _fs(COM_LOW_BAT_ACT=2, COM_FAIL_ACT_T=0.0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, Flags(battery_warning=warning))
    assert (f.selected, f.selected_caller, list(f.actions)) == (action, caller, [caller])


def test_a_failsafe_failing_at_the_arming_pass_holds_then_returns() -> None:
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=2.0)
    assert f.update(0.0, True, Mode.POSCTL, False, DL_LOST) is Mode.POSCTL
    assert (f.selected, f.delayed, f.user_takeover_active) == (Action.HOLD, Action.RTL, False)
    _run(f, Q, 1.996, Mode.POSCTL, DL_LOST)
    assert f.selected is Action.HOLD
    _run(f, 2.0, 2.004, Mode.POSCTL, DL_LOST)
    assert (f.selected, f.user_takeover_active) == (Action.RTL, False)


def test_the_first_pass_counts_no_time_for_the_start_delay() -> None:
    # failing from the very first pass: 1 s of hold, then a takeover; the next loss holds
    # 5 - 1 = 4 s (the first pass adds no time: there is no pass before it)
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=5.0)
    _run(f, 0.0, 1.0, Mode.POSCTL, DL_LOST)
    _run(f, 1.004, 1.008, Mode.ALTCTL, OK)
    assert (f.selected, f.actions) == (Action.NONE, {})
    f.notifications.clear()
    _run(f, 1.012, 1.012, Mode.ALTCTL, DL_LOST)
    assert f.notifications == [("Failsafe activated: entering Hold for 4 seconds", 2)]


def test_a_failsafe_after_a_takeover_restarts_the_hold_delay() -> None:
    # clearDelayIfNeeded: a takeover clears the running delay, so a new failsafe (a Return
    # geofence, GF_ACTION 3) starts a full one (the start delay is back at 5 s meanwhile)
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=5.0, GF_ACTION=3)
    _armed(f)
    f.update(Q, True, Mode.POSCTL, False, DL_LOST)
    _run(f, 2 * Q, 2 * Q, Mode.ALTCTL, DL_LOST)  # the user takes over at once
    assert (f.selected, f.user_takeover_active) == (Action.WARN, True)
    _run(f, 3 * Q, 3.0, Mode.ALTCTL, DL_LOST)
    f.notifications.clear()
    _run(f, 3.004, 3.004, Mode.ALTCTL, Flags(gcs_connection_lost=True, geofence_breached=True))
    assert f.notifications == [("Failsafe activated: entering Hold for 5 seconds", 2)]


def test_after_a_full_hold_a_new_failsafe_right_away_holds_no_time() -> None:
    # the start delay is used up by the 5 s hold (updateStartDelay, down to 0)
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=5.0)
    _armed(f)
    _run(f, Q, 5.2, Mode.POSCTL, DL_LOST)
    assert f.selected is Action.RTL
    _run(f, 5.204, 5.208, Mode.ALTCTL, OK)  # switched away, link back
    assert (f.selected, f.actions) == (Action.NONE, {})
    f.notifications.clear()
    _run(f, 5.212, 5.212, Mode.ALTCTL, DL_LOST)
    assert f.notifications == [("Failsafe activated: entering Hold for 0 seconds", 2)]


def test_the_start_delay_recovers_at_a_quarter_of_the_time_passed() -> None:
    # COM_FAIL_ACT_T 25 s used up, then 40 s without a failsafe: 10 s back (not 8, not 20)
    f = _fs(NAV_DLL_ACT=2, COM_FAIL_ACT_T=25.0)
    _armed(f)
    t = 0.0
    for _ in range(260):  # 26 s of data-link loss in 0.1 s passes: the 25 s hold, then Return
        t = round(t + 0.1, 6)
        f.update(t, True, Mode.POSCTL, False, DL_LOST)
    assert f.selected is Action.RTL
    for mode in (Mode.ALTCTL, Mode.ALTCTL):  # switched away, link back
        t = round(t + 0.1, 6)
        f.update(t, True, mode, False, OK)
    t0 = t
    while t < t0 + 40.0 - 1e-9:
        t = round(t + 0.1, 6)
        f.update(t, True, Mode.ALTCTL, False, OK)
    f.notifications.clear()
    f.update(round(t + 0.1, 6), True, Mode.ALTCTL, False, DL_LOST)
    assert f.notifications == [("Failsafe activated: entering Hold for 10 seconds", 2)]


def test_arming_in_offboard_without_setpoints_falls_back_at_once() -> None:
    # the offboard fallback is checked disarmed too; arming (forced past the pre-arm check)
    # is no user takeover: the fallback's Land is flown from the arming pass on
    f = _fs(COM_OBL_RC_ACT=4, NAV_RCL_ACT=0)
    lost = Flags(offboard_lost=True)
    f.update(0.0, False, Mode.OFFBOARD, False, lost)
    assert f.selected is Action.NONE and "fallback" in f.actions
    f.update(0.004, True, Mode.OFFBOARD, False, lost)
    assert (f.selected, f.user_takeover_active) == (Action.LAND, False)
    _run(f, 0.008, 1.0, Mode.OFFBOARD, lost)
    assert f.nav_mode(Mode.OFFBOARD) is Mode.LAND


def test_no_caller_is_selected_once_the_failsafe_is_gone() -> None:
    f = _fs(GF_ACTION=3, COM_FAIL_ACT_T=0.0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, Flags(geofence_breached=True))
    assert f.selected_caller == "gf"
    f.update(1.004, True, Mode.ALTCTL, True, OK)  # a takeover: Warn
    f.update(1.008, True, Mode.ALTCTL, False, OK)
    assert (f.selected, f.selected_caller, f.actions) == (Action.NONE, "", {})


def test_a_disabled_rc_loss_action_does_not_hide_a_later_failsafe() -> None:
    # NAV_RCL_ACT 0: the RC-loss check holds an action of None, checked first; the geofence's
    # Return that comes after it is still selected
    f = _fs(NAV_RCL_ACT=0, GF_ACTION=3, COM_FAIL_ACT_T=0.0)
    _armed(f)
    f.update(1.0, True, Mode.POSCTL, False, RC_LOST)
    assert f.actions["rc"].action is Action.NONE and f.selected is Action.NONE
    f.update(1.004, True, Mode.POSCTL, False, Flags(manual_control_lost=True,
                                                    geofence_breached=True))
    assert (f.selected, f.selected_caller) == (Action.RTL, "gf")


def test_of_two_equal_actions_the_first_check_is_the_cause() -> None:
    # getSelectedAction takes a later action only when it is worse (strictly)
    f = _fs(NAV_DLL_ACT=2, GF_ACTION=3, COM_FAIL_ACT_T=0.0)
    _armed(f)
    both = Flags(gcs_connection_lost=True, geofence_breached=True)
    f.update(1.0, True, Mode.POSCTL, False, both)
    assert (f.selected, f.selected_caller) == (Action.RTL, "dl")


@pytest.mark.parametrize("hold_s", [0.0, 5.0])
def test_an_rc_loss_return_while_landing_stays_a_landing(hold_s: float) -> None:
    f = _fs(NAV_RCL_ACT=2, COM_FAIL_ACT_T=hold_s)
    _armed(f, mode=Mode.LAND)
    f.update(1.0, True, Mode.LAND, False, RC_LOST)
    assert (f.selected, f.delayed) == (Action.WARN, Action.NONE)
    assert f.nav_mode(Mode.LAND) is Mode.LAND


@pytest.mark.parametrize(("rcl", "action"), [(3, Action.LAND), (2, Action.WARN)])
def test_while_returning_an_rc_loss_land_is_flown_a_return_is_not(rcl: int,
                                                                   action: Action) -> None:
    f = _fs(NAV_RCL_ACT=rcl, COM_FAIL_ACT_T=0.0)
    _armed(f, mode=Mode.RTL)
    f.update(1.0, True, Mode.RTL, False, RC_LOST)
    assert (f.selected, f.delayed) == (action, Action.NONE)


def test_a_new_failsafe_framework_selects_nothing() -> None:
    f = _fs()
    assert (f.selected, f.delayed, f.selected_caller, f.user_takeover_active) == (
        Action.NONE, Action.NONE, "", False)
    assert (f.actions, f.notifications, f.manual_control_lost_at_arming) == ({}, [], False)
