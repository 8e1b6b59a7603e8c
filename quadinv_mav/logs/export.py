"""Export decoded log messages as CSV or JSON lines, in the spirit of pymavlink's mavlogdump.

JSON: one object per line, ``{"meta": {"type", "timestamp", "srcSystem", "srcComponent"},
"data": {field: value}}`` (mavlogdump's ``--format json``). CSV: a header row
``timestamp,type,sysid,compid,<fields>`` where the fields are those of the selected types that
the log holds (a first, undecoded pass finds them; ``TYPE.field`` when there are several);
arrays are written ``a;b;c``.
"""

from __future__ import annotations

import csv
import fnmatch
import json
import math
from collections.abc import Iterable
from typing import Any, TextIO

from quadinv_mav.errors import QuadinvError
from quadinv_mav.logs.tlog_reader import TlogReader


def select_msgids(reader: TlogReader, types: Iterable[str] | None,
                  nottypes: Iterable[str] | None) -> set[int]:
    """Message ids whose names match a ``types`` pattern (all if None) and no ``nottypes``
    pattern (shell wildcards, case-insensitive, as mavlogdump)."""
    names = {reader.codec.name(i): i for i in reader.codec.crc_extras}
    inc = [t.upper() for t in types] if types else ["*"]
    exc = [t.upper() for t in nottypes] if nottypes else []
    out = {i for n, i in names.items()
           if any(fnmatch.fnmatchcase(n, p) for p in inc)
           and not any(fnmatch.fnmatchcase(n, p) for p in exc)}
    if types and not out:
        raise QuadinvError(f"--types {','.join(types)} matches no message of dialect "
                           f"{reader.codec.dialect!r}")
    return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else (1e308 if v > 0 else -1e308)
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    return v


def export(reader: TlogReader, wanted: set[int], fmt: str, out: TextIO) -> int:
    """Write the ``wanted`` messages of ``reader`` to ``out``; return how many were written."""
    codec = reader.codec
    reader.decode = wanted
    count = 0
    if fmt == "json":
        for t, msgid, sysid, compid, _seq, values, _v, _o in reader.records():
            if values is None:
                continue
            out.write(json.dumps({
                "meta": {"type": codec.name(msgid), "timestamp": t / 1e6, "srcSystem": sysid,
                         "srcComponent": compid},
                "data": {k: _jsonable(v) for k, v in zip(codec.fieldnames(msgid), values,
                                                           strict=True)}}) + "\n")
            count += 1
        return count
    if fmt != "csv":
        raise QuadinvError(f"unknown export format {fmt!r}: use csv or json")
    reader.decode, progress, reader.progress = None, reader.progress, None
    try:  # the types present (a quick pass; the progress bar is for the export)
        present = {msgid for _t, msgid, *_rest in reader.records()}
    finally:
        reader.decode, reader.progress = wanted, progress
    ids = sorted(wanted & present)
    multi = len(ids) > 1
    columns: list[str] = []
    slots: dict[int, list[int]] = {}
    for i in ids:
        names = codec.fieldnames(i)
        slots[i] = list(range(len(columns), len(columns) + len(names)))
        columns += [f"{codec.name(i)}.{n}" if multi else n for n in names]
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["timestamp", "type", "sysid", "compid", *columns])
    width = len(columns)
    for t, msgid, sysid, compid, _seq, values, _v, _o in reader.records():
        if values is None:
            continue
        row: list[Any] = [""] * width
        for slot, v in zip(slots[msgid], values, strict=True):
            row[slot] = ";".join(map(str, v)) if isinstance(v, list) else v
        w.writerow([f"{t / 1e6:.6f}", codec.name(msgid), sysid, compid, *row])
        count += 1
    return count
