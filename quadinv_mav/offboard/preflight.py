"""PX4 parameters that make an offboard flight fail safe in SITL or on a bench, explained.

``check_params(values)`` is pure: it takes the parameter values read from the autopilot
(None = not available) and returns one :class:`Finding` per parameter, with a verdict
(``ok``, ``warn``, ``fail``, ``unknown``), what it means and what to set.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.params import read_param

Verdict = Literal["ok", "warn", "fail", "unknown"]

PARAMS = ("COM_RCL_EXCEPT", "NAV_RCL_ACT", "NAV_DLL_ACT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT")

_OBL_ACTIONS = {0: "Position", 1: "Altitude", 2: "Stabilized/Manual", 3: "Return", 4: "Land",
                5: "Hold", 6: "Terminate", 7: "Disarm"}
# NAV_RCL_ACT / NAV_DLL_ACT (PX4 commander_params.c): 0 "Disabled" is gone from NAV_RCL_ACT
# since 1.14 (min 1); 4 was CASA Outback Challenge auto recovery; 6 was "Lockdown" before it
# became "Disarm".
_RCL_ACTIONS = {0: "disabled", 1: "Hold", 2: "Return", 3: "Land",
                4: "auto recovery (old PX4 only)", 5: "Terminate",
                6: "Disarm (Lockdown in old PX4)"}


@dataclass(frozen=True)
class Finding:
    name: str
    value: float | int | None
    verdict: Verdict
    explanation: str


def check_params(values: Mapping[str, float | int | None]) -> list[Finding]:
    out: list[Finding] = []
    rcl_exc = values.get("COM_RCL_EXCEPT")
    rcl_act = values.get("NAV_RCL_ACT")
    if rcl_exc is None:
        out.append(Finding("COM_RCL_EXCEPT", None, "unknown", "not reported by the autopilot"))
    elif int(rcl_exc) & 4 and int(rcl_exc) & 2:
        out.append(Finding("COM_RCL_EXCEPT", rcl_exc, "ok",
                           "offboard (4) and hold (2) are excepted from the RC-loss failsafe"))
    elif int(rcl_exc) & 4:
        out.append(Finding(
            "COM_RCL_EXCEPT", rcl_exc, "warn",
            "offboard (4) is excepted from RC loss, hold (2) is not: when this client holds "
            "on stale telemetry, PX4 without a radio turns Hold into its RC-loss action "
            "(NAV_RCL_ACT). Set COM_RCL_EXCEPT 6"))
    else:
        bad = rcl_act is not None and int(rcl_act) != 0
        out.append(Finding(
            "COM_RCL_EXCEPT", rcl_exc, "fail" if bad else "warn",
            "offboard is not excepted from RC loss: without a radio (SITL, bench) PX4 fails "
            "safe with 'Manual control lost' right after arming. Set COM_RCL_EXCEPT to include "
            "4 (offboard) and 2 (hold, used on stale telemetry): `param set COM_RCL_EXCEPT 6`"))
    if rcl_act is None:
        out.append(Finding("NAV_RCL_ACT", None, "unknown", "not reported by the autopilot"))
    else:
        act = _RCL_ACTIONS.get(int(rcl_act), str(rcl_act))
        exc_ok = rcl_exc is not None and int(rcl_exc) & 4
        verdict: Verdict = "ok" if int(rcl_act) == 0 or exc_ok else "fail"
        out.append(Finding("NAV_RCL_ACT", rcl_act, verdict,
                           f"RC-loss action {act}" + ("" if verdict == "ok" else
                           "; with no radio it triggers as soon as the vehicle arms: set "
                           "COM_RCL_EXCEPT 6 (NAV_RCL_ACT 0, disabled, exists only before "
                           "PX4 1.14)")))
    dll = values.get("NAV_DLL_ACT")
    if dll is None:
        out.append(Finding("NAV_DLL_ACT", None, "unknown", "not reported by the autopilot"))
    else:
        act = _RCL_ACTIONS.get(int(dll), str(dll))
        out.append(Finding(
            "NAV_DLL_ACT", dll, "ok" if int(dll) == 0 else "warn",
            f"data-link-loss action {act}: triggered when no GCS heartbeat arrives; this "
            "client's 1 Hz heartbeat (onboard controller) counts for PX4 only if it sees it "
            "on a GCS link" if int(dll) else "data-link-loss failsafe disabled (SITL default)"))
    loss_t = values.get("COM_OF_LOSS_T")
    if loss_t is None:
        out.append(Finding("COM_OF_LOSS_T", None, "unknown", "not reported by the autopilot"))
    else:
        v = float(loss_t)
        verdict = "ok" if 0.1 <= v <= 2.0 else "warn"
        out.append(Finding(
            "COM_OF_LOSS_T", loss_t, verdict,
            f"offboard setpoints lost for {v:g} s trigger COM_OBL_RC_ACT"
            + ("" if verdict == "ok" else
               "; below 0.1 s a single late packet fails safe, above 2 s a dead client "
                "keeps control too long (0.5-1 s is usual)")))
    obl = values.get("COM_OBL_RC_ACT")
    if obl is None:
        out.append(Finding("COM_OBL_RC_ACT", None, "unknown", "not reported by the autopilot"))
    else:
        name = _OBL_ACTIONS.get(int(obl), str(obl))
        verdict = "ok" if int(obl) in (0, 4, 5) else "warn"
        out.append(Finding(
            "COM_OBL_RC_ACT", obl, verdict,
            f"offboard-loss action {name}" + ("" if verdict == "ok" else
            ": without RC, Altitude/Stabilized need sticks, Terminate/Disarm drop the vehicle; "
            "prefer 0 Position, 4 Land or 5 Hold")))
    return out


async def read_preflight_params(link: MavLink, target: Target) -> dict[str, float | int | None]:
    return {name: await read_param(link, target, name) for name in PARAMS}
