"""The emulator driven over real UDP by a raw pymavlink client, in lockstep (simulated time)."""

from __future__ import annotations

import asyncio
import math
import struct

import pytest
from simclient import arm_offboard, mavlink, start

pytestmark = pytest.mark.io


async def test_heartbeat_reports_px4_identity_and_standby(lockstep) -> None:
    _sim, client = lockstep
    await client.rates(n=5)  # any setpoint advances time; idle time also does while disarmed
    hb = client.expect("HEARTBEAT")
    await client.rates(n=260)
    m = await hb
    assert (m.type, m.autopilot, m.mavlink_version) == (2, 12, 3)
    assert m.get_srcSystem() == 1 and m.get_srcComponent() == 1
    assert m.system_status == 3 and not m.base_mode & 128
    assert m.custom_mode == 4 << 16 | 3 << 24  # AUTO.LOITER (Hold)


async def test_each_setpoint_grants_one_quantum_and_is_acknowledged(lockstep) -> None:
    sim, client = lockstep
    await client.rates(n=1)
    assert (await client.command(400, 1)).result == 0  # armed: no idle self-advance
    await client.rates(n=1)
    t0 = client.time_ms
    await client.rates(n=25)
    assert client.time_ms - t0 == 100  # 25 x 4 ms
    assert sim.time_s * 1000 == pytest.approx(client.time_ms)


async def test_arm_offboard_and_climb_on_rate_setpoints(lockstep) -> None:
    sim, client = lockstep
    await arm_offboard(client)
    assert sim.armed and sim.mode.name == "OFFBOARD"
    hb = client.last["HEARTBEAT"]
    assert hb.base_mode & 128 and hb.custom_mode == 6 << 16 and hb.system_status == 4
    await client.rates(thrust=0.7, n=250)  # 1 s at 0.7 > hover 0.49
    z = sim.truth.position_ned_m[2]
    assert z < -1.0
    lp = client.last["LOCAL_POSITION_NED"]
    assert lp.z == pytest.approx(sim.truth.position_ned_m[2], abs=0.1)


async def test_hover_at_mpc_thr_hover_holds_altitude_within_5_cm(lockstep) -> None:
    sim, client = lockstep
    hover = sim.params["MPC_THR_HOVER"]
    assert hover == pytest.approx(9.81 / 20.0, abs=1e-3)
    await arm_offboard(client)
    # climb off the ground with position setpoints, then hand over to open-loop hover thrust
    await client.position((0.0, 0.0, -3.0), n=250 * 8)
    z0 = sim.truth.position_ned_m[2]
    assert z0 == pytest.approx(-3.0, abs=0.05)
    zs = []
    for _ in range(250 * 10):
        await client.rates(thrust=hover)
        zs.append(sim.truth.position_ned_m[2])
    assert max(abs(z - z0) for z in zs) < 0.05


async def test_hold_mode_holds_altitude_within_5_cm(lockstep) -> None:
    sim, client = lockstep
    await arm_offboard(client)
    await client.position((0.0, 0.0, -4.0), n=250 * 6)
    ack = await client.command(176, 1, 4, 3)  # Hold
    assert ack.result == 0
    await client.rates(n=250 * 3)  # settle
    z0 = sim.truth.position_ned_m[2]
    zs = []
    for _ in range(250 * 10):
        await client.rates()
        zs.append(sim.truth.position_ned_m[2])
    assert max(abs(z - z0) for z in zs) < 0.05
    assert z0 == pytest.approx(-4.0, abs=0.15)


async def test_setpoint_loss_triggers_the_configured_failsafe(lockstep) -> None:
    sim, client = lockstep
    sim.params.set("COM_OBL_RC_ACT", 4)  # Land
    await arm_offboard(client)
    await client.position((0.0, 0.0, -3.0), n=250 * 4)
    # incoming loss: setpoints still grant time but are not proof of life
    sim.faults.in_loss = 1.0
    text = client.expect("STATUSTEXT", lambda m: "Failsafe activated" in m.text)
    await client.rates(n=int(250 * 1.2))
    assert (await asyncio.wait_for(text, 2.0)).text == "Failsafe activated"
    assert sim.mode.name == "LAND"
    assert sim.autopilot.commander.failsafe == "Offboard signal lost"
    sim.faults.in_loss = 0.0
    await client.rates()  # setpoints are proof of life again: back in Offboard, as PX4
    assert sim.mode.name == "OFFBOARD"
    await client.rates(n=250 * 10)  # zero thrust: it falls, lands, disarms
    assert sim.landed and not sim.armed  # landed, then COM_DISARM_LAND


async def test_commands_are_acknowledged_idempotently_and_unknown_are_unsupported(lockstep) -> None:
    sim, client = lockstep
    await client.rates(n=260)
    assert (await client.command(400, 1)).result == 0
    assert (await client.command(400, 1)).result == 0  # a re-send: still accepted
    assert sim.armed
    assert (await client.command(31000, 1)).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert (await client.command(400, 0)).result == 0
    assert not sim.armed


