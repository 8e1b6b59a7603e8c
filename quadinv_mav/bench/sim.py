"""Benchmark: lockstep real-time factor of the emulator with MAVLink over UDP in the loop.

A 20 s flight of the PX4 SIH quadx (1 kHz physics, 250 Hz setpoints): the emulator runs in its
own process (``python -m sim_bridge --lockstep``); this process is a lean lockstep client on a
blocking UDP socket: it arms, streams SET_ATTITUDE_TARGET body rates + thrust from a small
altitude/attitude hold law computed from the ODOMETRY it receives at 250 Hz, switches to
offboard and climbs to 5 m; each setpoint waits for the tick acknowledgement (SYSTEM_TIME).
RTF = simulated seconds / wall seconds of the 20 s offboard flight.

Strict lockstep (each setpoint applies to the quantum it grants) and pipelined lockstep
(``sim --pipeline``: the emulator computes the next quantum while the client computes, so each
setpoint applies one quantum later; ``sim_lockstep_rtf_pipelined``, flown twice), each also
with the emulator polling its socket for up to SPIN_US between datagrams (``--spin-us``).

Two figures: both processes free to move between the cores (``sim_lockstep_rtf``), and both
pinned to one core (``sim_lockstep_rtf_pinned``: PERFORMANCE_FACTS measures the cross-core
wake-up at ~83 us per round trip against ~10 us on one core). The client is lean (it walks
frames by their header and CRC-checks/decodes only the four messages it uses); per quantum of
the free flight the section also reports each process's CPU (``/proc`` and ``os.times``).

Reference version in the same run: with ``QUADINV_BENCH_REFERENCE_TREE=<dir>`` (a source tree
of another version, e.g. ``git archive <rev> | tar -x -C <dir>``) two more flights fly the
same client against that tree's emulator, interleaved with two of this one
(``sim_lockstep_rtf_vs_reference_tree`` = ours / theirs, sums of the pairs).
"""

from __future__ import annotations

import math
import os
import socket
import struct
import subprocess
import sys
import time
from typing import Any

from quadinv_mav.mavlink.codec import Codec, crc_x25

FLIGHT_S = 20.0
SPIN_US = 100
"""``sim --spin-us`` of the spinning flights (us)."""
RATE_HZ = 250
_WANTED = frozenset((0, 2, 77, 331))  # HEARTBEAT, SYSTEM_TIME, COMMAND_ACK, ODOMETRY


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Client:
    def __init__(self, sim_port: int, sock: socket.socket) -> None:
        self.codec = Codec("common")
        self.sock = sock
        self.dst = ("127.0.0.1", sim_port)
        self.seq = 0
        self.odom: tuple[Any, ...] | None = None
        self.time_ms = 0
        self.acks: dict[int, int] = {}
        self.heartbeat: tuple[Any, ...] | None = None
        self._timeout = -1.0

    def send(self, msgid: int, values: list[Any]) -> None:
        self.seq = (self.seq + 1) & 0xFF
        self.sock.sendto(self.codec.encode(msgid, values, seq=self.seq, sysid=255, compid=190),
                         self.dst)

    def pump(self, until_tick: bool, timeout_s: float = 2.0) -> bool:
        """Read datagrams; with ``until_tick`` stop at the next SYSTEM_TIME.

        Lean, as a lockstep client can be: frames are walked by their header length and only
        the messages this client uses (ODOMETRY, SYSTEM_TIME, COMMAND_ACK, HEARTBEAT) are
        CRC-checked and decoded; the rest of PX4's streams are skipped unread."""
        deadline = time.monotonic() + timeout_s
        codec = self.codec
        crc = crc_x25
        extra = codec.crc_extras
        recv = self.sock.recv
        if self._timeout != timeout_s:
            # a kernel receive timeout on a blocking socket: one recv system call per
            # datagram (Python's own socket timeout adds a poll() before each recv)
            self._timeout = timeout_s
            self.sock.settimeout(None)
            sec = int(timeout_s)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                                 struct.pack("ll", sec, int((timeout_s - sec) * 1e6)))
        while True:
            try:
                data = recv(65536)
            except (BlockingIOError, TimeoutError):  # EAGAIN: SO_RCVTIMEO expired
                return False
            off = 0
            n = len(data)
            tick = False
            while off + 12 <= n and data[off] == 0xFD:
                plen = data[off + 1]
                end = off + 10 + plen
                mid = data[off + 7] | data[off + 8] << 8 | data[off + 9] << 16
                if mid in _WANTED and end + 2 <= n and crc(
                        bytes((extra[mid],)), crc(data[off + 1:end])) == (
                            data[end] | data[end + 1] << 8):
                    payload = data[off + 10:end]
                    if mid == 331:
                        self.odom = codec.decode(331, payload)
                    elif mid == 2:
                        self.time_ms = codec.decode(2, payload)[1]
                        tick = True
                    elif mid == 77:
                        v = codec.decode(77, payload)
                        self.acks[v[0]] = v[1]
                    else:
                        self.heartbeat = codec.decode(0, payload)
                off = end + 2 + (13 if data[off + 2] & 1 else 0)
            if tick and until_tick:
                return True
            if not until_tick:
                return True
            if time.monotonic() > deadline:
                return False

    def setpoint(self, rates: tuple[float, float, float], thrust: float) -> None:
        self.send(82, [self.time_ms, 1, 1, 128, [0.0, 0.0, 0.0, 0.0], rates[0], rates[1],
                       rates[2], thrust])
        if not self.pump(until_tick=True):
            raise RuntimeError("no tick acknowledgement from the emulator")


