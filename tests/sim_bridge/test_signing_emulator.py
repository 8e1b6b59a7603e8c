"""The emulator's MAVLink 2 signing (sim_bridge/signing_gate.py) with pymavlink's own signing
as the client (``mav.signing``, what ``mavutil.setup_signing`` sets up), in lockstep.

Ordering instead of waiting: the emulator handles datagrams one at a time in arrival order, so
when the answer to a signed request sent after a rejected frame has arrived, the rejected frame
was handled (and changed nothing) before it.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink
from simclient import LockstepClient, arm_offboard, start
from testkit import free_udp_port

from quadinv_mav.mavlink.commands import command_long
from quadinv_mav.mavlink.discovery import discover
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.signing import SigningKey, SigningState, now_timestamp
from sim_bridge import SimBridge, SimConfig

pytestmark = pytest.mark.io

KEY = SigningKey(bytes(range(100, 132)))
WRONG = SigningKey(bytes(range(1, 33)))


def sign_with(mav: Any, key: SigningKey, link_id: int = 0) -> None:
    """pymavlink's own signing on ``mav`` (as mavutil's ``setup_signing`` does)."""
    mav.signing.secret_key = key.secret
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = now_timestamp()


def raw(key: SigningKey | None) -> Any:
    """Another pymavlink sender with the client's ids: unsigned, or signed with ``key``."""
    m = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        sign_with(m, key, link_id=9)
    return m