async def test_disarm_in_air_needs_force(lockstep) -> None:
    sim, client = lockstep
    await arm_offboard(client)
    await client.position((0.0, 0.0, -2.0), n=250 * 4)
    assert (await client.command(400, 0)).result == mavlink.MAV_RESULT_DENIED
    assert sim.armed
    assert (await client.command(400, 0, 21196)).result == 0
    assert not sim.armed


async def test_int32_parameters_use_px4_bytewise_encoding(lockstep) -> None:
    sim, client = lockstep
    await client.rates(n=5)
    fut = client.expect("PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT")
    client.send(mavlink.MAVLink_param_request_read_message(1, 1, b"COM_OBL_RC_ACT", -1))
    m = await fut
    assert m.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 0
    wire = struct.unpack("<f", struct.pack("<i", 2))[0]  # int 2 travels as 2.8e-45
    fut = client.expect("PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT")
    client.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", wire,
                                                   mavlink.MAV_PARAM_TYPE_INT32))
    echo = await fut
    assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 2
    assert sim.params["COM_OBL_RC_ACT"] == 2


async def test_out_of_range_param_set_is_rejected_and_echoes_old_value(lockstep) -> None:
    sim, client = lockstep
    fut = client.expect("PARAM_VALUE", lambda m: m.param_id == "COM_OF_LOSS_T")
    client.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 99.0,
                                                   mavlink.MAV_PARAM_TYPE_REAL32))
    m = await fut
    assert m.param_value == pytest.approx(1.0)
    assert sim.params["COM_OF_LOSS_T"] == 1.0


async def test_param_list_is_complete_and_indexed(lockstep) -> None:
    sim, client = lockstep
    n = len(sim.params)
    done = client.expect("PARAM_VALUE", lambda m: m.param_index == n - 1)
    client.send(mavlink.MAVLink_param_request_list_message(1, 1))
    await done
    got = {m.param_index for m in client.log if m.get_type() == "PARAM_VALUE"}
    assert got == set(range(n))


async def test_autopilot_version_reports_configured_px4_version() -> None:
    sim, client, tr = await start(px4_version=(1, 13, 3))
    try:
        fut = client.expect("AUTOPILOT_VERSION")
        ack = await client.command(512, 148)
        assert ack.result == 0
        m = await fut
        assert m.flight_sw_version >> 8 == (1 << 16 | 13 << 8 | 3)
    finally:
        await sim.aclose()
        tr.close()


async def test_set_message_interval_changes_the_stream_rate(lockstep) -> None:
    _sim, client = lockstep
    assert (await client.command(511, 331, 4000)).result == 0  # ODOMETRY at 250 Hz
    await client.rates(n=1)
    count = 0
    for _ in range(50):
        client.last.pop("ODOMETRY", None)
        await client.rates()
        count += "ODOMETRY" in client.last
    assert count == 50


async def test_actuator_control_target_is_ignored_on_px4_1_14(lockstep) -> None:
    sim, client = lockstep
    text = client.expect("STATUSTEXT", lambda m: "SET_ACTUATOR_CONTROL_TARGET" in m.text)
    client.send(mavlink.MAVLink_set_actuator_control_target_message(0, 0, 1, 1,
                                                                    [0, 0, 0, 0.6, 0, 0, 0, 0]))
    assert "ignored" in (await text).text
    assert sim.autopilot.setpoint is None


async def test_actuator_controls_fly_on_px4_1_13() -> None:
    sim, client, tr = await start(px4_version=(1, 13, 3))
    try:
        def act(thrust: float) -> None:
            client.tick.clear()
            client.send(mavlink.MAVLink_set_actuator_control_target_message(
                0, 0, 1, 1, [0, 0, 0, thrust, 0, 0, 0, 0]))
        for _ in range(260):
            act(0.0)
            await client.tick.wait()
        assert (await client.command(400, 1)).result == 0
        assert (await client.command(176, 1, 6, 0)).result == 0
        for _ in range(250):
            act(0.7)
            await client.tick.wait()
        assert sim.truth.position_ned_m[2] < -0.5
        assert sim.autopilot.motor_cmd == pytest.approx((0.7,) * 4)
    finally:
        await sim.aclose()
        tr.close()


async def test_paper_case3_disturbance_shakes_the_collective_force(lockstep) -> None:
    sim, client = lockstep
    await arm_offboard(client)
    await client.position((0.0, 0.0, -3.0), n=250 * 6)
    sim.params.set("SIM_DIST_CASE", 3)
    zs = []
    for _ in range(250 * 4):
        await client.rates(thrust=sim.params["MPC_THR_HOVER"])
        zs.append(sim.truth.position_ned_m[2])
    # 1 N at 5 rad/s on 1 kg: about 1/25 m amplitude of oscillation on top of any drift
    detrended = [z - zs[0] for z in zs]
    assert 0.01 < max(detrended) - min(detrended) < 0.5


