"""`quadinv-mav identify LOG`: hover thrust and thrust curve, linear drag and the autopilot's
rate loop from a flight log (.tlog, a `fly` tlog, or a PX4 .ulg), written as a vehicle TOML
that `fly --vehicle` accepts."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from quadinv_mav.errors import QuadinvError


def register(sub: Any) -> None:
    p = sub.add_parser("identify", help="identify a vehicle from a flight log (vehicle TOML)",
                       description=__doc__)
    p.add_argument("log", help="a .tlog or .ulg")
    p.add_argument("--base", default="sih_quadx", metavar="VEHICLE",
                   help="vehicle file (or name in configs/vehicles) for what a log cannot tell: "
                        "mass, inertia, geometry (default sih_quadx)")
    p.add_argument("--name", default=None,
                   help="vehicle name in the file (default: the base's, so that `fly` finds "
                        "the base's gains file configs/gains/<name>.toml)")
    p.add_argument("--mass-kg", type=float, default=None,
                   help="the vehicle's mass if known (default: the base's); thrust and drag "
                        "are identified per unit mass and scaled by it")
    p.add_argument("--out", default=None, metavar="FILE.toml",
                   help="write the vehicle file here (default: print it)")
    p.add_argument("--json", action="store_true", help="print the estimates as JSON instead")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
    from quadinv_mav.identify.vehicle_file import identify, vehicle_toml
    from quadinv_mav.logs.telemetry import load_telemetry

    path = Path(args.log)
    if not path.is_file():
        raise QuadinvError(f"{path}: no such file")
    base_path = vehicle_path(args.base)
    base = load_vehicle(base_path)
    if args.mass_kg is not None:
        import dataclasses

        if not 0.01 <= args.mass_kg <= 1e4:
            raise QuadinvError(f"--mass-kg: {args.mass_kg:g} kg must be in 0.01..10000")
        base = dataclasses.replace(base, mass_kg=float(args.mass_kg))
    ident = identify(load_telemetry(path))
    if args.json:
        print(json.dumps(ident.to_json()))
        return 0
    if ident.hover_thrust is None and ident.drag_per_mass_1_s is None and not ident.rate_loop:
        raise QuadinvError(f"{path}: nothing to identify (no commanded thrust with airborne "
                           "data, no fast flight with an IMU, no commanded body rates)")
    name = args.name or base.name
    text = vehicle_toml(ident, base, str(args.base), name)
    if args.out:
        out = Path(args.out)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(text)
        except OSError as exc:
            raise QuadinvError(f"--out {out}: {exc.strerror}") from None
        print(f"identify: wrote {out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
