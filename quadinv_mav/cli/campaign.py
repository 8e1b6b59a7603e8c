"""`quadinv-mav campaign FILE.toml`: a Monte Carlo campaign of flights against the emulator, on
all cores or a Dask cluster; results in ``--out`` (docs/CAMPAIGNS.md)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("campaign", help="fly a Monte Carlo campaign (local cores or Dask)",
                       description=__doc__)
    p.add_argument("file", help="campaign TOML (configs/campaigns/*.toml)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="results folder (default logs/campaigns/<name>)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (cores)")
    p.add_argument("--dask", default=None, metavar="tcp://HOST:8786",
                   help="fly on this Dask scheduler's workers instead")
    p.add_argument("--transport", choices=("inprocess", "udp"), default=None,
                   help="how flights reach the emulator (default: the campaign file's "
                        "transport, inprocess)")
    p.add_argument("--resume", action="store_true", help="go on where a campaign stopped")
    p.add_argument("--csv", action="store_true", help="also write flights.csv")
    p.add_argument("--json", action="store_true", help="print the per-cell summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from quadinv_mav.campaign.run import run_campaign
    from quadinv_mav.campaign.spec import load_campaign
    from quadinv_mav.campaign.summary import format_table
    from quadinv_mav.cli.campaign_flight import fly_task
    from quadinv_mav.errors import QuadinvError
    from quadinv_mav.logs.progress import Progress

    c = load_campaign(args.file)
    if args.transport is not None:
        c = dataclasses.replace(c, header=dataclasses.replace(c.header,
                                                              transport=args.transport))
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise QuadinvError(f"--workers: {args.workers} must be 1..1024")
    if args.dask is not None and not re.match(r"^(tcp|tls|inproc)://", args.dask):
        raise QuadinvError(f"--dask {args.dask!r}: expected tcp://HOST:PORT")
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", c.header.name)
    out = Path(args.out) if args.out else Path("logs") / "campaigns" / safe
    bar = Progress(f"campaign {c.header.name}", enabled=None if not args.quiet else False)
    try:
        res = run_campaign(c, out, fly_task, workers=args.workers, dask=args.dask,
                           resume=args.resume, csv_out=args.csv, progress=bar)
    finally:
        bar.close()
    if args.json:
        print(json.dumps({"out": str(res.out_dir), "flights": res.flights, "flown": res.flown,
                          "skipped": res.skipped, "cells": res.cells}))
        return 0
    print(f"campaign {c.header.name}: {res.flown} flown, {res.skipped} already done, "
          f"{res.flights} in all -> {res.parquet}")
    print(format_table(res.cells))
    return 0
