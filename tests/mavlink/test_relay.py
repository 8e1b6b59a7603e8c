"""The recording relay forwards both ways unchanged and taps whole frames."""

from __future__ import annotations

import asyncio

import pytest

from quadinv_mav.mavlink.connection import parse_connection
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.relay import TapRelay, split_frames


def test_split_frames_cuts_back_to_back_frames_and_stops_at_garbage() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    a = mav.attitude_encode(1, 0, 0, 0, 0, 0, 0).pack(mav)
    b = mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav)
    assert split_frames(a + b) == [a, b]
    assert split_frames(a + b"\x00junk" + b) == [a]
    assert split_frames(a[:-1]) == []


@pytest.mark.io
async def test_relay_forwards_both_ways_and_taps_each_frame(udp_port: int) -> None:
    taps: list[tuple[str, int]] = []
    vehicle = MavLink(f"udpout://127.0.0.1:{udp_port}", sysid=1, compid=1, heartbeat_hz=0)
    relay = TapRelay(parse_connection(f"udpin://127.0.0.1:{udp_port}"),
                     lambda d, f: taps.append((d, f[7])))  # msgid low byte
    async with relay:
        client = MavLink(relay.client_url, sysid=1, compid=195, heartbeat_hz=0)
        async with vehicle, client:
            up = vehicle.expect(lambda m: m.get_type() == "HEARTBEAT")
            vehicle.heartbeat()  # the relay learns the vehicle's address (udpin)
            client.heartbeat()  # ... and the client's
            await asyncio.wait_for(up, 2.0)
            down = client.expect(lambda m: m.get_type() == "ATTITUDE")
            vehicle.send(vehicle.mav.attitude_encode(5, 0.2, 0, 0, 0, 0, 0))
            msg = await asyncio.wait_for(down, 2.0)
    assert msg.time_boot_ms == 5 and msg.get_srcComponent() == 1
    assert ("out", 0) in taps and ("in", 30) in taps  # HEARTBEAT up, ATTITUDE down
