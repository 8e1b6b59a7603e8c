"""Where a campaign's rows go: Parquet part files appended as flights finish (a killed campaign
loses at most the rows not yet written), ``flights.parquet`` at the end, a CSV if asked.

Layout of ``--out DIR``: ``parts/part-NNNNNNNN.parquet`` (the rows of one write, named after
its first flight index), ``flights.parquet`` (all rows by index), ``summary.csv``, figures.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from quadinv_mav.errors import QuadinvError

VOLATILE = ("runtime_s", "cpu_s", "worker")
"""Columns that depend on where and when a flight ran (left out when runs are compared)."""


def table_from_rows(rows: list[dict[str, Any]]) -> pa.Table:
    """A table with the union of the rows' columns (first seen first; missing = null):
    ``pa.Table.from_pylist`` alone takes the first row's columns and drops the others', and
    an error row first would drop every metric."""
    names: dict[str, None] = {}
    for r in rows:
        for k in r:
            names.setdefault(k, None)
    return pa.Table.from_pylist([{k: r.get(k) for k in names} for r in rows])


class ResultsStore:
    """The rows of one campaign in ``out_dir``."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        self.parts = out_dir / "parts"
        try:
            self.parts.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise QuadinvError(f"--out {out_dir}: {exc.strerror}") from None

    def rows(self) -> list[dict[str, Any]]:
        """Every row written so far (a part that cannot be read, cut short by a kill, is
        ignored: its flights are flown again)."""
        out: list[dict[str, Any]] = []
        for p in sorted(self.parts.glob("part-*.parquet")):
            try:
                out += pq.read_table(p).to_pylist()
            except (OSError, pa.ArrowException):
                continue
        seen: dict[int, dict[str, Any]] = {}
        for r in out:
            seen.setdefault(int(r["index"]), r)
        return [seen[i] for i in sorted(seen)]

    def done(self) -> set[int]:
        return {int(r["index"]) for r in self.rows()}

    def append(self, rows: Iterable[dict[str, Any]]) -> None:
        rows = list(rows)
        if not rows:
            return
        first = min(int(r["index"]) for r in rows)
        path = self.parts / f"part-{first:08d}.parquet"
        n = 0
        while path.exists():  # a resumed run re-flying from the same index
            n += 1
            path = self.parts / f"part-{first:08d}-{n}.parquet"
        tmp = path.with_suffix(".tmp")
        pq.write_table(table_from_rows(rows), tmp)
        os.replace(tmp, path)  # whole or absent, never half a file

    def finish(self, csv: bool = False) -> Path:
        """``flights.parquet`` (and ``flights.csv``) of all rows, by index."""
        table = table_from_rows(self.rows())
        path = self.out_dir / "flights.parquet"
        pq.write_table(table, path)
        if csv:
            import pyarrow.csv as pacsv

            pacsv.write_csv(table, self.out_dir / "flights.csv")
        return path
