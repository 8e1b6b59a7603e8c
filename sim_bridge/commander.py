"""PX4 commander: arming, mode changes, pre-arm checks, landed state and failsafes.

Pure state machine on simulated time (seconds); no sockets, no clocks. Decisions return a
``(accepted, reason)`` pair; events (mode changes, arming, failsafes, STATUSTEXTs) are queued in
``events`` for the bridge to announce (extra HEARTBEAT, STATUSTEXT, console line).
:meth:`Commander.update` and :meth:`Commander.setpoint_received` run every lockstep quantum:
the module is compiled by mypyc (setup.py; quadinv_mav/native.py chooses the twin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadinv_mav import native
from sim_bridge.modes import NAV_ACTIONS, OBL_ACTIONS, Mode
from sim_bridge.params import ParamStore

# MAV_SEVERITY
SEV_CRITICAL = 2
SEV_WARNING = 4
SEV_NOTICE = 5
SEV_INFO = 6

_LANDED_HOLD_S = 0.3
_RC_IN_MODE_DISABLED = 4  # COM_RC_IN_MODE 4: RcInMode::DisableManualControl


@dataclass(frozen=True)
class Event:
    kind: str
    """"mode", "arm", "disarm", "failsafe", "text"."""
    text: str
    severity: int = SEV_INFO


class Commander:
    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self.mode = Mode.HOLD
        self.armed = False
        self.landed = True
        self.events: list[Event] = []
        self.arm_time_s = 0.0
        self.took_off = False
        self.failsafe: str | None = None
        self.last_setpoint_s = -math.inf
        self.last_manual_control_s = -math.inf
        self.manual_control_lost_at_arming = True
        """PX4's ``_manual_control_lost_at_arming`` (failsafe.cpp, updateArmingState): manual
        control absent when armed, so its loss is ignored until it has been regained once."""
        self.last_gcs_heartbeat_s = -math.inf
        self._landed_since_s = 0.0
        self._ground_since_s: float | None = 0.0
        self.mission_valid = False
        """A mission is uploaded (set by the bridge): Mission mode is available."""

    # --- inputs ------------------------------------------------------------------------------

    def setpoint_received(self, t: float) -> None:
        self.last_setpoint_s = t

    def offboard_available(self, t: float) -> bool:
        """PX4's offboardCheck.cpp (OffboardChecks::checkAndReport): offboard is available while
        the latest offboard setpoint is younger than COM_OF_LOSS_T; no minimum stream length."""
        return t < self.last_setpoint_s + self.params["COM_OF_LOSS_T"]

    def manual_control_lost(self, t: float) -> bool:
        """PX4's rcAndDataLinkCheck.cpp: no manual control input for COM_RC_LOSS_T."""
        return t - self.last_manual_control_s > self.params["COM_RC_LOSS_T"]

    def announce(self, text: str, severity: int = SEV_INFO) -> None:
        """Queue a STATUSTEXT / console line."""
        self._emit("text", text, severity)

    def _emit(self, kind: str, text: str, severity: int = SEV_INFO) -> None:
        self.events.append(Event(kind, text, severity))

    # --- arming --------------------------------------------------------------------------------

    def prearm_failure(self, t: float, tilt_rad: float) -> str | None:
        """Why arming is refused now, or None (PX4's pre-arm checks that apply here)."""
        if not self.landed:
            return "Arming denied: vehicle not landed"
        if tilt_rad > math.radians(45.0):
            return "Arming denied: attitude not level"
        if self.mode in (Mode.LAND, Mode.RTL):
            return f"Arming denied: {self.mode.label} mode not armable"
        if self.mode is Mode.OFFBOARD and not self.offboard_available(t):
            return "Arming denied: offboard setpoints missing"
        return None

    def arm(self, t: float, tilt_rad: float, force: bool) -> tuple[bool, str]:
        if self.armed:
            return True, "already armed"
        why = None if force else self.prearm_failure(t, tilt_rad)
        if why is not None:
            self._emit("text", why, SEV_CRITICAL)
            return False, why
        self.armed = True
        self.arm_time_s = t
        self.took_off = False
        self.failsafe = None
        self.manual_control_lost_at_arming = self.manual_control_lost(t)
        self._emit("arm", "Armed by external command")
        return True, ""

    def disarm(self, t: float, force: bool,
               reason: str = "Disarmed by external command") -> tuple[bool, str]:
        if not self.armed:
            return True, "already disarmed"
        if not self.landed and not force:
            why = "Disarming denied: not landed"
            self._emit("text", why, SEV_CRITICAL)
            return False, why
        self.armed = False
        self._emit("disarm", reason)
        return True, ""

    # --- modes ---------------------------------------------------------------------------------

    def set_mode(self, t: float, mode: Mode, *, failsafe: str | None = None) -> tuple[bool, str]:
        if mode is self.mode:
            return True, ""
        if mode is Mode.OFFBOARD and not self.offboard_available(t):
            why = "Switching to Offboard is currently not available"
            self._emit("text", why, SEV_CRITICAL)
            return False, why
        if mode in (Mode.READY, Mode.ACRO) or (mode is Mode.MISSION and not self.mission_valid):
            why = f"Switching to {mode.label} is currently not available"
            self._emit("text", why, SEV_CRITICAL)
            return False, why
        self.mode = mode
        self.failsafe = failsafe
        if failsafe is None:
            self._emit("mode", f"Mode: {mode.label}")
        return True, ""

    # --- periodic checks -----------------------------------------------------------------------

    def update(self, t: float, on_ground: bool, thrust_low: bool) -> None:
        """Landed detection, auto-disarm and failsafes; called once per quantum."""
        # landed: in ground contact with low thrust for a short while (PX4 land detector)
        if on_ground and (thrust_low or not self.armed):
            if self._ground_since_s is None:
                self._ground_since_s = t
            # landed stays landed (arming does not make a takeoff); back on the ground, landed
            # after _LANDED_HOLD_S
            landed = self.landed or not self.armed or t - self._ground_since_s >= _LANDED_HOLD_S
        else:
            self._ground_since_s = None
            landed = False
        if landed != self.landed:
            self.landed = landed
            if landed:
                self._landed_since_s = t
                if self.armed:
                    self._emit("text", "Landing detected")
            elif self.armed:
                self.took_off = True
                self._emit("text", "Takeoff detected")
        rc_lost = self.manual_control_lost(t)
        if not self.armed or not rc_lost:
            # failsafe.cpp: updateArmingState (disarmed) and checkStateAndMode (regained)
            self.manual_control_lost_at_arming = rc_lost
        if not self.armed:
            return
        p = self.params
        # auto-disarm (Commander.cpp, Commander::handleAutoDisarm: enabled when > 0)
        if self.landed:
            if self.took_off:
                lim = p["COM_DISARM_LAND"]
                if lim > 0 and t - self._landed_since_s >= lim:
                    self.disarm(t, True, "Disarmed by landing")
                    return
            else:
                lim = p["COM_DISARM_PRFLT"]
                if lim > 0 and t - self.arm_time_s >= lim:
                    self.disarm(t, True, "Disarmed by auto preflight disarming")
                    return
        # offboard loss
        if self.mode is Mode.OFFBOARD and not self.offboard_available(t):
            self._failsafe(t, "Offboard signal lost",
                           OBL_ACTIONS.get(int(p["COM_OBL_RC_ACT"]), "hold"))
            return
        # manual control (RC) loss: never had RC here unless MANUAL_CONTROL arrives
        act = int(p["NAV_RCL_ACT"])
        if act and self.failsafe is None and rc_lost and not self.manual_control_lost_at_arming \
                and int(p["COM_RC_IN_MODE"]) != _RC_IN_MODE_DISABLED:
            exc = int(p["COM_RCL_EXCEPT"])
            excepted = ((self.mode is Mode.MISSION and exc & 1)
                        or (self.mode is Mode.HOLD and exc & 2)
                        or (self.mode is Mode.OFFBOARD and exc & 4)
                        or self.mode in (Mode.LAND, Mode.RTL, Mode.TAKEOFF))
            if not excepted:
                self._failsafe(t, "Manual control lost", NAV_ACTIONS.get(act, "hold"))
                return
        # data link loss: only after a GCS heartbeat was once seen
        act = int(p["NAV_DLL_ACT"])
        if act and self.failsafe is None and math.isfinite(self.last_gcs_heartbeat_s) \
                and t - self.last_gcs_heartbeat_s > p["COM_DL_LOSS_T"] \
                and self.mode not in (Mode.LAND, Mode.RTL):
            self._failsafe(t, "Data link lost", NAV_ACTIONS.get(act, "hold"))

    def _failsafe(self, t: float, why: str, action: str) -> None:
        self._emit("failsafe", f"Failsafe activated: {why}, action: {action}", SEV_CRITICAL)
        if action in ("disarm", "terminate"):
            self.disarm(t, True, f"Disarmed by failsafe ({why})")
            self.failsafe = action
            return
        mode = {"hold": Mode.HOLD, "rtl": Mode.RTL, "land": Mode.LAND}[action]
        self.mode = mode
        self.failsafe = why
        self._emit("mode", f"Mode: {mode.label} (failsafe)")


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), ("Commander", "Event"))