async def test_garbage_datagrams_do_not_break_the_link(lockstep) -> None:
    sim, client = lockstep
    assert client.transport is not None
    client.transport.sendto(b"\xfd\x09garbage\x00\xff" * 20, client.dst)
    client.transport.sendto(b"", client.dst)
    await client.rates(n=3)
    assert math.isfinite(sim.truth.position_ned_m[2])


async def test_attitude_setpoints_tilt_the_vehicle(lockstep) -> None:
    sim, client = lockstep
    await arm_offboard(client)
    await client.position((0.0, 0.0, -5.0), n=250 * 4)
    q_sp = (math.cos(0.1), math.sin(0.1), 0.0, 0.0)  # 0.2 rad roll
    for _ in range(250):
        client.tick.clear()
        client.send(mavlink.MAVLink_set_attitude_target_message(
            client.time_ms, 1, 1, 0b0000_0111, list(q_sp), 0, 0, 0, 0.5))
        await client.tick.wait()
    roll = sim.autopilot.euler()[0]
    assert roll == pytest.approx(0.2, abs=0.02)


async def test_thrust_body_extension_sets_the_collective_thrust(lockstep) -> None:
    sim, client = lockstep
    await arm_offboard(client)
    msg = mavlink.MAVLink_set_attitude_target_message(client.time_ms, 1, 1, 128 | 32,
                                                      [0.0] * 4, 0, 0, 0, 0.0)
    frame = bytearray(msg.pack(client.mav))
    # append thrust_body = (0, 0, -0.7) (normalized, body FRD) as the payload extension
    plen = frame[1]
    payload = bytes(frame[10:10 + plen]).ljust(39, b"\0") + struct.pack("<3f", 0.0, 0.0, -0.7)
    from quadinv_mav.mavlink.codec import Codec
    codec = Codec("common")
    raw = codec.frame(82, payload, sysid=255, compid=190)
    for _ in range(250):
        client.tick.clear()
        assert client.transport is not None
        client.transport.sendto(raw, client.dst)
        await client.tick.wait()
    assert sim.autopilot.thrust_sp == pytest.approx(0.7)
    assert sim.truth.position_ned_m[2] < -0.5


async def test_global_position_setpoints_fly_to_a_lat_lon_alt() -> None:
    sim, client, tr = await start()
    try:
        await arm_offboard(client)
        lat0, lon0, _alt0 = sim.config.home
        north = 3.0
        lat = round((lat0 + math.degrees(north / 6371000.0)) * 1e7)
        for _ in range(250 * 8):
            client.tick.clear()
            client.send(mavlink.MAVLink_set_position_target_global_int_message(
                client.time_ms, 1, 1, 6, 0b0000_1111_1111_1000, lat, round(lon0 * 1e7),
                4.0, 0, 0, 0, 0, 0, 0, 0, 0))  # frame 6: GLOBAL_RELATIVE_ALT_INT
            await client.tick.wait()
        x, y, z = sim.truth.position_ned_m
        assert x == pytest.approx(north, abs=0.3) and abs(y) < 0.3
        assert z == pytest.approx(-4.0, abs=0.3)
    finally:
        await sim.aclose()
        tr.close()


async def test_paper_vehicle_takes_off_and_holds_position() -> None:
    sim, client, tr = await start("paper")
    try:
        assert sim.params["MC_ROLLRATE_P"] == 10.0  # from configs/vehicles/paper.toml
        await arm_offboard(client)
        await client.position((1.0, 0.5, -3.0), n=250 * 15)
        x, y, z = sim.truth.position_ned_m
        assert (x, y, z) == pytest.approx((1.0, 0.5, -3.0), abs=0.15)
    finally:
        await sim.aclose()
        tr.close()


async def test_system_time_stream_cannot_be_enabled_in_lockstep(lockstep) -> None:
    _, client = lockstep
    assert (await client.command(511, 2, 1e5)).result == mavlink.MAV_RESULT_DENIED


async def test_non_finite_setpoints_are_ignored_with_one_warning(lockstep) -> None:
    sim, client = lockstep
    await arm_offboard(client, thrust=0.0)
    before = sim.autopilot.setpoint
    texts = []
    for _ in range(50):
        client.tick.clear()
        client.send(mavlink.MAVLink_set_attitude_target_message(
            client.time_ms, 1, 1, 128, [0.0] * 4, float("nan"), 0.0, 0.0, 0.5))
        await client.tick.wait()  # time still advances: the setpoint is proof of life
        texts += [m for m in client.log if m.get_type() == "STATUSTEXT" and "non-finite" in m.text]
        client.log.clear()
    assert len(texts) == 1
    assert sim.autopilot.setpoint == before
    assert math.isfinite(sim.truth.position_ned_m[2])
