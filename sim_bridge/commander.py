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

_STREAM_MIN_RATE_GAP_S = 0.5  # > 2 Hz
_STREAM_MIN_DURATION_S = 1.0  # PX4 >= 1.14: for more than 1 s
_LANDED_HOLD_S = 0.3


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
        self.stream_start_s = math.inf
        self.last_manual_control_s = -math.inf
        self.last_gcs_heartbeat_s = -math.inf
        self._landed_since_s = 0.0
        self._ground_since_s: float | None = 0.0
        self.mission_valid = False
        """A mission is uploaded (set by the bridge): Mission mode is available."""

    # --- inputs ------------------------------------------------------------------------------

    def setpoint_received(self, t: float) -> None:
        if t - self.last_setpoint_s > _STREAM_MIN_RATE_GAP_S:
            self.stream_start_s = t
        self.last_setpoint_s = t

    def stream_ok(self, t: float) -> bool:
        return (t - self.last_setpoint_s <= _STREAM_MIN_RATE_GAP_S
                and t - self.stream_start_s >= _STREAM_MIN_DURATION_S)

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
        if self.mode is Mode.OFFBOARD and not self.stream_ok(t):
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
        if mode is Mode.OFFBOARD and not self.stream_ok(t):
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
            landed = t - self._ground_since_s >= _LANDED_HOLD_S or not self.armed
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
        if not self.armed:
            return
        p = self.params
        # auto-disarm
        if self.landed:
            if self.took_off:
                lim = p["COM_DISARM_LAND"]
                if lim >= 0 and t - self._landed_since_s >= lim:
                    self.disarm(t, True, "Disarmed by landing")
                    return
            else:
                lim = p["COM_DISARM_PRFLT"]
                if lim >= 0 and t - self.arm_time_s >= lim:
                    self.disarm(t, True, "Disarmed by auto preflight disarming")
                    return
        # offboard loss
        if self.mode is Mode.OFFBOARD and t - self.last_setpoint_s > p["COM_OF_LOSS_T"]:
            self._failsafe(t, "Offboard signal lost",
                           OBL_ACTIONS.get(int(p["COM_OBL_RC_ACT"]), "hold"))
            return
        # manual control (RC) loss: never had RC here unless MANUAL_CONTROL arrives
        act = int(p["NAV_RCL_ACT"])
        if act and self.failsafe is None and t - self.last_manual_control_s > p["COM_RC_LOSS_T"] \
                and t - self.arm_time_s > p["COM_RC_LOSS_T"]:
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
