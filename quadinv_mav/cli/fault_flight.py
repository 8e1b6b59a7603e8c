"""One flight under a link or telemetry fault: the controller against the bundled emulator.

Wiring (like ``campaign_flight``), so it lives with the CLI: the real `fly` code (``Flight``)
against ``SimBridge`` in strict lockstep over UDP loopback. The fault's emulator parameters
(``SIM_FI_*``) are set at a simulated instant, never after wall seconds: link faults at the
start of the pre-stream (discovery and the preflight reads are not what is measured), and
mid-flight faults (a telemetry dropout, corrupt samples) ``at_mission_s`` into the mission.
``fly_fault`` never raises: a flight that fails is a row with its error.
"""

from __future__ import annotations

import asyncio
import math
import socket
import time
from dataclasses import dataclass
from typing import Any

FLYAWAY_ERR_M = 5.0
"""A flight whose true position is this far from the reference (m) flew away."""
LOST_ATTITUDE_DEG = 80.0
"""A flight whose true tilt exceeds this lost its attitude (not a safe landing either)."""


@dataclass(frozen=True)
class FaultCase:
    name: str
    link: tuple[tuple[str, float], ...] = ()
    """SIM_FI_* set when the pre-stream starts (loss, latency, duplication, reordering)."""
    mid: tuple[tuple[str, float], ...] = ()
    """SIM_FI_* set ``at_mission_s`` into the mission (dropout, corrupt samples)."""
    at_mission_s: float = 10.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _behaviour(events: list[tuple[float, str]]) -> str:
    """What the vehicle did, from the sequence's events: held (PX4 Hold on stale telemetry)
    and how it landed."""
    what = [w for _t, w in events]
    out = []
    if any(w.startswith("hold") for w in what):
        out.append("held")
    land = [w for w in what if w.startswith("land:")]
    if land:
        out.append("landed (" + land[0].removeprefix("land: ") + ")")
    if "AUTO.LAND accepted" in what:
        out.append("PX4 AUTO.LAND")
    return ", ".join(out)


async def _fly(case: FaultCase, mission: str, vehicle: str, seed: int) -> dict[str, Any]:
    from quadinv_mav import frames
    from quadinv_mav.cli.demo import emulator_params
    from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
    from quadinv_mav.control.gains import gains_path, load_gains
    from quadinv_mav.control.limits import load_limits
    from quadinv_mav.control.mission import load_mission, mission_path
    from quadinv_mav.mavlink.link import MavLink
    from quadinv_mav.offboard.clock import LockstepClock
    from quadinv_mav.offboard.flight import Flight, FlightConfig
    from quadinv_mav.offboard.params import OffboardParams
    from sim_bridge.bridge import SimBridge, SimConfig

    veh = load_vehicle(vehicle_path(vehicle))
    port = _free_udp_port()
    cfg = SimConfig.from_vehicle_file(vehicle, api_port=0, api_target=("127.0.0.1", port),
                                      gcs_link=False, lockstep=True, px4_version=(1, 14, 3),
                                      px4_params=emulator_params(veh.name))
    gp = gains_path(vehicle)
    fc = FlightConfig(vehicle=veh, gains=load_gains(gp), limits=load_limits(gp),
                      mission=load_mission(mission_path(mission)),
                      params=OffboardParams(tick_timeout_s=1.0))
    clock = LockstepClock()
    tilt, err = [0.0], [0.0]
    done = {"link": not case.link, "mid": not case.mid}
    async with SimBridge(cfg) as sim, MavLink(f"udpin://127.0.0.1:{port}", clock=clock) as link:
        flight = Flight(link, fc, clock)

        def watch(_msg: Any) -> None:
            tilt[0] = max(tilt[0], sim.autopilot.tilt())
            if not done["link"] and flight.phase == "prestream":
                done["link"] = True
                sim.params.set("SIM_FI_SEED", float(seed))
                for name, value in case.link:
                    sim.params.set(name, value)
            run = flight.seq.run
            if not done["mid"] and run is not None and flight.phase == "mission" \
                    and round((clock.now() - run.t0_s) * 1e3) >= round(case.at_mission_s * 1e3):
                done["mid"] = True
                for name, value in case.mid:
                    sim.params.set(name, value)
            traj = flight.seq.trajectory
            if run is not None and traj is not None and flight.phase == "mission":
                ref = frames.nwu_to_ned(traj.reference_at(clock.now() - run.t0_s).pos_nwu_m)
                err[0] = max(err[0], math.dist(ref, sim.truth.position_ned_m))

        link.add_listener(watch)
        res = await flight.run()
        final_ned = sim.truth.position_ned_m
    rms, mx = res.rms_pos_err_m, res.max_pos_err_m
    finite = all(math.isfinite(v) for v in (*rms, *mx))
    rms3d = math.sqrt(sum(v * v for v in rms)) if finite else math.nan
    max_tilt = math.degrees(tilt[0])
    flyaway = err[0] > FLYAWAY_ERR_M
    lost = max_tilt > LOST_ATTITUDE_DEG
    return {"completed": bool(res.mission_completed),
            "landed": bool(res.landed and res.disarmed),
            "safely_landed": bool(res.landed and res.disarmed and not res.mission_completed
                                  and not flyaway and not lost),
            "flyaway": bool(flyaway), "lost_attitude": bool(lost), "failsafe": res.failsafe,
            "did": _behaviour(res.events),
            "rms_3d_m": round(rms3d, 4), "max_err_m": round(max(mx), 4) if finite else None,
            "max_true_err_m": round(err[0], 3), "max_tilt_deg": round(max_tilt, 1),
            "missed_deadlines": res.missed_deadlines,
            "final_height_m": round(-final_ned[2], 2), "sim_duration_s": round(res.duration_s, 2)}


def fly_fault(case: FaultCase, *, mission: str = "paper_case1", vehicle: str = "sih_quadx",
              seed: int = 1) -> dict[str, Any]:
    """Fly ``mission`` under ``case``; its row (``error`` set when it could not fly)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"case": case.name}
    try:
        row.update(asyncio.run(_fly(case, mission, vehicle, seed)))
        row["error"] = ""
    except Exception as exc:  # a flight that raises is an error row; the benchmark goes on
        row.update({"completed": False, "landed": False, "safely_landed": False,
                    "flyaway": False, "lost_attitude": False,
                    "error": f"{type(exc).__name__}: {exc}"})
    row["wall_s"] = round(time.perf_counter() - t0, 2)
    return row
