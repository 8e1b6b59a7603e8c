"""PX4's failsafe framework (src/modules/commander/failsafe/), reproduced rule by rule.

Pure state machine on simulated time; no I/O. :class:`FailsafeState` follows
``FailsafeBase::update`` (framework.cpp): the checks of ``Failsafe::checkStateAndMode``
(failsafe.cpp) add, keep or remove *actions*; the worst one is selected
(``getSelectedAction``), delayed by a Hold of COM_FAIL_ACT_T (the "hold delay"), overridden by a
user takeover (a mode switch) where its ``allow_user_takeover`` permits, and announced with PX4's
STATUSTEXT (``notifyUser``). docs/SIM_BRIDGE.md, "Failsafes: PX4's rules", cites each rule.

Not reproduced: stick takeover (no RC sticks here), deferral, VTOL/mission-specific checks,
estimator-validity mode requirements (the emulator's estimate is always valid).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum

from quadinv_mav import native
from sim_bridge.modes import Mode


def since_s(t: float, t0: float) -> float:
    """``t - t0`` (s) in whole microseconds (``inf`` when ``t0`` is ``-inf``): the emulator's
    times are whole microseconds, and a duration that does not depend on the rounding of the
    instants keeps a lockstep flight bit-identical whatever simulated instant it began at (a
    hold of exactly COM_DISARM_LAND trips on the same quantum in every run)."""
    d = t - t0
    return round(d * 1e6) / 1e6 if math.isfinite(d) else d


class Action(IntEnum):
    """FailsafeBase::Action; later members take precedence."""

    NONE = 0
    WARN = 1
    FALLBACK_POSCTL = 2
    FALLBACK_ALTCTL = 3
    FALLBACK_STAB = 4
    HOLD = 5
    RTL = 6
    LAND = 7
    DESCEND = 8
    DISARM = 9
    TERMINATE = 10


class Clear(IntEnum):
    """FailsafeBase::ClearCondition."""

    WHEN_CONDITION_CLEARS = 0
    ON_MODE_CHANGE_OR_DISARM = 1
    ON_DISARM = 2
    NEVER = 3


class Takeover(IntEnum):
    """FailsafeBase::UserTakeoverAllowed (ordered: most permissive first)."""

    ALWAYS = 0
    MODE_SWITCH_ONLY = 1
    AUTO = 2
    NEVER = 3


class Cause(IntEnum):
    GENERIC = 0
    MANUAL_CONTROL_LOSS = 1
    GCS_CONNECTION_LOSS = 2
    BATTERY_LOW = 3
    BATTERY_CRITICAL = 4
    BATTERY_EMERGENCY = 5


# battery_status_s::WARNING_*
BAT_WARNING_NONE = 0
BAT_WARNING_LOW = 1
BAT_WARNING_CRITICAL = 2
BAT_WARNING_EMERGENCY = 3


@dataclass
class ActionOptions:
    """FailsafeBase::ActionOptions (defaults as framework.h)."""

    action: Action = Action.NONE
    clear: Clear = Clear.WHEN_CONDITION_CLEARS
    cause: Cause = Cause.GENERIC
    takeover: Takeover = Takeover.AUTO
    state_failure: bool = False
    activated: bool = False
    caller: str = ""


@dataclass(frozen=True)
class Flags:
    """The failsafe_flags_s fields the emulator computes."""

    manual_control_lost: bool = False
    gcs_connection_lost: bool = False
    offboard_lost: bool = True
    battery_warning: int = BAT_WARNING_NONE
    geofence_breached: bool = False


# --- the parameter-to-action tables of failsafe.cpp -------------------------------------------

def from_nav_dll_or_rcl_act(value: int) -> ActionOptions:
    """Failsafe::fromNavDllOrRclActParam (NAV_RCL_ACT, NAV_DLL_ACT)."""
    o = ActionOptions()
    if value == 1:
        o.action, o.clear = Action.HOLD, Clear.ON_MODE_CHANGE_OR_DISARM
    elif value == 2:
        o.action, o.clear = Action.RTL, Clear.ON_MODE_CHANGE_OR_DISARM
    elif value == 3:
        o.action, o.clear = Action.LAND, Clear.ON_MODE_CHANGE_OR_DISARM
    elif value == 5:
        o.action, o.clear, o.takeover = Action.TERMINATE, Clear.NEVER, Takeover.NEVER
    elif value == 6:
        o.action, o.takeover = Action.DISARM, Takeover.NEVER
    return o


def from_gf_action(value: int) -> ActionOptions:
    """Failsafe::fromGfActParam (GF_ACTION)."""
    o = ActionOptions()
    if value == 0:
        o.action = Action.NONE
    elif value == 2:
        o.action, o.clear, o.takeover = (Action.HOLD, Clear.ON_MODE_CHANGE_OR_DISARM,
                                         Takeover.MODE_SWITCH_ONLY)
    elif value == 3:
        o.action, o.clear = Action.RTL, Clear.ON_MODE_CHANGE_OR_DISARM
    elif value == 4:
        o.action, o.clear, o.takeover = Action.TERMINATE, Clear.NEVER, Takeover.NEVER
    elif value == 5:
        o.action, o.clear = Action.LAND, Clear.ON_MODE_CHANGE_OR_DISARM
    else:  # 1 and anything else: Warning
        o.action = Action.WARN
    return o


def from_battery_warning(act: int, warning: int) -> ActionOptions:
    """Failsafe::fromBatteryWarningActParam (COM_LOW_BAT_ACT: 0 Warning, 1 Return, 2 Land,
    3 Return at critical then Land at emergency)."""
    o = ActionOptions()
    if warning == BAT_WARNING_LOW:
        o.action, o.cause = Action.WARN, Cause.BATTERY_LOW
    elif warning == BAT_WARNING_CRITICAL:
        o.action, o.cause = Action.WARN, Cause.BATTERY_CRITICAL
        if act in (1, 3):
            o.action = Action.RTL
        elif act == 2:
            o.action = Action.LAND
    elif warning == BAT_WARNING_EMERGENCY:
        o.action, o.cause = Action.WARN, Cause.BATTERY_EMERGENCY
        if act == 1:
            o.action = Action.RTL
        elif act in (2, 3):
            o.action = Action.LAND
    return o


def from_offboard_loss_act(value: int) -> tuple[Action, Mode | None]:
    """Failsafe::fromOffboardLossActParam (COM_OBL_RC_ACT): the action and the user-intended
    mode it implies."""
    table: dict[int, tuple[Action, Mode | None]] = {
        1: (Action.FALLBACK_ALTCTL, Mode.ALTCTL), 2: (Action.FALLBACK_STAB, Mode.STABILIZED),
        3: (Action.RTL, Mode.RTL), 4: (Action.LAND, Mode.LAND), 5: (Action.HOLD, Mode.HOLD),
        6: (Action.TERMINATE, None), 7: (Action.DISARM, None)}
    return table.get(value, (Action.FALLBACK_POSCTL, Mode.POSCTL))


def is_failsafe_ignored(mode: Mode, exceptions: int) -> bool:
    """Failsafe::isFailsafeIgnored (COM_RCL_EXCEPT / COM_DLL_EXCEPT bits: 1 Mission,
    2 Hold and the other auto modes, 4 Offboard)."""
    if mode is Mode.MISSION:
        return bool(exceptions & 1)
    if mode in (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.RTL):
        return bool(exceptions & 2)
    if mode is Mode.OFFBOARD:
        return bool(exceptions & 4)
    return False


def mode_from_action(action: Action, intended: Mode) -> Mode:
    """FailsafeBase::modeFromAction."""
    return {Action.FALLBACK_POSCTL: Mode.POSCTL, Action.FALLBACK_ALTCTL: Mode.ALTCTL,
            Action.FALLBACK_STAB: Mode.STABILIZED, Action.HOLD: Mode.HOLD,
            Action.RTL: Mode.RTL, Action.LAND: Mode.LAND,
            Action.DESCEND: Mode.LAND}.get(action, intended)


_FALLBACKS = (Action.FALLBACK_POSCTL, Action.FALLBACK_ALTCTL, Action.FALLBACK_STAB)
_MANUAL_MODES = (Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZED, Mode.MANUAL, Mode.ACRO)


class FailsafeState:
    """One vehicle's failsafe framework (FailsafeBase + Failsafe)."""

    def __init__(self, params: Mapping[str, float]) -> None:
        self.params = params
        self.actions: dict[str, ActionOptions] = {}
        self.selected = Action.NONE
        self.delayed = Action.NONE
        self.selected_caller = ""
        """The check whose action is selected ("rc", "dl", "gf", "bat1".."bat3", "fallback")."""
        self.user_takeover_active = False
        self._last_flags = Flags()
        self._last_armed = False
        self._last_intended: Mode | None = None
        self._last_t: float | None = None
        self._delay_s = 0.0
        self._start_delay_s = params["COM_FAIL_ACT_T"]
        self._pending_cause: Cause | None = None
        self.manual_control_lost_at_arming = False
        self._battery_warning_at_arming = BAT_WARNING_NONE
        self.notifications: list[tuple[str, int]] = []
        """(STATUSTEXT, MAV_SEVERITY) queued by notifyUser."""

    # --- checkFailsafe / removeAction ---------------------------------------------------------

    def _check(self, caller: str, last: bool, cur: bool, options: ActionOptions) -> bool:
        """FailsafeBase::checkFailsafe."""
        a = self.actions.get(caller)
        if cur:
            if a is not None:
                a.state_failure = a.activated = True
                a.action = options.action
            else:
                a = ActionOptions(options.action, options.clear, options.cause, options.takeover,
                                  True, True, caller)
                if a.takeover is Takeover.AUTO:
                    if self.params["COM_FAIL_ACT_T"] > 0.1:
                        if a.action is not Action.WARN and self._delay_s == 0.0:
                            self._delay_s = self._start_delay_s
                        a.takeover = Takeover.ALWAYS
                    else:
                        a.takeover = Takeover.MODE_SWITCH_ONLY
                if a.action is not Action.NONE:
                    self._pending_cause = a.cause
                if a.action >= Action.HOLD:
                    self.user_takeover_active = False
                self.actions[caller] = a
        elif last and a is not None:
            self._remove(a)
        return cur

    def _due(self, caller: str, cur: bool) -> bool:
        """Whether ``_check`` can do anything: a failing condition or an action to update
        (skipping the rest only saves building its options; the outcome is the same)."""
        return cur or caller in self.actions

    def _remove(self, a: ActionOptions) -> None:
        if a.clear is Clear.WHEN_CONDITION_CLEARS:
            self.actions.pop(a.caller, None)
        else:
            a.state_failure = False

    def _remove_all(self, clear: Clear) -> None:
        for k, a in list(self.actions.items()):
            if not a.state_failure and a.clear is clear:
                del self.actions[k]

    # --- Failsafe::checkStateAndMode ----------------------------------------------------------

    def _check_state_and_mode(self, armed: bool, intended: Mode, f: Flags) -> None:
        p = self.params
        last = self._last_flags
        # updateArmingState
        if not self._last_armed and armed:
            self.manual_control_lost_at_arming = f.manual_control_lost
            self._battery_warning_at_arming = f.battery_warning
        elif not armed:
            self.manual_control_lost_at_arming = f.manual_control_lost
        # manual control loss
        if not f.manual_control_lost:
            self.manual_control_lost_at_arming = False
        ignored = (is_failsafe_ignored(intended, int(p["COM_RCL_EXCEPT"]))
                   or self.manual_control_lost_at_arming)
        if int(p["COM_RC_IN_MODE"]) != 4 and not ignored and self._due("rc", f.manual_control_lost):
            o = from_nav_dll_or_rcl_act(int(p["NAV_RCL_ACT"]))
            o.cause = Cause.MANUAL_CONTROL_LOSS
            self._check("rc", last.manual_control_lost, f.manual_control_lost, o)
        # data link loss
        dll_ignored = (is_failsafe_ignored(intended, int(p["COM_DLL_EXCEPT"]))
                       or intended is Mode.LAND or not armed)
        if int(p["NAV_DLL_ACT"]) != 0 and not dll_ignored \
                and self._due("dl", f.gcs_connection_lost):
            o = from_nav_dll_or_rcl_act(int(p["NAV_DLL_ACT"]))
            o.cause = Cause.GCS_CONNECTION_LOSS
            self._check("dl", last.gcs_connection_lost, f.gcs_connection_lost, o)
        # geofence (cannot be deferred: no deferral here anyway)
        if self._due("gf", f.geofence_breached):
            self._check("gf", last.geofence_breached, f.geofence_breached,
                        from_gf_action(int(p["GF_ACTION"])))
        # low battery: the action only for a warning worse than at arming
        worse = f.battery_warning > self._battery_warning_at_arming
        act = int(p["COM_LOW_BAT_ACT"]) if worse else 0
        for level, name in ((BAT_WARNING_LOW, "bat1"), (BAT_WARNING_CRITICAL, "bat2"),
                            (BAT_WARNING_EMERGENCY, "bat3")):
            cur = f.battery_warning == level
            if self._due(name, cur):
                self._check(name, last.battery_warning == level, cur,
                            from_battery_warning(act, level))
        # mode fallback (last): offboard signal
        fb = self._mode_fallback(f, intended)
        if self._due("fallback", fb is not Action.NONE):
            self._check("fallback", self._fallback_active, fb is not Action.NONE,
                        ActionOptions(fb, takeover=Takeover.ALWAYS))
        self._fallback_active = fb is not Action.NONE

    _fallback_active = False

    def _mode_fallback(self, f: Flags, intended: Mode) -> Action:
        """Failsafe::checkModeFallback (the offboard signal is the one mode requirement here)."""
        action = Action.NONE
        if f.offboard_lost and intended is Mode.OFFBOARD:
            action, _ = from_offboard_loss_act(int(self.params["COM_OBL_RC_ACT"]))
            if action is Action.DISARM:
                return action
        if f.manual_control_lost and action in _FALLBACKS:
            # manualControlLossFallbackAction(): NAV_RCL_ACT's action; for NAV_RCL_ACT 0 PX4
            # main defers to Commander (manualControlLossModeSwitch, not read): Hold here
            action = from_nav_dll_or_rcl_act(int(self.params["NAV_RCL_ACT"])).action
            if action is Action.NONE:
                action = Action.HOLD
        return action

    # --- FailsafeBase::update -----------------------------------------------------------------

    def update(self, t: float, armed: bool, intended: Mode, intended_updated: bool,
               flags: Flags) -> Mode:
        """One pass; returns the user-intended mode (changed by a takeover)."""
        dt = 0.0 if self._last_t is None else max(0.0, since_s(t, self._last_t))
        if armed != self._last_armed:
            self._remove_all(Clear.ON_DISARM)
            self._remove_all(Clear.ON_MODE_CHANGE_OR_DISARM)
            self.user_takeover_active = False
        intended_updated = intended_updated or intended is not self._last_intended
        if intended_updated or self.user_takeover_active:
            self._remove_all(Clear.ON_MODE_CHANGE_OR_DISARM)
        self._delay_s = max(0.0, self._delay_s - dt)  # updateDelay
        for a in self.actions.values():
            a.activated = False
        self._check_state_and_mode(armed, intended, flags)
        for a in list(self.actions.values()):  # removeNonActivatedActions
            if not a.activated:
                self._remove(a)
        if self.selected > Action.HOLD or self.user_takeover_active:  # clearDelayIfNeeded
            self._delay_s = 0.0
        action, delayed, cause, new_intended, takeover = self._select(armed, intended,
                                                                      intended_updated)
        # updateStartDelay: shrinks while delaying, recovers at a quarter of the rate
        if delayed is not Action.NONE:
            self._start_delay_s = max(0.0, self._start_delay_s - dt)
        else:
            self._start_delay_s = min(self.params["COM_FAIL_ACT_T"],
                                      self._start_delay_s + dt / 4)
        if action > self.selected:
            self._notify(action, delayed, cause)
        elif self._pending_cause is not None:
            self._notify(Action.WARN, Action.NONE, self._pending_cause)
        self._pending_cause = None
        self._last_intended = new_intended
        self.user_takeover_active = takeover
        self.selected = action
        self.delayed = delayed
        self._last_t = t
        self._last_flags = flags
        self._last_armed = armed
        return new_intended

    def _select(self, armed: bool, intended: Mode, intended_updated: bool
                ) -> tuple[Action, Action, Cause, Mode, bool]:
        """FailsafeBase::getSelectedAction."""
        if self.selected is Action.TERMINATE:
            return Action.TERMINATE, Action.NONE, Cause.GENERIC, intended, False
        if not armed:
            return Action.NONE, Action.NONE, Cause.GENERIC, intended, False
        selected = Action.NONE
        cause = Cause.GENERIC
        allow = Takeover.ALWAYS
        self.selected_caller = ""
        for a in self.actions.values():
            if a.action is Action.NONE:
                continue
            allow = max(allow, a.takeover)
            if a.action > selected:
                selected, cause, self.selected_caller = a.action, a.cause, a.caller
        delayed = Action.NONE
        can_delay = selected not in (Action.NONE, Action.WARN, Action.DISARM, Action.TERMINATE,
                                     Action.HOLD)
        if (self._delay_s > 0.0 and not self.user_takeover_active
                and allow <= Takeover.MODE_SWITCH_ONLY and can_delay):
            delayed, selected, allow = selected, Action.HOLD, Takeover.MODE_SWITCH_ONLY
        want_switch = intended_updated and self.selected > Action.WARN
        takeover_ok = allow in (Takeover.ALWAYS, Takeover.MODE_SWITCH_ONLY) and (
            self.user_takeover_active or want_switch)
        takeover = False
        if selected in (Action.HOLD, Action.RTL, Action.LAND, Action.DESCEND) and takeover_ok:
            selected, takeover, delayed = Action.WARN, True, Action.NONE
        # UX: already landing / returning: no Return on top
        if intended is Mode.LAND and (selected is Action.RTL or delayed is Action.RTL):
            selected, delayed = Action.WARN, Action.NONE
        if intended is Mode.RTL and (selected is Action.RTL or delayed is Action.RTL):
            selected, delayed = Action.WARN, Action.NONE
        return selected, delayed, cause, intended, takeover

    def _notify(self, action: Action, delayed: Action, cause: Cause) -> None:
        """FailsafeBase::notifyUser: its mavlink_log (STATUSTEXT) lines. PX4's detailed texts
        ("Manual control lost: switching to Return") travel as events, which the emulator does
        not send; the trailing tab PX4 appends (the events marker) is left out, so that a
        ground station that supports events does not hide the line."""
        if action is Action.HOLD and delayed is not Action.NONE:
            delay = int(self._delay_s + 0.5)
            self.notifications.append(
                (f"Failsafe activated: entering Hold for {delay} seconds", 2))
        elif action is not Action.WARN:
            self.notifications.append(("Failsafe activated", 2))
        elif cause is Cause.BATTERY_LOW:
            self.notifications.append(("Low battery level, return advised", 4))
        elif cause is Cause.BATTERY_CRITICAL:
            self.notifications.append(("Critical battery level, land now", 2))
        elif cause is Cause.BATTERY_EMERGENCY:
            self.notifications.append(("Emergency battery level, land immediately", 0))

    def nav_mode(self, intended: Mode) -> Mode:
        """The mode flown: the selected action's, or the user's."""
        if self.selected > Action.WARN:
            return mode_from_action(self.selected, intended)
        return intended


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), (
    "since_s", "Action", "Clear", "Takeover", "Cause", "ActionOptions", "Flags",
    "from_nav_dll_or_rcl_act", "from_gf_action", "from_battery_warning",
    "from_offboard_loss_act", "is_failsafe_ignored", "mode_from_action", "FailsafeState"))
