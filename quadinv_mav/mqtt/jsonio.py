"""JSON for MQTT payloads: strict decoding of untrusted input, safe encoding of telemetry.

Decoding rejects what Python's ``json`` would otherwise accept but no other JSON parser does
(``NaN``, ``Infinity``), duplicate keys in an object (which one would count is parser-dependent),
payloads over a size limit, non-UTF-8 bytes and absurd nesting, always with a
:class:`PayloadError` whose message is fit for a rejection ack. Integers longer than 19 digits
become floats (JSON numbers have no size; ``1`` followed by 400 zeros is then ``inf``, which
the field checks reject as not finite, like ``1e999``), so no number can overflow later.
Encoding turns non-finite floats into ``null`` (a telemetry value that is NaN is "unknown",
not a crash).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from quadinv_mav.errors import QuadinvError

MAX_PAYLOAD_BYTES = 65536


class PayloadError(QuadinvError, ValueError):
    """An incoming payload is not acceptable JSON."""


def _reject_constant(name: str) -> Any:
    raise PayloadError(f"not finite JSON: {name} is not allowed")


_MAX_INT_DIGITS = 19
"""Longest integer kept as an int (2**63 has 19 digits); longer ones are parsed as floats."""


def _parse_int(text: str) -> int | float:
    digits = len(text) - (text[0] == "-")
    return int(text) if digits <= _MAX_INT_DIGITS else float(text)


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    doc = dict(pairs)
    if len(doc) != len(pairs):
        seen: set[str] = set()
        for key, _ in pairs:
            if key in seen:
                raise PayloadError(f"not acceptable JSON: duplicate key {key[:40]!r}")
            seen.add(key)
    return doc


def decode_json(payload: bytes | bytearray | str, *, max_bytes: int = MAX_PAYLOAD_BYTES) -> Any:
    """Decode one JSON document, or raise PayloadError saying why not."""
    if len(payload) > max_bytes:
        raise PayloadError(f"payload too large: {len(payload)} bytes > {max_bytes}")
    if isinstance(payload, bytes | bytearray):
        try:
            text = bytes(payload).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise PayloadError(f"not UTF-8 text (byte {exc.start})") from None
    else:
        text = payload
    if not text.strip():
        raise PayloadError("empty payload, expected a JSON object")
    try:
        return json.loads(text, parse_constant=_reject_constant, parse_int=_parse_int,
                          object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise PayloadError(f"not JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    except RecursionError:
        raise PayloadError("not acceptable JSON: nested too deeply") from None


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def encode_json(payload: Mapping[str, Any]) -> bytes:
    """Compact UTF-8 JSON; non-finite floats become null, tuples become arrays."""
    try:
        return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()
    except ValueError:
        return json.dumps(_finite(payload), separators=(",", ":"), allow_nan=False).encode()
