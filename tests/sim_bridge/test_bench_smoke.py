"""`quadinv-mav bench --only sim` runs and reports every figure (values are not judged here:
performance is measured by the benchmark itself, never in a test)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.io, pytest.mark.slow]


def test_sim_benchmark_flies_both_lockstep_modes_and_reports_every_key() -> None:
    r = subprocess.run([sys.executable, "-m", "quadinv_mav.cli.main", "bench", "--only", "sim",
                        "--quick", "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    keys = ("sim_lockstep_rtf", "sim_lockstep_rtf_pipelined", "sim_lockstep_rtf_pipelined_repeat",
            "sim_lockstep_rtf_pinned", "sim_lockstep_rtf_lean", "sim_core_rtf",
            "sim_lockstep_floor_rtf", "sim_lockstep_emulator_cpu_us",
            "sim_lockstep_pipelined_emulator_cpu_us", "sim_lockstep_wall_us")
    for k in keys:
        assert isinstance(out[k], float) and math.isfinite(out[k]) and out[k] > 0, k
    assert out["sim_lockstep_flight_s"] == 5.0
    # the hold law really climbed towards 5 m (NED z = -5) in the 5 s flight
    assert -5.5 < out["sim_lockstep_final_z_ned_m"] < -3.0
    assert set(out["machine"]["compiled"]) >= {"sim_bridge.lockstep", "sim_bridge.physics"}
