"""The emulator's parameter file: PX4 SITL's saved parameters (eeprom/parameters_<airframe>,
parameters.bson on newer PX4) as a small JSON table of the values that differ from the boot
defaults. Written atomically; a damaged or foreign file is refused with a clear error, an
unknown or invalid entry is skipped with a logged warning (as PX4's param import skips it).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping
from pathlib import Path

from quadinv_mav.config.spec import ConfigError
from sim_bridge.params import ParamStore

log = logging.getLogger(__name__)

FORMAT = "quadinv-mav sim parameters 1"


def load(path: Path, store: ParamStore) -> int:
    """Apply the saved values to ``store``; returns how many were applied (0: no file yet)."""
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return 0
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: not a parameter file ({exc})") from None
    if not isinstance(raw, dict) or raw.get("format") != FORMAT \
            or not isinstance(raw.get("params"), dict):
        raise ConfigError(f"{path}: not a parameter file (expected format {FORMAT!r})")
    n = 0
    for name, value in raw["params"].items():
        try:
            store.set(str(name), value)
            n += 1
        except ConfigError as exc:
            log.warning("%s: %s: skipped", path, exc)
    return n


def save(path: Path, store: ParamStore, baseline: Mapping[str, float]) -> int:
    """Write the values that differ from ``baseline``; returns how many."""
    changed = {n: store[n] for n in store if store[n] != baseline.get(n)}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"format": FORMAT, "params": changed}, indent=1, sort_keys=True)
                   + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return len(changed)
