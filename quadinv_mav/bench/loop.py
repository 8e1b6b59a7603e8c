"""Benchmark `loop`: the offboard loop at 250 Hz in real time against sim_bridge.

The emulator runs as a separate process (``quadinv-mav sim``, real time, SIH quadx); this
process flies a hover mission with the pymavlink backend on the wall clock, paced by the
ATTITUDE_QUATERNION stream (250 Hz by SET_MESSAGE_INTERVAL). Figures: achieved loop rate,
p50/p99 of |setpoint interval - 4 ms|, telemetry-to-setpoint latency (pacing message parsed ->
setpoint written), missed deadlines, and the CPU share of this process during the flight.

Reference, same run, same emulator: a bare echo loop on the same link layer that answers each
pacing message with a constant SET_ATTITUDE_TARGET (no controller, mapping, safety or record):
the ``*_ratio`` keys are ours / reference. With ``QUADINV_BENCH_REFERENCE_TREE=<dir>`` (a
source tree of another version) the flight and the echo run again against that tree's
emulator: ``*_reference_tree`` keys (e.g. the previous real-time scheduler); and the two
versions' flights (this tree's and that tree's offboard code, each in a child process whose
working directory is its tree) fly in turn, ``FLIGHT_ROUNDS`` times, against this tree's
emulator: ``loop_flight_*`` (median of the rounds, ours), ``loop_flight_*_reference_tree``
(theirs) and ``loop_flight_*_vs_reference_tree`` (ours / theirs), so only the flight's code
differs; and each version's control step alone (``bench/step_child.py``, a hover tick on a
stand-in link: estimate, supervisors, pipeline, record), ``loop_step_us*``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.mission import mission_from_mapping
from quadinv_mav.mavlink.discovery import discover
from quadinv_mav.mavlink.intervals import set_message_intervals
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard.clock import WallClock
from quadinv_mav.offboard.flight import Flight, FlightConfig
from quadinv_mav.offboard.params import OffboardParams

RATE_HZ = 250.0
FLIGHT_ROUNDS = 3
"""Flights of each version, interleaved, in the flight-code comparison."""
STEP_ROUNDS = 6
"""Runs of each version's control step alone (``step_child.py``), interleaved."""
_FLY_CHILD = ("import asyncio, json, sys\n"
              "from quadinv_mav.bench.loop import _fly\n"
              "print(json.dumps(asyncio.run(_fly(int(sys.argv[1]), int(sys.argv[2]), "
              "float(sys.argv[3])))))")
_THIS_TREE = str(Path(__file__).resolve().parents[2])
_FLIGHT_KEYS = ("loop_rate_hz", "loop_jitter_p50_ms", "loop_jitter_p99_ms",
                "loop_latency_p50_us", "loop_latency_p99_us", "loop_missed_deadlines",
                "loop_cpu_share")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _mission(hover_s: float) -> Any:
    return mission_from_mapping({"mission": {"name": f"bench_hover_{hover_s:g}s", "segment": [
        {"to_position_ned_m": [0.0, 0.0, -2.0], "duration_s": 3.0}, {"hover_s": hover_s},
        {"land": True, "speed_m_s": 1.0}]}})


