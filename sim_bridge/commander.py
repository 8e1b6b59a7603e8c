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
from typing import Any

from quadinv_mav import native
from sim_bridge.battery import SimBattery
from sim_bridge.failsafe import Action, FailsafeState, Flags, since_s
from sim_bridge.modes import Mode
from sim_bridge.params import ParamStore
from sim_bridge.sticks import StickMovement

# MAV_SEVERITY
SEV_CRITICAL = 2
SEV_WARNING = 4
SEV_NOTICE = 5
SEV_INFO = 6

_LANDED_HOLD_S = 0.3
_GEOFENCE_WARNING_S = 3.0  # geofence.cpp GEOFENCE_RANGE_WARNING_LIMIT
_CAUSES = {"rc": "Manual control lost", "dl": "Data link lost", "gf": "Geofence breached",
           "bat1": "Low battery", "bat2": "Critical battery", "bat3": "Emergency battery",
           "fallback": "Offboard signal lost"}
_RC_IN_MODE_DISABLED = 4  # COM_RC_IN_MODE 4: RcInMode::DisableManualControl
_AUTO_MODES = (Mode.MISSION, Mode.HOLD, Mode.RTL, Mode.LAND, Mode.TAKEOFF)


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
        """The mode flown and reported (PX4's nav_state)."""
        self.user_mode = Mode.HOLD
        """The mode the user asked for (PX4's user_intended_mode)."""
        self.armed = False
        self.landed = True
        self.events: list[Event] = []
        self.arm_time_s = 0.0
        self.took_off = False
        self.failsafe: str | None = None
        """The cause of the failsafe action in force, None without one."""
        self.fs = FailsafeState(params.live_values)
        self.battery = SimBattery(params.live_values)
        self.body: Any = None
        """The rigid body (position for the geofence); set by the autopilot."""
        self._intended_updated = False
        self._gf_warned_s = -math.inf
        self.last_setpoint_s = -math.inf
        self.last_manual_control_s = -math.inf
        self.last_gcs_heartbeat_s = -math.inf
        """The last HEARTBEAT of type MAV_TYPE_GCS (the data link; -inf: none yet)."""
        self.sticks = StickMovement()
        self._stick_override_request = False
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
        return since_s(t, self.last_setpoint_s) < self.params["COM_OF_LOSS_T"]

    def manual_control_received(self, t: float, x: int, y: int, z: int, r: int) -> None:
        """A MANUAL_CONTROL sample. Moving sticks in an auto mode or offboard take over as
        Commander.cpp ``Commander::manualControlCheck`` (COM_RC_OVERRIDE bit 0 auto modes,
        bit 1 offboard): Position at once without a failsafe ("Pilot took over using sticks"),
        during one a takeover request to the failsafe framework (sim_bridge/failsafe.py)."""
        self.last_manual_control_s = t
        moving = self.sticks.update(t, x, y, z, r, self.params["COM_RC_STICK_OV"])
        if not (moving and self.armed):
            return
        bits = int(self.params["COM_RC_OVERRIDE"])
        if not ((self.mode in _AUTO_MODES and bits & 1)
                or (self.mode is Mode.OFFBOARD and bits & 2)):
            return
        if self.fs.selected <= Action.WARN:
            self.set_mode(t, Mode.POSCTL)
            self._emit("text", "Pilot took over using sticks", SEV_INFO)
        else:
            self._stick_override_request = True
            self._evaluate(t)

    def manual_control_lost(self, t: float) -> bool:
        """PX4's rcAndDataLinkCheck.cpp: no manual control input for COM_RC_LOSS_T."""
        return since_s(t, self.last_manual_control_s) > self.params["COM_RC_LOSS_T"]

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
        if self.params["NAV_DLL_ACT"] > 0 and self.gcs_connection_lost(t):
            # rcAndDataLinkCheck.cpp (PX4 1.14+): a GCS link is required when NAV_DLL_ACT > 0
            return "Preflight Fail: No connection to the ground control station"
        return None

    def arm(self, t: float, tilt_rad: float, force: bool) -> tuple[bool, str]:
        if self.armed:
            return True, "already armed"
        why = None if force else self.prearm_failure(t, tilt_rad)
        if why is not None:
            if why.startswith("Preflight Fail"):  # a health check's report, then the denial
                self._emit("text", why, SEV_WARNING)
                why = "Arming denied: Resolve system health failures first"
            self._emit("text", why, SEV_CRITICAL)
            return False, why
        self.armed = True
        self.arm_time_s = t
        self.took_off = False
        self.failsafe = None
        self._emit("arm", "Armed by external command")
        self._evaluate(t)  # updateArmingState sees the arming now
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

    def set_mode(self, t: float, mode: Mode) -> tuple[bool, str]:
        if mode is self.mode and mode is self.user_mode:
            return True, ""
        if mode is Mode.OFFBOARD and not self.offboard_available(t):
            why = "Switching to Offboard is currently not available"
            self._emit("text", why, SEV_CRITICAL)
            return False, why
        if mode in (Mode.READY, Mode.ACRO) or (mode is Mode.MISSION and not self.mission_valid):
            why = f"Switching to {mode.label} is currently not available"
            self._emit("text", why, SEV_CRITICAL)
            return False, why
        self.user_mode = mode
        self._intended_updated = True
        if self.fs.selected <= Action.WARN:
            self.mode = mode
            self._emit("mode", f"Mode: {mode.label}")
        self._evaluate(t)  # a switch during a failsafe is a user takeover, where allowed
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
            landed = (self.landed or not self.armed
                      or since_s(t, self._ground_since_s) >= _LANDED_HOLD_S)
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
        self.battery.update(t, self.armed)
        if not self.armed:
            self._evaluate(t)
            return
        p = self.params
        # auto-disarm (Commander.cpp, Commander::handleAutoDisarm: enabled when > 0)
        if self.landed:
            if self.took_off:
                lim = p["COM_DISARM_LAND"]
                if lim > 0 and since_s(t, self._landed_since_s) >= lim:
                    self.disarm(t, True, "Disarmed by landing")
                    self._evaluate(t)
                    return
            else:
                lim = p["COM_DISARM_PRFLT"]
                if lim > 0 and since_s(t, self.arm_time_s) >= lim:
                    self.disarm(t, True, "Disarmed by auto preflight disarming")
                    self._evaluate(t)
                    return
        self._evaluate(t)

    def gcs_connection_lost(self, t: float) -> bool:
        """Commander.cpp ``Commander::dataLinkCheck``: lost from boot until a GCS heartbeat
        (the constructor's "mark all signals lost as long as they haven't been found"), and
        again after none for COM_DL_LOSS_T."""
        return since_s(t, self.last_gcs_heartbeat_s) > self.params["COM_DL_LOSS_T"]

    def geofence_breached(self, t: float) -> bool:
        """geofence.cpp, Geofence::isCloserThanMaxDistToHome / isBelowMaxAltitude (home: the
        origin); warns at most every _GEOFENCE_WARNING_S."""
        b = self.body
        if b is None or not self.armed:
            return False
        p = self.params
        hor, ver = p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"]
        text = ""
        if hor > 0 and math.hypot(b.px, b.py) > hor:
            text = f"Maximum distance from home reached ({hor:.5f})"
        elif ver > 0 and -b.pz > ver:
            text = f"Maximum altitude above home reached ({ver:.5f})"
        if not text:
            return False
        if since_s(t, self._gf_warned_s) > _GEOFENCE_WARNING_S:
            self._gf_warned_s = t
            self._emit("text", text, SEV_CRITICAL)
        return True

    def _evaluate(self, t: float) -> None:
        """One pass of PX4's failsafe framework (sim_bridge/failsafe.py) and its outcome."""
        fs = self.fs
        flags = Flags(manual_control_lost=self.manual_control_lost(t),
                      gcs_connection_lost=self.gcs_connection_lost(t),
                      offboard_lost=not self.offboard_available(t),
                      battery_warning=self.battery.warning,
                      geofence_breached=self.geofence_breached(t))
        self.user_mode = fs.update(t, self.armed, self.user_mode, self._intended_updated, flags,
                                   self._stick_override_request)
        self._intended_updated = False
        self._stick_override_request = False
        for text, sev in fs.notifications:
            self._emit("failsafe", text, sev)
        fs.notifications.clear()
        sel = fs.selected
        if sel is Action.DISARM or sel is Action.TERMINATE:
            if self.armed:
                self.failsafe = _CAUSES.get(fs.selected_caller, "failsafe")
                self.disarm(t, True, "Disarmed by failsafe")
            return
        self.failsafe = _CAUSES.get(fs.selected_caller, "failsafe") if sel > Action.WARN \
            else None
        mode = fs.nav_mode(self.user_mode)
        if mode is not self.mode:
            self.mode = mode
            self._emit("mode", f"Mode: {mode.label}")


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), ("Commander", "Event"))
