"""`quadinv-mav doctor --connect URL`: check a PX4 for what makes offboard flights fail safe.

Discovers the autopilot, reads AUTOPILOT_VERSION and the parameters behind the usual SITL and
bench failsafes (COM_RCL_EXCEPT, NAV_RCL_ACT, NAV_DLL_ACT, COM_OF_LOSS_T, COM_OBL_RC_ACT),
explains each and what to set, and estimates the rate-loop bandwidth the rates output uses.
Exit code 0 when nothing fails, 1 otherwise.
"""

from __future__ import annotations

import argparse
import asyncio
import json
from typing import Any

from quadinv_mav.cli.fly import DEFAULT_CONNECT
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.errors import QuadinvError
from quadinv_mav.mavlink.connection import parse_connection
from quadinv_mav.mavlink.discovery import discover
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard import px4
from quadinv_mav.offboard.preflight import check_params, read_preflight_params
from quadinv_mav.offboard.rate_loop import read_rate_loop_bandwidth


def register(sub: Any) -> None:
    p = sub.add_parser("doctor", help="explain the PX4 parameters that make offboard fail safe",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", default=DEFAULT_CONNECT, help="connection string")
    p.add_argument("--baud", type=int, default=None, help="serial baud rate")
    p.add_argument("--vehicle", default="sih_quadx", help="vehicle model for the bandwidth")
    p.add_argument("--timeout", type=float, default=10.0, help="discovery timeout, s")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(func=run)


async def diagnose(connect: str, *, baud: int | None = None, vehicle: str = "sih_quadx",
                   timeout_s: float = 10.0) -> dict[str, Any]:
    spec = parse_connection(connect, baud=baud)
    veh = load_vehicle(vehicle_path(vehicle))
    async with MavLink(spec) as link:
        target = await discover(link, timeout_s=timeout_s)
        version = await px4.request_autopilot_version(link, target)
        findings = check_params(await read_preflight_params(link, target))
        bandwidth = await read_rate_loop_bandwidth(link, target, veh)
    actuators = "supported"
    try:
        px4.check_actuator_output_supported(target, version)
    except Exception as exc:
        actuators = str(exc)
    return {
        "connection": str(spec),
        "target": {"sysid": target.sysid, "compid": target.compid,
                   "autopilot": "PX4" if target.is_px4 else target.autopilot},
        "autopilot_version": ".".join(map(str, version)) if version else None,
        "actuator_output": actuators,
        "params": [{"name": f.name, "value": f.value, "verdict": f.verdict,
                    "explanation": f.explanation} for f in findings],
        "rate_loop_bandwidth_rad_s": [round(b, 2) for b in bandwidth] if bandwidth else None,
        "ok": not any(f.verdict == "fail" for f in findings),
    }


def run(args: argparse.Namespace) -> int:
    if not 0.0 < args.timeout <= 3600.0:  # also refuses nan
        raise QuadinvError(f"--timeout: {args.timeout:g} s must be in (0, 3600]")
    report = asyncio.run(diagnose(args.connect, baud=args.baud, vehicle=args.vehicle,
                                  timeout_s=args.timeout))
    if args.json:
        print(json.dumps(report))
    else:
        t = report["target"]
        print(f"{report['connection']}: autopilot {t['autopilot']} {t['sysid']}/{t['compid']}, "
              f"version {report['autopilot_version'] or 'unknown'}")
        print(f"  --output actuators: {report['actuator_output']}")
        for f in report["params"]:
            mark = {"ok": "ok  ", "warn": "WARN", "fail": "FAIL", "unknown": "??  "}[f["verdict"]]
            print(f"  [{mark}] {f['name']:15s} = {f['value']!s:6s} {f['explanation']}")
        b = report["rate_loop_bandwidth_rad_s"]
        if b:
            print(f"  rate-loop bandwidth (roll, pitch, yaw) on {args.vehicle}: "
                  f"{b[0]}, {b[1]}, {b[2]} rad/s")
        print("  verdict: " + ("ready for offboard" if report["ok"] else
                               "fix the FAIL lines before flying offboard"))
    return 0 if report["ok"] else 1
