"""Executors: flights in local worker processes (all cores by default) or on a Dask cluster.

Both take the same tasks and the same flight function and yield rows as flights finish; the
rows do not depend on the executor, the number of workers or the order (each flight carries
its own seed). A local worker that dies breaks its pool: the flights that had not returned are
flown again in a new pool (reported). On Dask the scheduler reschedules a lost worker's tasks
(``retries``); a task that still fails becomes an error row.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from quadinv_mav.campaign.plan import FlightTask
from quadinv_mav.errors import QuadinvError

log = logging.getLogger(__name__)

FlightFn = Callable[[FlightTask], dict[str, Any]]
MAX_POOL_RESTARTS = 3


def _with_worker(fn: Callable[[Any], dict[str, Any]], item: Any) -> dict[str, Any]:
    row = fn(item)
    row["worker"] = f"{os.uname().nodename}:{os.getpid()}"
    return row


def _error_row(task: FlightTask, why: str) -> dict[str, Any]:
    return {"index": task.index, "cell": task.cell, "mission": task.mission, "seed": task.seed,
            **{f"p_{k}": v for k, v in task.params}, "completed": False, "landed": False,
            "diverged": False, "failsafe": "", "error": why, "runtime_s": 0.0, "worker": ""}


ErrorRow = Callable[[Any, str], dict[str, Any]]


def map_local(items: list[Any], fn: Callable[[Any], dict[str, Any]], workers: int | None,
              error_row: ErrorRow) -> Iterator[dict[str, Any]]:
    """``fn`` over ``items`` in ``workers`` processes (default: every core), rows as they
    finish; an item whose ``fn`` raises gives ``error_row(item, reason)``; the items a dead
    worker took down are run again in a new pool (reported)."""
    n = workers or os.cpu_count() or 1
    pending = dict(enumerate(items))
    restarts = 0
    while pending:
        try:
            with ProcessPoolExecutor(max_workers=min(n, len(pending))) as pool:
                futs = {pool.submit(_with_worker, fn, it): k for k, it in pending.items()}
                for fut in as_completed(futs):
                    k = futs[fut]
                    exc = fut.exception()
                    if isinstance(exc, BrokenProcessPool):
                        raise exc
                    row = (error_row(pending[k], f"{type(exc).__name__}: {exc}")
                           if exc is not None else fut.result())
                    pending.pop(k, None)
                    yield row
        except BrokenProcessPool:
            restarts += 1
            log.warning("a worker process died: %d item(s) run again (restart %d)",
                        len(pending), restarts)
            if restarts > MAX_POOL_RESTARTS:
                for it in pending.values():
                    yield error_row(it, "worker process died repeatedly")
                return


def map_dask(items: list[Any], fn: Callable[[Any], dict[str, Any]], address: Any,
             error_row: ErrorRow, retries: int = 3) -> Iterator[dict[str, Any]]:
    """``fn`` over ``items`` on the Dask cluster at ``address`` (``tcp://host:8786``, or a
    Client); a lost worker's tasks are rescheduled (``retries``), one that still fails gives
    ``error_row(item, reason)``."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise QuadinvError("--dask needs the 'distributed' package: pip install "
                           "'quadinv-mav[campaign]'") from None
    own = not isinstance(address, Client)
    try:
        client = Client(address, timeout="10s") if own else address
    except OSError as exc:
        raise QuadinvError(f"--dask {address}: cannot reach the scheduler ({exc})") from None
    try:
        futs = client.map(_with_worker, [fn] * len(items), items, pure=False, retries=retries)
        by_key = {f.key: it for f, it in zip(futs, items, strict=True)}
        for fut in dask_completed(futs):
            try:
                yield fut.result()
            except Exception as exc:  # failed on every try (e.g. its workers were killed)
                yield error_row(by_key[fut.key], f"{type(exc).__name__}: {exc}")
    finally:
        if own:
            client.close()


def run_local(tasks: list[FlightTask], fn: FlightFn, workers: int | None = None
              ) -> Iterator[dict[str, Any]]:
    """Fly ``tasks`` in ``workers`` processes (default: every core); rows as they finish."""
    return map_local(tasks, fn, workers, _error_row)


def run_dask(tasks: list[FlightTask], fn: FlightFn, address: Any, retries: int = 3
             ) -> Iterator[dict[str, Any]]:
    """Fly ``tasks`` on the Dask cluster at ``address`` (``tcp://host:8786``, or a Client)."""
    return map_dask(tasks, fn, address, _error_row, retries)