def _law(odom: tuple[Any, ...] | None, z_sp: float,
         hover: float) -> tuple[tuple[float, float, float], float]:
    """Tiny hold law: level attitude by rates, altitude by thrust (NED, body FRD)."""
    if odom is None:
        return (0.0, 0.0, 0.0), 0.0
    z = odom[5]
    w, x, y, zq = odom[6]
    vz_b = odom[9]
    roll = math.atan2(2 * (w * x + y * zq), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - zq * x))))
    rates = (-4.0 * roll, -4.0 * pitch, 0.0)
    thrust = hover + 0.08 * (z - z_sp) + 0.12 * vz_b
    return rates, min(max(thrust, 0.0), 1.0)


# PX4's default onboard streams other than HEARTBEAT and ODOMETRY (sim_bridge/telemetry.py)
_OTHER_STREAMS = (30, 31, 33, 105, 32, 111, 141, 83, 85, 74, 1, 245, 242, 147, 36)


def _proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc; NaN elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return math.nan


def fly(pinned: bool, flight_s: float = FLIGHT_S, lean: bool = False,
        emulator_tree: str | None = None, pipeline: bool = False,
        spin_us: int = 0, emulator_args: tuple[str, ...] = ()) -> dict[str, float]:
    """One lockstep flight against a separate emulator process; returns RTF and details.

    ``lean``: the client turns off every default stream but HEARTBEAT and ODOMETRY (with
    SET_MESSAGE_INTERVAL -1, as a bandwidth-conscious offboard client may).
    ``emulator_tree``: run the emulator from that source tree instead (its working directory
    comes first on the child's ``sys.path``), e.g. a previous version as the reference."""
    sim_port = _free_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    my_port = sock.getsockname()[1]
    cmd = [sys.executable, "-m", "sim_bridge", "--lockstep", "--no-gcs", "--vehicle", "sih_quadx",
           "--api-port", str(sim_port), "--api-target", f"127.0.0.1:{my_port}",
           "--param", "NAV_RCL_ACT=0", "--param", "COM_RCL_EXCEPT=4"]
    if pipeline:
        cmd.append("--pipeline")
    if spin_us:
        cmd += ["--spin-us", str(spin_us)]
    cmd += emulator_args
    preexec = None
    if pinned and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})
        preexec = None  # the child inherits the affinity
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=preexec, cwd=emulator_tree)
    try:
        c = _Client(sim_port, sock)
        t_end = time.monotonic() + 20.0
        while c.heartbeat is None:
            if time.monotonic() > t_end or proc.poll() is not None:
                err = proc.stderr.read().decode() if proc.stderr else ""
                raise RuntimeError(f"emulator did not start: {err[-500:]}")
            c.send(0, [6, 8, 0, 0, 0, 3])
            c.pump(until_tick=False, timeout_s=0.2)
        # stream ODOMETRY at the setpoint rate, as an offboard controller does
        c.send(76, [1, 1, 511, 0, 331, 1e6 / RATE_HZ, 0, 0, 0, 0, 0])
        if lean:
            for mid in _OTHER_STREAMS:
                c.send(76, [1, 1, 511, 0, mid, -1, 0, 0, 0, 0, 0])
        hover = 0.4905
        for _ in range(300):  # > 1 s of setpoints before offboard
            c.setpoint((0.0, 0.0, 0.0), 0.0)
        c.send(76, [1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0])
        c.setpoint((0.0, 0.0, 0.0), 0.0)
        c.send(76, [1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0])
        c.setpoint((0.0, 0.0, 0.0), 0.0)
        if c.acks.get(400) != 0 or c.acks.get(176) != 0:
            raise RuntimeError(f"arming/offboard refused: {c.acks}")
        n = int(flight_s * RATE_HZ)
        t0_ms = c.time_ms
        emu0, me0 = _proc_cpu_s(proc.pid), os.times()
        w0 = time.perf_counter()
        for _ in range(n):
            rates, thrust = _law(c.odom, -5.0, hover)
            c.setpoint(rates, thrust)
        wall = time.perf_counter() - w0
        emu1, me1 = _proc_cpu_s(proc.pid), os.times()
        sim_s = (c.time_ms - t0_ms) / 1000.0
        z = c.odom[5] if c.odom else float("nan")
        return {"rtf": sim_s / wall, "sim_s": sim_s, "wall_s": wall, "final_z_ned_m": z,
                "emulator_cpu_us": (emu1 - emu0) / n * 1e6,
                "client_cpu_us": (me1.user + me1.system - me0.user - me0.system) / n * 1e6,
                "wall_us": wall / n * 1e6}
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
        sock.close()
        if pinned and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))


