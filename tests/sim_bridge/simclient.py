"""A raw pymavlink lockstep client for the emulator tests (asyncio datagram transport)."""

from __future__ import annotations

import asyncio
import os
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge import SimBridge, SimConfig


class LockstepClient(asyncio.DatagramProtocol):
    """Sends setpoints and waits for the tick acknowledgement; keeps the newest messages."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.last: dict[str, Any] = {}
        self.log: list[Any] = []
        self.tick = asyncio.Event()
        self.time_ms = 0
        self.transport: asyncio.DatagramTransport | None = None
        self.dst: tuple[str, int] = ("127.0.0.1", 0)
        self.waiters: list[tuple[str, Any, asyncio.Future[Any]]] = []

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Any) -> None:
        for m in self.mav.parse_buffer(data) or []:
            t = m.get_type()
            self.last[t] = m
            if t in ("COMMAND_ACK", "STATUSTEXT", "PARAM_VALUE", "HEARTBEAT",
                     "AUTOPILOT_VERSION", "HOME_POSITION", "PING", "TIMESYNC", "MISSION_COUNT"):
                self.log.append(m)
            for w in list(self.waiters):
                if w[0] == t and (w[1] is None or w[1](m)) and not w[2].done():
                    w[2].set_result(m)
                    self.waiters.remove(w)
            if t == "SYSTEM_TIME":
                self.time_ms = m.time_boot_ms
                self.tick.set()

    def send(self, msg: Any) -> None:
        assert self.transport is not None
        self.transport.sendto(msg.pack(self.mav), self.dst)

    def expect(self, msg_type: str, cond: Any = None) -> asyncio.Future[Any]:
        fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self.waiters.append((msg_type, cond, fut))
        return fut

    async def command(self, command: int, *params: float, wait_s: float = 2.0) -> Any:
        p = [*params, *([0.0] * (7 - len(params)))]
        fut = self.expect("COMMAND_ACK", lambda m: m.command == command)
        self.send(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p))
        return await asyncio.wait_for(fut, wait_s)

    async def rates(self, rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    thrust: float = 0.0, n: int = 1) -> None:
        """Send ``n`` attitude-rate setpoints, each waiting for its tick."""
        for _ in range(n):
            self.tick.clear()
            self.send(mavlink.MAVLink_set_attitude_target_message(
                self.time_ms, 1, 1, 128, [0.0, 0.0, 0.0, 0.0], *rates, thrust))
            await asyncio.wait_for(self.tick.wait(), 2.0)

    async def position(self, pos_ned: tuple[float, float, float], n: int = 1,
                       yaw: float = 0.0) -> None:
        for _ in range(n):
            self.tick.clear()
            self.send(mavlink.MAVLink_set_position_target_local_ned_message(
                self.time_ms, 1, 1, 1, 0b0000_1111_1111_1000 & ~0x400, *pos_ned, 0, 0, 0,
                0, 0, 0, yaw, 0))
            await asyncio.wait_for(self.tick.wait(), 2.0)


async def start(vehicle: str = "sih_quadx", **kwargs: Any) -> tuple[SimBridge, LockstepClient,
                                                                    asyncio.DatagramTransport]:
    loop = asyncio.get_running_loop()
    client = LockstepClient()
    tr, _ = await loop.create_datagram_endpoint(lambda: client, local_addr=("127.0.0.1", 0))
    port = tr.get_extra_info("sockname")[1]
    params = kwargs.pop("px4_params", (("NAV_RCL_ACT", 0),))
    cfg = SimConfig.from_vehicle_file(vehicle, api_port=0, api_target=("127.0.0.1", port),
                                      gcs_link=False, px4_params=params, **kwargs)
    sim = SimBridge(cfg)
    await sim.__aenter__()
    client.dst = ("127.0.0.1", sim.api_port)
    return sim, client, tr


async def arm_offboard(client: LockstepClient, thrust: float = 0.0) -> None:
    """Stream ~1 s of setpoints, arm, switch to offboard (one setpoint would do: PX4's
    offboardCheck.cpp; the stream settles the flight tests' figures as before)."""
    await client.rates(thrust=thrust, n=260)
    ack = await client.command(400, 1)
    assert ack.result == 0
    await client.rates(thrust=thrust)
    ack = await client.command(176, 1, 6, 0)
    assert ack.result == 0
