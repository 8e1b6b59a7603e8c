"""Campaign and archive throughput: flights per core, the Dask executor against the local
pool (same flights, same run), and archive replay against pymavlink on the same files.

Keys: ``campaign_flight_rtf_per_core`` (simulated / wall seconds of hover flights on one local
worker: the real `fly` code against the emulator in strict lockstep over loopback, campaign
transport ``udp``), ``campaign_inprocess_rtf_per_core`` (the same flights in process, transport
``inprocess``: cli/inprocess_flight.py, one core each) beside ``campaign_sim_lockstep_rtf``
(bench/sim.py's strict-lockstep UDP flight with a minimal client, the emulator's own figure,
in the same run) and ``campaign_inprocess_vs_udp`` (their ratio to the udp flights),
``campaign_local_1_wall_s`` / ``campaign_local_2_wall_s``, ``campaign_dask_1_wall_s`` /
``campaign_dask_2_wall_s`` (a LocalCluster of 1 and 2 worker processes),
``campaign_dask_overhead_frac`` (dask 1 / local 1 - 1), ``campaign_dask_speedup_2_workers``
(dask 1 / dask 2), ``archive_replay_msgs_per_s`` (the archive summary rows of the tlogs, one
worker) and ``archive_pymavlink_msgs_per_s`` (pymavlink's mavutil reading the same files), and
``campaign_1000_case3_wall_s``: 1,000 in-process flights of configs/campaigns/
paper_case3_mass_inertia.toml (paper_case3 on the paper vehicle, random mass and inertia) on
two local workers (None in a ``--quick`` run, which flies ``campaign_case3_sample_flights``
of them and gives ``campaign_case3_sample_wall_s`` instead). Flight functions fly on their own
worker processes; ``*_cpu_rtf`` keys divide by the flights' own CPU time instead of wall time
(what a loaded host does not inflate as much).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from quadinv_mav.bench.replay import _SHARED, _pymavlink_rate

_REPO = Path(__file__).resolve().parents[2]


def _tasks(n: int, transport: str = "udp") -> list[Any]:
    from quadinv_mav.campaign.plan import plan
    from quadinv_mav.campaign.spec import campaign_from_mapping

    c = campaign_from_mapping({
        "campaign": {"name": "bench", "seed": 1, "flights_per_cell": n, "missions": ["hover"],
                     "vehicle": "sih_quadx", "transport": transport},
        "perturb": {"mass": {"uniform": [0.9, 1.1]}}})
    return plan(c)


def _case3_tasks(n: int) -> list[Any]:
    import dataclasses

    from quadinv_mav.campaign.plan import plan
    from quadinv_mav.campaign.spec import load_campaign

    c = load_campaign(_REPO / "configs" / "campaigns" / "paper_case3_mass_inertia.toml")
    c = dataclasses.replace(c, header=dataclasses.replace(c.header, flights_per_cell=n,
                                                          transport="inprocess"))
    return plan(c)


def _inprocess(quick: bool) -> dict[str, Any]:
    from quadinv_mav.bench.sim import fly
    from quadinv_mav.campaign.executors import run_local
    from quadinv_mav.cli.campaign_flight import fly_task

    out: dict[str, Any] = {}
    tasks = _tasks(2 if quick else 6, "inprocess")
    t = time.perf_counter()
    rows = list(run_local(tasks, fly_task, workers=1))
    wall = time.perf_counter() - t
    sim_s = sum(float(r.get("sim_duration_s") or 0.0) for r in rows)
    cpu = sum(float(r.get("cpu_s") or 0.0) for r in rows)
    out["campaign_inprocess_flight_errors"] = sum(1 for r in rows if r.get("error"))
    out["campaign_inprocess_rtf_per_core"] = sim_s / wall if wall > 0 else None
    out["campaign_inprocess_cpu_rtf"] = sim_s / cpu if cpu > 0 else None
    out["campaign_sim_lockstep_rtf"] = fly(pinned=False, flight_s=5.0 if quick else 20.0)["rtf"]
    n = 10 if quick else 1000
    t = time.perf_counter()
    rows = list(run_local(_case3_tasks(n), fly_task, workers=2))
    wall = time.perf_counter() - t
    out["campaign_case3_errors"] = sum(1 for r in rows if r.get("error"))
    out["campaign_case3_completed"] = sum(1 for r in rows if r.get("completed"))
    out["campaign_case3_sim_s"] = sum(float(r.get("sim_duration_s") or 0.0) for r in rows)
    out["campaign_case3_cpu_rtf"] = out["campaign_case3_sim_s"] / max(
        sum(float(r.get("cpu_s") or 0.0) for r in rows), 1e-9)
    if quick:
        out["campaign_case3_sample_flights"] = n
        out["campaign_case3_sample_wall_s"] = wall
        out["campaign_1000_case3_wall_s"] = None
    else:
        out["campaign_1000_case3_wall_s"] = wall
    return out


def _warm_up() -> None:
    """What a forked local worker inherits: the flight's modules, imported."""
    import importlib

    for m in ("quadinv_mav.cli.campaign_flight", "quadinv_mav.offboard.flight",
              "quadinv_mav.cli.inprocess_flight", "sim_bridge.bridge"):
        importlib.import_module(m)


