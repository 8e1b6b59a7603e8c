"""Live re-stream of a tlog's vehicle messages to a MAVLink endpoint, at the recorded pace or
``speed`` times faster (``quadinv-mav replay LOG --stream udpout:127.0.0.1:14550 --speed 4``).

"Vehicle messages": the raw frames (bytes unchanged, CRC-checked by the reader) of every source
except ground stations and onboard controllers (HEARTBEAT type GCS / ONBOARD_CONTROLLER, or
autopilot INVALID), and except frames a recorder logged as sent (link id 3, MAVProxy's and
TlogWriter's convention). Pacing follows the record timestamps: a jump back in time restarts
the pace from there, and a pause longer than ``max_pause_s`` (logging gaps) is cut to it.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable, Iterable

from quadinv_mav.logs.export import select_msgids
from quadinv_mav.logs.tlog import LINK_OUTGOING
from quadinv_mav.logs.tlog_reader import TlogReader

log = logging.getLogger(__name__)

MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8


def non_vehicle_sources(reader: TlogReader) -> set[tuple[int, int]]:
    """(sysid, compid) of sources that announce themselves as GCS / companion / no autopilot."""
    codec = reader.codec
    hb = codec.msgid("HEARTBEAT")
    names = codec.fieldnames(hb)
    i_type, i_ap = names.index("type"), names.index("autopilot")
    saved = reader.decode
    reader.decode = {hb}
    out: set[tuple[int, int]] = set()
    try:
        for _t, msgid, sysid, compid, _s, values, _v, _o in reader.records():
            if msgid == hb and values is not None and (
                    values[i_type] in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER)
                    or values[i_ap] == MAV_AUTOPILOT_INVALID):
                out.add((sysid, compid))
    finally:
        reader.decode = saved
    return out


async def restream_async(reader: TlogReader, url: str, *, speed: float = 1.0,
                         types: Iterable[str] | None = None,
                         nottypes: Iterable[str] | None = None,
                         max_pause_s: float = 5.0,
                         clock: Callable[[], float] = time.monotonic,
                         sleep: Callable[[float], Awaitable[None]] = asyncio.sleep) -> int:
    """Send the log's vehicle frames to ``url``; return how many were sent.

    ``clock`` (s) and ``sleep`` pace the frames (tests pass a simulated pair)."""
    from quadinv_mav.mavlink.connection import parse_connection
    from quadinv_mav.mavlink.transport import make_transport

    wanted = select_msgids(reader, list(types) if types else None,
                           list(nottypes) if nottypes else None)
    skip_sources = non_vehicle_sources(reader)
    transport = make_transport(parse_connection(url), lambda _b: None)
    await transport.open()
    reader.decode = None
    sent = 0
    try:
        wall0 = clock()
        log_t0: int | None = None
        last_t = 0
        for t, msgid, sysid, compid, _s, _values, _v, off in reader.records():
            if (t & 3) == LINK_OUTGOING or (sysid, compid) in skip_sources or msgid not in wanted:
                continue
            if log_t0 is None or t < last_t or (t - last_t) / 1e6 > max_pause_s:
                # start, a jump back in time, or a long pause: re-anchor the pace here
                gap = 0.0 if log_t0 is None or t < last_t else max_pause_s
                log_t0, wall0 = t, clock() + gap / speed
            last_t = t
            delay = wall0 + (t - log_t0) / 1e6 / speed - clock()
            if delay > 0.0005:
                await sleep(delay)
            transport.write(reader.frame(off))
            sent += 1
    finally:
        await transport.close()
    log.info("re-streamed %d frames to %s", sent, url)
    return sent


def restream(reader: TlogReader, url: str, *, speed: float = 1.0,
             types: Iterable[str] | None = None, nottypes: Iterable[str] | None = None) -> int:
    """Blocking wrapper of :func:`restream_async` for the CLI."""
    return asyncio.run(restream_async(reader, url, speed=speed, types=types, nottypes=nottypes))
