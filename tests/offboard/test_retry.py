"""command_until (offboard/retry.py) against a scripted autopilot: what decides a command, how
often it is sent, and its errors (fast: no emulator; the flights are in
test_commands_under_faults.py)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.offboard.clock import WallClock
from quadinv_mav.offboard.retry import RetryPolicy, armed_is, command_until, custom_mode_is

ARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
TARGET = Target(sysid=1, compid=1, autopilot=mavlink2.MAV_AUTOPILOT_PX4, mav_type=2)
FAST = RetryPolicy(deadline_s=0.4, first_resend_s=0.05, max_resend_s=0.1)


class ScriptedLink:
    """A link whose autopilot answers the n-th send (0-based) with ``answer(n)``: a message
    to deliver, or None (lost)."""

    def __init__(self, answer: Callable[[int], Any | None]) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.answer = answer
        self.sent: list[Any] = []
        self._waiters: list[tuple[Callable[[Any], bool], asyncio.Future[Any]]] = []

    def expect(self, predicate: Callable[[Any], bool]) -> asyncio.Future[Any]:
        fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self._waiters.append((predicate, fut))
        return fut

    def send(self, msg: Any) -> None:
        self.sent.append(msg)
        reply = self.answer(len(self.sent) - 1)
        if reply is not None:
            asyncio.get_running_loop().call_soon(self._deliver, reply)

    def _deliver(self, msg: Any) -> None:
        for pred, fut in list(self._waiters):
            if not fut.done() and pred(msg):
                fut.set_result(msg)
                self._waiters.remove((pred, fut))


def _from_target(msg: Any) -> Any:
    msg._header = mavlink2.MAVLink_header(msg.id, srcSystem=1, srcComponent=1)
    return msg


def ack(result: int, command: int = ARM) -> Any:
    return _from_target(mavlink2.MAVLink_command_ack_message(command, result))


def heartbeat(armed: bool, main: int = 6, sub: int = 0) -> Any:
    base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
        mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return _from_target(mavlink2.MAVLink_heartbeat_message(
        2, mavlink2.MAV_AUTOPILOT_PX4, base, (main << 16) | (sub << 24), 4, 3))


async def _run(link: ScriptedLink, **kw: Any) -> Any:
    return await command_until(link, TARGET, WallClock(), FAST, ARM, 1,  # type: ignore[arg-type]
                               **kw)


async def test_a_lost_ack_is_re_sent_and_the_late_answer_decides() -> None:
    link = ScriptedLink(lambda n: ack(mavlink2.MAV_RESULT_ACCEPTED) if n == 2 else None)
    out = await _run(link)
    assert out.ack.result == mavlink2.MAV_RESULT_ACCEPTED and out.sends == 3
    assert [m.confirmation for m in link.sent] == [0, 1, 2]  # MAVLink's confirmation counter


async def test_a_heartbeat_showing_the_command_done_decides_when_every_ack_is_lost() -> None:
    link = ScriptedLink(lambda n: heartbeat(armed=n >= 1))
    out = await _run(link, heartbeat_done=armed_is(True))
    assert out.by_heartbeat and out.sends == 2  # the first heartbeat still showed disarmed


async def test_a_refusal_is_an_answer_and_ends_at_once() -> None:
    # PX4 refuses an arming or a mode with TEMPORARILY_REJECTED: no re-send delays its error
    link = ScriptedLink(lambda n: ack(mavlink2.MAV_RESULT_TEMPORARILY_REJECTED))
    out = await _run(link)
    assert out.ack.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED and out.sends == 1


async def test_in_progress_is_waited_out_without_a_re_send() -> None:
    replies = iter([ack(mavlink2.MAV_RESULT_IN_PROGRESS), ack(mavlink2.MAV_RESULT_ACCEPTED)])

    def answer(n: int) -> Any:
        if n == 0:
            first = next(replies)
            asyncio.get_running_loop().call_later(0.03, link._deliver, next(replies))
            return first
        return None
    link = ScriptedLink(answer)
    out = await _run(link)
    assert out.ack.result == mavlink2.MAV_RESULT_ACCEPTED and out.sends == 1


async def test_the_deadline_ends_it_with_an_error_naming_the_sends() -> None:
    link = ScriptedLink(lambda n: None)
    with pytest.raises(LinkError, match=r"COMPONENT_ARM_DISARM: no COMMAND_ACK from 1/1 and no "
                                        r"heartbeat showing it done within the 0.4 s deadline "
                                        r"\(5 sends\)"):
        await _run(link, heartbeat_done=armed_is(True))
    assert len(link.sent) == len(FAST.resend_waits()) == 5  # 0.05, 0.075, 0.1, 0.1, 0.075


async def test_an_ack_of_another_command_or_a_heartbeat_in_another_mode_decides_nothing(
        ) -> None:
    link = ScriptedLink(lambda n: (ack(mavlink2.MAV_RESULT_ACCEPTED, command=176)
                                   if n % 2 else heartbeat(True, main=4, sub=3)))
    with pytest.raises(LinkError):
        await _run(link, heartbeat_done=custom_mode_is(4, 6))  # asked for Land, it holds


def test_custom_mode_is_reads_px4s_main_and_sub_mode() -> None:
    assert custom_mode_is(4, 6)(heartbeat(True, 4, 6))
    assert not custom_mode_is(4, 6)(heartbeat(True, 4, 3))
    assert custom_mode_is(6, 0)(heartbeat(False, 6, 0))
    assert armed_is(False)(heartbeat(False)) and not armed_is(False)(heartbeat(True))
