"""Flight functions for the executor tests: pure functions of the task (no emulator)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from quadinv_mav.campaign.plan import FlightTask


def fake_flight(task: FlightTask) -> dict[str, Any]:
    """A deterministic row from the task alone (seed and perturbations)."""
    p = dict(task.params)
    rms = (task.seed % 1000) * 1e-5 + p.get("mass", 1.0) * 1e-3
    return {"index": task.index, "cell": task.cell, "mission": task.mission, "seed": task.seed,
            **{f"p_{k}": v for k, v in task.params}, "completed": True, "landed": True,
            "diverged": False, "failsafe": "", "error": "", "rms_3d_m": rms,
            "runtime_s": 0.0}


def dies_once(task: FlightTask) -> dict[str, Any]:
    """Kills its own worker process the first time flight 1 is flown (a marker file in
    $QUADINV_TEST_MARKER_DIR remembers), then flies like fake_flight."""
    marker = Path(os.environ["QUADINV_TEST_MARKER_DIR"]) / "died"
    if task.index == 1 and not marker.exists():
        marker.write_text("x")
        os._exit(1)
    return fake_flight(task)


def raises_on_2(task: FlightTask) -> dict[str, Any]:
    if task.index == 2:
        raise RuntimeError("boom")
    return fake_flight(task)
