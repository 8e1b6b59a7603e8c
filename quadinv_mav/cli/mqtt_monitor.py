"""`quadinv-mav mqtt-monitor --mqtt URL`: a live table of every vehicle on a broker.

``--once`` prints one table after ``--wait`` seconds (retained state arrives at once), ``--count
N`` prints N tables ``--interval`` apart, ``--json`` prints one JSON object per table
(``{"vehicles": [...]}``) instead; without these it refreshes until Ctrl-C.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import secrets
import sys
import time
from typing import Any

from quadinv_mav.config.spec import ConfigError


def register(sub: Any) -> None:
    p = sub.add_parser("mqtt-monitor", help="live table of all vehicles on an MQTT broker")
    p.add_argument("--mqtt", required=True, metavar="URL",
                   help="broker, mqtt://[user[:pass]@]HOST[:PORT] or mqtts://...")
    p.add_argument("--prefix", default=None,
                   help="topic prefix (default: the URL's ?prefix=, else quadinv)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--once", action="store_true", help="print one table and exit")
    mode.add_argument("--count", type=int, metavar="N", help="print N tables and exit")
    p.add_argument("--json", action="store_true", help="JSON output (one object per table)")
    p.add_argument("--wait", type=float, default=1.0, metavar="S",
                   help="seconds to collect before the first table (default 1)")
    p.add_argument("--interval", type=float, default=1.0, metavar="S",
                   help="seconds between tables (default 1)")
    p.add_argument("--username", help="broker user name (overrides the URL)")
    p.add_argument("--password-env", metavar="VAR",
                   help="read the broker password from this environment variable")
    p.add_argument("--tls-ca", metavar="FILE", help="CA certificate file (turns TLS on)")
    p.add_argument("--tls-insecure", action="store_true",
                   help="TLS without certificate verification (test brokers only)")
    p.add_argument("--connect-timeout", type=float, default=5.0, metavar="S",
                   help="give up if the broker does not answer within S seconds (default 5)")
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> None:
    for name in ("wait", "interval", "connect_timeout"):
        v = getattr(args, name)
        if not 0.0 <= v <= 3600.0:
            raise ConfigError(f"--{name.replace('_', '-')}: {v} s must be within 0-3600 s")
    if args.interval <= 0.0:
        raise ConfigError("--interval: must be > 0 s")
    if args.count is not None and args.count < 1:
        raise ConfigError(f"--count: {args.count} must be >= 1")


async def _monitor(args: argparse.Namespace) -> int:
    from quadinv_mav.mqtt.connection import MqttLink, cancel_and_wait
    from quadinv_mav.mqtt.monitor import FleetView, render_table
    from quadinv_mav.mqtt.settings import TlsOptions, check_prefix, parse_broker_url
    from quadinv_mav.mqtt.topics import DEFAULT_PREFIX

    if args.prefix is not None:
        check_prefix(args.prefix)
    password = None
    if args.password_env:
        password = os.environ.get(args.password_env)
        if password is None:
            raise ConfigError(f"--password-env: environment variable {args.password_env} is unset")
    tls = TlsOptions(args.tls_ca, insecure=args.tls_insecure) \
        if (args.tls_ca or args.tls_insecure) else None
    broker = parse_broker_url(args.mqtt, username=args.username, password=password, tls=tls)
    view = FleetView(args.prefix if args.prefix is not None
                     else broker.options.prefix or DEFAULT_PREFIX)
    link = MqttLink(
        broker, client_id=f"quadinv-monitor-{secrets.token_hex(4)}",
        subscriptions=view.subscriptions(),
        on_message=lambda m: view.ingest(str(m.topic), m.payload
                                         if isinstance(m.payload, bytes | str) else b""),
        persistent=False,
    )
    tables = 1 if args.once else args.count
    live = tables is None and not args.json and sys.stdout.isatty()
    # One background task (the link); the table loop is this coroutine itself.
    runner = asyncio.create_task(link.run(), name="mqtt-monitor-link")
    try:
        await link.wait_connected(args.connect_timeout)
        await asyncio.sleep(args.wait)
        shown = 0
        while tables is None or shown < tables:
            if shown:
                await asyncio.sleep(args.interval)
            rows = view.rows(time.time())
            if args.json:
                print(json.dumps({"vehicles": rows, "connected": link.connected.is_set()}),
                      flush=True)
            else:
                text = render_table(rows)
                if not link.connected.is_set():
                    text += f"\n(broker unreachable: {link.stats.last_error})"
                print(("\x1b[H\x1b[2J" if live else "") + text + ("" if live else "\n"),
                      flush=True)
            shown += 1
    finally:
        await link.stop()
        await cancel_and_wait(runner)
    return 0


def run(args: argparse.Namespace) -> int:
    _check(args)
    return asyncio.run(_monitor(args))
