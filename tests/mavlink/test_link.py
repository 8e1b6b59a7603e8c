"""The async link over real sockets and a pty: framing, identity, commands, rates, errors."""

from __future__ import annotations

import asyncio
import os
import random
import socket
import struct
from typing import Any

import pytest

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.commands import command_long
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target, discover
from quadinv_mav.mavlink.intervals import RateMeter, set_message_intervals
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.params import read_param
from quadinv_mav.mavlink.transport import StreamTransport, backoff_delays

pytestmark = pytest.mark.io


class FakeAutopilot:
    """A minimal PX4-like peer: heartbeats, ACKs commands, answers params, streams ATTITUDE."""

    def __init__(self, link: MavLink, *, ack: int | None = mavlink2.MAV_RESULT_ACCEPTED) -> None:
        self.link = link
        self.ack = ack
        self.commands: list[Any] = []
        self.t_ms = 0
        self.interval_us: dict[int, float] = {}
        link.add_listener(self._on)

    def heartbeat(self) -> None:
        self.link.send(self.link.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 1, 0, 3))

    def _on(self, m: Any) -> None:
        if m.get_type() == "COMMAND_LONG":
            self.commands.append(m)
            if m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
                self.interval_us[int(m.param1)] = m.param2
            if self.ack is not None:
                self.link.send(self.link.mav.command_ack_encode(m.command, self.ack))
        elif m.get_type() == "PARAM_REQUEST_READ" and m.param_id == "COM_RCL_EXCEPT":
            v = struct.unpack("<f", struct.pack("<i", 4))[0]
            self.link.send(self.link.mav.param_value_encode(
                b"COM_RCL_EXCEPT", v, mavlink2.MAV_PARAM_TYPE_INT32, 1, 0))

    def stream(self, n: int, hz: float) -> None:
        for _ in range(n):
            self.t_ms += round(1000 / hz)
            self.link.send(self.link.mav.attitude_encode(self.t_ms, 0, 0, 0, 0, 0, 0))


def _pair(port: int) -> tuple[MavLink, MavLink]:
    client = MavLink(f"udpin:127.0.0.1:{port}")
    vehicle = MavLink(f"udpout:127.0.0.1:{port}", sysid=1, compid=1, heartbeat_hz=0)
    return client, vehicle


async def test_client_heartbeat_identifies_an_onboard_controller_at_191(udp_port: int) -> None:
    client, vehicle = _pair(udp_port)
    async with client, vehicle:
        seen = vehicle.expect(lambda m: m.get_type() == "HEARTBEAT")
        vehicle.heartbeat()  # vehicle speaks first, so the udpin side learns where to reply
        # our own heartbeat loop sent one at startup (dropped: no peer yet); send one now
        await client.wait_for(lambda m: m.get_type() == "HEARTBEAT", 2.0)
        client.heartbeat()
        hb = await asyncio.wait_for(seen, 2.0)
    assert hb.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 191)
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 without MAVLINK20 in the environment


