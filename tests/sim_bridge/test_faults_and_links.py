"""Fault injection, both links, real-time clock, telemetry contents, and the `sim` CLI."""

from __future__ import annotations

import asyncio
import itertools
import math
import os
import signal
import socket
import subprocess
import sys
from typing import Any

import pytest
from simclient import LockstepClient, arm_offboard, mavlink, start

from quadinv_mav.config.spec import ConfigError
from sim_bridge import SimBridge, SimConfig

pytestmark = pytest.mark.io


async def _count(client: LockstepClient, msg_type: str, n_quanta: int) -> int:
    seen = 0
    for _ in range(n_quanta):
        client.last.pop(msg_type, None)
        await client.rates()
        seen += msg_type in client.last
    return seen


async def test_outgoing_loss_drops_telemetry_but_never_the_tick(lockstep) -> None:
    sim, client = lockstep
    assert (await client.command(511, 331, 4000)).result == 0
    await client.rates(n=2)
    sim.faults.loss = 0.5
    seen = await _count(client, "ODOMETRY", 400)  # every tick arrived, or rates() times out
    assert 120 < seen < 280
    assert sim.faults.dropped > 100


async def test_telemetry_dropout_window_silences_streams_then_recovers(lockstep) -> None:
    sim, client = lockstep
    assert (await client.command(511, 331, 4000)).result == 0
    await client.rates(n=2)
    sim.faults.telemetry_off_s = 0.4  # 100 quanta
    assert await _count(client, "ODOMETRY", 95) == 0
    await client.rates(n=10)
    assert await _count(client, "ODOMETRY", 20) == 20


async def test_latency_delays_telemetry_by_simulated_time(lockstep) -> None:
    sim, client = lockstep
    assert (await client.command(511, 331, 4000)).result == 0
    sim.faults.latency_ms = 40.0
    await client.rates(n=50)
    odo = client.last["ODOMETRY"]
    age_ms = client.time_ms - odo.time_usec / 1000.0
    assert 36.0 <= age_ms <= 44.0


def _spy_odometry_stamps(client: Any) -> list[int]:
    """time_usec of every ODOMETRY frame the client receives, in arrival order."""
    stamps: list[int] = []
    orig = client.datagram_received

    def spy(data: bytes, addr: object) -> None:
        for m in mavlink.MAVLink(None).parse_buffer(data) or []:
            if m.get_type() == "ODOMETRY":
                stamps.append(m.time_usec)
        orig(data, addr)

    client.datagram_received = spy
    return stamps


async def test_duplication_sends_frames_twice(lockstep) -> None:
    sim, client = lockstep
    assert (await client.command(511, 331, 4000)).result == 0
    await client.rates(n=2)
    sim.faults.duplication = 1.0
    stamps = _spy_odometry_stamps(client)
    await client.rates(n=20)
    assert len(stamps) == 40 and len(set(stamps)) == 20


async def test_reordering_swaps_neighbouring_frames(lockstep) -> None:
    sim, client = lockstep
    assert (await client.command(511, 331, 4000)).result == 0
    await client.rates(n=2)
    sim.faults.reordering = 0.5
    stamps = _spy_odometry_stamps(client)
    await client.rates(n=100)
    assert any(b < a for a, b in itertools.pairwise(stamps))


async def test_sensor_noise_affects_the_estimate_not_the_truth(lockstep) -> None:
    sim, client = lockstep
    assert (await client.command(511, 32, 4000)).result == 0
    sim.faults.noise_position_m = 0.2
    errs = []
    for _ in range(200):
        await client.rates()
        errs.append(client.last["LOCAL_POSITION_NED"].x - sim.truth.position_ned_m[0])
    std = math.sqrt(sum(e * e for e in errs) / len(errs))
    assert 0.14 < std < 0.26
    assert sim.truth.position_ned_m[0] == 0.0


async def test_fault_settings_are_validated_and_reachable_as_params(lockstep) -> None:
    sim, client = lockstep
    with pytest.raises(ConfigError, match="SIM_FI_LOSS"):
        sim.faults.loss = 1.5
    fut = client.expect("PARAM_VALUE", lambda m: m.param_id == "SIM_FI_LAT_MS")
    client.send(mavlink.MAVLink_param_set_message(1, 1, b"SIM_FI_LAT_MS", 25.0,
                                                   mavlink.MAV_PARAM_TYPE_REAL32))
    assert (await fut).param_value == pytest.approx(25.0)
    assert sim.faults.latency_ms == 25.0


async def test_lockstep_runs_are_deterministic() -> None:
    finals = []
    for _ in range(2):
        sim, client, tr = await start(px4_params=(("NAV_RCL_ACT", 0), ("SIM_GUST_STD", 1.0)))
        try:
            await arm_offboard(client)
            await client.position((2.0, -1.0, -3.0), n=500)
            finals.append(sim.truth)
        finally:
            await sim.aclose()
            tr.close()
    assert finals[0] == finals[1]


