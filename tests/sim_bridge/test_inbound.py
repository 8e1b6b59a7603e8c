"""The lockstep client's SET_ATTITUDE_TARGET fast path (sim_bridge/inbound.py) decodes as the
codec-based decoding it replaced, and a datagram it does not recognise takes the generic path."""

from __future__ import annotations

import math
import random
import struct
from typing import Any

import pytest

from quadinv_mav.mavlink.codec import Codec
from sim_bridge import SimBridge, SimConfig
from sim_bridge.autopilot import Setpoint
from sim_bridge.inbound import attitude_target, single_frame_payload

CODEC = Codec("common")


def _codec_reference(payload: bytes, sysid: int) -> Any:
    """The bridge's decoding before the fast path: codec.decode, then the type mask rules."""
    _, target, _, mask, q, rr, pr, yr, thrust = CODEC.decode(82, payload)
    if target not in (0, sysid):
        return None
    nan = math.nan
    if mask & 32 and len(payload) > 39:
        thrust = -struct.unpack("<3f", (payload[39:51] + bytes(12))[:12])[2]
    if mask & 64:
        thrust = nan
    isfinite = math.isfinite
    if not (isfinite(rr) and isfinite(pr) and isfinite(yr)) or (not isfinite(thrust)
                                                               and not mask & 64):
        return "SET_ATTITUDE_TARGET with non-finite values ignored"
    if mask & 128:
        rates = (nan if mask & 1 else rr, nan if mask & 2 else pr, nan if mask & 4 else yr)
        return Setpoint("rates", rates_frd=rates, thrust=thrust)
    n = math.sqrt(sum(c * c for c in q))
    if not n > 0.5 or not math.isfinite(n):
        return "SET_ATTITUDE_TARGET with an invalid quaternion ignored"
    return Setpoint("attitude", q_ned_frd=(q[0] / n, q[1] / n, q[2] / n, q[3] / n),
                    thrust=thrust, yaw_rate_rad_s=nan if mask & 4 else yr)


def _payloads(count: int) -> list[bytes]:
    rng = random.Random(11)
    specials = (0.0, -0.0, 1.0, 0.3, -2.5, math.nan, math.inf, -math.inf, 1e-30)

    def f() -> float:
        return rng.choice(specials) if rng.random() < 0.2 else rng.uniform(-3.0, 3.0)
    out = []
    for k in range(count):
        q = (f(), f(), f(), f()) if k % 3 else (0.9, 0.1, -0.2, 0.3)
        mask = rng.choice((0, 1, 4, 7, 32, 64, 128, 128 | 32, 128 | 64, 128 | 5, 255))
        full = struct.pack("<I4fffffBBB3f", k, *q, f(), f(), f(), f(),
                           rng.choice((0, 1, 1, 2)), 1, mask, f(), f(), f())
        cut = rng.choice((51, 51, 39, 40, 45, 20, 60))
        out.append((full + bytes(10))[:cut].rstrip(b"\x00") or b"\x00")
    return out


def test_attitude_target_decodes_as_the_codec_based_decoding() -> None:
    kinds = set()
    for p in _payloads(4000):
        got, want = attitude_target(p, 1), _codec_reference(p, 1)
        assert type(got) is type(want) and repr(got) == repr(want), p.hex()
        kinds.add(got.kind if isinstance(got, Setpoint) else type(got).__name__)
    assert kinds == {"NoneType", "str", "rates", "attitude"}


def test_thrust_body_replaces_thrust_only_when_the_extension_is_present() -> None:
    full = struct.pack("<I4fffffBBB3f", 0, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, 0.4, 1, 1,
                       128 | 32, 0.0, 0.0, -0.7)
    sp = attitude_target(full, 1)
    assert isinstance(sp, Setpoint) and sp.kind == "rates"
    assert sp.thrust == pytest.approx(0.7) and sp.rates_frd == pytest.approx((0.1, 0.2, 0.3))
    sp = attitude_target(full[:39], 1)
    assert isinstance(sp, Setpoint) and sp.thrust == pytest.approx(0.4)


async def test_a_setpoint_datagram_with_trailing_bytes_is_applied_as_the_fast_path_does() -> None:
    frame = CODEC.encode(82, [0, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], 0.25, -0.5, 0.125, 0.6],
                         seq=1, sysid=255, compid=190)
    payload = CODEC.parse_frame(frame).payload
    assert single_frame_payload(frame, 82, bytes((CODEC.spec(82).crc_extra,))) == payload
    assert single_frame_payload(frame + b"\x55", 82, bytes((CODEC.spec(82).crc_extra,))) is None
    setpoints = []
    for data in (frame, frame + b"\x55"):  # fast path, then the generic frame walk
        cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0,
                                          api_target=("127.0.0.1", 9), gcs_link=False)
        async with SimBridge(cfg) as sim:
            link = sim.links[0]
            sim._on_datagram(link, data, ("127.0.0.1", 9))
            assert link.rx_frames == 1 and sim.setpoints_received == 1 and sim.quanta == 1
            setpoints.append(sim.autopilot.setpoint)
    assert setpoints[0] == setpoints[1]
    assert setpoints[0].kind == "rates" and setpoints[0].rates_frd == (0.25, -0.5, 0.125)