def _campaign(quick: bool) -> dict[str, Any]:
    from distributed import Client, LocalCluster

    from quadinv_mav.campaign.executors import run_dask, run_local
    from quadinv_mav.cli.campaign_flight import fly_task

    _warm_up()
    tasks = _tasks(2 if quick else 6)
    out: dict[str, Any] = {"campaign_flights": len(tasks)}

    def timed(rows: Any) -> tuple[float, list[dict[str, Any]]]:
        t = time.perf_counter()
        got = list(rows)
        return time.perf_counter() - t, got

    w1, rows = timed(run_local(tasks, fly_task, workers=1))
    sim_s = sum(float(r.get("sim_duration_s") or 0.0) for r in rows)
    out["campaign_flight_errors"] = sum(1 for r in rows if r.get("error"))
    out["campaign_flight_rtf_per_core"] = sim_s / w1 if w1 > 0 else None
    cpu = sum(float(r.get("cpu_s") or 0.0) for r in rows)
    out["campaign_flight_cpu_rtf"] = sim_s / cpu if cpu > 0 else None
    out["campaign_local_1_wall_s"] = w1
    out["campaign_local_2_wall_s"], _ = timed(run_local(tasks, fly_task, workers=2))
    for n in (1, 2):
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                          dashboard_address=None, silence_logs=40) as lc, Client(lc) as client:
            client.run(_warm_up)  # workers up, the flight's modules imported, before timing
            out[f"campaign_dask_{n}_wall_s"], _ = timed(run_dask(tasks, fly_task, client))
    out["campaign_dask_overhead_frac"] = out["campaign_dask_1_wall_s"] / w1 - 1.0
    out["campaign_dask_speedup_2_workers"] = (out["campaign_dask_1_wall_s"]
                                              / out["campaign_dask_2_wall_s"])
    out.update(_inprocess(quick))
    udp, inproc = out["campaign_flight_rtf_per_core"], out["campaign_inprocess_rtf_per_core"]
    out["campaign_inprocess_vs_udp"] = inproc / udp if udp and inproc else None
    return out


def _archive(quick: bool) -> dict[str, Any]:
    from quadinv_mav.logs.archive import archive_row

    files = sorted(_SHARED.glob("tlogs/*.tlog")) or sorted((_REPO / "tests" / "data")
                                                             .glob("*.tlog"))
    if quick:
        files = files[:2]
    t = time.perf_counter()
    msgs = sum(int(archive_row(f).get("messages") or 0) for f in files)
    ours = msgs / (time.perf_counter() - t)
    t = time.perf_counter()
    n_pm = sum(_pymavlink_rate(f)[1] for f in files)
    pm = n_pm / (time.perf_counter() - t)
    return {"archive_files": len(files), "archive_messages": msgs,
            "archive_replay_msgs_per_s": ours, "archive_pymavlink_msgs_per_s": pm,
            "archive_speedup": ours / pm if pm > 0 else None}


def run(quick: bool = False) -> dict[str, Any]:
    os.environ.setdefault("MAVLINK20", "1")
    return {**_archive(quick), **_campaign(quick)}
