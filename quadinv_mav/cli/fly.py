"""`quadinv-mav fly`: fly a mission with the paper's controller over MAVLink (PX4 offboard).

Prints progress (phase, position, error) on stderr while flying and a summary at the end
(`--json`: one JSON object on stdout); records a .tlog of both directions, a CSV of the
control record and a figure next to it. Ctrl-C lands and disarms (a second Ctrl-C aborts).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import signal
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.mission import load_mission, mission_path
from quadinv_mav.errors import LockstepDetected, QuadinvError
from quadinv_mav.mavlink.connection import parse_connection
from quadinv_mav.mavlink.dialect import DEFAULT_COMPID, DEFAULT_SYSID
from quadinv_mav.offboard.flight import FlightConfig, FlightResult
from quadinv_mav.offboard.params import OffboardParams, load_offboard_params

DEFAULT_CONNECT = "udpin://0.0.0.0:14540"


def add_flight_arguments(p: argparse.ArgumentParser, *, mission_default: str | None) -> None:
    """The options shared by `fly` and `demo`."""
    p.add_argument("--mission", default=mission_default, required=mission_default is None,
                   help="mission TOML file or name under configs/missions/")
    p.add_argument("--vehicle", default="sih_quadx",
                   help="vehicle TOML file or name under configs/vehicles/ (default sih_quadx)")
    p.add_argument("--gains", default=None,
                   help="gains TOML file or name under configs/gains/ (default: the vehicle's)")
    p.add_argument("--output", choices=("rates", "actuators"), default="rates",
                   help="rates: SET_ATTITUDE_TARGET body rates + thrust (default); actuators: "
                        "SET_ACTUATOR_CONTROL_TARGET (emulator or PX4 <= 1.13)")
    p.add_argument("--rate", type=float, default=None, help="control loop rate, Hz (250)")
    p.add_argument("--command-deadline", type=float, default=None, metavar="S",
                   help="re-send arming and mode commands for this long before failing (10 s; "
                        "a heartbeat showing them done also ends it; docs/OFFBOARD.md)")
    p.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink",
                   help="MAVLink implementation (mavsdk: MAVSDK's Offboard set_attitude_rate)")
    p.add_argument("--offboard", default=None, metavar="FILE",
                   help="TOML with an [offboard] table (loop, safety limits; docs/OFFBOARD.md)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.add_argument("--log", default=None, metavar="PATH",
                   help="tlog path (default logs/YYYY-MM-DD/flightN/flight.tlog)")
    p.add_argument("--no-figure", action="store_true", help="do not write the figure")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--mqtt", default=None, metavar="URL",
                   help="publish telemetry and accept commands over MQTT (mqtt://host:1883)")
    p.add_argument("--mqtt-id", default=None, metavar="NAME",
                   help="vehicle id on MQTT (default sys<sysid>)")


def register(sub: Any) -> None:
    p = sub.add_parser("fly", help="fly a mission over MAVLink (PX4 offboard)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", default=DEFAULT_CONNECT,
                   help="connection string, pymavlink or MAVSDK syntax "
                        f"(default {DEFAULT_CONNECT})")
    p.add_argument("--baud", type=int, default=None, help="serial baud rate")
    p.add_argument("--lockstep", action="store_true",
                   help="the autopilot is sim_bridge in --lockstep: fly on its simulated clock")
    p.add_argument("--sysid", type=int, default=DEFAULT_SYSID, help="own system id (1)")
    p.add_argument("--compid", type=int, default=DEFAULT_COMPID, help="own component id (191)")
    p.add_argument("--target-sysid", type=int, default=None,
                   help="autopilot system id (default: the one autopilot heard; two are an "
                        "error naming both)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing: sign what is sent and accept only correctly signed "
                        "frames; FILE holds the 32-byte key as 64 hex digits (default "
                        "$QUADINV_SIGNING_KEY; docs/SIGNING.md)")
    p.add_argument("--force", action="store_true",
                   help="fly even when a preflight finding (`quadinv-mav doctor`) says the "
                        "flight would end in a PX4 failsafe")
    add_flight_arguments(p, mission_default=None)
    p.set_defaults(func=run)


def _gains_file(args: argparse.Namespace, vehicle_name: str) -> Path:
    if args.gains is not None:
        return gains_path(args.gains)
    own = gains_path(vehicle_name)
    if own.exists():
        return own
    logging.getLogger("quadinv_mav.cli.fly").warning(
        "no gains file configs/gains/%s.toml for vehicle %r: flying the paper's gains (give "
        "--gains)", vehicle_name, vehicle_name)
    return gains_path("paper")


def _in_range(name: str, flag: str, value: float) -> float:
    """``value`` of a command-line flag for the OffboardParams field ``name``, checked against
    the field's range (a clear error naming the flag)."""
    from quadinv_mav.config.spec import ConfigError, param_info
    info = param_info(OffboardParams, name)
    assert info is not None and info.min is not None and info.max is not None
    if not info.min <= value <= info.max:
        raise ConfigError(f"{flag}: {value:g} {info.unit} must be in {info.min:g}..{info.max:g}")
    return float(value)


