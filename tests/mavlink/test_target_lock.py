"""The locked target (discovery.py, link.py, transport.py): two emulators on loopback sending to
one client port, as two SITL instances with the same client port would."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

import pytest

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.codec import Codec
from quadinv_mav.mavlink.commands import command_long
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target, discover
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.transport import UdpTransport
from sim_bridge import SimBridge, SimConfig

pytestmark = pytest.mark.io


async def _count(link: MavLink, n: int, pred: object) -> None:
    """Until ``n`` messages satisfying ``pred`` have been handled."""
    done = asyncio.get_running_loop().create_future()
    seen = [0]

    def on(m: object) -> None:
        if pred(m) and not done.done():  # type: ignore[operator]
            seen[0] += 1
            if seen[0] >= n:
                done.set_result(None)

    link.add_listener(on)
    try:
        await asyncio.wait_for(done, 5.0)
    finally:
        link.remove_listener(on)


@pytest.fixture
async def two_autopilots(udp_port: int) -> AsyncIterator[tuple[SimBridge, SimBridge]]:
    """Emulators instance 0 (sysid 1) and 1 (sysid 2), both sending to ``udp_port``."""
    sims = [SimBridge(SimConfig.from_vehicle_file(
        "sih_quadx", instance=i, api_port=0, api_target=("127.0.0.1", udp_port),
        gcs_link=False, lockstep=True)) for i in (0, 1)]
    for s in sims:
        await s.__aenter__()
    try:
        yield sims[0], sims[1]
    finally:
        for s in sims:
            await s.aclose()


async def test_a_second_autopilot_at_discovery_is_named_in_the_error(
        udp_port: int, two_autopilots: tuple[SimBridge, SimBridge]) -> None:
    a, b = two_autopilots
    async with MavLink(f"udpin://127.0.0.1:{udp_port}") as link:
        with pytest.raises(LinkError) as exc:
            await discover(link, timeout_s=3.0)
        assert link.locked is None
    text = str(exc.value)
    assert "2 autopilots answer: " in text and "pick one with --target-sysid" in text
    assert f"1/1 at 127.0.0.1:{a.api_port} (PX4)" in text
    assert f"2/1 at 127.0.0.1:{b.api_port} (PX4)" in text


async def test_target_sysid_picks_one_and_the_other_is_counted_and_ignored(
        udp_port: int, two_autopilots: tuple[SimBridge, SimBridge]) -> None:
    a, b = two_autopilots
    async with MavLink(f"udpin://127.0.0.1:{udp_port}") as link:
        target = await discover(link, sysid=2, timeout_s=3.0)
        assert target == Target(2, 1, mavlink2.MAV_AUTOPILOT_PX4, mavlink2.MAV_TYPE_QUADROTOR)
        assert link.locked == (2, 1, ("127.0.0.1", b.api_port))
        after: list[int] = []
        link.add_listener(lambda m: after.append(m.get_srcSystem()))
        a_frames = a.api.rx_frames if a.api else 0
        await _count(link, 30, lambda m: m.get_type() == "ATTITUDE")
        for _ in range(3):  # our commands go to the locked autopilot only
            ack = await command_long(link, target, mavlink2.MAV_CMD_REQUEST_MESSAGE, 148)
            assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
        assert set(after) == {2}
        tr = link.transport
        assert isinstance(tr, UdpTransport) and tr.foreign_datagrams > 0
        assert tr.peer == ("127.0.0.1", b.api_port)
        assert a.api is not None and a.api.rx_frames == a_frames


async def test_frames_of_other_ids_from_the_locked_address_are_counted_and_ignored(
        udp_port: int) -> None:
    """A router in front of several systems: one address, the lock also names the ids."""
    codec = Codec("common")
    client = MavLink(f"udpin://127.0.0.1:{udp_port}", heartbeat_hz=0)
    vehicle = MavLink(f"udpout://127.0.0.1:{udp_port}", sysid=1, compid=1, heartbeat_hz=0)
    hb = [mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 4, 3]
    async with client, vehicle:
        vehicle.send_values(0, hb)
        await discover(client, timeout_s=2.0, settle_s=0.0)
        got: list[tuple[int, int]] = []
        client.add_listener(lambda m: got.append((m.get_srcSystem(), m.get_srcComponent())))
        vehicle.send_bytes(codec.encode(0, hb, sysid=9, compid=1))   # another autopilot
        vehicle.send_bytes(codec.encode(30, [0, 0, 0, 0, 0, 0, 0], sysid=1, compid=42))
        fut = client.expect(lambda m: m.get_type() == "ATTITUDE")
        vehicle.send_values(30, [1, 0, 0, 0, 0, 0, 0])
        await asyncio.wait_for(fut, 2.0)
    source = client.locked[2] if client.locked else None
    assert got == [(1, 1)]
    assert client.rx_foreign == 2
    assert client.foreign == {(9, 1, source): 1, (1, 42, source): 1}
