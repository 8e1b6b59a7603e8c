"""The hot inbound path: a lockstep client's SET_ATTITUDE_TARGET, one per quantum.

Typed for mypyc and compiled by setup.py (quadinv_mav/native.py chooses the twin).
:func:`single_frame_payload` recognises the common datagram (exactly one unsigned MAVLink 2
frame of a given message with a good CRC) so that the bridge skips its generic frame walk;
anything else returns None and takes the generic path, which gives the same result for it.
:func:`attitude_target` turns a SET_ATTITUDE_TARGET payload into the autopilot's
:class:`~sim_bridge.autopilot.Setpoint` (PX4's semantics of the type mask, NED/FRD frames).
"""

from __future__ import annotations

import math
import struct
from typing import Any

from fastcrc import crc16

from quadinv_mav import native
from sim_bridge.autopilot import Setpoint

_MAGIC_V2 = 0xFD
_HEADER_V2_LEN = 10
_ATT_TARGET_LEN = 51
"""SET_ATTITUDE_TARGET's full payload with its extension thrust_body[3] (bytes)."""
_ATT_TARGET = struct.Struct("<I4fffffBBB3f").unpack
"""Wire order: time_boot_ms, q[4], body roll/pitch/yaw rate, thrust, target_system,
target_component, type_mask, thrust_body[3] (extension)."""
_ZEROS = bytes(_ATT_TARGET_LEN)
# Setpoint's fields are given positionally, the others as its very default objects (a
# NamedTuple built with keywords costs twice as much, once per quantum). ``Any`` keeps them
# Python objects in the compiled twin: an unboxed NaN, reboxed, is another object, and tuples
# of NaN compare equal only when their NaN is the same object.
_DEFAULT: Any = Setpoint._field_defaults
_NAN: Any = _DEFAULT["yaw_rad"]
_NAN3: Any = _DEFAULT["position_ned"]
_Q_IDENTITY: Any = _DEFAULT["q_ned_frd"]
_NO_CONTROLS: Any = _DEFAULT["controls"]


def single_frame_payload(data: bytes, msgid: int, crc_extra: bytes) -> bytes | None:
    """The payload (as received, zero-trimmed) when ``data`` is exactly one unsigned MAVLink 2
    frame of ``msgid`` whose CRC (seeded with ``crc_extra``) is good; None otherwise."""
    n = len(data)
    if n < _HEADER_V2_LEN + 2 or data[0] != _MAGIC_V2 or data[2] != 0:
        return None
    end = _HEADER_V2_LEN + data[1]
    if n != end + 2 or (data[7] | data[8] << 8 | data[9] << 16) != msgid:
        return None
    crc: int = crc16.mcrf4xx(data[1:end])
    crc = crc16.mcrf4xx(crc_extra, crc)
    if crc != (data[end] | data[end + 1] << 8):
        return None
    return data[_HEADER_V2_LEN:end]


def attitude_target(payload: bytes, sysid: int) -> Any:
    """SET_ATTITUDE_TARGET ``payload`` -> a Setpoint (``"rates"`` or ``"attitude"``), a str
    (why it is rejected: non-finite values, invalid quaternion), or None when it is addressed
    to another system than ``sysid`` (0 = broadcast)."""
    full = (payload + _ZEROS)[:_ATT_TARGET_LEN] if len(payload) < _ATT_TARGET_LEN \
        else payload[:_ATT_TARGET_LEN]
    (_, qw, qx, qy, qz, rr, pr, yr, thrust, target, _, mask, _, _, tbz) = _ATT_TARGET(full)
    if target != 0 and target != sysid:
        return None
    nan = math.nan
    if mask & 32 and len(payload) > 39:  # thrust_body given (PX4 >= 1.13): thrust = -z
        thrust = -tbz
    if mask & 64:
        thrust = nan
    if not (math.isfinite(rr) and math.isfinite(pr) and math.isfinite(yr)) or (
            not math.isfinite(thrust) and not mask & 64):
        return "SET_ATTITUDE_TARGET with non-finite values ignored"
    if mask & 128:
        rates = (nan if mask & 1 else rr, nan if mask & 2 else pr, nan if mask & 4 else yr)
        return Setpoint("rates", rates, _Q_IDENTITY, thrust, _NAN3, _NAN3, _NAN3, _NAN, _NAN,
                        _NO_CONTROLS)
    # the sum in order, as sum() adds: the same double as before and in both builds
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if not n > 0.5 or not math.isfinite(n):
        return "SET_ATTITUDE_TARGET with an invalid quaternion ignored"
    return Setpoint("attitude", _NAN3, (qw / n, qx / n, qy / n, qz / n), thrust, _NAN3, _NAN3,
                    _NAN3, _NAN, nan if mask & 4 else yr, _NO_CONTROLS)


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), ("single_frame_payload", "attitude_target"))