async def test_wind_pushes_a_hovering_vehicle_downwind(lockstep) -> None:
    sim, client = lockstep
    await arm_offboard(client)
    await client.position((0.0, 0.0, -3.0), n=250 * 3)
    sim.params.set("SIM_WIND_E", 5.0)
    await client.rates(thrust=sim.params["MPC_THR_HOVER"], n=250)
    assert sim.truth.velocity_ned_m_s[1] > 1.0


@pytest.mark.parametrize(("version", "child_frame"), [((1, 14, 3), 1), ((1, 13, 3), 12)])
async def test_odometry_velocity_frame_follows_the_px4_version(version, child_frame) -> None:
    sim, client, tr = await start(px4_version=version)
    try:
        await _fly_east_facing_east(client)
        lp = client.last["LOCAL_POSITION_NED"]
        od = client.last["ODOMETRY"]
        assert lp.vy > 1.0
        assert od.child_frame_id == child_frame and od.frame_id == 1
        if child_frame == 1:  # NED velocity
            assert (od.vx, od.vy) == pytest.approx((lp.vx, lp.vy), abs=0.05)
        else:  # body FRD, facing east: body x = east
            assert od.vx == pytest.approx(lp.vy, abs=0.05)
            assert abs(od.vy) < 0.1
    finally:
        await sim.aclose()
        tr.close()


async def _fly_east_facing_east(client: LockstepClient) -> None:
    for mid in (331, 32):
        assert (await client.command(511, mid, 4000)).result == 0
    await arm_offboard(client)
    await client.position((0.0, 0.0, -3.0), n=250 * 3)
    # fly east facing east (yaw 90 deg): body x velocity = NED east velocity
    ignore_xy_and_accel = 1 | 2 | 64 | 128 | 256
    for _ in range(250 * 5):
        client.tick.clear()
        client.send(mavlink.MAVLink_set_position_target_local_ned_message(
            client.time_ms, 1, 1, 1, ignore_xy_and_accel, 0, 0, -3.0, 0.0, 2.0, 0.0, 0, 0, 0,
            math.pi / 2, 0))
        await asyncio.wait_for(client.tick.wait(), 2.0)


async def test_global_position_is_around_the_configured_home() -> None:
    sim, client, tr = await start(home=(-33.9, 151.2, 30.0))
    try:
        fut = client.expect("HOME_POSITION")
        assert (await client.command(512, 242)).result == 0
        home = await fut
        assert (home.latitude, home.longitude, home.altitude) == (-339000000, 1512000000, 30000)
        await client.rates(n=20)
        gp = client.last["GLOBAL_POSITION_INT"]
        assert gp.lat == -339000000 and gp.alt == 30000 and gp.relative_alt == 0
    finally:
        await sim.aclose()
        tr.close()


async def test_takeoff_then_hold_then_rtl_land_and_auto_disarm(lockstep) -> None:
    sim, client = lockstep
    sim.params.set("RTL_RETURN_ALT", 6.0)
    await client.rates(n=10)
    assert (await client.command(400, 1)).result == 0
    assert (await client.command(22, *([math.nan] * 7))).result == 0
    await client.rates(n=250 * 6)
    assert sim.mode.name == "HOLD"  # takeoff completes into Hold, as PX4
    assert sim.truth.position_ned_m[2] == pytest.approx(-2.5, abs=0.15)  # MIS_TAKEOFF_ALT
    assert (await client.command(20)).result == 0  # RTL
    await client.rates(n=250 * 30)
    assert sim.landed and not sim.armed
    assert abs(sim.truth.position_ned_m[0]) < 0.3


async def test_both_links_answer_and_stream_at_once() -> None:
    loop = asyncio.get_running_loop()
    clients = [LockstepClient(), LockstepClient()]
    trs = []
    for c in clients:
        tr, _ = await loop.create_datagram_endpoint(lambda c=c: c, local_addr=("127.0.0.1", 0))
        trs.append(tr)
    ports = [tr.get_extra_info("sockname")[1] for tr in trs]
    cfg = SimConfig.from_vehicle_file("sih_quadx", instance=3, api_port=0, gcs_port=0,
                                      api_target=("127.0.0.1", ports[0]),
                                      gcs_target=("127.0.0.1", ports[1]))
    try:
        async with SimBridge(cfg) as sim:
            assert sim.sysid == 4
            clients[0].dst = ("127.0.0.1", sim.api_port)
            assert sim.gcs_port is not None
            clients[1].dst = ("127.0.0.1", sim.gcs_port)
            hb = [c.expect("HEARTBEAT") for c in clients]
            await asyncio.wait_for(asyncio.gather(*hb), 5.0)
            fut = clients[1].expect("COMMAND_ACK")
            clients[1].send(mavlink.MAVLink_command_long_message(4, 1, 512, 0, 148, 0, 0, 0,
                                                                 0, 0, 0))
            assert (await asyncio.wait_for(fut, 2.0)).result == 0
    finally:
        for tr in trs:
            tr.close()


