"""One campaign flight: the controller against the bundled emulator, in this process.

Wiring (like ``demo``), so it lives with the CLI: the controller side never imports sim_bridge
otherwise. ``task.transport`` "inprocess" (the default) flies the controller's sequence
against the emulator in this process (cli/inprocess_flight.py, no sockets); "udp" flies the
real `fly` code (``Flight``) against ``SimBridge`` in strict lockstep over UDP loopback on
free ports. Both give the record `fly --lockstep` gives for the same vehicle, perturbation and
seed, bit for bit (tests/offboard/test_inprocess_flight.py). ``fly_task`` never raises: a
flight that fails is an error row with its reason.
"""

from __future__ import annotations

import asyncio
import math
import socket
import time
from typing import Any

from quadinv_mav.campaign.plan import FlightTask

DIVERGED_TILT_DEG = 80.0
"""A flight whose true tilt exceeds this, or that ends far from its path, diverged."""
DIVERGED_ERR_M = 5.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def emulator_params(task: FlightTask, vehicle: Any, base: dict[str, float]
                    ) -> tuple[tuple[str, float], ...]:
    """The flown vehicle's boot parameters for ``task``'s perturbations and seed."""
    from sim_bridge.mismatch import KEYS as MISMATCH_KEYS
    from sim_bridge.mismatch import mismatch_params

    p = dict(task.params)
    out = list(mismatch_params({k: v for k, v in p.items() if k in MISMATCH_KEYS}, vehicle,
                               base))
    direct = {"loss": "SIM_FI_LOSS", "wind_n_m_s": "SIM_WIND_N", "gust_std_m_s": "SIM_GUST_STD"}
    for key, name in direct.items():
        if key in p:
            out.append((name, p[key]))
    if "estimator" in p:
        out.append(("SIM_EST_MODE", float(round(p["estimator"]))))
    if "disturbance" in p:
        out.append(("SIM_DIST_CASE", 3.0 if round(p["disturbance"]) == 3 else 0.0))
    out.append(("SIM_FI_SEED", float(task.seed)))
    return tuple(out)


def _configs(task: FlightTask) -> tuple[Any, Any]:
    """(the controller's FlightConfig, the emulator's SimConfig without its ports) of ``task``."""
    from quadinv_mav.cli.demo import emulator_params as demo_params
    from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
    from quadinv_mav.control.gains import gains_path, load_gains
    from quadinv_mav.control.limits import load_limits
    from quadinv_mav.control.mission import load_mission, mission_path
    from quadinv_mav.offboard.flight import FlightConfig
    from quadinv_mav.offboard.params import OffboardParams
    from sim_bridge.bridge import SimConfig
    from sim_bridge.mismatch import boot_values

    veh = load_vehicle(vehicle_path(task.vehicle))
    base = SimConfig.from_vehicle_file(task.sim_vehicle)
    extra = emulator_params(task, base.vehicle, boot_values(base))
    version = (1, 13, 3) if task.output == "actuators" else (1, 14, 3)
    cfg = SimConfig.from_vehicle_file(task.sim_vehicle, api_port=0, gcs_link=False,
                                      lockstep=True, px4_version=version,
                                      px4_params=demo_params(veh.name) + extra)
    gp = gains_path(task.gains or veh.name)
    fc = FlightConfig(vehicle=veh, gains=load_gains(gp), limits=load_limits(gp),
                      mission=load_mission(mission_path(task.mission)),
                      params=OffboardParams(tick_timeout_s=1.0), output=task.output)
    return fc, cfg


async def _fly_udp(task: FlightTask) -> tuple[Any, float]:
    """The real `fly` code (``Flight``) against ``SimBridge`` in strict lockstep over UDP
    loopback: (its result, the largest true tilt seen, rad)."""
    import dataclasses

    from quadinv_mav.mavlink.link import MavLink
    from quadinv_mav.offboard.clock import LockstepClock
    from quadinv_mav.offboard.flight import Flight
    from sim_bridge.bridge import SimBridge

    fc, cfg = _configs(task)
    port = _free_udp_port()
    cfg = dataclasses.replace(cfg, api_target=("127.0.0.1", port))
    clock = LockstepClock()
    tilt = [0.0]
    async with SimBridge(cfg) as sim, MavLink(f"udpin://127.0.0.1:{port}", clock=clock) as link:
        def watch(_msg: Any) -> None:
            t = sim.autopilot.tilt()
            if t > tilt[0]:
                tilt[0] = t
        link.add_listener(watch)
        res = await Flight(link, fc, clock).run()
    return res, tilt[0]


def _fly_inprocess(task: FlightTask) -> tuple[Any, float]:
    """The same flight in this process (cli/inprocess_flight.py): one synchronous loop, no
    sockets, the same record bit for bit."""
    from quadinv_mav.cli.inprocess_flight import InProcessFlight
    from quadinv_mav.cli.inprocess_link import InProcessLink

    fc, cfg = _configs(task)
    link = InProcessLink(cfg)
    flight = InProcessFlight(link, fc)
    ap = link.autopilot
    tilt = [0.0]

    def watch(msg: Any) -> None:
        # once per quantum (its tick): the messages of a quantum all see its final state
        if msg.get_type() == "SYSTEM_TIME":
            t = ap.tilt()
            if t > tilt[0]:
                tilt[0] = t
    flight.listeners.append(watch)
    return flight.run(), tilt[0]


def _fly(task: FlightTask) -> dict[str, Any]:
    res, tilt = (asyncio.run(_fly_udp(task)) if task.transport == "udp"
                 else _fly_inprocess(task))
    rms, mx = res.rms_pos_err_m, res.max_pos_err_m
    rms3d = math.sqrt(sum(v * v for v in rms)) if all(math.isfinite(v) for v in rms) else math.nan
    max_tilt = math.degrees(tilt)
    diverged = (max_tilt > DIVERGED_TILT_DEG or not math.isfinite(rms3d)
                or max(mx) > DIVERGED_ERR_M)
    return {"completed": bool(res.mission_completed), "landed": bool(res.landed),
            "diverged": bool(diverged), "failsafe": res.failsafe,
            "rms_x_m": rms[0], "rms_y_m": rms[1], "rms_z_m": rms[2], "rms_3d_m": rms3d,
            "max_x_m": mx[0], "max_y_m": mx[1], "max_z_m": mx[2], "max_tilt_deg": max_tilt,
            "sim_duration_s": res.duration_s}


def fly_task(task: FlightTask) -> dict[str, Any]:
    """Fly ``task``; the row of its inputs and results (``error`` set when it could not fly)."""
    row: dict[str, Any] = {"index": task.index, "cell": task.cell, "mission": task.mission,
                           "seed": task.seed, "transport": task.transport,
                           **{f"p_{k}": v for k, v in task.params}}
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        row.update(_fly(task))
        row["error"] = ""
    except Exception as exc:  # a flight that raises is an error row; the campaign goes on
        row.update({"completed": False, "landed": False, "diverged": False,
                    "failsafe": "", "error": f"{type(exc).__name__}: {exc}"})
    row["runtime_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0
    return row
