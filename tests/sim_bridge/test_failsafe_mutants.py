"""PX4's failsafe framework without a flight (sim_bridge/failsafe.py): the parameter-to-action
tables of failsafe.cpp row by row, and FailsafeState driven pass by pass on simulated time.
Pure and fast; each test kills mutants `tools/mutation failsafe` left (docs/TESTING.md)."""

from __future__ import annotations

import pytest

from sim_bridge.failsafe import (
    Action,
    Cause,
    Clear,
    Takeover,
    from_battery_warning,
    from_gf_action,
    from_nav_dll_or_rcl_act,
    from_offboard_loss_act,
    is_failsafe_ignored,
    mode_from_action,
)
from sim_bridge.modes import Mode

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