async def _start_sim(api: int, client: int, tree: str | None = None
                     ) -> asyncio.subprocess.Process:
    """The emulator as a separate process; ``tree``: from that source tree (its working
    directory comes first on the child's ``sys.path``), e.g. a previous version."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "quadinv_mav.cli.main", "sim", "--vehicle", "sih_quadx",
        "--api-port", str(api), "--api-target", f"127.0.0.1:{client}", "--no-gcs",
        "--param", "COM_RCL_EXCEPT=6", cwd=tree,
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
    await asyncio.sleep(1.5)  # let it bind (a benchmark, not a test: a plain startup delay)
    return proc


async def _fly(client: int, api: int, hover_s: float) -> dict[str, Any]:
    veh = load_vehicle(vehicle_path("sih_quadx"))
    gp = gains_path("sih_quadx")
    cfg = FlightConfig(vehicle=veh, gains=load_gains(gp), limits=load_limits(gp),
                       mission=_mission(hover_s), params=OffboardParams(rate_hz=RATE_HZ))
    clock = WallClock()
    async with MavLink(f"udpout://127.0.0.1:{api}", clock=clock) as link:
        flight = Flight(link, cfg, clock)
        cpu0, wall0 = time.process_time(), time.monotonic()
        res = await flight.run()
        wall = time.monotonic() - wall0
        cpu = (time.process_time() - cpu0) / wall
        n_att = flight.tracker.counts.get("ATTITUDE_QUATERNION", 0)
    return {"loop_rate_hz": round(res.loop_rate_hz, 2),
            "loop_jitter_p50_ms": round(res.jitter_p50_ms, 4),
            "loop_jitter_p99_ms": round(res.jitter_p99_ms, 4),
            "loop_latency_p50_us": round(res.latency_p50_us, 1),
            "loop_latency_p99_us": round(res.latency_p99_us, 1),
            "loop_missed_deadlines": res.missed_deadlines,
            "loop_cpu_share": round(cpu, 4),
            "loop_telemetry_arrival_hz": round(n_att / wall, 1),
            "loop_flight_landed": res.landed and res.disarmed,
            "loop_rms_pos_err_m": [round(v, 4) for v in res.rms_pos_err_m]}


async def _child_json(tree: str, args: list[str], env: dict[str, str] | None = None
                      ) -> dict[str, Any]:
    """Run ``python ARGS`` with the working directory at the source tree ``tree`` (its code
    comes first on the child's path); the JSON object of its last output line."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, *args, cwd=tree, env=env, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.DEVNULL)
    out, _ = await proc.communicate()
    lines = out.decode().strip().splitlines()
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"{args[0]} in {tree} failed (exit {proc.returncode})")
    return dict(json.loads(lines[-1]))


async def _fly_from(tree: str, client: int, api: int, hover_s: float) -> dict[str, Any]:
    """:func:`_fly` with the code of the source tree ``tree`` (a child process)."""
    return await _child_json(tree, ["-c", _FLY_CHILD, str(client), str(api), str(hover_s)])


async def _step_cost(tree: str, steps: int) -> dict[str, Any]:
    """``bench/step_child.py`` (the control step alone) with the code of ``tree``."""
    return await _child_json(tree, [str(Path(__file__).with_name("step_child.py"))],
                             {**os.environ, "QUADINV_STEP_CHILD_STEPS": str(steps)})


async def _step_costs(tree: str, quick: bool) -> dict[str, Any]:
    """The control step of both versions, ``STEP_ROUNDS`` interleaved runs each (median)."""
    ours: list[float] = []
    theirs: list[float] = []
    for _ in range(STEP_ROUNDS):
        ours.append((await _step_cost(_THIS_TREE, 2000 if quick else 10000))["median_us"])
        theirs.append((await _step_cost(tree, 2000 if quick else 10000))["median_us"])
    a, b = float(np.median(ours)), float(np.median(theirs))
    return {"loop_step_us": round(a, 3), "loop_step_us_reference_tree": round(b, 3),
            "loop_step_us_vs_reference_tree": round(a / b, 3) if b else None,
            "loop_step_us_rounds": [ours, theirs]}


async def _flights(tree: str, quick: bool) -> dict[str, Any]:
    """This tree's and ``tree``'s flights in turn against one emulator of this tree."""
    api, client = _free_port(), _free_port()
    proc = await _start_sim(api, client)
    runs: dict[str, list[dict[str, Any]]] = {"ours": [], "theirs": []}
    try:
        for _ in range(FLIGHT_ROUNDS):
            for who, src in (("ours", _THIS_TREE), ("theirs", tree)):
                runs[who].append(await _fly_from(src, client, api, 2.0 if quick else 10.0))
    finally:
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
        await proc.wait()
    out: dict[str, Any] = {}
    for k in _FLIGHT_KEYS:
        a = float(np.median([r[k] for r in runs["ours"]]))
        b = float(np.median([r[k] for r in runs["theirs"]]))
        name = k.removeprefix("loop_")
        out[f"loop_flight_{name}"] = a
        out[f"loop_flight_{name}_reference_tree"] = b
        if b:
            out[f"loop_flight_{name}_vs_reference_tree"] = round(a / b, 3)
    out["loop_flight_rounds_landed"] = all(r["loop_flight_landed"] for v in runs.values()
                                           for r in v)
    return out


