"""Benchmark `faults`: how reliably paper_case1 flies on the SIH quadx over a faulty link.

Each case is one lockstep flight of the real `fly` code against the bundled emulator
(``quadinv_mav/cli/fault_flight.py``) with one fault of the emulator's fault injection
(``sim_bridge/faults.py``): packet loss both ways (SIM_FI_LOSS and SIM_FI_IN_LOSS) 10/30/50 %,
telemetry latency (SIM_FI_LAT_MS) 20/50/100 ms, 30 % duplication, 30 % reordering (set at the
pre-stream's start), a 2 s and a 10 s telemetry dropout (SIM_FI_TLM_OFF) and 10 corrupt
position/attitude samples, NaN or wild (SIM_FI_BAD_N / SIM_FI_BAD_KIND) 10 s into the mission.

Keys, stable: ``faults_cases`` (the case names in order), per case ``faults_<case>_<key>`` with
key ``completed``, ``landed`` (landed and disarmed at the end), ``safely_landed`` (landed
without completing, no flyaway, attitude kept), ``flyaway`` (the true position more than 5 m
from the reference in the mission), ``lost_attitude`` (true tilt > 80 deg), ``did`` (what the
vehicle did: held, landed (why), PX4 AUTO.LAND), ``failsafe``, ``rms_3d_m`` / ``max_err_m``
(tracking, from the flight's record), ``max_true_err_m`` (truth against the reference),
``max_tilt_deg``, ``final_height_m``, ``missed_deadlines``, ``error`` ("" when it flew); and
``faults_completion_rate``, ``faults_safe_rate`` (completed or safely landed),
``faults_flyaways``, ``faults_lost_attitude``, ``faults_missed_deadlines_total``,
``faults_wall_s``. ``--quick`` flies
the baseline and the harshest case of each kind only.
"""

from __future__ import annotations

import time
from typing import Any

from quadinv_mav.cli.fault_flight import FaultCase, fly_fault

MISSION = "paper_case1"
VEHICLE = "sih_quadx"
SEED = 1
"""SIM_FI_SEED of every case (the flights are lockstep and seeded)."""


def _loss(p: float) -> tuple[tuple[str, float], ...]:
    return (("SIM_FI_LOSS", p), ("SIM_FI_IN_LOSS", p))


CASES: tuple[FaultCase, ...] = (
    FaultCase("baseline"),
    FaultCase("loss_10", link=_loss(0.1)),
    FaultCase("loss_30", link=_loss(0.3)),
    FaultCase("loss_50", link=_loss(0.5)),
    FaultCase("latency_20ms", link=(("SIM_FI_LAT_MS", 20.0),)),
    FaultCase("latency_50ms", link=(("SIM_FI_LAT_MS", 50.0),)),
    FaultCase("latency_100ms", link=(("SIM_FI_LAT_MS", 100.0),)),
    FaultCase("duplication_30", link=(("SIM_FI_DUP", 0.3),)),
    FaultCase("reordering_30", link=(("SIM_FI_REORD", 0.3),)),
    FaultCase("dropout_2s", mid=(("SIM_FI_TLM_OFF", 2.0),)),
    FaultCase("dropout_10s", mid=(("SIM_FI_TLM_OFF", 10.0),)),
    FaultCase("corrupt_nan_10", mid=(("SIM_FI_BAD_KIND", 0.0), ("SIM_FI_BAD_N", 10.0))),
    FaultCase("corrupt_wild_10", mid=(("SIM_FI_BAD_KIND", 1.0), ("SIM_FI_BAD_N", 10.0))),
)
QUICK = ("baseline", "loss_50", "latency_100ms", "dropout_10s", "corrupt_wild_10")
_KEYS = ("completed", "landed", "safely_landed", "flyaway", "lost_attitude", "did", "failsafe",
         "rms_3d_m", "max_err_m", "max_true_err_m", "max_tilt_deg", "final_height_m",
         "missed_deadlines", "error")


def run(quick: bool = False) -> dict[str, Any]:
    cases = [c for c in CASES if not quick or c.name in QUICK]
    t0 = time.perf_counter()
    rows = [fly_fault(c, mission=MISSION, vehicle=VEHICLE, seed=SEED) for c in cases]
    out: dict[str, Any] = {"faults_mission": MISSION, "faults_vehicle": VEHICLE,
                           "faults_cases": [c.name for c in cases]}
    for row in rows:
        for k in _KEYS:
            out[f"faults_{row['case']}_{k}"] = row.get(k)
    n = len(rows)
    out["faults_completion_rate"] = round(sum(bool(r["completed"]) for r in rows) / n, 3)
    out["faults_safe_rate"] = round(sum(bool(r["completed"] or r["safely_landed"])
                                        for r in rows) / n, 3)
    out["faults_flyaways"] = sum(bool(r["flyaway"]) for r in rows)
    out["faults_lost_attitude"] = sum(bool(r["lost_attitude"]) for r in rows)
    out["faults_missed_deadlines_total"] = sum(int(r.get("missed_deadlines") or 0)
                                               for r in rows)
    out["faults_wall_s"] = round(time.perf_counter() - t0, 1)
    return out
