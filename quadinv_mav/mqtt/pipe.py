"""Frames between a flight and its MQTT process: a 4-byte big-endian length, then a pickle.

Both ends are our own code (``adapter.MqttAdapter`` starts ``python -m
quadinv_mav.mqtt.worker`` and talks to it over its stdin and stdout), so pickle carries the
typed commands and settings as they are. Messages are tuples whose first item names them;
docs/MQTT.md ("Isolation") lists them.
"""

from __future__ import annotations

import asyncio
import pickle
import struct
from typing import Any

_LEN = struct.Struct(">I")
MAX_FRAME_BYTES = 1 << 24
"""A frame larger than this is a broken peer (a command is at most 64 KiB)."""


class PipeClosed(Exception):
    """The other end closed the pipe (or sent something that is not a frame)."""


def frame(message: tuple[Any, ...]) -> bytes:
    body = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    return _LEN.pack(len(body)) + body


async def read_frame(reader: asyncio.StreamReader) -> tuple[Any, ...]:
    try:
        head = await reader.readexactly(_LEN.size)
        (n,) = _LEN.unpack(head)
        if n > MAX_FRAME_BYTES:
            raise PipeClosed(f"frame of {n} bytes")
        message = pickle.loads(await reader.readexactly(n))
    except (asyncio.IncompleteReadError, ConnectionError) as exc:
        raise PipeClosed(str(exc)) from None
    if not isinstance(message, tuple) or not message:
        raise PipeClosed(f"not a message: {type(message).__name__}")
    return message
