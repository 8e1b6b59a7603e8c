"""`quadinv-mav` entry point: one module per subcommand in this package.

Each subcommand module defines ``register(subparsers)`` which adds its parser and sets
``func=run`` with ``run(args) -> int``. User errors (:class:`QuadinvError`) become one line on
stderr and exit code 2; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from quadinv_mav.errors import QuadinvError

# Subcommand modules, in the order `--help` lists them.
COMMANDS: tuple[str, ...] = (
    "demo",
    "fly",
    "sim",
    "paper",
    "replay",
    "identify",
    "campaign",
    "doctor",
    "mqtt_monitor",
    "bench",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quadinv-mav",
        description="Fly the Das-Subbarao-Lewis dynamic-inversion quadrotor controller"
        " over MAVLink.",
    )
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-v info, -vv debug)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(f"quadinv_mav.cli.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except QuadinvError as exc:
        print(f"quadinv-mav {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"quadinv-mav {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