async def test_realtime_clock_follows_the_wall_clock_times_speed() -> None:
    cfg = SimConfig.from_vehicle_file("sih_quadx", lockstep=False, speed=4.0, api_port=0,
                                      api_target=("127.0.0.1", 9), gcs_link=False)
    async with SimBridge(cfg) as sim:
        loop = asyncio.get_running_loop()
        t0, s0 = loop.time(), sim.time_s
        await asyncio.sleep(0.5)  # measuring the clock itself needs wall time
        rate = (sim.time_s - s0) / (loop.time() - t0)
    # never ahead of wall time x speed (one quantum of slack); behind only if the host starves it
    assert 0.5 < rate <= 4.0 + 0.004 / 0.5


def test_bad_config_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match="speed"):
        SimConfig.from_vehicle_file("sih_quadx", speed=-1.0)
    with pytest.raises(ConfigError, match="NOT_A_PARAM"):
        SimBridge(SimConfig.from_vehicle_file("sih_quadx", px4_params=(("NOT_A_PARAM", 1),)))
    with pytest.raises(ConfigError, match="MPC_THR_HOVER"):
        SimBridge(SimConfig.from_vehicle_file("sih_quadx", px4_params=(("MPC_THR_HOVER", 3.0),)))


@pytest.mark.slow
def test_sim_cli_prints_events_and_stops_cleanly_on_sigterm() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "sim_bridge", "--lockstep", "--no-gcs",
                             "--api-port", str(port), "--api-target", "127.0.0.1:9"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None
        line = ""
        for line in proc.stdout:
            if "ready" in line:
                break
        assert f"API udp {port}" in line
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
            c.settimeout(3.0)
            mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            c.sendto(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                     .pack(mav), ("127.0.0.1", port))
            for line in proc.stdout:
                if "Armed" in line:
                    break
        assert "[commander] Armed by external command" in line
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert "stopping" in out
        assert "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()


async def test_vehicle_parameters_are_reported_and_take_effect(lockstep) -> None:
    sim, client = lockstep
    assert sim.params["SIH_MASS"] == 1.0
    assert sim.params["SIH_L_ROLL"] == pytest.approx(0.2, abs=1e-3)
    await arm_offboard(client)
    hover = sim.params["MPC_THR_HOVER"]
    await client.position((0.0, 0.0, -3.0), n=250 * 5)
    sim.params.set("SIH_MASS", 1.3)  # 30 % heavier: hover thrust no longer holds altitude
    z0 = sim.truth.position_ned_m[2]
    await client.rates(thrust=hover, n=250)
    assert sim.truth.position_ned_m[2] - z0 > 0.5  # sinking
    with pytest.raises(ConfigError, match="SIH_MASS"):
        sim.params.set("SIH_MASS", 5.0)  # 4 x 5 N cannot lift 5 kg: refused, value kept
    assert sim.params["SIH_MASS"] == 1.3
    assert sim.autopilot.vehicle.mass_kg == 1.3


async def test_data_link_loss_triggers_nav_dll_act(lockstep) -> None:
    sim, client = lockstep
    sim.params.set("NAV_DLL_ACT", 3)  # Land
    sim.params.set("COM_DL_LOSS_T", 5)
    sim.params.set("COM_FAIL_ACT_T", 0.0)  # no Hold delay first (test_failsafe_links.py)
    client.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # a GCS is there
    await arm_offboard(client)
    await client.position((0.0, 0.0, -3.0), n=250 * 3)  # no more GCS heartbeats
    assert sim.mode.name == "OFFBOARD"  # about 4 s since the heartbeat: not yet
    await client.position((0.0, 0.0, -3.0), n=250 * 2)
    assert sim.mode.name == "LAND"
    assert sim.autopilot.commander.failsafe == "Data link lost"


async def test_telemetry_can_stream_at_the_physics_rate(lockstep) -> None:
    _, client = lockstep
    assert (await client.command(511, 31, 1000)).result == 0  # 1 kHz ATTITUDE_QUATERNION
    assert (await client.command(511, 31, 100)).result == 0  # faster than physics: clamped
    await client.rates(n=2)
    got: list[int] = []
    orig = client.datagram_received

    def spy(data: bytes, addr: object) -> None:
        for m in mavlink.MAVLink(None).parse_buffer(data) or []:
            if m.get_type() == "ATTITUDE_QUATERNION":
                got.append(m.time_boot_ms)
        orig(data, addr)

    client.datagram_received = spy  # type: ignore[method-assign]
    await client.rates(n=25)
    assert len(got) == 100 and len(set(got)) == 100  # 4 per 4 ms quantum, one per physics step