async def test_discovery_ignores_non_autopilot_heartbeats_and_finds_px4(udp_port: int) -> None:
    client, vehicle = _pair(udp_port)
    async with client, vehicle:
        gcs = MavLink(f"udpout:127.0.0.1:{client.spec.port}", sysid=255, compid=190,
                      heartbeat_hz=0)
        async with gcs:
            gcs.send(gcs.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS,
                                              mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            task = asyncio.create_task(discover(client, timeout_s=2.0))
            await asyncio.sleep(0.05)
            FakeAutopilot(vehicle).heartbeat()
            target = await task
    assert target == Target(1, 1, mavlink2.MAV_AUTOPILOT_PX4, mavlink2.MAV_TYPE_QUADROTOR)
    assert target.is_px4


async def test_discovery_timeout_says_what_was_heard(udp_port: int) -> None:
    client, vehicle = _pair(udp_port)
    async with client, vehicle:
        vehicle.send(vehicle.mav.attitude_encode(1, 0, 0, 0, 0, 0, 0))
        with pytest.raises(LinkError, match=r"no autopilot heartbeat.*heard only ATTITUDE"):
            await discover(client, timeout_s=0.3)


async def test_command_long_returns_the_ack_result(udp_port: int) -> None:
    client, vehicle = _pair(udp_port)
    async with client, vehicle:
        ap = FakeAutopilot(vehicle, ack=mavlink2.MAV_RESULT_TEMPORARILY_REJECTED)
        ap.heartbeat()
        target = await discover(client, timeout_s=2.0)
        ack = await command_long(client, target, mavlink2.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert ack.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    assert ap.commands[0].param2 == 6.0
    assert (ap.commands[0].get_srcSystem(), ap.commands[0].get_srcComponent()) == (1, 191)


async def test_command_without_ack_fails_after_its_retries(udp_port: int) -> None:
    client, vehicle = _pair(udp_port)
    async with client, vehicle:
        FakeAutopilot(vehicle, ack=None).heartbeat()
        target = await discover(client, timeout_s=2.0)
        with pytest.raises(LinkError, match=r"COMPONENT_ARM_DISARM: no COMMAND_ACK .* after 2"):
            await command_long(client, target, 400, 1, retries=2, resend_s=0.05)


async def test_px4_int32_parameter_is_decoded_from_its_bytes(udp_port: int) -> None:
    client, vehicle = _pair(udp_port)
    async with client, vehicle:
        ap = FakeAutopilot(vehicle)
        ap.heartbeat()
        target = await discover(client, timeout_s=2.0)
        assert await read_param(client, target, "COM_RCL_EXCEPT") == 4
        assert await read_param(client, target, "NO_SUCH", timeout_s=0.05, retries=1) is None


async def test_set_message_interval_reports_requested_and_achieved_rates(udp_port: int) -> None:
    client, vehicle = _pair(udp_port)
    async with client, vehicle:
        ap = FakeAutopilot(vehicle)
        ap.heartbeat()
        target = await discover(client, timeout_s=2.0)

        async def streamer() -> None:
            while True:
                ap.stream(5, 200.0)  # message clock: 5 ms steps = 200 Hz
                await asyncio.sleep(0.005)

        task = asyncio.create_task(streamer())
        try:
            rates = await set_message_intervals(client, target, {"ATTITUDE": 250.0},
                                                measure_s=0.5)
        finally:
            task.cancel()
    assert ap.interval_us[mavlink2.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(4000.0)
    assert rates[0].result == "ACCEPTED"
    assert rates[0].achieved_hz == pytest.approx(200.0, rel=1e-6)


def test_rate_meter_ignores_duplicates() -> None:
    mav = mavlink2.MAVLink(None)
    meter = RateMeter({"ATTITUDE"})
    for t in (0, 10, 10, 20, 30):
        msg = mav.attitude_encode(t, 0, 0, 0, 0, 0, 0)
        msg.pack(mav)
        meter(msg)
    assert meter.rate_hz("ATTITUDE") == pytest.approx(100.0)


async def test_second_bind_on_the_same_port_explains_eaddrinuse(udp_port: int) -> None:
    port = udp_port
    async with MavLink(f"udpin:127.0.0.1:{port}", heartbeat_hz=0):
        with pytest.raises(LinkError, match=r"already in use.*QGroundControl.*MAVROS.*quadinv-mav"):
            async with MavLink(f"udpin:127.0.0.1:{port}", heartbeat_hz=0):
                pass


async def test_the_port_is_free_again_as_soon_as_the_link_is_closed(udp_port: int) -> None:
    for _ in range(3):  # a second flight in the same process binds the same port at once
        async with MavLink(f"udpin:127.0.0.1:{udp_port}", heartbeat_hz=0):
            pass


async def test_parser_resynchronises_after_garbage(udp_port: int) -> None:
    async with MavLink(f"udpin:127.0.0.1:{udp_port}", heartbeat_hz=0) as client:
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        got = client.expect(lambda m: m.get_type() == "ATTITUDE")
        # garbage then a frame: the frame is found; a false magic costs the frame behind it
        # (pymavlink skips the whole claimed length), the next one is found again
        raw.sendto(b"\x00garbage" + mav.attitude_encode(7, 0.1, 0, 0, 0, 0, 0).pack(mav),
                   ("127.0.0.1", udp_port))
        first = await asyncio.wait_for(got, 2.0)
        got = client.expect(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms >= 9)
        raw.sendto(b"\xfd\x01" + mav.attitude_encode(8, 0, 0, 0, 0, 0, 0).pack(mav),
                   ("127.0.0.1", udp_port))
        for t in range(9, 12):
            raw.sendto(mav.attitude_encode(t, 0, 0, 0, 0, 0, 0).pack(mav), ("127.0.0.1", udp_port))
        await asyncio.wait_for(got, 2.0)
        raw.close()
    assert first.time_boot_ms == 7 and first.roll == pytest.approx(0.1)
    assert client.rx_bad >= 2


async def test_tcp_client_and_server_exchange_frames_and_tap_sees_both_directions(
        tcp_port: int) -> None:
    port = tcp_port
    seen: list[tuple[str, int]] = []
    server = MavLink(f"tcpin:127.0.0.1:{port}", sysid=1, compid=1, heartbeat_hz=0)
    client = MavLink(f"tcp:127.0.0.1:{port}", tap=lambda d, b: seen.append((d, len(b))),
                     heartbeat_hz=0)
    async with server, client:
        got = server.expect(lambda m: m.get_type() == "HEARTBEAT")
        client.heartbeat()
        await asyncio.wait_for(got, 2.0)
        back = client.expect(lambda m: m.get_type() == "ATTITUDE")
        server.send(server.mav.attitude_encode(3, 0, 0, 0, 0, 0, 0))
        assert (await asyncio.wait_for(back, 2.0)).time_boot_ms == 3
    assert ("out", 21) in seen and any(d == "in" for d, _ in seen)


async def test_a_failing_tap_is_dropped_and_costs_no_message_and_no_send(
        udp_port: int, caplog) -> None:
    calls: list[str] = []

    def broken_recorder(direction: str, frame: bytes) -> None:
        calls.append(direction)
        raise OSError(28, "No space left on device")

    client, vehicle = _pair(udp_port)
    client.taps.append(broken_recorder)
    async with client, vehicle:
        vehicle.heartbeat()
        hb = await client.wait_for(lambda m: m.get_type() == "HEARTBEAT", 2.0)  # still seen
        got = vehicle.expect(lambda m: m.get_type() == "ATTITUDE")
        client.send(client.mav.attitude_encode(7, 0, 0, 0, 0, 0, 0))  # still sent
        assert (await asyncio.wait_for(got, 2.0)).time_boot_ms == 7
    assert hb.get_srcSystem() == 1
    assert len(calls) == 1  # called once (its first frame, either way), then removed
    assert broken_recorder not in client.taps
    assert "link tap" in caplog.text and "removed" in caplog.text


async def test_tcp_connect_refused_is_a_clear_error(tcp_port: int) -> None:
    port = tcp_port
    with pytest.raises(LinkError, match=r"cannot connect.*is the autopilot or simulator running"):
        async with MavLink(f"tcp:127.0.0.1:{port}", heartbeat_hz=0):
            pass


async def test_serial_link_reads_frames_from_a_pty() -> None:
    master, slave = os.openpty()
    name = os.ttyname(slave)
    try:
        async with MavLink(f"serial://{name}:115200", heartbeat_hz=0) as link:
            mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
            got = link.expect(lambda m: m.get_type() == "ATTITUDE")
            os.write(master, mav.attitude_encode(42, 0, 0, 0, 0, 0, 0).pack(mav))
            assert (await asyncio.wait_for(got, 2.0)).time_boot_ms == 42
            link.heartbeat()
            await asyncio.sleep(0.05)
            out = os.read(master, 100)
        assert out[0] == 0xFD and out[5] == 1 and out[6] == 191  # magic, sysid, compid
    finally:
        os.close(master)
        os.close(slave)


def test_backoff_doubles_with_jitter_and_is_capped() -> None:
    gen = backoff_delays(0.25, 2.0, random.Random(1))
    delays = [next(gen) for _ in range(8)]
    nominal = [0.25, 0.5, 1.0, 2.0, 2.0, 2.0, 2.0, 2.0]
    for d, n in zip(delays, nominal, strict=True):
        assert 0.75 * n <= d <= 1.25 * n
    assert len(set(delays)) == len(delays)  # jittered, not lockstep retries


async def test_tcp_client_reconnects_after_the_server_drops_it(tcp_port: int) -> None:
    server = MavLink(f"tcpin:127.0.0.1:{tcp_port}", sysid=1, compid=1, heartbeat_hz=0)
    client = MavLink(f"tcp:127.0.0.1:{tcp_port}", heartbeat_hz=20)  # keeps sending
    async with server, client:
        await server.wait_for(lambda m: m.get_type() == "HEARTBEAT", 2.0)
        srv_tr = server.transport
        assert isinstance(srv_tr, StreamTransport) and srv_tr._tr is not None
        srv_tr._tr.close()  # the server drops the client
        await asyncio.sleep(0.05)
        # the client reconnects on its own (backoff from 0.25 s) and its heartbeats flow again
        await server.wait_for(lambda m: m.get_type() == "HEARTBEAT", 5.0)
        assert isinstance(client.transport, StreamTransport)
        assert client.transport.reconnects == 1
