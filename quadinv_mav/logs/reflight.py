"""Re-flight determinism: the offboard commands of two tlogs written by ``fly``, compared.

``command_stream(tlog)`` takes the setpoints a recorder logged as sent (link id 3:
SET_ATTITUDE_TARGET, SET_POSITION_TARGET_*, SET_ACTUATOR_CONTROL_TARGET; payload bytes as sent)
and marks the offboard mission: from the first setpoint after the ARM command
(COMMAND_LONG 400, p1 = 1) that differs from the one before it (the controller's first active
command; before it the client streams the same idle setpoint for a number of ticks that depends
on command round trips) to the last one before the client asks for another mode (DO_SET_MODE,
176, with main mode != OFFBOARD) or disarms. Setpoints are compared without their time field
(time_boot_ms / time_usec); ``same_times`` says whether the times agree as well.
``compare_streams(a, b)`` says whether those mission setpoints are identical (``identical``),
whether the setpoints both flights sent are (``prefix_identical``: the missions may end some
setpoints apart), and where they first differ.

In lockstep the controller sees the same simulated states, so its commands must be identical;
what happens after the hand-over (PX4 land, disarm) depends on command round trips and is
reported separately (``tail_a`` / ``tail_b``), not required to match.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadinv_mav.logs.tlog import LINK_OUTGOING
from quadinv_mav.logs.tlog_reader import TlogReader

SETPOINT_IDS = frozenset({82, 84, 86, 139})
COMMAND_LONG = 76
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
PX4_MAIN_MODE_OFFBOARD = 6.0


@dataclass(frozen=True)
class CommandStream:
    setpoints: tuple[tuple[int, bytes], ...]
    """(msgid, payload) of every setpoint sent, in order."""
    mission: tuple[int, int]
    """[start, end) indices of the offboard mission's setpoints in ``setpoints``."""

    def mission_setpoints(self) -> tuple[tuple[int, bytes], ...]:
        return self.setpoints[self.mission[0]:self.mission[1]]


def command_stream(source: str | Path | bytes) -> CommandStream:
    reader = TlogReader(source, decode={COMMAND_LONG})
    sps: list[tuple[int, bytes]] = []
    start = end = None
    for t, msgid, _sys, _comp, _seq, values, version, off in reader.records():
        if t & 3 != LINK_OUTGOING:
            continue
        if msgid in SETPOINT_IDS:
            head = 10 if version == 2 else 6
            frame = reader.frame(off)
            sig = 13 if version == 2 and frame[2] & 1 else 0
            sps.append((msgid, frame[head:len(frame) - 2 - sig]))
        elif msgid == COMMAND_LONG and values is not None:
            command, p1, p2 = values[2], values[4], values[5]
            if command == MAV_CMD_COMPONENT_ARM_DISARM and p1 == 1.0 and start is None:
                start = len(sps)
            elif start is not None and end is None and (
                    (command == MAV_CMD_DO_SET_MODE and p2 != PX4_MAIN_MODE_OFFBOARD)
                    or (command == MAV_CMD_COMPONENT_ARM_DISARM and p1 == 0.0)):
                end = len(sps)
    if start is None:
        start = 0
    stop = len(sps) if end is None else end
    while 0 < start < stop and _body(sps[start]) == _body(sps[start - 1]):
        start += 1
    return CommandStream(tuple(sps), (start, stop))


def _body(sp: tuple[int, bytes]) -> bytes:
    """A setpoint's payload without its leading time field (4 bytes; 8 for msgid 139)."""
    msgid, payload = sp
    return payload[8:] if msgid == 139 else payload[4:]


def compare_streams(a: CommandStream, b: CommandStream) -> dict[str, Any]:
    ma, mb = a.mission_setpoints(), b.mission_setpoints()
    first = next((i for i, (x, y) in enumerate(zip(ma, mb, strict=False))
                  if x[0] != y[0] or _body(x) != _body(y)), None)
    same_times = all(x == y for x, y in zip(ma, mb, strict=False))
    if first is None and len(ma) != len(mb):
        first = min(len(ma), len(mb))
    common = min(len(ma), len(mb))
    return {
        "identical": first is None and len(ma) > 0,
        "prefix_identical": common > 0 and (first is None or first == common),
        "mission_setpoints": [len(ma), len(mb)],
        "first_difference": first,
        "same_times": same_times,
        "mission_start": [a.mission[0], b.mission[0]],
        "tail_a": len(a.setpoints) - a.mission[1],
        "tail_b": len(b.setpoints) - b.mission[1],
        "total_setpoints": [len(a.setpoints), len(b.setpoints)],
    }