def flight_config(args: argparse.Namespace) -> FlightConfig:
    """FlightConfig from the parsed options (validated files, clear errors)."""
    vehicle = load_vehicle(vehicle_path(args.vehicle))
    gp = _gains_file(args, vehicle.name)
    params = load_offboard_params(args.offboard) if args.offboard else OffboardParams()
    if args.rate is not None:
        import dataclasses

        from quadinv_mav.config.spec import ConfigError, param_info
        info = param_info(OffboardParams, "rate_hz")
        assert info is not None and info.min is not None and info.max is not None
        if not info.min <= args.rate <= info.max:
            raise ConfigError(f"--rate: {args.rate:g} Hz must be in {info.min:g}..{info.max:g}")
        params = dataclasses.replace(params, rate_hz=float(args.rate))
    deadline = getattr(args, "command_deadline", None)
    if deadline is not None:
        import dataclasses
        params = dataclasses.replace(params, command_deadline_s=_in_range(
            "command_deadline_s", "--command-deadline", deadline))
    target_sysid = getattr(args, "target_sysid", None)
    if target_sysid is not None and not 1 <= target_sysid <= 255:
        raise QuadinvError(f"--target-sysid: {target_sysid} must be a MAVLink system id, 1..255")
    return FlightConfig(vehicle=vehicle, gains=load_gains(gp), limits=load_limits(gp),
                        mission=load_mission(mission_path(args.mission)), params=params,
                        output=args.output, target_sysid=target_sysid,
                        preflight_force=bool(getattr(args, "force", False)))


def print_progress(d: Mapping[str, Any]) -> None:
    if "event" in d:
        print(f"  t={d['t_s']:6.1f}s  {d['event']}", file=sys.stderr, flush=True)
        return
    p = d["pos_ned_m"]
    print(f"  t={d['t_s']:6.1f}s  {d['phase']:8s} {d['segment']:8s} "
          f"pos NED ({p[0]:7.2f}, {p[1]:7.2f}, {p[2]:7.2f}) m  err {d['err_m'] * 100:7.2f} cm  "
          f"thrust {d['thrust_norm']:.3f}", file=sys.stderr, flush=True)


def print_summary(res: FlightResult, log_dir: Path | None, figure: Path | None) -> None:
    r, m = res.rms_pos_err_m, res.max_pos_err_m
    print(f"mission {res.mission} ({res.output}, {'lockstep' if res.lockstep else 'wall clock'})"
          f": {'completed' if res.mission_completed else 'NOT completed'}")
    print(f"  RMS position error  x {r[0] * 100:.3f}  y {r[1] * 100:.3f}  z {r[2] * 100:.3f} cm")
    print(f"  max position error  x {m[0] * 100:.3f}  y {m[1] * 100:.3f}  z {m[2] * 100:.3f} cm")
    timing = ("simulated time" if res.lockstep else
              f"jitter p99 {res.jitter_p99_ms:.3f} ms, latency p50 {res.latency_p50_us:.0f} us")
    print(f"  loop {res.loop_rate_hz:.1f} Hz, {res.missed_deadlines} missed deadlines, {timing}")
    if res.telemetry_rates_hz:
        print("  telemetry achieved " + ", ".join(f"{k} {v:.0f} Hz"
                                                  for k, v in res.telemetry_rates_hz.items()))
    print(f"  landed {res.landed}, disarmed {res.disarmed}"
          + (f", failsafe: {res.failsafe}" if res.failsafe else ""))
    mq = res.remote.get("mqtt")
    if mq:
        print(f"  mqtt: {mq['commands_received']} commands ({mq['commands_applied']} applied), "
              f"{mq['acks_delivered']} of {mq['acks_sent']} acks delivered"
              + (f", {mq['acks_undelivered']} NOT delivered" if mq["acks_undelivered"] else ""))
    if log_dir is not None:
        print(f"  logs in {log_dir}" + (f" (figure {figure.name})" if figure else ""))


