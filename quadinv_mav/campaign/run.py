"""Run a campaign: plan, skip what is already done (``resume``), fly on an executor, write the
rows as they come (batched), then ``flights.parquet``, the summary and the figures."""

from __future__ import annotations

import csv
import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadinv_mav.campaign.executors import FlightFn, run_dask, run_local
from quadinv_mav.campaign.plan import plan
from quadinv_mav.campaign.results import ResultsStore
from quadinv_mav.campaign.spec import Campaign
from quadinv_mav.campaign.summary import cell_summary, write_figures
from quadinv_mav.errors import QuadinvError

log = logging.getLogger(__name__)

FLUSH_ROWS = 20
FLUSH_S = 5.0


@dataclass(frozen=True)
class CampaignRun:
    out_dir: Path
    flights: int
    flown: int
    skipped: int
    """Flights already in the results (``resume``)."""
    cells: list[dict[str, Any]]
    parquet: Path
    figures: list[Path]


def run_campaign(c: Campaign, out_dir: Path, fn: FlightFn, *, workers: int | None = None,
                 dask: Any = None, resume: bool = False, csv_out: bool = False,
                 progress: Callable[[int, int], None] | None = None,
                 limit: int | None = None) -> CampaignRun:
    """Fly ``c`` into ``out_dir``. ``limit``: stop after that many new flights (tests of
    ``resume``). An ``out_dir`` with results and no ``resume`` is refused."""
    store = ResultsStore(out_dir)
    done = store.done()
    if done and not resume:
        raise QuadinvError(f"--out {out_dir}: holds {len(done)} flights already: --resume to "
                           "go on, or another --out")
    tasks = [t for t in plan(c) if t.index not in done]
    if limit is not None:
        tasks = tasks[:limit]
    rows: Iterator[dict[str, Any]] = (run_dask(tasks, fn, dask) if dask is not None
                                      else run_local(tasks, fn, workers))
    batch: list[dict[str, Any]] = []
    last = time.monotonic()
    flown = 0
    total = len(tasks)
    for row in rows:
        batch.append(row)
        flown += 1
        if progress is not None:
            progress(flown, total)
        if len(batch) >= FLUSH_ROWS or time.monotonic() - last > FLUSH_S:
            store.append(batch)
            batch, last = [], time.monotonic()
    store.append(batch)
    parquet = store.finish(csv_out)
    all_rows = store.rows()
    cells = cell_summary(c, all_rows)
    if cells:
        with (out_dir / "summary.csv").open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(cells[0]))
            w.writeheader()
            w.writerows(cells)
    figures = write_figures(c, all_rows, out_dir) if all_rows else []
    return CampaignRun(out_dir, c.n_flights, flown, len(done), cells, parquet, figures)