_ECHO = r"""
import socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    d, a = s.recvfrom(4096)
    s.sendto(d, a)
"""


def floor_rtf(pinned: bool, n: int = 5000) -> float:
    """The reference: RTF of a 250 Hz lockstep loop whose "emulator" only echoes the
    setpoint datagram (no physics, no telemetry) - the machine's UDP round-trip floor."""
    if pinned and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})
    proc = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        port = int(proc.stdout.readline())
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
            codec = Codec("common")
            msg = codec.encode(82, [0, 1, 1, 128, [0.0] * 4, 0.0, 0.0, 0.0, 0.5])
            for _ in range(200):
                c.sendto(msg, ("127.0.0.1", port))
                c.recv(4096)
            t0 = time.perf_counter()
            for _ in range(n):
                c.sendto(msg, ("127.0.0.1", port))
                c.recv(4096)
            dt = (time.perf_counter() - t0) / n
    finally:
        proc.kill()
        proc.wait()
        if pinned and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    return 1.0 / (RATE_HZ * dt)


def core_rtf(flight_s: float) -> float:
    """The emulator's own compute, in process and without sockets: quanta (4 physics steps,
    the cascade, telemetry encoding into the send queue) per wall second, as an RTF."""
    import asyncio

    from sim_bridge import SimBridge, SimConfig
    from sim_bridge.autopilot import Setpoint
    from sim_bridge.modes import Mode

    async def go() -> float:
        cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0, api_target=("127.0.0.1", 9),
                                          gcs_link=False, px4_params=(("NAV_RCL_ACT", 0),))
        async with SimBridge(cfg) as sim:
            for link in sim.links:
                link.set_interval(331, 1_000_000 // RATE_HZ, 0)
                link.flush = lambda: None  # type: ignore[method-assign]
                link.out.clear()
            ap = sim.autopilot
            ap.body.reset((0.0, 0.0, -5.0))
            ap.commander.landed = False
            ap.commander.arm(0.0, 0.0, True)
            ap.setpoint = Setpoint("rates", rates_frd=(0.0, 0.0, 0.0), thrust=0.4905)
            # through the commander (a mode set directly is undone by its failsafe framework,
            # which then flies the user's intended mode, Hold: the position controller's work)
            ap.commander.setpoint_received(ap.time_s)
            ok, why = ap.commander.set_mode(ap.time_s, Mode.OFFBOARD)
            if not ok:
                raise RuntimeError(f"bench: offboard refused: {why}")
            n = int(flight_s * RATE_HZ)
            t0 = time.perf_counter()
            for _ in range(n):
                ap.commander.setpoint_received(ap.time_s)
                sim.run_quantum()
                for link in sim.links:
                    link.out.clear()
            return flight_s / (time.perf_counter() - t0)

    return asyncio.run(go())


def run(quick: bool) -> dict[str, object]:
    flight = 5.0 if quick else FLIGHT_S
    ref_tree = os.environ.get("QUADINV_BENCH_REFERENCE_TREE")
    ref: list[float] = []
    if ref_tree:  # the previous version, interleaved with this one in the same run
        ref.append(fly(pinned=False, flight_s=flight, emulator_tree=ref_tree)["rtf"])
    free = fly(pinned=False, flight_s=flight)
    spun = fly(pinned=False, flight_s=flight, spin_us=SPIN_US)
    piped = fly(pinned=False, flight_s=flight, pipeline=True, spin_us=SPIN_US)
    piped_sleep = fly(pinned=False, flight_s=flight, pipeline=True)
    ref_free = floor_rtf(pinned=False)
    pinned = fly(pinned=True, flight_s=flight)
    ref_pinned = floor_rtf(pinned=True)
    lean = fly(pinned=False, flight_s=flight, lean=True)
    core = core_rtf(flight)
    extra: dict[str, object] = {}
    piped_again = fly(pinned=False, flight_s=flight, pipeline=True, spin_us=SPIN_US)
    if ref_tree:
        again = fly(pinned=False, flight_s=flight)
        ref.append(fly(pinned=False, flight_s=flight, emulator_tree=ref_tree)["rtf"])
        ours = sorted((free["rtf"], again["rtf"]))
        extra = {"sim_lockstep_rtf_reference_tree": [round(r, 1) for r in ref],
                 "sim_lockstep_rtf_repeat": round(again["rtf"], 1),
                 "sim_lockstep_rtf_vs_reference_tree": round(sum(ours) / sum(ref), 2)}
    return {**extra,
        "sim_lockstep_rtf": round(free["rtf"], 1),
        # the emulator polls for the next datagram for up to SPIN_US instead of sleeping
        "sim_lockstep_rtf_spin": round(spun["rtf"], 1),
        # pipelined lockstep (sim --pipeline): each setpoint one quantum later, see SIM_BRIDGE.md
        "sim_lockstep_rtf_pipelined": round(piped["rtf"], 1),
        "sim_lockstep_rtf_pipelined_no_spin": round(piped_sleep["rtf"], 1),
        "sim_lockstep_rtf_pipelined_repeat": round(piped_again["rtf"], 1),
        "sim_lockstep_pipelined_emulator_cpu_us": round(piped["emulator_cpu_us"], 1),
        "sim_lockstep_pipelined_client_cpu_us": round(piped["client_cpu_us"], 1),
        "sim_lockstep_pipelined_wall_us": round(piped["wall_us"], 1),
        "sim_lockstep_rtf_pinned": round(pinned["rtf"], 1),
        "sim_lockstep_floor_rtf": round(ref_free, 1),
        "sim_lockstep_floor_rtf_pinned": round(ref_pinned, 1),
        "sim_lockstep_rtf_vs_floor": round(free["rtf"] / ref_free, 3),
        "sim_lockstep_rtf_lean": round(lean["rtf"], 1),
        "sim_core_rtf": round(core, 1),
        # per quantum of the first (free) flight: CPU of each process and the wall time
        "sim_lockstep_emulator_cpu_us": round(free["emulator_cpu_us"], 1),
        "sim_lockstep_client_cpu_us": round(free["client_cpu_us"], 1),
        "sim_lockstep_wall_us": round(free["wall_us"], 1),
        "sim_lockstep_flight_s": flight,
        "sim_lockstep_final_z_ned_m": round(pinned["final_z_ned_m"], 2),
    }


if __name__ == "__main__":
    print(run(quick="--quick" in sys.argv))  # noqa: T201
