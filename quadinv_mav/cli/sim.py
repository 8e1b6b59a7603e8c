"""`quadinv-mav sim`: run the emulated PX4 autopilot (sim_bridge) until interrupted."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
from typing import Any

from quadinv_mav.config.spec import ConfigError


def _home(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--home: expected LAT,LON,ALT, got {text!r}") from None
    return lat, lon, alt


def _version(text: str) -> tuple[int, int, int]:
    try:
        parts = tuple(int(x) for x in text.split("."))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--px4-version: expected X.Y.Z, got {text!r}") from None
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"--px4-version: expected X.Y.Z, got {text!r}")
    return parts[0], parts[1], parts[2]


def register(sub: Any) -> None:
    p = sub.add_parser("sim", help="run the emulated PX4 autopilot (MAVLink over UDP)")
    p.add_argument("--vehicle", default="sih_quadx",
                   help="vehicle file or name in configs/vehicles (default sih_quadx)")
    p.add_argument("--instance", type=int, default=0,
                   help="SITL instance N: API udp 14580+N -> 14540+N, GCS udp 18570+N -> 14550")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true",
                       help="simulated time advances one quantum per received setpoint")
    clock.add_argument("--speed", type=float, default=1.0,
                       help="real-time mode: simulated seconds per wall second (default 1)")
    p.add_argument("--lockstep-rate", type=int, default=250, help="lockstep quantum rate, Hz")
    p.add_argument("--physics-rate", type=int, default=1000, help="physics rate, Hz")
    p.add_argument("--home", type=_home, default=None, help="home LAT,LON,ALT (deg, deg, m AMSL)")
    p.add_argument("--px4-version", type=_version, default=(1, 14, 3),
                   help="PX4 version to report (1.13.x accepts SET_ACTUATOR_CONTROL_TARGET)")
    p.add_argument("--api-port", type=int, default=None, help="override the API link's UDP port")
    p.add_argument("--api-target", default=None, help="override the API link's HOST:PORT target")
    p.add_argument("--no-gcs", action="store_true", help="do not open the GCS link")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a PX4 parameter at boot (repeatable)")
    p.set_defaults(func=run)


def _params(items: list[str]) -> tuple[tuple[str, float], ...]:
    out = []
    for it in items:
        name, sep, value = it.partition("=")
        try:
            out.append((name.strip().upper(), float(value)))
        except ValueError:
            raise ConfigError(f"--param {it!r}: expected NAME=VALUE") from None
        if not sep:
            raise ConfigError(f"--param {it!r}: expected NAME=VALUE")
    return tuple(out)


def _target(text: str | None) -> tuple[str, int] | None:
    if text is None:
        return None
    host, _, port = text.rpartition(":")
    try:
        return (host or "127.0.0.1", int(port))
    except ValueError:
        raise ConfigError(f"--api-target {text!r}: expected HOST:PORT") from None


async def _main(args: argparse.Namespace) -> int:
    from sim_bridge import SimBridge, SimConfig
    from sim_bridge.console import Console

    kwargs: dict[str, Any] = dict(
        instance=args.instance, lockstep=args.lockstep, speed=args.speed,
        lockstep_rate_hz=args.lockstep_rate, physics_rate_hz=args.physics_rate,
        px4_version=args.px4_version, api_port=args.api_port,
        api_target=_target(args.api_target), gcs_link=not args.no_gcs,
        px4_params=_params(args.param),
    )
    if args.home is not None:
        kwargs["home"] = args.home
    config = SimConfig.from_vehicle_file(args.vehicle, **kwargs)
    holder: list[Any] = []
    console = Console(lambda: holder[0].time_s if holder else 0.0)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError):
            loop.add_signal_handler(sig, stop.set)
    async with SimBridge(config, on_event=console) as sim:
        holder.append(sim)
        print(f"sim: ready (sysid {sim.sysid}, API udp {sim.api_port}"
              + (f", GCS udp {sim.gcs_port}" if sim.gcs_port else "") + "); Ctrl-C to stop",
              flush=True)
        await stop.wait()
        print("sim: stopping", flush=True)
    return 0


def run(args: argparse.Namespace) -> int:
    return asyncio.run(_main(args))