async def fly(args: argparse.Namespace, cfg: FlightConfig, connect: str, *, lockstep: bool,
              sysid: int = DEFAULT_SYSID, compid: int = DEFAULT_COMPID,
              handle_sigint: bool = True) -> tuple[FlightResult, Path | None, Path | None]:
    """Open the link, record the tlog, run the flight (and MQTT), write CSV and figure."""
    from quadinv_mav.logs.tlog import LINK_OUTGOING, LINK_VEHICLE, TlogWriter, default_tlog_path

    spec = parse_connection(connect, baud=getattr(args, "baud", None))
    if args.backend == "mavsdk" and args.mqtt:
        raise QuadinvError("--mqtt needs --backend pymavlink (the MQTT commands drive "
                           "offboard.Flight; the MAVSDK backend has no remote commands)")
    if args.backend == "mavsdk" and getattr(args, "signing_key", None):
        raise QuadinvError("--signing-key needs --backend pymavlink (the MAVSDK backend's "
                           "link is MAVSDK's own)")
    if args.backend == "mavsdk" and lockstep:
        raise QuadinvError("--lockstep needs --backend pymavlink (MAVSDK runs on the wall "
                           "clock: run the emulator in real time, --speed 1)")
    if args.mqtt:
        from quadinv_mav.mqtt.settings import check_topic_level, parse_broker_url

        parse_broker_url(args.mqtt)  # a bad URL or vehicle id now, not after discovery
        if args.mqtt_id is not None:
            check_topic_level("--mqtt-id", args.mqtt_id)
    # a bad key file now, before any I/O (the MAVSDK backend signs nothing: refused above)
    signing = signing_state(args) if args.backend == "pymavlink" else None
    if not args.quiet and not args.json:
        print(f"connecting {spec} (pymavlink: {spec.pymavlink()}), backend {args.backend}",
              file=sys.stderr)
    tlog_path = Path(args.log) if args.log else default_tlog_path()
    try:
        tlog_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise QuadinvError(f"--log {tlog_path}: cannot create its folder: {exc.strerror}"
                           ) from None
    if args.backend == "mavsdk":
        from quadinv_mav.offboard.mavsdk_backend import fly_mavsdk

        with TlogWriter(tlog_path) as tlog:
            def tap(direction: str, frame: bytes) -> None:
                tlog.write(frame, link_id=LINK_OUTGOING if direction == "out" else LINK_VEHICLE)

            holder: list[Any] = []
            with ctrl_c_lands(lambda: holder[0] if holder else None, enabled=handle_sigint):
                res, record = await fly_mavsdk(
                    spec, cfg, tap=tap, on_flight=holder.append,
                    progress=None if args.quiet or args.json else print_progress)
    else:
        try:
            res, record = await _fly_pymavlink(args, cfg, spec, lockstep, sysid, compid,
                                               tlog_path, LINK_VEHICLE, LINK_OUTGOING,
                                               TlogWriter, handle_sigint, signing)
        except LockstepDetected as exc:
            if lockstep:
                raise
            # found before arming: keep that recording, fly again on the emulator's clock
            with contextlib.suppress(OSError):
                tlog_path.replace(tlog_path.with_suffix(".wallclock.tlog"))
            print(f"fly: the autopilot's clock ran {exc.ratio:.2f}x wall time: it is a "
                  "lockstep emulator; flying on its clock (as with --lockstep)",
                  file=sys.stderr)
            res, record = await _fly_pymavlink(args, cfg, spec, True, sysid, compid,
                                               tlog_path, LINK_VEHICLE, LINK_OUTGOING,
                                               TlogWriter, handle_sigint, signing)
    record.write_csv(tlog_path.with_name("control.csv"))
    figure = None
    if not args.no_figure:
        from quadinv_mav.offboard.figure import plot_flight

        figure = plot_flight(record, tlog_path.with_name("flight.png"),
                             f"{cfg.mission.name} on {cfg.vehicle.name} ({cfg.output})")
    (tlog_path.with_name("summary.json")).write_text(json.dumps(res.to_json(), indent=1))
    return res, tlog_path.parent, figure


async def _fly_pymavlink(args: argparse.Namespace, cfg: FlightConfig, spec: Any, lockstep: bool,
                         sysid: int, compid: int, tlog_path: Path, link_in: int, link_out: int,
                         writer_cls: Any, handle_sigint: bool, signing: Any = None
                         ) -> tuple[FlightResult, Any]:
    from quadinv_mav.mavlink.link import MavLink
    from quadinv_mav.offboard.clock import LockstepClock, WallClock
    from quadinv_mav.offboard.flight import Flight

    clock: WallClock | LockstepClock = LockstepClock() if lockstep else WallClock()
    stamp = lockstep_stamp(clock) if isinstance(clock, LockstepClock) else None
    with writer_cls(tlog_path) as tlog:
        def tap(direction: str, frame: bytes) -> None:
            tlog.write(frame, None if stamp is None else stamp(),
                       link_out if direction == "out" else link_in)

        async with MavLink(spec, sysid=sysid, compid=compid, clock=clock, tap=tap,
                           signing=signing) as link:
            progress = None if args.quiet or args.json else print_progress
            flight = Flight(link, cfg, clock, progress=progress, vehicle_id=args.mqtt_id)
            with ctrl_c_lands(lambda: flight, enabled=handle_sigint):
                if args.mqtt:
                    res = await _with_mqtt(flight, args.mqtt)
                else:
                    res = await flight.run()
    return res, flight.record


