"""PX4 commands of the offboard sequence: modes (DO_SET_MODE), arming, version, with clear errors.

Modes: custom_mode main/sub as PX4 (OFFBOARD 6/0, AUTO.LOITER "Hold" 4/3, AUTO.LAND 4/6).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from quadinv_mav.errors import FlightError
from quadinv_mav.mavlink.commands import command_long, result_name
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard.clock import LockstepClock, WallClock
from quadinv_mav.offboard.retry import RetryPolicy, armed_is, command_until, custom_mode_is
from quadinv_mav.offboard.telemetry import TelemetryTracker, px4_version

log = logging.getLogger(__name__)

MODES: dict[str, tuple[int, int]] = {
    "offboard": (6, 0), "hold": (4, 3), "land": (4, 6), "rtl": (4, 5), "position": (3, 0),
}
_CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def autopilot_said(tracker: TelemetryTracker | None) -> str:
    if tracker is None or not tracker.statustext:
        return ""
    return f"; the autopilot said: {' / '.join(tracker.statustext[-3:])}"


async def set_mode(link: MavLink, target: Target, mode: str,
                   tracker: TelemetryTracker | None = None, *,
                   clock: WallClock | LockstepClock | None = None,
                   policy: RetryPolicy | None = None,
                   on_sent: Callable[[], None] | None = None) -> Any:
    """DO_SET_MODE to a PX4 mode; :class:`FlightError` unless ACCEPTED. With ``clock`` and
    ``policy``: re-sent until the deadline, and a heartbeat in the mode counts as accepted
    (``offboard/retry.py``; returns None then)."""
    main, sub = MODES[mode]
    args = (_CUSTOM, main, sub)
    if clock is not None and policy is not None:
        out = await command_until(link, target, clock, policy, mavlink2.MAV_CMD_DO_SET_MODE,
                                  *args, heartbeat_done=custom_mode_is(main, sub),
                                  on_sent=on_sent)
        ack = out.ack
    else:
        ack = await command_long(link, target, mavlink2.MAV_CMD_DO_SET_MODE, *args)
        if on_sent is not None:
            on_sent()
    if ack is not None and ack.result != mavlink2.MAV_RESULT_ACCEPTED:
        hint = ""
        if mode == "offboard":
            hint = (" (PX4 needs a setpoint stream for more than 1 s before offboard, "
                    "and a valid local position)")
        raise FlightError(f"switch to {mode} refused: {result_name(ack.result)}{hint}"
                          f"{autopilot_said(tracker)}")
    return ack


async def arm(link: MavLink, target: Target, tracker: TelemetryTracker | None = None, *,
              clock: WallClock | LockstepClock | None = None,
              policy: RetryPolicy | None = None) -> None:
    """ARM; :class:`FlightError` when refused, :class:`LinkError` when nothing answered (with
    ``clock`` and ``policy``: until the deadline, a heartbeat showing armed is success)."""
    if clock is not None and policy is not None:
        ack = (await command_until(link, target, clock, policy,
                                   mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1,
                                   heartbeat_done=armed_is(True))).ack
    else:
        ack = await command_long(link, target, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    if ack is not None and ack.result != mavlink2.MAV_RESULT_ACCEPTED:
        raise FlightError(f"arming refused: {result_name(ack.result)}{autopilot_said(tracker)}")


async def disarm(link: MavLink, target: Target, *,
                 clock: WallClock | LockstepClock | None = None,
                 policy: RetryPolicy | None = None) -> bool:
    """DISARM: whether it was accepted (or, with ``clock`` and ``policy``, a heartbeat showed
    the vehicle disarmed)."""
    if clock is not None and policy is not None:
        ack = (await command_until(link, target, clock, policy,
                                   mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                   heartbeat_done=armed_is(False))).ack
    else:
        ack = await command_long(link, target, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    return ack is None or bool(ack.result == mavlink2.MAV_RESULT_ACCEPTED)


async def request_autopilot_version(link: MavLink, target: Target,
                                    timeout_s: float = 2.0) -> tuple[int, int, int] | None:
    """(major, minor, patch) from AUTOPILOT_VERSION, or None when it does not come."""
    fut = link.expect(lambda m: m.get_type() == "AUTOPILOT_VERSION"
                      and m.get_srcSystem() == target.sysid)
    try:
        await command_long(link, target, mavlink2.MAV_CMD_REQUEST_MESSAGE,
                           mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, retries=2)
    except Exception as exc:  # an old autopilot without REQUEST_MESSAGE
        log.info("REQUEST_MESSAGE(AUTOPILOT_VERSION): %s", exc)
    import asyncio
    try:
        async with asyncio.timeout(timeout_s):
            msg = await fut
    except TimeoutError:
        return None
    finally:
        fut.cancel()
    return px4_version(msg.flight_sw_version)


def check_actuator_output_supported(target: Target, version: tuple[int, int, int] | None) -> None:
    """SET_ACTUATOR_CONTROL_TARGET has no effect on PX4 >= 1.14: refuse with a clear message."""
    if target.is_px4 and version is not None and version[:2] >= (1, 14):
        v = ".".join(map(str, version))
        raise FlightError(
            f"--output actuators is not possible on PX4 {v}: since 1.14 PX4 ignores "
            "SET_ACTUATOR_CONTROL_TARGET (direct actuator control moved to the ROS 2 bridge). "
            "Use --output rates, or PX4 <= 1.13 (the bundled emulator: --px4-version 1.13.3).")
