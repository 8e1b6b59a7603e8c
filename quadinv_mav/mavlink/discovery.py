"""Target discovery: the one autopilot on the link, then the link locked on it.

:func:`discover` waits for an autopilot HEARTBEAT (of system ``sysid`` when given), then keeps
listening for ``settle_s`` (a little more than PX4's 1 Hz heartbeat period) for other autopilots
(another system id, component id or source address). One autopilot: the link is locked on its
(sysid, compid, source address) (:meth:`MavLink.lock_target`) and it is the target. More than
one: :class:`LinkError` naming each of them, and ``--target-sysid`` to pick one (two with the
same system id from different addresses stay an error: nothing tells them apart).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.link import MavLink, describe_source

_NOT_AUTOPILOT_TYPES = {
    mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_TYPE_GIMBAL,
    mavlink2.MAV_TYPE_CAMERA, mavlink2.MAV_TYPE_ADSB,
}
SETTLE_S = 1.1
"""How long discovery listens after the first autopilot heartbeat for a second one (wall s):
one heartbeat period of PX4 (1 Hz on every link) and a margin."""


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


def _autopilots(link: MavLink, sysid: int | None) -> dict[tuple[int, int, Any], Any]:
    """(sysid, compid, source) -> newest heartbeat of every autopilot heard so far."""
    return {k: hb for k, hb in link.heartbeat_sources.items()
            if is_autopilot_heartbeat(hb, sysid)}


async def discover(link: MavLink, *, sysid: int | None = None, timeout_s: float = 10.0,
                   settle_s: float = SETTLE_S, lock: bool = True) -> Target:
    """The one autopilot on ``link`` (module docstring); :class:`LinkError` with hints after
    ``timeout_s`` without one, or naming them when several answer. ``lock=False`` leaves the
    link unlocked (a monitor that watches everything)."""
    if not _autopilots(link, sysid):
        try:
            await link.wait_for(lambda m: is_autopilot_heartbeat(m, sysid), timeout_s)
        except TimeoutError:
            heard = sorted(link.rx_count)
            what = f"heard only {', '.join(heard)}" if heard else "nothing was received"
            hint = ("check that the autopilot sends to this port" if link.spec.listens
                    else "check the address, and that the autopilot listens there")
            who = f" of system {sysid}" if sysid is not None else ""
            rejected = (f"; rejected by signing: {_counts(link.rx_rejected)} (is the key the "
                        "autopilot's?)" if link.rx_rejected else "")
            raise LinkError(f"{link.spec}: no autopilot heartbeat{who} within {timeout_s:g} s "
                            f"({what}){rejected}; {hint}") from None
    if settle_s > 0:
        await asyncio.sleep(settle_s)
    found = _autopilots(link, sysid)
    if len(found) > 1:
        names = " and ".join(describe_source(k) + f" ({_kind(hb)})" for k, hb in found.items())
        pick = ("pick one with --target-sysid" if sysid is None or
                len({k[0] for k in found}) > 1 else
                "they share system id and differ only by address: stop one, or give each its "
                "own MAV_SYS_ID")
        raise LinkError(f"{link.spec}: {len(found)} autopilots answer: {names}; {pick}")
    (key, hb), = found.items()
    if lock:
        link.lock_target(*key)
    return Target(hb.get_srcSystem(), hb.get_srcComponent(), hb.autopilot, hb.type)


def _kind(hb: Any) -> str:
    return "PX4" if hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4 else f"autopilot {hb.autopilot}"


def _counts(d: dict[str, int]) -> str:
    return ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in sorted(d.items()))