def signing_state(args: argparse.Namespace) -> Any:
    """The link's SigningState from ``--signing-key FILE`` or $QUADINV_SIGNING_KEY (None:
    unsigned; always None for a command without ``--signing-key``, e.g. ``demo``, whose
    emulator has no key). The key is never printed; the fingerprint names it."""
    from quadinv_mav.mavlink.signing import SigningState, resolve_key

    if not hasattr(args, "signing_key"):
        return None
    key = resolve_key(args.signing_key)
    if key is None:
        return None
    if not getattr(args, "quiet", False) and not getattr(args, "json", False):
        print(f"signing with key {key.fingerprint}", file=sys.stderr)
    return SigningState(key)


@contextlib.contextmanager
def ctrl_c_lands(flight: Callable[[], Any], *, enabled: bool = True) -> Iterator[None]:
    """SIGINT while flying: the first lands and disarms (``flight().request_land("Ctrl-C")``),
    a second aborts (every task cancelled). Before takeoff (no flight yet, or phase connect /
    prestream and not armed) it cancels the running task: KeyboardInterrupt, exit 130.
    ``flight`` returns the running ``Flight`` or ``MavsdkFlight`` (None until it exists)."""
    if not enabled:
        yield
        return
    loop = asyncio.get_running_loop()
    main_task = asyncio.current_task()
    presses = [0]

    def on_sigint() -> None:
        presses[0] += 1
        f = flight()
        if f is None or (f.phase in ("connect", "prestream") and not f.tracker.armed):
            print("Ctrl-C before takeoff: stopping", file=sys.stderr)
            if main_task is not None:
                main_task.cancel()
        elif presses[0] == 1:
            print("Ctrl-C: landing and disarming (again to abort)", file=sys.stderr)
            f.request_land("Ctrl-C")
        else:
            for t in asyncio.all_tasks(loop):
                t.cancel()

    loop.add_signal_handler(signal.SIGINT, on_sigint)
    try:
        yield
    finally:
        loop.remove_signal_handler(signal.SIGINT)


def lockstep_stamp(clock: Any, start_unix_us: int | None = None) -> Callable[[], int]:
    """Record times of a lockstep tlog, UNIX us: the wall time the recording started plus the
    simulated time since the first tick acknowledgement (before it: the start). A 24 s
    simulated flight then lasts 24 s in the log, however fast it ran."""
    import time

    start = time.time_ns() // 1000 if start_unix_us is None else start_unix_us
    first: list[float] = []

    def stamp() -> int:
        if not first:
            if not clock.acks:
                return start
            first.append(clock.now())
        return start + round((clock.now() - first[0]) * 1e6)

    return stamp


async def _with_mqtt(flight: Any, url: str) -> FlightResult:
    from quadinv_mav.mqtt.adapter import MqttAdapter

    await flight.connect()  # the default MQTT id is sys<the vehicle's sysid>
    mqtt = MqttAdapter(url, flight.vehicle_id, flight)
    async with mqtt:
        flight.sinks = (mqtt,)
        result: FlightResult = await flight.run()
    # after the adapter's exit: the acks it flushed, and those it could not (docs/MQTT.md)
    result.remote["mqtt"] = mqtt.summary().to_json()
    return result


def run(args: argparse.Namespace) -> int:
    cfg = flight_config(args)
    res, log_dir, figure = run_flight(fly(args, cfg, args.connect, lockstep=args.lockstep,
                                          sysid=args.sysid, compid=args.compid))
    if args.json:
        print(json.dumps(res.to_json()))
    else:
        print_summary(res, log_dir, figure)
    return exit_code(res)


def run_flight(coro: Any) -> Any:
    """asyncio.run with the CLI's error mapping: the first QuadinvError of a task group, and
    Ctrl-C before takeoff (the flight task cancelled) as KeyboardInterrupt (exit 130)."""
    try:
        try:
            return asyncio.run(coro)
        except* QuadinvError as eg:
            raise eg.exceptions[0] from None
    except asyncio.CancelledError:
        raise KeyboardInterrupt from None


COMMANDED_ENDS = frozenset({"remote land"})
"""Landing reasons that are an ordered end of the flight, not a failsafe (exit 0 when the
vehicle ends landed and disarmed). A remote abort stays non-zero: the mission was aborted."""


def exit_code(res: FlightResult) -> int:
    """0 flown (mission completed, or a commanded land over MQTT) and landed + disarmed;
    130 landed after Ctrl-C; 1 anything else (a failsafe, an abort, not landed/disarmed)."""
    down = res.landed and res.disarmed
    if res.failsafe == "Ctrl-C" and down:
        return 130
    return 0 if down and (not res.failsafe or res.failsafe in COMMANDED_ENDS) else 1

