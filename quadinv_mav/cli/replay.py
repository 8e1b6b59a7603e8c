"""`quadinv-mav replay LOG`: summarise, export, controller-replay or re-stream a .tlog / .ulg."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from quadinv_mav.errors import QuadinvError


def register(sub: Any) -> None:
    p = sub.add_parser("replay", help="summarise / export / controller-replay a .tlog or .ulg",
                       description="Read a MAVLink .tlog or PX4 .ulg robustly and summarise it; "
                       "export messages; run the controller offline against it; re-stream it.")
    p.add_argument("log", nargs="+",
                   help="the .tlog or .ulg file; several files, folders or globs "
                        "('logs/**/*.tlog') summarise an archive, one row per file")
    p.add_argument("--summary", type=Path, metavar="OUT.parquet",
                   help="archive: write the rows here (.parquet, or .csv)")
    p.add_argument("--workers", type=int, default=None,
                   help="archive: local worker processes (default: every core)")
    p.add_argument("--dask", default=None, metavar="tcp://HOST:8786",
                   help="archive: read on this Dask scheduler's workers")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--types", action="append", metavar="T1,T2",
                   help="only these message types (wildcards allowed, e.g. 'ATTITUDE*')")
    p.add_argument("--nottypes", action="append", metavar="T1,T2",
                   help="leave out these message types")
    p.add_argument("--format", choices=("csv", "json"),
                   help="export the (selected) messages instead of summarising")
    p.add_argument("--out", type=Path, help="export / JSON output file (default: stdout)")
    p.add_argument("--dialect", default="all",
                   help="pymavlink dialect for .tlog decoding (default: all)")
    p.add_argument("--controller", action="store_true",
                   help="rebuild the state timeline and run the controller offline against it")
    p.add_argument("--mission", help="mission name or TOML: the reference for --controller "
                   "(default: the recorded trajectory, smoothed), the mission for --reflight")
    p.add_argument("--vehicle", help="vehicle name or TOML for --controller / --reflight "
                   "(default: sih_quadx)")
    p.add_argument("--rate", type=float, default=50.0, help="timeline rate, Hz (default 50)")
    p.add_argument("--plot", type=Path, help="write a figure (PNG) here: the log overview, or "
                   "with --controller the controller replay")
    p.add_argument("--stream", metavar="URL",
                   help="re-stream the log's vehicle messages to udpout:HOST:PORT")
    p.add_argument("--speed", type=float, default=1.0, help="re-stream speed factor (default 1)")
    p.add_argument("--reflight", action="store_true",
                   help="fly the mission of a `fly`/`demo` tlog again against the emulator in "
                   "lockstep and compare the controller's commands (--mission, --vehicle; "
                   "default: the mission in summary.json beside the log, sih_quadx)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")
    p.set_defaults(func=run)


def _split(values: list[str] | None) -> list[str] | None:
    if not values:
        return None
    return [t.strip() for v in values for t in v.split(",") if t.strip()]


def _open_out(args: argparse.Namespace) -> Any:
    if args.out is None:
        return sys.stdout
    try:
        return open(args.out, "w", newline="")  # closed by the caller
    except OSError as exc:
        raise QuadinvError(f"cannot write {args.out}: {exc}") from None


def _run_archive(args: argparse.Namespace) -> int:
    """Many logs: one summary row each (an error row for a file that cannot be read)."""
    from quadinv_mav.campaign.executors import map_dask, map_local
    from quadinv_mav.logs.archive import archive_error_row, archive_row, expand
    from quadinv_mav.logs.progress import Progress

    files = [str(f) for f in expand(list(args.log))]
    if not files:
        raise QuadinvError("no .tlog or .ulg file in " + " ".join(args.log))
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise QuadinvError(f"--workers: {args.workers} must be 1..1024")
    bar = Progress("archive", enabled=args.progress)
    rows = []
    it = (map_dask(files, archive_row, args.dask, archive_error_row) if args.dask
          else map_local(files, archive_row, args.workers, archive_error_row))
    try:
        for row in it:
            rows.append(row)
            bar(len(rows), len(files))
    finally:
        bar.close()
    rows.sort(key=lambda r: r["file"])
    if args.summary is not None:
        from quadinv_mav.campaign.results import table_from_rows

        table = table_from_rows(rows)
        try:
            if args.summary.suffix.lower() == ".csv":
                import pyarrow.csv as pacsv

                pacsv.write_csv(table, args.summary)
            else:
                import pyarrow.parquet as pq

                pq.write_table(table, args.summary)
        except OSError as exc:
            raise QuadinvError(f"--summary {args.summary}: {exc.strerror}") from None
    if args.json:
        print(json.dumps(rows, default=str))
    else:
        bad = [r for r in rows if r.get("error")]
        n_msgs = sum(int(r.get("messages") or 0) for r in rows)
        print(f"{len(rows)} logs, {n_msgs} messages, {len(bad)} unreadable"
              + (f" -> {args.summary}" if args.summary else ""))
        for r in rows:
            if r.get("error"):
                print(f"  {r['file']}: {r['error']}")
            else:
                print(f"  {r['file']}: {r['vehicle']} {r['firmware']} {r['duration_s']:.0f} s, "
                      f"{r['messages']} messages, modes {r['flight_modes'] or '-'}, "
                      f"{r['failsafes']} failsafe texts")
    return 0


def run(args: argparse.Namespace) -> int:
    from quadinv_mav.logs.progress import Progress

    logs: list[str] = args.log
    if (len(logs) > 1 or args.summary is not None or args.dask is not None
            or any(c in logs[0] for c in "*?[") or Path(logs[0]).is_dir()):
        return _run_archive(args)
    path = args.log = Path(logs[0])
    if not path.exists():
        raise QuadinvError(f"log {path} does not exist (give a .tlog or .ulg file)")
    if not path.is_file():
        kind = "a directory" if path.is_dir() else "not a regular file"
        raise QuadinvError(f"log {path} is {kind} (give a .tlog or .ulg file)")
    progress = Progress(f"reading {path.name}", enabled=args.progress)
    if not args.speed > 0:  # NaN too
        raise QuadinvError(f"--speed must be > 0, got {args.speed}")
    if not 1.0 <= args.rate <= 1000.0:
        raise QuadinvError(f"--rate must be in 1..1000 Hz, got {args.rate}")
    if path.suffix.lower() == ".ulg":
        return _run_ulog(args, path, progress)
    from quadinv_mav.logs.tlog_reader import TlogReader

    reader = TlogReader(path, dialect=args.dialect, progress=progress)
    reader.check_is_tlog()  # a file that is not a tlog: one line now, not a scan to its end
    try:
        if args.stream:
            from quadinv_mav.logs.restream import restream

            sent = restream(reader, args.stream, speed=args.speed,
                            types=_split(args.types), nottypes=_split(args.nottypes))
            print(f"sent {sent} messages to {args.stream}", file=sys.stderr)
            return 0
        if args.reflight:
            return _run_reflight(args, path)
        if args.controller:
            return _run_controller(args, path, progress)
        if args.format:
            from quadinv_mav.logs.export import export, select_msgids

            wanted = select_msgids(reader, _split(args.types), _split(args.nottypes))
            out = _open_out(args)
            try:
                n = export(reader, wanted, args.format, out)
            finally:
                if out is not sys.stdout:
                    out.close()
            progress.close()
            print(f"exported {n} messages", file=sys.stderr)
            return 0
        from quadinv_mav.logs.summary import summarize_tlog

        summary = summarize_tlog(reader)
        if args.types or args.nottypes:
            _filter_types(summary, _split(args.types), _split(args.nottypes))
    finally:
        progress.close()
    if args.plot:
        _summary_plot(args, path, summary)
    _emit_summary(args, summary)
    return 0


def _summary_plot(args: argparse.Namespace, path: Path, summary: dict[str, Any]) -> None:
    from quadinv_mav.logs.summary_figure import summary_figure
    from quadinv_mav.logs.telemetry import load_telemetry

    summary_figure(args.plot, load_telemetry(path, dialect=args.dialect), summary)
    summary["figure"] = str(args.plot)


def _filter_types(summary: dict[str, Any], types: list[str] | None,
                  nottypes: list[str] | None) -> None:
    """Keep only the selected types in the per-type tables (``messages`` stays the total)."""
    import fnmatch

    inc = [t.upper() for t in types] if types else ["*"]
    exc = [t.upper() for t in nottypes] if nottypes else []
    for key in ("by_type", "rates_hz"):  # case-insensitive: MAVLink types and ULog topics
        summary[key] = {k: v for k, v in summary[key].items()
                        if any(fnmatch.fnmatchcase(k.upper(), p) for p in inc)
                        and not any(fnmatch.fnmatchcase(k.upper(), p) for p in exc)}


def _run_ulog(args: argparse.Namespace, path: Path, progress: Any) -> int:
    from quadinv_mav.logs.ulog import summarize_ulog

    if args.stream or args.format:
        raise QuadinvError("--stream and --format work on .tlog files; a .ulg has no MAVLink")
    if args.controller:
        return _run_controller(args, path, progress)
    summary = summarize_ulog(path, progress)
    progress.close()
    if args.types or args.nottypes:
        _filter_types(summary, _split(args.types), _split(args.nottypes))
    if args.plot:
        _summary_plot(args, path, summary)
    _emit_summary(args, summary)
    return 0


def _run_controller(args: argparse.Namespace, path: Path, progress: Any) -> int:
    from quadinv_mav.logs.controller_replay import replay_controller

    result = replay_controller(path, rate_hz=args.rate, mission=args.mission,
                               vehicle=args.vehicle, plot=args.plot, dialect=args.dialect,
                               progress=progress)
    progress.close()
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:32s} {value}")
    return 0


def _run_reflight(args: argparse.Namespace, path: Path) -> int:
    import asyncio
    import tempfile

    from quadinv_mav.cli.demo import demo
    from quadinv_mav.cli.main import build_parser
    from quadinv_mav.logs.reflight import command_stream, compare_streams

    meta: dict[str, Any] = {}
    summary = path.with_name("summary.json")
    if summary.is_file():
        try:
            meta = json.loads(summary.read_text())
        except (OSError, ValueError):
            meta = {}
    mission = str(args.mission) if args.mission else meta.get("mission")
    if not mission:
        raise QuadinvError(f"--reflight needs --mission (no summary.json beside {path})")
    vehicle = str(args.vehicle) if args.vehicle else "sih_quadx"
    recorded = command_stream(path)
    if not recorded.setpoints:
        raise QuadinvError(f"--reflight: {path} holds no setpoints sent by a client (link 3); "
                           "it needs a tlog written by `fly`, `demo` or `sim --log`")
    with tempfile.TemporaryDirectory(prefix="reflight") as tmp:
        again = Path(tmp) / "flight.tlog"
        ns = build_parser().parse_args([
            "demo", "--mission", mission, "--vehicle", vehicle,
            "--output", str(meta.get("output", "rates")), "--log", str(again), "--no-figure",
            "--quiet", "--json"])
        asyncio.run(demo(ns))
        result = compare_streams(recorded, command_stream(again))
    result.update({"log": str(path), "mission": mission, "vehicle": vehicle})
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:20s} {value}")
    return 0 if result["identical"] else 1


def _emit_summary(args: argparse.Namespace, s: dict[str, Any]) -> None:
    if args.json:
        text = json.dumps(s)
        if args.out:
            out = _open_out(args)
            out.write(text + "\n")
            out.close()
        else:
            print(text)
        return
    empty = " (the file is empty)" if s.get("bytes") == 0 else ""
    print(f"{s.get('file')}: {s['messages']} messages, {s['duration_s']:.1f} s{empty}")
    for v in s["vehicles"]:
        if "sysid" in v and s.get("format") != "ulog":
            clock = (f", vehicle clock {v['vehicle_clock_s']:.1f} s"
                     if v.get("vehicle_clock_s") is not None else "")
            print(f"  vehicle {v['sysid']}/{v['compid']}: {v.get('autopilot')} "
                  f"{v.get('type')} firmware {v.get('firmware')} ({v.get('messages')} messages"
                  f"{clock})")
        else:
            print("  vehicle: " + ", ".join(f"{k} {x}" for k, x in v.items() if x is not None))
    if s.get("timeline"):
        print("  modes / arming:")
        for e in s["timeline"]:
            print(f"    {e['t_s']:9.2f} s  {e.get('sysid', '')}  "
                  f"{'ARMED   ' if e['armed'] else 'disarmed'}  {e['mode']}")
    skipped = s.get("skipped") or {}
    print(f"  skipped: {sum(skipped.values())} bytes "
          + (", ".join(f"{k} {v}" for k, v in skipped.items()) or "(none)"))
    for key in ("unknown_msgids", "bad_crc_by_type"):
        if s.get(key):
            print(f"  {key}: {s[key]}")
    for g in s.get("gaps", []):
        print(f"  gap at {g['t_s']:.1f} s: {g['length_s']:.1f} s without messages")
    for j in s.get("time_jumps_back", []):
        print(f"  time jumps back {j['back_s']:.1f} s at byte {j['offset']}")
    if s.get("time_outliers"):
        print(f"  {s['time_outliers']} records with a damaged timestamp (given the previous "
              f"record's time), first at byte {s['time_outlier_offsets'][0]}")
    print("  messages per type (rate Hz):")
    rates = s.get("rates_hz", {})
    for name, n in s["by_type"].items():
        r = rates.get(name)
        print(f"    {name:32s} {n:7d}  {'' if r is None else f'{r:8.2f}'}")
