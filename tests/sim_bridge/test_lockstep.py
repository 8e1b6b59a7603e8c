"""Lockstep time (sim_bridge/lockstep.py): datagrams out, and pipelined lockstep (`--pipeline`).

Pipelined, the next quantum is computed while the client computes. The contract: every
setpoint (and command) takes effect exactly one quantum later than in strict lockstep, and
nothing else changes. So a pipelined flight equals, bit for bit, a strict flight whose client
sent one more setpoint before its first command.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink
from simclient import LockstepClient, start

from quadinv_mav.config.spec import ConfigError
from sim_bridge import SimConfig
from sim_bridge.lockstep import MAX_DATAGRAM, flush_link
from sim_bridge.physics import TruthState

pytestmark = pytest.mark.io

_FLIGHT_QUANTA = 500


def _flight_setpoint(k: int, hover: float) -> tuple[tuple[float, float, float], float]:
    """An open-loop, ever-changing body-rate + thrust sequence (so any shift shows)."""
    rates = (0.4 * math.sin(k / 17.0), 0.3 * math.sin(k / 29.0), 0.2 * math.cos(k / 41.0))
    return rates, hover + 0.15 + 0.1 * math.sin(k / 23.0)


async def _fly(pipeline: bool) -> tuple[TruthState, LockstepClient, list[int]]:
    sim, client, tr = await start(lockstep_pipeline=pipeline,
                                  px4_params=(("NAV_RCL_ACT", 0), ("SIM_FI_NOISE_P", 0.01)))
    odom_us: list[int] = []
    try:
        client.send(mavlink.MAVLink_command_long_message(1, 1, 511, 0, 331, 4000, 0, 0, 0, 0, 0))
        # the strict client grants one quantum more before its first command (see module doc)
        await client.rates(n=261 if not pipeline else 260)
        assert (await client.command(400, 1)).result == 0
        await client.rates()
        assert (await client.command(176, 1, 6, 0)).result == 0
        hover = sim.params["MPC_THR_HOVER"]
        for k in range(_FLIGHT_QUANTA):
            rates, thrust = _flight_setpoint(k, hover)
            await client.rates(rates, thrust)
            odom_us.append(client.last["ODOMETRY"].time_usec)
        return sim.truth, client, odom_us
    finally:
        await sim.aclose()
        tr.close()


async def test_pipelined_lockstep_applies_every_setpoint_one_quantum_later() -> None:
    strict, c_strict, odom_strict = await _fly(pipeline=False)
    piped, c_piped, odom_piped = await _fly(pipeline=True)
    # the vehicle really flew (climbing, turning), and both runs are the same flight
    assert strict.position_ned_m[2] < -0.5
    assert strict.omega_frd_rad_s != (0.0, 0.0, 0.0)
    for field in ("time_s", "position_ned_m", "velocity_ned_m_s", "q_ned_frd",
                  "omega_frd_rad_s", "motor_outputs"):
        assert getattr(piped, field) == getattr(strict, field), field
    # the pipelined client's clock runs one quantum behind the state computed ahead ...
    assert c_piped.time_ms == c_strict.time_ms - 4
    # ... and each tick closes the telemetry of its own instant, never of the next one
    assert odom_piped[-1] == c_piped.time_ms * 1000
    assert odom_piped == [t - 4000 for t in odom_strict]
    assert all(b - a == 4000 for a, b in itertools.pairwise(odom_piped))


async def test_pipelined_lockstep_hands_over_to_idle_grants_in_time_order() -> None:
    """Disarmed and silent, the emulator grants itself time again: what it had computed ahead
    goes out first, so the client sees time move forward only."""
    sim, client, tr = await start(lockstep_pipeline=True)
    try:
        await client.rates(n=10)
        t_tick = client.time_ms
        times: list[int] = []
        for _ in range(5):  # the idle grants' telemetry (20 ms of silence each time)
            m = await asyncio.wait_for(client.expect("ATTITUDE"), 2.0)
            times.append(m.time_boot_ms)
        assert times == sorted(times)
        assert times[0] > t_tick
    finally:
        await sim.aclose()
        tr.close()


def test_pipeline_needs_lockstep() -> None:
    with pytest.raises(ConfigError, match="lockstep_pipeline"):
        SimConfig.from_vehicle_file("sih_quadx", lockstep=False, lockstep_pipeline=True)


def test_sim_cli_refuses_pipeline_in_real_time() -> None:
    r = subprocess.run([sys.executable, "-m", "quadinv_mav.cli.main", "sim", "--pipeline",
                        "--no-gcs"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "lockstep_pipeline: needs lockstep" in r.stderr
    assert "Traceback" not in r.stderr


class _Transport:
    def __init__(self) -> None:
        self.sent: list[tuple[bytes, object]] = []

    def is_closing(self) -> bool:
        return False

    def sendto(self, data: bytes, addr: object) -> None:
        self.sent.append((data, addr))


class _FakeLink:
    name = "api"

    def __init__(self, out: dict[object, list[bytes]]) -> None:
        self.out = out
        self.transport = _Transport()


def test_queued_frames_leave_in_order_in_datagrams_of_at_most_1400_bytes() -> None:
    a, b = ("127.0.0.1", 1), ("127.0.0.1", 2)
    frames = [bytes([i]) * (40 + 37 * i) for i in range(20)]  # 40..743 bytes
    link = _FakeLink({a: list(frames), b: [b"x" * 2000, b"y"]})
    flush_link(link)
    assert link.out == {}
    to_a = [d for d, addr in link.transport.sent if addr == a]
    assert b"".join(to_a) == b"".join(frames)  # nothing lost, nothing reordered
    assert all(len(d) <= MAX_DATAGRAM for d in to_a) and len(to_a) > 1
    # every datagram but the last was full: the next frame would not have fitted
    sizes = [len(f) for f in frames]
    k = 0
    for d in to_a[:-1]:
        n = 0
        while n < len(d):
            n += sizes[k]
            k += 1
        assert n == len(d) and len(d) + sizes[k] > MAX_DATAGRAM
    # a frame longer than a datagram still goes out, alone
    assert [d for d, addr in link.transport.sent if addr == b] == [b"x" * 2000, b"y"]


@pytest.mark.parametrize("kwargs", [{"lockstep_spin_us": -1}, {"lockstep_spin_us": 20_000},
                                    {"lockstep": False, "lockstep_spin_us": 100}])
def test_spin_wait_is_bounded_and_needs_lockstep(kwargs) -> None:
    with pytest.raises(ConfigError, match="lockstep_spin_us"):
        SimConfig.from_vehicle_file("sih_quadx", **kwargs)


@pytest.mark.slow
@pytest.mark.parametrize("pipeline", [False, True])
def test_polling_for_the_next_datagram_changes_no_result(pipeline) -> None:
    """The emulator in its own process, a client over real UDP (the benchmark's): with and
    without the busy wait, the same flight to the same float."""
    from quadinv_mav.bench.sim import fly

    sleeping = fly(pinned=False, flight_s=2.0, pipeline=pipeline)
    spinning = fly(pinned=False, flight_s=2.0, pipeline=pipeline, spin_us=500)
    assert sleeping["sim_s"] == spinning["sim_s"] == 2.0
    assert sleeping["final_z_ned_m"] < -0.5  # it climbed
    assert spinning["final_z_ned_m"] == sleeping["final_z_ned_m"]


@pytest.mark.slow
def test_sim_log_records_every_setpoint_received_while_polling(tmp_path) -> None:
    """`sim --log` taps datagram_received: the busy wait hands its datagrams through it too."""
    from quadinv_mav.bench.sim import RATE_HZ, fly
    from quadinv_mav.logs.tlog_reader import TlogReader

    log = tmp_path / "sim.tlog"
    r = fly(pinned=False, flight_s=1.0, pipeline=True, spin_us=2000,
            emulator_args=("--log", str(log)))
    assert r["sim_s"] == 1.0
    msgs = list(TlogReader(log, decode=None))
    setpoints = [m for m in msgs if m.msgid == 82]
    # the client's 300 + 2 setpoints before the flight and RATE_HZ x 1 s in it, all on link 3
    assert len(setpoints) == 302 + RATE_HZ
    assert all(m.sysid == 255 and m.t_us & 3 == 3 for m in setpoints)
    assert sum(m.msgid == 2 for m in msgs) >= len(setpoints)  # a tick for each
