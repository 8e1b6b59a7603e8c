"""Target discovery: the first autopilot HEARTBEAT (optionally of one system) names the target."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.link import MavLink

_NOT_AUTOPILOT_TYPES = {
    mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_TYPE_GIMBAL,
    mavlink2.MAV_TYPE_CAMERA, mavlink2.MAV_TYPE_ADSB,
}


@dataclass(frozen=True)
class Target:
    """The autopilot we talk to: ids, HEARTBEAT autopilot and vehicle type."""

    sysid: int
    compid: int
    autopilot: int
    mav_type: int

    @property
    def is_px4(self) -> bool:
        return self.autopilot == mavlink2.MAV_AUTOPILOT_PX4


def is_autopilot_heartbeat(msg: Any, sysid: int | None = None) -> bool:
    return (msg.get_type() == "HEARTBEAT"
            and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID
            and msg.type not in _NOT_AUTOPILOT_TYPES
            and (sysid is None or msg.get_srcSystem() == sysid))


async def discover(link: MavLink, *, sysid: int | None = None, timeout_s: float = 10.0) -> Target:
    """Wait for an autopilot heartbeat; :class:`LinkError` with hints after ``timeout_s``."""
    for (s, _c), hb in list(link.heartbeats.items()):
        if is_autopilot_heartbeat(hb, sysid) and (sysid is None or s == sysid):
            return Target(hb.get_srcSystem(), hb.get_srcComponent(), hb.autopilot, hb.type)
    try:
        hb = await link.wait_for(lambda m: is_autopilot_heartbeat(m, sysid), timeout_s)
    except TimeoutError:
        heard = sorted(link.rx_count)
        what = f"heard only {', '.join(heard)}" if heard else "nothing was received"
        hint = ("check that the autopilot sends to this port" if link.spec.listens
                else "check the address, and that the autopilot listens there")
        who = f" of system {sysid}" if sysid is not None else ""
        raise LinkError(f"{link.spec}: no autopilot heartbeat{who} within {timeout_s:g} s "
                        f"({what}); {hint}") from None
    return Target(hb.get_srcSystem(), hb.get_srcComponent(), hb.autopilot, hb.type)
