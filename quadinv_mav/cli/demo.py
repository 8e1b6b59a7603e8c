"""`quadinv-mav demo`: start the bundled emulator and fly the paper's Case 1 over MAVLink.

The emulator (sim_bridge) runs in this process in lockstep on a free UDP port; the flight is
the same code as `quadinv-mav fly` (real UDP, MAVLink 2, the PX4 offboard sequence). Prints
the summary and writes the tlog, the control record and the figure under logs/.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
from pathlib import Path
from typing import Any

from quadinv_mav.cli.fly import (
    add_flight_arguments,
    exit_code,
    flight_config,
    fly,
    print_summary,
    run_flight,
)
from quadinv_mav.errors import QuadinvError
from quadinv_mav.offboard.flight import FlightResult

# PX4 parameters of the emulated autopilot for a demo without a radio (what `doctor` advises):
# offboard and hold (used on stale telemetry) excepted from RC loss.
SITL_NO_RC = (("COM_RCL_EXCEPT", 6),)
# The vehicle files' [px4_params] tune the emulated PX4 for each vehicle (the paper vehicle's
# rate loop: MC_*RATE_P 10 / 60 there, about 40 rad/s roll/pitch, 8 rad/s yaw).


def emulator_params(vehicle_name: str) -> tuple[tuple[str, float], ...]:
    """PX4 parameters the demo adds on top of the vehicle file's [px4_params]."""
    del vehicle_name
    return SITL_NO_RC


def register(sub: Any) -> None:
    p = sub.add_parser("demo", help="start the emulator and fly the paper's Case 1 over MAVLink",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_flight_arguments(p, mission_default="paper_case1")
    p.set_defaults(vehicle="paper")
    p.add_argument("--realtime", action="store_true",
                   help="run the emulator on the wall clock instead of lockstep")
    p.set_defaults(func=run)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def demo(args: argparse.Namespace) -> tuple[FlightResult, Path | None, Path | None]:
    from sim_bridge.bridge import SimBridge, SimConfig

    if args.backend == "mavsdk" and not args.realtime:
        # MAVSDK has no lockstep: its setpoints would pace the emulator's time
        print("demo --backend mavsdk: the emulator runs in real time (MAVSDK has no lockstep)",
              file=sys.stderr)
        args.realtime = True
    cfg = flight_config(args)
    if args.realtime and cfg.vehicle.name == "paper" and cfg.output == "rates":
        # measured: on the wall clock the paper's vehicle (1 kg, I = 5/5/15 kg m^2, about
        # 1 rad/s^2 of torque headroom) flown through the rates mapping oscillates in roll and
        # pitch after lift-off, saturates its torque and flies away; in lockstep, or with
        # --output actuators on the wall clock, it tracks Case 1 to 0.1-0.2 mm (OFFBOARD.md)
        why = "--backend mavsdk runs on the wall clock" if args.backend == "mavsdk" \
            else "drop --realtime, use --output actuators"
        raise QuadinvError("demo: the paper's vehicle flies --output rates only in lockstep (on "
                           "the wall clock its attitude loop diverges: about 1 rad/s^2 of "
                           f"torque headroom); {why}, or use --vehicle sih_quadx")
    port = _free_udp_port()
    px4_version = (1, 13, 3) if args.output == "actuators" else (1, 14, 3)
    sim_cfg = SimConfig.from_vehicle_file(
        args.vehicle, api_port=0, api_target=("127.0.0.1", port), gcs_link=False,
        lockstep=not args.realtime, px4_params=emulator_params(cfg.vehicle.name),
        px4_version=px4_version)
    async with SimBridge(sim_cfg):
        return await fly(args, cfg, f"udpin://127.0.0.1:{port}", lockstep=not args.realtime)


def run(args: argparse.Namespace) -> int:
    res, log_dir, figure = run_flight(demo(args))
    if args.json:
        print(json.dumps(res.to_json()))
    else:
        print_summary(res, log_dir, figure)
    return exit_code(res)
