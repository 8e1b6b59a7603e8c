"""Acks by command id, so a redelivered command (QoS 1) is answered again, never re-applied."""

from __future__ import annotations

import json
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

from quadinv_mav.mqtt.commands import CommandId


def _key(command_id: CommandId) -> str:
    return json.dumps(command_id)  # "1" and 1 are different ids


class AckLedger:
    """The last ``capacity`` ids with the fingerprint of their payload and the ack they got."""

    def __init__(self, capacity: int = 4096) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self._capacity = capacity
        self._entries: OrderedDict[str, tuple[bytes, Mapping[str, Any]]] = OrderedDict()

    def lookup(self, command_id: CommandId) -> tuple[bytes, Mapping[str, Any]] | None:
        return self._entries.get(_key(command_id))

    def record(self, command_id: CommandId, fingerprint: bytes, ack: Mapping[str, Any]) -> None:
        k = _key(command_id)
        self._entries[k] = (fingerprint, ack)
        self._entries.move_to_end(k)
        while len(self._entries) > self._capacity:
            self._entries.popitem(last=False)

    def __len__(self) -> int:
        return len(self._entries)
