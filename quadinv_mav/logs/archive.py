"""Log archives: one summary row per log file, for ``replay`` over many files and globs.

``expand(patterns)`` turns files, folders and globs (``logs/**/*.tlog``) into the .tlog / .ulg
files they name; ``archive_row(path)`` summarises one (vehicle, firmware, duration, message
counts, flight modes, failsafe texts, max tilt). A file that cannot be read is a row with its
``error`` and nothing else: the batch goes on.
"""

from __future__ import annotations

import glob
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from quadinv_mav.errors import QuadinvError

SUFFIXES = (".tlog", ".ulg")
FAILSAFE_WORDS = ("failsafe", "lost", "emergency", "critical")


def expand(patterns: list[str]) -> list[Path]:
    """Files (any suffix), folders (their .tlog / .ulg, recursively) and globs; sorted, once."""
    out: dict[Path, None] = {}
    for pat in patterns:
        p = Path(pat)
        if p.is_file():
            out[p] = None
        elif p.is_dir():
            for f in sorted(p.rglob("*")):
                if f.is_file() and f.suffix.lower() in SUFFIXES:
                    out[f] = None
        else:
            hits = sorted(glob.glob(pat, recursive=True))
            if not hits:
                raise QuadinvError(f"{pat}: no such file, folder or matching log")
            for h in hits:
                if Path(h).is_file():
                    out[Path(h)] = None
    return list(out)


def _vehicle(s: dict[str, Any]) -> dict[str, Any]:
    vs = [v for v in s.get("vehicles", []) if v.get("type") not in ("GCS", None)
          and v.get("autopilot") not in ("INVALID", None)] or s.get("vehicles", [])
    if not vs:
        return {}
    v = max(vs, key=lambda v: v.get("messages", 0))
    return v


def archive_row(path: str | Path) -> dict[str, Any]:
    """The summary row of one log file (``error`` set, the rest empty, when it cannot be read)."""
    from quadinv_mav.logs.summary import summarize_tlog
    from quadinv_mav.logs.telemetry import load_telemetry
    from quadinv_mav.logs.tlog_reader import TlogReader
    from quadinv_mav.logs.ulog import summarize_ulog

    p = Path(path)
    row: dict[str, Any] = {"file": str(p), "format": p.suffix.lower().lstrip(".")}
    t0 = time.perf_counter()
    try:
        s = summarize_ulog(p) if p.suffix.lower() == ".ulg" else summarize_tlog(TlogReader(p))
        if not s.get("messages"):
            raise QuadinvError("not a log: no message could be read")
        v = _vehicle(s)
        modes = sorted({e["mode"] for e in s.get("timeline", []) if e.get("mode")})
        texts = [str(t.get("text", t)) if isinstance(t, dict) else str(t)
                 for t in s.get("statustext", [])]
        failsafes = [t for t in texts if any(w in t.lower() for w in FAILSAFE_WORDS)]
        row.update({
            "bytes": int(s.get("bytes", 0)), "messages": int(s.get("messages", 0)),
            "message_types": len(s.get("by_type", {})),
            "duration_s": float(s.get("duration_s") or 0.0),
            "vehicle": f"{v.get('autopilot', '')} {v.get('type', '')}".strip(),
            "firmware": str(v.get("firmware") or ""),
            "flight_modes": ",".join(modes), "failsafes": len(failsafes),
            "failsafe_texts": " | ".join(failsafes[:5]),
            "skipped_bytes": int(sum(s.get("skipped", {}).values())),
        })
        try:
            tel = load_telemetry(p)
            e = tel.euler_rad
            row["max_tilt_deg"] = (float(np.degrees(np.max(np.arccos(np.clip(
                np.cos(e[1][:, 0]) * np.cos(e[1][:, 1]), -1.0, 1.0))))) if e is not None
                and len(e[0]) else math.nan)
        except QuadinvError:
            row["max_tilt_deg"] = math.nan
        row["error"] = ""
    except (QuadinvError, OSError, ValueError) as exc:
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["runtime_s"] = time.perf_counter() - t0
    return row


def archive_error_row(path: Any, why: str) -> dict[str, Any]:
    return {"file": str(path), "format": Path(str(path)).suffix.lower().lstrip("."),
            "error": why, "runtime_s": 0.0}
