"""`quadinv-mav doctor --connect URL`: check a PX4 for what makes offboard flights fail safe.

Discovers the autopilot, reads AUTOPILOT_VERSION, whether a radio is connected (SYS_STATUS) and
the parameters behind the usual SITL and bench failsafes (COM_RCL_EXCEPT, NAV_RCL_ACT,
COM_RC_IN_MODE, NAV_DLL_ACT, COM_OF_LOSS_T, COM_OBL_RC_ACT, COM_OBL_ACT), judges each by the
rules of the PX4 version it reports (docs/PREFLIGHT.md), says what to set, and estimates the
rate-loop bandwidth the rates output uses. `--fix` sets the recommended parameters (PARAM_SET,
confirmed by PARAM_VALUE) and says what it changed. Exit code 0 when nothing fails (after
`--fix`: when everything was set and nothing fails any more), 1 otherwise.
"""

from __future__ import annotations

import argparse
import asyncio
import json
from typing import Any

from quadinv_mav.cli.fly import DEFAULT_CONNECT
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.mission import load_mission, mission_path
from quadinv_mav.errors import QuadinvError
from quadinv_mav.mavlink.connection import parse_connection
from quadinv_mav.mavlink.discovery import discover
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard import px4
from quadinv_mav.offboard.preflight import Finding, mission_extent_of
from quadinv_mav.offboard.preflight_link import apply_fixes, read_preflight, read_rc_present
from quadinv_mav.offboard.rate_loop import read_rate_loop_bandwidth


def register(sub: Any) -> None:
    p = sub.add_parser("doctor", help="explain the PX4 parameters that make offboard fail safe",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", default=DEFAULT_CONNECT, help="connection string")
    p.add_argument("--baud", type=int, default=None, help="serial baud rate")
    p.add_argument("--vehicle", default="sih_quadx", help="vehicle model for the bandwidth")
    p.add_argument("--timeout", type=float, default=10.0, help="discovery timeout, s")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.add_argument("--mission", default=None,
                   help="mission TOML file or name: also check it against the geofence "
                        "(GF_ACTION, GF_MAX_HOR_DIST, GF_MAX_VER_DIST)")
    p.add_argument("--fix", action="store_true",
                   help="set the parameters the findings recommend (PARAM_SET, confirmed by "
                        "PARAM_VALUE) and check again")
    p.set_defaults(func=run)


def _finding_json(f: Finding) -> dict[str, Any]:
    return {"name": f.name, "value": f.value, "verdict": f.verdict,
            "explanation": f.explanation, "source": f.source,
            "fix": f.fix_command if f.fix and f.verdict in ("warn", "fail") else None}


async def diagnose(connect: str, *, baud: int | None = None, vehicle: str = "sih_quadx",
                   timeout_s: float = 10.0, fix: bool = False,
                   mission: str | None = None) -> dict[str, Any]:
    spec = parse_connection(connect, baud=baud)
    veh = load_vehicle(vehicle_path(vehicle))
    extent = None if mission is None else mission_extent_of(load_mission(mission_path(mission)))
    changes = []
    async with MavLink(spec) as link:
        target = await discover(link, timeout_s=timeout_s)
        version = await px4.request_autopilot_version(link, target)
        rc_present = await read_rc_present(link, target)
        findings = await read_preflight(link, target, version, rc_present, extent)
        if fix:
            changes = await apply_fixes(link, target, findings)
            if changes:
                findings = await read_preflight(link, target, version, rc_present, extent)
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
        "rc_present": rc_present,
        "actuator_output": actuators,
        "params": [_finding_json(f) for f in findings],
        "changes": [{"name": c.name, "old": c.old, "new": c.new, "confirmed": c.confirmed,
                     "ok": c.ok, "text": c.text()} for c in changes],
        "rate_loop_bandwidth_rad_s": [round(b, 2) for b in bandwidth] if bandwidth else None,
        "ok": (not any(f.verdict == "fail" for f in findings)
               and all(c.ok for c in changes)),
    }


def run(args: argparse.Namespace) -> int:
    if not 0.0 < args.timeout <= 3600.0:  # also refuses nan
        raise QuadinvError(f"--timeout: {args.timeout:g} s must be in (0, 3600]")
    report = asyncio.run(diagnose(args.connect, baud=args.baud, vehicle=args.vehicle,
                                  timeout_s=args.timeout, fix=args.fix,
                                  mission=args.mission))
    if args.json:
        print(json.dumps(report))
    else:
        print_report(report, args.vehicle, fix=args.fix)
    return 0 if report["ok"] else 1


def print_report(report: dict[str, Any], vehicle: str, *, fix: bool) -> None:
    t = report["target"]
    rc = {True: "connected", False: "none", None: "not reported"}[report["rc_present"]]
    print(f"{report['connection']}: autopilot {t['autopilot']} {t['sysid']}/{t['compid']}, "
          f"version {report['autopilot_version'] or 'unknown'}, radio {rc}")
    print(f"  --output actuators: {report['actuator_output']}")
    for c in report["changes"]:
        print(f"  [{'SET ' if c['ok'] else 'FAIL'}] {c['text']}")
    if fix and not report["changes"]:
        print("  --fix: nothing to change")
    for f in report["params"]:
        mark = {"ok": "ok  ", "warn": "WARN", "fail": "FAIL", "unknown": "??  "}[f["verdict"]]
        print(f"  [{mark}] {f['name']:15s} = {f['value']!s:6s} {f['explanation']}"
              + (f". Fix: `{f['fix']}`" if f["fix"] else ""))
    b = report["rate_loop_bandwidth_rad_s"]
    if b:
        print(f"  rate-loop bandwidth (roll, pitch, yaw) on {vehicle}: "
              f"{b[0]}, {b[1]}, {b[2]} rad/s")
    hint = "" if fix else " (`quadinv-mav doctor --fix` sets them)"
    print("  verdict: " + ("ready for offboard" if report["ok"] else
                           "fix the FAIL lines before flying offboard" + hint))
