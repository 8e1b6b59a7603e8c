"""PX4 parameters that end an offboard flight in a failsafe, judged by the PX4 version's rules.

``check_params(values, version, rc_present=..., extent=...)`` is pure: it takes the parameter
values read from the autopilot (None = not reported), the version from AUTOPILOT_VERSION (None =
unknown), whether a radio is connected (SYS_STATUS RC_RECEIVER bit; None = unknown) and, for the
geofence, how far the mission goes (:func:`mission_extent_of`), and returns one
:class:`Finding` per rule with a verdict:

``fail``     the flight this client flies (offboard, no radio unless one is reported) ends in
             a failsafe: ``fly`` refuses it unless ``--force``;
``warn``     a failsafe follows only when something else happens (a radio or ground station
             is lost, this client stops streaming);
``ok`` / ``unknown`` (parameter not reported).

The rules are PX4's, per version family (docs/PREFLIGHT.md has the table and the source of
each): PX4 >= 1.14 decides failsafes in ``src/modules/commander/failsafe/failsafe.cpp``
(``Failsafe::checkStateAndMode``); up to 1.13 in ``src/modules/commander/
state_machine_helper.cpp`` (``set_nav_state``). An unknown version is judged by the >= 1.14
rules and says so.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from quadinv_mav.control.mission import Mission
from quadinv_mav.control.trajectory import Trajectory

Verdict = Literal["ok", "warn", "fail", "unknown"]
Version = tuple[int, int, int]

PARAMS = ("COM_RCL_EXCEPT", "NAV_RCL_ACT", "COM_RC_IN_MODE", "NAV_DLL_ACT", "COM_OF_LOSS_T",
          "COM_OBL_RC_ACT", "COM_OBL_ACT", "GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST")
FLOAT_PARAMS = frozenset({"COM_OF_LOSS_T", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST"})
"""The REAL32 ones (the others are INT32)."""
LEGACY_ONLY = frozenset({"COM_OBL_ACT"})
"""Gone since 1.14 (not asked for there: an unknown name costs a read timeout)."""

FRAMEWORK_VERSION: Version = (1, 14, 0)
"""First PX4 release with the failsafe framework (failsafe/failsafe.cpp)."""

# COM_RCL_EXCEPT bits (commander_params.c): 1 mission, 2 hold (auto modes in newer PX4),
# 4 offboard. This client flies offboard and falls back to Hold on stale telemetry.
RCL_OFFBOARD, RCL_HOLD = 4, 2
RC_IN_MODE_DISABLED = 4  # COM_RC_IN_MODE 4: stick input disabled (RcInMode, >= 1.14)

_OBL_ACTIONS = {0: "Position", 1: "Altitude", 2: "Stabilized/Manual", 3: "Return", 4: "Land",
                5: "Hold", 6: "Terminate", 7: "Disarm"}
# COM_OBL_ACT (<= 1.13, used when the radio is lost too): offboard_loss_actions_t
_OBL_LEGACY_ACTIONS = {-1: "disabled", 0: "Land", 1: "Hold", 2: "Return", 3: "Terminate",
                       4: "Lockdown"}
# NAV_RCL_ACT / NAV_DLL_ACT (gcs_connection_loss_failsafe_mode): 0 disabled (NAV_RCL_ACT min 1
# since 1.14), 4 was CASA Outback Challenge auto recovery, 6 Lockdown before it became Disarm.
_LINK_ACTIONS = {0: "disabled", 1: "Hold", 2: "Return", 3: "Land",
                 4: "auto recovery (old PX4 only)", 5: "Terminate",
                 6: "Disarm (Lockdown in old PX4)"}

SRC_FAILSAFE = "src/modules/commander/failsafe/failsafe.cpp"
SRC_LEGACY = "src/modules/commander/state_machine_helper.cpp"
SRC_DATALINK = ("src/modules/mavlink/mavlink_receiver.cpp "
                "MavlinkReceiver::handle_message_heartbeat; src/modules/commander/Commander.cpp "
                "Commander::dataLinkCheck; HealthAndArmingChecks/checks/rcAndDataLinkCheck.cpp")
SRC_OFFBOARD = ("src/modules/commander/HealthAndArmingChecks/checks/offboardCheck.cpp; "
                f"{SRC_FAILSAFE} Failsafe::checkModeFallback")
SRC_GEOFENCE = ("src/modules/navigator/geofence.cpp Geofence::isCloserThanMaxDistToHome, "
                "Geofence::isBelowMaxAltitude")

_GF_ACTIONS = {0: "none", 1: "warning", 2: "Hold", 3: "Return", 4: "Terminate", 5: "Land"}
_GF_MARGIN_M, _GF_MARGIN_FRAC = 5.0, 0.2
"""Headroom a mission should keep inside the fence: PX4 predicts breaches from the braking
distance (GF_PREDICT), and the vehicle is not exactly on its reference."""


@dataclass(frozen=True)
class MissionExtent:
    """How far a mission goes from home (its start on the ground): horizontal and up, m."""

    max_horizontal_m: float
    max_altitude_m: float


def mission_extent_of(mission: Mission) -> MissionExtent:
    """:func:`mission_extent` of a mission flown from where it starts (home)."""
    start = mission.header.start_position_ned_m
    return mission_extent(mission.trajectory(start if start is not None else (0.0, 0.0, 0.0)))


def mission_extent(traj: Trajectory) -> MissionExtent:
    """The farthest horizontal distance from the trajectory's start and the highest altitude
    above it (min-jerk moves do not overshoot their ends; a circle's farthest point is its
    centre's distance plus the radius)."""
    home = traj.start_nwu_m
    hor, up = 0.0, 0.0
    for p in traj.pieces:
        c = p.circle
        if c is None:
            for q in (p.p0_nwu_m, p.p1_nwu_m):
                hor = max(hor, math.hypot(q[0] - home[0], q[1] - home[1]))
                up = max(up, q[2] - home[2])
        else:
            d = math.hypot(c.center_nwu_m[0] - home[0], c.center_nwu_m[1] - home[1])
            hor = max(hor, d + c.radius_m)
            up = max(up, c.center_nwu_m[2] - home[2])
    return MissionExtent(hor, up)


@dataclass(frozen=True)
class Finding:
    name: str
    value: float | int | None
    verdict: Verdict
    explanation: str
    source: str = ""
    """PX4 source file and function of the rule."""
    fix: tuple[tuple[str, int | float], ...] = ()
    """The parameters to set (what ``doctor --fix`` sets)."""

    @property
    def fix_command(self) -> str:
        """One line for a PX4 shell / MAVProxy: ``param set NAME VALUE``."""
        return "; ".join(f"param set {n} {_num(v)}" for n, v in self.fix)


def _num(v: float | int) -> str:
    return str(int(v)) if float(v).is_integer() else f"{float(v):g}"


def is_framework(version: Version | None) -> bool:
    return version is None or tuple(version) >= FRAMEWORK_VERSION


def params_for(version: Version | None) -> tuple[str, ...]:
    """The parameters the rules of ``version`` need."""
    return PARAMS if not is_framework(version) else tuple(
        n for n in PARAMS if n not in LEGACY_ONLY)


def parse_version(text: str | None) -> Version | None:
    """``"1.14.3"`` -> (1, 14, 3); None for anything else ("unknown", "")."""
    parts = (text or "").split(".")
    if len(parts) != 3 or not all(p.isdigit() for p in parts):
        return None
    return int(parts[0]), int(parts[1]), int(parts[2])


def version_text(version: Version | None) -> str:
    if version is None:
        return "PX4 of unknown version (judged by the rules of 1.14 and later)"
    return "PX4 " + ".".join(map(str, version))


def check_params(values: Mapping[str, float | int | None], version: Version | None = None,
                 *, rc_present: bool | None = None,
                 extent: MissionExtent | None = None) -> list[Finding]:
    """One finding per rule (module docstring); the geofence one with a mission's extent."""
    fw = is_framework(version)
    out = [_manual_control_loss(values, version, fw, rc_present),
           _rc_loss_action(values),
           _data_link_loss(values, fw),
           _offboard_loss_timeout(values),
           *_offboard_loss_action(values, fw, rc_present)]
    if extent is not None:
        out.append(_geofence(values, extent, fw))
    return out


def blocking(findings: list[Finding]) -> list[Finding]:
    """The findings that end the flight in a failsafe (``fly`` refuses them)."""
    return [f for f in findings if f.verdict == "fail"]


def _unknown(name: str) -> Finding:
    return Finding(name, None, "unknown", "not reported by the autopilot")


def _manual_control_loss(values: Mapping[str, float | int | None], version: Version | None,
                         fw: bool, rc_present: bool | None) -> Finding:
    exc, act = values.get("COM_RCL_EXCEPT"), values.get("NAV_RCL_ACT")
    if exc is None:
        return _unknown("COM_RCL_EXCEPT")
    bits = int(exc)
    want = bits | RCL_OFFBOARD | RCL_HOLD
    fix = (("COM_RCL_EXCEPT", want),)
    act_name = _LINK_ACTIONS.get(int(act), str(act)) if act is not None else "NAV_RCL_ACT"
    who = version_text(version)
    if bits & RCL_OFFBOARD and bits & RCL_HOLD:
        return Finding("COM_RCL_EXCEPT", exc, "ok", "offboard (4) and hold (2) are excepted "
                       "from the manual-control-loss failsafe",
                       f"{SRC_FAILSAFE} Failsafe::checkStateAndMode" if fw
                       else f"{SRC_LEGACY} set_nav_state")
    if fw:
        src = (f"{SRC_FAILSAFE} Failsafe::updateArmingState (_manual_control_lost_at_arming), "
               "Failsafe::checkStateAndMode")
        rc_in = values.get("COM_RC_IN_MODE")
        if rc_in is not None and int(rc_in) == RC_IN_MODE_DISABLED:
            return Finding("COM_RCL_EXCEPT", exc, "ok", "COM_RC_IN_MODE 4: manual control is "
                           f"disabled, {who} has no manual-control-loss failsafe", src)
        if act is not None and int(act) == 0:
            return Finding("COM_RCL_EXCEPT", exc, "ok", f"NAV_RCL_ACT 0: {who} takes no action "
                           "on manual-control loss", f"{SRC_FAILSAFE} "
                           "Failsafe::fromNavDllOrRclActParam")
        if rc_present:
            return Finding(
                "COM_RCL_EXCEPT", exc, "warn",
                f"a radio is connected: if it is lost in offboard or in Hold (this client's "
                f"stale-telemetry fallback), {who} fails safe with {act_name}; excepting "
                f"offboard (4) and hold (2) keeps the flight going (up to PX4 1.16 the hold "
                "bit does not cover Land: a radio lost during the final land still triggers "
                "it)", src, fix)
        return Finding(
            "COM_RCL_EXCEPT", exc, "ok",
            f"no radio {'connected' if rc_present is False else 'reported'}: {who} ignores "
            "manual control that was already absent at arming, until it has been regained "
            f"once, so there is no failsafe without a radio. Only a radio connected at arming "
            f"and then lost triggers {act_name}; set COM_RCL_EXCEPT {want} to except offboard "
            "and hold then", src)
    src = f"{SRC_LEGACY} set_nav_state (MAIN_STATE_OFFBOARD, MAIN_STATE_AUTO_LOITER)"
    disabled = act is not None and int(act) == 0
    if not bits & RCL_OFFBOARD:
        if rc_present or disabled:
            return Finding(
                "COM_RCL_EXCEPT", exc, "warn",
                f"offboard is not excepted from RC loss: {who} fails safe with {act_name} "
                "when the radio is lost in offboard" if not disabled else
                f"NAV_RCL_ACT 0: {who} takes no action on RC loss", src, () if disabled else fix)
        return Finding(
            "COM_RCL_EXCEPT", exc, "fail",
            f"offboard is not excepted from RC loss and no radio is "
            f"{'connected' if rc_present is False else 'reported'}: {who} treats the missing "
            f"radio as lost and fails safe with {act_name} as soon as it is in offboard", src,
            fix)
    return Finding(
        "COM_RCL_EXCEPT", exc, "warn",
        f"offboard (4) is excepted from RC loss, hold (2) is not: when this client holds on "
        f"stale telemetry without a radio and without a ground station, {who} turns Hold into "
        f"its RC-loss action ({act_name})", src, fix)


def _rc_loss_action(values: Mapping[str, float | int | None]) -> Finding:
    act = values.get("NAV_RCL_ACT")
    if act is None:
        return _unknown("NAV_RCL_ACT")
    return Finding("NAV_RCL_ACT", act, "ok",
                   f"RC-loss action {_LINK_ACTIONS.get(int(act), str(act))} (when it applies: "
                   "COM_RCL_EXCEPT)", f"{SRC_FAILSAFE} Failsafe::fromNavDllOrRclActParam")


def _data_link_loss(values: Mapping[str, float | int | None], fw: bool) -> Finding:
    dll = values.get("NAV_DLL_ACT")
    if dll is None:
        return _unknown("NAV_DLL_ACT")
    if int(dll) == 0:
        return Finding("NAV_DLL_ACT", dll, "ok", "data-link-loss failsafe disabled",
                       SRC_DATALINK)
    act = _LINK_ACTIONS.get(int(dll), str(dll))
    if fw:
        text = (f"data-link-loss action {act}: PX4 counts only ground-station (MAV_TYPE_GCS) "
                "heartbeats as the data link, and this client's heartbeat is an onboard "
                "controller's. Without a ground station PX4 refuses to arm ('No connection to "
                "the ground control station'); with one, losing it for COM_DL_LOSS_T in flight "
                f"triggers {act}")
    else:
        text = (f"data-link-loss action {act}: PX4 counts only ground-station heartbeats; "
                "offboard ignores the loss, but Hold (this client's stale-telemetry fallback) "
                f"without a ground station triggers {act}")
    return Finding("NAV_DLL_ACT", dll, "warn", text, SRC_DATALINK, (("NAV_DLL_ACT", 0),))


def _offboard_loss_timeout(values: Mapping[str, float | int | None]) -> Finding:
    loss_t = values.get("COM_OF_LOSS_T")
    if loss_t is None:
        return _unknown("COM_OF_LOSS_T")
    v = float(loss_t)
    ok = 0.1 <= v <= 2.0
    return Finding(
        "COM_OF_LOSS_T", loss_t, "ok" if ok else "warn",
        f"offboard is available while the latest setpoint is younger than {v:g} s, and a "
        "longer gap triggers the offboard-loss action"
        + ("" if ok else ("; at 0 offboard is never available" if v <= 0.0 else
           "; below 0.1 s a single late packet fails safe" if v < 0.1 else
           "; above 2 s a dead client keeps control too long") + " (0.5-1 s is usual)"),
        SRC_OFFBOARD, () if ok else (("COM_OF_LOSS_T", 1.0),))


def _offboard_loss_action(values: Mapping[str, float | int | None], fw: bool,
                          rc_present: bool | None) -> list[Finding]:
    out: list[Finding] = []
    obl = values.get("COM_OBL_RC_ACT")
    if obl is None:
        out.append(_unknown("COM_OBL_RC_ACT"))
    else:
        name = _OBL_ACTIONS.get(int(obl), str(obl))
        drops = int(obl) in (6, 7)
        manual = int(obl) in (0, 1, 2)
        if fw:
            text = f"offboard-loss action {name}"
            if manual and not rc_present:
                text += (": without manual control that mode cannot run, so PX4 falls back to "
                         "Return")
            src = f"{SRC_FAILSAFE} Failsafe::checkModeFallback"
        else:
            text = (f"offboard-loss action {name} while the radio works (without a radio "
                    "COM_OBL_ACT applies)")
            src = f"{SRC_LEGACY} set_offboard_loss_rc_nav_state"
        if drops:
            text += ": Terminate/Disarm drop the vehicle; prefer 4 Land or 5 Hold"
        out.append(Finding("COM_OBL_RC_ACT", obl, "warn" if drops else "ok", text, src,
                           (("COM_OBL_RC_ACT", 4),) if drops else ()))
    legacy = values.get("COM_OBL_ACT")
    if not fw and legacy is not None:
        name = _OBL_LEGACY_ACTIONS.get(int(legacy), str(legacy))
        drops = int(legacy) in (3, 4)
        out.append(Finding(
            "COM_OBL_ACT", legacy, "warn" if drops else "ok",
            f"offboard-loss action {name} without a radio"
            + (": Terminate/Lockdown drop the vehicle; prefer 0 Land or 1 Hold" if drops else ""),
            f"{SRC_LEGACY} set_offboard_loss_nav_state", (("COM_OBL_ACT", 0),) if drops else ()))
    return out


def _fence_needed_m(extent_m: float) -> float:
    return float(math.ceil(extent_m + max(_GF_MARGIN_M, _GF_MARGIN_FRAC * extent_m)))


def _geofence(values: Mapping[str, float | int | None], extent: MissionExtent,
              fw: bool) -> Finding:
    act = values.get("GF_ACTION")
    if act is None:
        return _unknown("GF_ACTION")
    name = _GF_ACTIONS.get(int(act), str(act))
    src = (f"{SRC_GEOFENCE}; {SRC_FAILSAFE} Failsafe::fromGfActParam" if fw else
           f"{SRC_GEOFENCE}; src/modules/navigator/navigator_main.cpp "
           "Navigator::geofence_breach_check")
    where = (f"the mission goes {extent.max_horizontal_m:.1f} m from home and "
             f"{extent.max_altitude_m:.1f} m up")
    if int(act) in (0, 1):
        return Finding("GF_ACTION", act, "ok", f"geofence action {name}: no failsafe; {where}",
                       src)
    fix: list[tuple[str, int | float]] = []
    short: list[str] = []
    blocked = False
    for pname, reach, what in (("GF_MAX_HOR_DIST", extent.max_horizontal_m, "from home"),
                               ("GF_MAX_VER_DIST", extent.max_altitude_m, "above home")):
        limit = values.get(pname)
        if limit is None or float(limit) <= 0.0:
            continue  # 0: that limit is off
        need = _fence_needed_m(reach)
        if reach >= float(limit):
            blocked = True
            short.append(f"{pname} {float(limit):g} m {what} is inside the mission's "
                         f"{reach:.1f} m")
        elif need > float(limit):
            short.append(f"{pname} {float(limit):g} m leaves less than "
                         f"{need - reach:.0f} m beyond the mission's {reach:.1f} m (PX4 "
                         "predicts breaches from the braking distance)")
        else:
            continue
        fix.append((pname, need))
    if not short:
        return Finding("GF_ACTION", act, "ok", f"geofence action {name}; {where}, inside "
                       "GF_MAX_HOR_DIST / GF_MAX_VER_DIST (0 = off)", src)
    then = (f"so PX4 switches to {name} when the vehicle gets there" if blocked else
            f"so PX4 may switch to {name} near the fence")
    return Finding("GF_ACTION", act, "fail" if blocked else "warn",
                   f"geofence action {name}: {'; '.join(short)}, {then}", src, tuple(fix))
