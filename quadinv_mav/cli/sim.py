"""`quadinv-mav sim`: run the emulated PX4 autopilot (sim_bridge) until interrupted.

``--log PATH`` records the API link's frames both ways as a .tlog that reads like a client's
(the vehicle's frames on link 0, what clients sent on link 3; in lockstep stamped with the
recording start + simulated time). ``--mqtt URL`` publishes the ground truth on
``<prefix>/<id>/ground_truth`` (default id ``sys<sysid>``, the flight's default too, so that
``mqtt-monitor`` shows both in one row).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from quadinv_mav.cli import eventloop
from quadinv_mav.config.spec import ConfigError
from quadinv_mav.mavlink.relay import split_frames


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
    p.add_argument("--pipeline", action="store_true",
                   help="with --lockstep: compute the next quantum while the client computes; "
                        "each setpoint takes effect one quantum later (a fixed link delay)")
    p.add_argument("--spin-us", type=int, default=0, metavar="US",
                   help="with --lockstep: poll for the client's next datagram for up to US "
                        "microseconds instead of sleeping (faster lockstep, costs a CPU)")
    p.add_argument("--physics-rate", type=int, default=1000, help="physics rate, Hz")
    p.add_argument("--home", type=_home, default=None, help="home LAT,LON,ALT (deg, deg, m AMSL)")
    p.add_argument("--px4-version", type=_version, default=(1, 14, 3),
                   help="PX4 version to report (1.13.x accepts SET_ACTUATOR_CONTROL_TARGET)")
    p.add_argument("--api-port", type=int, default=None, help="override the API link's UDP port")
    p.add_argument("--api-target", default=None, help="override the API link's HOST:PORT target")
    p.add_argument("--no-gcs", action="store_true", help="do not open the GCS link")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a PX4 parameter at boot (repeatable)")
    p.add_argument("--param-file", default=None, metavar="PATH",
                   help="saved parameters (as PX4's parameter file): loaded at boot, written on "
                        "PARAM_SET and PREFLIGHT_STORAGE; --param still wins at boot")
    p.add_argument("--log", default=None, metavar="PATH",
                   help="record the API link both ways as a .tlog (as a client's log reads)")
    p.add_argument("--mqtt", default=None, metavar="URL",
                   help="publish the ground truth over MQTT (mqtt://host:1883)")
    p.add_argument("--mqtt-id", default=None, metavar="NAME",
                   help="vehicle id on MQTT (default sys<sysid>, as `fly` uses)")
    p.add_argument("--mqtt-rate", type=float, default=10.0, metavar="HZ",
                   help="ground-truth publish rate, Hz (default 10)")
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
        lockstep_pipeline=args.pipeline, lockstep_spin_us=args.spin_us,
        px4_version=args.px4_version, api_port=args.api_port,
        api_target=_target(args.api_target), gcs_link=not args.no_gcs,
        px4_params=_params(args.param),
        param_file=Path(args.param_file) if args.param_file else None,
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
    async with contextlib.AsyncExitStack() as stack:
        sim = await stack.enter_async_context(SimBridge(config, on_event=console))
        holder.append(sim)
        extra = ""
        writer = None
        if args.log:
            from quadinv_mav.logs.tlog import TlogWriter

            path = Path(args.log)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ConfigError(f"--log {path}: cannot create its folder: {exc.strerror}"
                                  ) from None
            writer = stack.enter_context(TlogWriter(path))
            record_api_link(sim, writer, lockstep=args.lockstep)
            extra += f", recording {path}"
        if args.mqtt:
            from quadinv_mav.mqtt.ground_truth import GroundTruthPublisher

            vid = args.mqtt_id or f"sys{sim.sysid}"
            pub = await stack.enter_async_context(
                GroundTruthPublisher(args.mqtt, vid, rate_hz=args.mqtt_rate))
            feeder = asyncio.create_task(feed_ground_truth(sim, pub, args.mqtt_rate),
                                         name="ground truth")
            stack.push_async_callback(_cancel, feeder)
            extra += f", ground truth on {pub.topic}"
        print(f"sim: ready (sysid {sim.sysid}, API udp {sim.api_port}"
              + (f", GCS udp {sim.gcs_port}" if sim.gcs_port else "") + extra
              + "); Ctrl-C to stop", flush=True)
        await stop.wait()
        print("sim: stopping", flush=True)
        if writer is not None and writer.error is not None:
            print(f"sim: {writer.error}; the log holds the {writer.records} records before it",
                  file=sys.stderr, flush=True)
            return 1
    return 0


async def _cancel(task: asyncio.Task[Any]) -> None:
    task.cancel()
    await asyncio.wait([task])


async def feed_ground_truth(sim: Any, pub: Any, rate_hz: float) -> None:
    """Offer the emulator's true state to the publisher at its rate (wall clock)."""
    period = 1.0 / rate_hz
    while True:
        tr = sim.truth
        pub.publish(t_s=tr.time_s, position_ned_m=tr.position_ned_m,
                    velocity_ned_m_s=tr.velocity_ned_m_s, q_ned_frd=tr.q_ned_frd,
                    omega_frd_rad_s=tr.omega_frd_rad_s)
        await asyncio.sleep(period)


class _TappedTransport:
    """The API link's datagram transport with every whole frame sent handed to ``tap``."""

    def __init__(self, inner: Any, tap: Callable[[str, bytes], None]) -> None:
        self._inner = inner
        self._tap = tap

    def sendto(self, data: bytes, addr: Any = None) -> None:
        for frame in split_frames(data):
            self._tap("out", frame)
        self._inner.sendto(data, addr)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def record_api_link(sim: Any, writer: Any, *, lockstep: bool) -> None:
    """Tap the emulator's API link into ``writer``: frames the emulator receives (a client's)
    on link 3, those it sends on link 0. Lockstep stamps: the start + simulated time.

    sim_bridge has no frame tap of its own: this wraps the link's transport (sends) and its
    ``datagram_received`` (receives) from outside, without changing what goes over the wire.
    """
    from quadinv_mav.logs.tlog import LINK_OUTGOING, LINK_VEHICLE

    start_us = time.time_ns() // 1000
    t0_s = sim.time_s

    def tap(direction: str, frame: bytes) -> None:
        t_us = start_us + round((sim.time_s - t0_s) * 1e6) if lockstep else None
        writer.write(frame, t_us, LINK_OUTGOING if direction == "in" else LINK_VEHICLE)

    link = sim.api
    if link is None or link.transport is None:
        raise ConfigError("sim --log: the API link is not open")
    link.transport = _TappedTransport(link.transport, tap)
    received = link.datagram_received

    def datagram_received(data: bytes, addr: Any) -> None:
        for frame in split_frames(data):
            tap("in", frame)
        received(data, addr)

    link.datagram_received = datagram_received


def run(args: argparse.Namespace) -> int:
    return eventloop.run(_main(args))