async def _reference(api: int, seconds: float) -> dict[str, Any]:
    """Bare echo: pacing message -> constant setpoint, same link layer, same emulator."""
    lat: list[float] = []
    sends: list[float] = []
    async with MavLink(f"udpout://127.0.0.1:{api}") as link:
        target = await discover(link, timeout_s=5.0)
        await set_message_intervals(link, target, {"ATTITUDE_QUATERNION": RATE_HZ},
                                    measure_s=0.3)
        mav = link.mav

        def echo(msg: Any) -> None:
            if msg.get_type() != "ATTITUDE_QUATERNION":
                return
            t_in = time.monotonic()
            link.send(mav.set_attitude_target_encode(msg.time_boot_ms, target.sysid,
                                                     target.compid, 0x80, (1.0, 0.0, 0.0, 0.0),
                                                     0.0, 0.0, 0.0, 0.0))
            t_out = time.monotonic()
            lat.append(t_out - t_in + link_parse_s[0])
            sends.append(t_out)

        link_parse_s = [0.0]
        link.add_listener(echo)
        cpu0, wall0 = time.process_time(), time.monotonic()
        await asyncio.sleep(seconds)
        cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
    jit = np.abs(np.diff(sends) - 1.0 / RATE_HZ) * 1e3 if len(sends) > 2 else np.zeros(1)
    return {"loop_ref_rate_hz": round((len(sends) - 1) / (sends[-1] - sends[0]), 2)
            if len(sends) > 2 else 0.0,
            "loop_ref_jitter_p99_ms": round(float(np.percentile(jit, 99)), 4),
            "loop_ref_latency_p50_us": round(float(np.percentile(np.asarray(lat) * 1e6, 50)), 1)
            if lat else 0.0,
            "loop_ref_cpu_share": round(cpu, 4)}


async def _against(tree: str | None, quick: bool) -> dict[str, Any]:
    """Our flight, then the bare echo, against one emulator process."""
    api, client = _free_port(), _free_port()
    proc = await _start_sim(api, client, tree)
    try:
        ours = await _fly(client, api, 2.0 if quick else 10.0)
        ref = await _reference(api, 2.0 if quick else 8.0)
    finally:
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
        await proc.wait()
    return {**ours, **ref}


async def _bench(quick: bool) -> dict[str, Any]:
    out = await _against(None, quick)
    ours, ref = out, out
    tree = os.environ.get("QUADINV_BENCH_REFERENCE_TREE")
    if tree:  # the same flight and echo against another version's emulator, same run
        prev = await _against(tree, quick)
        for k in ("loop_rate_hz", "loop_jitter_p50_ms", "loop_jitter_p99_ms",
                  "loop_missed_deadlines", "loop_ref_jitter_p99_ms"):
            out[f"{k}_reference_tree"] = prev[k]
        if prev["loop_ref_jitter_p99_ms"]:
            out["loop_ref_jitter_p99_vs_reference_tree"] = round(
                ref["loop_ref_jitter_p99_ms"] / prev["loop_ref_jitter_p99_ms"], 2)
        out.update(await _flights(tree, quick))
        out.update(await _step_costs(tree, quick))
    if ref["loop_ref_latency_p50_us"]:
        out["loop_latency_p50_ratio"] = round(ours["loop_latency_p50_us"]
                                              / ref["loop_ref_latency_p50_us"], 2)
    if ref["loop_ref_cpu_share"]:
        out["loop_cpu_share_ratio"] = round(ours["loop_cpu_share"] / ref["loop_ref_cpu_share"], 2)
    return out


def run(quick: bool) -> dict[str, Any]:
    return asyncio.run(_bench(quick))
