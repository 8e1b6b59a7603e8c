"""`quadinv-mav bench [--json] [--only SECTION] [--quick]`."""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
from typing import Any

from quadinv_mav.bench import SECTIONS


def register(sub: Any) -> None:
    p = sub.add_parser("bench", help="run the benchmarks (controller step, sim RTF, loop, "
                       "replay, MQTT, campaign, link faults)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--only", action="append", choices=SECTIONS, help="run only these sections")
    p.add_argument("--quick", action="store_true", help="fewer iterations (smoke run)")
    p.set_defaults(func=run)


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import os

    from quadinv_mav import native
    from quadinv_mav.cli import eventloop
    # which hot modules run compiled (mypyc twins), and the emulator CLI's event loop
    compiled = native.status(native.HOT_MODULES)
    return {"python": platform.python_version(), "cpu": cpu, "cores": os.cpu_count(),
            "platform": platform.platform(), "compiled": compiled,
            "sim_event_loop": eventloop.loop_name()}


def run(args: argparse.Namespace) -> int:
    result: dict[str, Any] = {"machine": _machine()}
    for name in args.only or SECTIONS:
        module = importlib.import_module(f"quadinv_mav.bench.{name}")
        if not args.json:
            print(f"running {name} ...", file=sys.stderr)
        result.update(module.run(quick=args.quick))
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:28s} {value}")
    return 0