async def param_roundtrip(client: LockstepClient, name: str = "MPC_THR_HOVER") -> Any:
    """A signed PARAM_REQUEST_READ and its answer: everything sent before it was handled."""
    fut = client.expect("PARAM_VALUE", lambda m: m.param_id == name)
    client.send(mavlink.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
    return await asyncio.wait_for(fut, 2.0)


def statustexts(client: LockstepClient) -> list[str]:
    return [m.text for m in client.log if m.get_type() == "STATUSTEXT"]


@pytest.fixture
async def signed() -> AsyncIterator[tuple[SimBridge, LockstepClient]]:
    """A --require-signing emulator and a pymavlink client signing with its key."""
    sim, client, tr = await start(signing_key=KEY, require_signing=True)
    sign_with(client.mav, KEY)
    try:
        yield sim, client
    finally:
        await sim.aclose()
        tr.close()


async def test_an_unsigned_or_wrongly_signed_command_changes_nothing(
        signed: tuple[SimBridge, LockstepClient]) -> None:
    sim, client = signed
    await client.rates(n=260)  # > 1 s of (signed) setpoints: arming would be allowed
    for mav in (raw(None), raw(WRONG)):
        assert client.transport is not None
        client.transport.sendto(mavlink.MAVLink_command_long_message(
            1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav), client.dst)
    await param_roundtrip(client)
    assert not sim.armed
    assert not [m for m in client.log if m.get_type() == "COMMAND_ACK"]
    assert sim.signing.rejected == {"unsigned": 1, "bad_signature": 1}
    texts = statustexts(client)
    assert "Signing: unsigned #1 255/190 COMMAND_LONG" in texts
    assert "Signing: bad sig #1 255/190 COMMAND_LONG" in texts
    # the same command signed with the key arms; pymavlink verified all the emulator sent
    ack = await client.command(400, 1)
    assert ack.result == 0 and sim.armed
    assert client.mav.signing.goodsig_count > 260 and client.mav.signing.badsig_count == 0


async def test_an_unsigned_or_wrongly_signed_setpoint_changes_nothing(
        signed: tuple[SimBridge, LockstepClient]) -> None:
    sim, client = signed
    await arm_offboard(client, thrust=0.3)
    await client.rates(thrust=0.3, n=50)
    ap = sim.autopilot
    before = (sim.time_s, sim.quanta, sim.setpoints_received, ap.setpoint, sim.truth)
    for mav in (raw(None), raw(WRONG)):
        assert client.transport is not None
        client.transport.sendto(mavlink.MAVLink_set_attitude_target_message(
            client.time_ms, 1, 1, 128, [0.0] * 4, 5.0, -5.0, 3.0, 1.0).pack(mav), client.dst)
    await param_roundtrip(client)  # armed: time stands still without (accepted) setpoints
    assert (sim.time_s, sim.quanta, sim.setpoints_received, ap.setpoint, sim.truth) == before
    assert sim.signing.rejected == {"unsigned": 1, "bad_signature": 1}
    await client.rates(thrust=0.3)  # a signed one grants its quantum
    assert sim.quanta == before[1] + 1 and sim.time_s > before[0]


async def test_a_replayed_signed_setpoint_is_rejected(
        signed: tuple[SimBridge, LockstepClient]) -> None:
    sim, client = signed
    await arm_offboard(client, thrust=0.3)
    frame = mavlink.MAVLink_set_attitude_target_message(
        client.time_ms, 1, 1, 128, [0.0] * 4, 0.0, 0.0, 0.0, 0.3).pack(client.mav)
    assert client.transport is not None
    client.tick.clear()
    client.transport.sendto(frame, client.dst)
    await asyncio.wait_for(client.tick.wait(), 2.0)
    quanta = sim.quanta
    client.transport.sendto(frame, client.dst)  # the same bytes again: an old timestamp
    await param_roundtrip(client)
    assert sim.quanta == quanta
    assert sim.signing.rejected == {"replay": 1}
    assert "Signing: replayed #1 255/190 SET_ATTITUDE_TARGET" in statustexts(client)


async def test_unsigned_heartbeat_and_radio_status_are_accepted_as_px4_does(
        signed: tuple[SimBridge, LockstepClient]) -> None:
    sim, client = signed
    m = raw(None)
    assert client.transport is not None
    client.transport.sendto(m.heartbeat_encode(6, 8, 0, 0, 4).pack(m), client.dst)
    client.transport.sendto(m.radio_status_encode(200, 190, 90, 0, 0, 0, 0).pack(m), client.dst)
    await param_roundtrip(client)
    assert sim.signing.rejected == {}
    assert sim.signing.accepted_unsigned == 2
    assert sim.autopilot.commander.last_gcs_heartbeat_s is not None


async def test_setup_signing_provisions_the_emulator_and_turning_it_off_needs_the_key() -> None:
    sim, client, tr = await start(require_signing=True)  # no key yet: PX4 accepts all
    try:
        await client.rates(n=5)
        assert client.mav.signing.sig_count == 0  # nothing signed yet
        m = raw(None)
        assert client.transport is not None
        client.transport.sendto(m.setup_signing_encode(1, 1, list(KEY.secret),
                                                       now_timestamp()).pack(m), client.dst)
        sign_with(client.mav, KEY)
        await param_roundtrip(client)
        assert sim.signing.active
        assert f"Signing: key {KEY.fingerprint} set" in statustexts(client)
        assert client.mav.signing.goodsig_count > 0
        # now an unsigned command is rejected, and so is an unsigned "disable signing"
        client.transport.sendto(mavlink.MAVLink_command_long_message(
            1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(m), client.dst)
        client.transport.sendto(m.setup_signing_encode(1, 1, [0] * 32, 0).pack(m), client.dst)
        await param_roundtrip(client)
        assert sim.signing.active and not sim.armed
        assert sim.signing.rejected == {"unsigned": 2}
        # a signed all-zero SETUP_SIGNING turns signing off
        client.send(client.mav.setup_signing_encode(1, 1, [0] * 32, 0))
        client.mav.signing.sign_outgoing = False
        client.mav.signing.secret_key = None
        await param_roundtrip(client)
        assert not sim.signing.active
    finally:
        await sim.aclose()
        tr.close()


async def test_optional_signing_accepts_unsigned_but_not_badly_signed_frames() -> None:
    sim, client, tr = await start(signing_key=KEY)  # a key, not required
    try:
        await client.rates(n=260)  # unsigned setpoints still fly
        m = raw(WRONG)
        assert client.transport is not None
        client.transport.sendto(mavlink.MAVLink_command_long_message(
            1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(m), client.dst)
        await param_roundtrip(client)
        assert not sim.armed and sim.signing.rejected == {"bad_signature": 1}
        assert (await client.command(400, 1)).result == 0  # unsigned, accepted
        assert sim.signing.accepted_unsigned > 260
    finally:
        await sim.aclose()
        tr.close()


async def test_our_link_provisions_the_emulator_with_setup_signing_and_then_signs() -> None:
    """MavLink.setup_signing: SETUP_SIGNING over the (still unsigned) link, then both sides sign
    and our link accepts only the emulator's signed frames."""
    udp_port = free_udp_port()
    cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0, gcs_link=False, lockstep=True,
                                      api_target=("127.0.0.1", udp_port), require_signing=True)
    async with SimBridge(cfg) as sim, MavLink(f"udpin://127.0.0.1:{udp_port}") as link:
        target = await discover(link, timeout_s=3.0, settle_s=0.0)
        assert not sim.signing.active
        fut = link.expect(lambda m: m.get_type() == "STATUSTEXT" and "Signing: key" in m.text)
        link.setup_signing(target.sysid, target.compid, SigningState(KEY))
        await asyncio.wait_for(fut, 2.0)
        ack = await command_long(link, target, mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
    assert ack.result == 0 and sim.signing.active
    assert sim.signing.accepted_signed > 0 and sim.signing.rejected == {}
    assert link.rx_rejected == {}
