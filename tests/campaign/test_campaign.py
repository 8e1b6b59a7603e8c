"""Campaign files, plans, results and executors (local processes and a real Dask
LocalCluster), with flight functions that need no emulator; one real flight pair at the end."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cloudpickle
import fakeflight
import pytest
from distributed import Client, LocalCluster

from quadinv_mav.campaign.executors import run_dask, run_local
from quadinv_mav.campaign.plan import plan
from quadinv_mav.campaign.results import VOLATILE, ResultsStore
from quadinv_mav.campaign.run import run_campaign
from quadinv_mav.campaign.spec import campaign_from_mapping, load_campaign
from quadinv_mav.config.spec import ConfigError
from quadinv_mav.errors import QuadinvError

cloudpickle.register_pickle_by_value(fakeflight)  # the Dask workers cannot import tests/

REPO = Path(__file__).resolve().parents[2]

SMALL: dict[str, Any] = {
    "campaign": {"name": "small", "seed": 3, "flights_per_cell": 3, "missions": ["hover"],
                 "vehicle": "sih_quadx"},
    "perturb": {"mass": {"grid": [0.9, 1.1]}, "drag": {"uniform": [0.5, 1.5]},
                "inertia": {"normal": [1.0, 0.05]}},
}


def _stable(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(({k: v for k, v in r.items() if k not in VOLATILE} for r in rows),
                  key=lambda r: r["index"])


def test_shipped_campaigns_load() -> None:
    names = {p.stem for p in (REPO / "configs" / "campaigns").glob("*.toml")}
    assert {"paper_case3_mass_inertia", "mismatch_matrix", "fault_matrix"} <= names
    for p in (REPO / "configs" / "campaigns").glob("*.toml"):
        c = load_campaign(p)
        assert c.n_flights == len(plan(c)) > 0


@pytest.mark.parametrize(("patch", "why"), [
    ({"perturb": {"weight": {"value": 1.0}}}, "perturb.weight: unknown"),
    ({"perturb": {"mass": {"grid": [1.0], "value": 1.0}}}, "exactly one of"),
    ({"perturb": {"mass": {"uniform": [2.0, 1.0]}}}, "low <= high"),
    ({"perturb": {"loss": {"value": 1.5}}}, r"perturb.loss: 1.5 outside \[0, 1\]"),
    ({"perturb": {"mass": {"value": float("nan")}}}, "mass"),
    ({"campaign": {**SMALL["campaign"], "missions": []}}, "at least one mission"),
    ({"campaign": {**SMALL["campaign"], "flights_per_cell": 0}}, "flights_per_cell"),
    ({"campaign": {**SMALL["campaign"], "colour": "red"}}, "colour"),
    ({"extra": {}}, "extra: unknown table"),
])
def test_bad_campaign_files_are_refused_naming_the_field(patch: dict[str, Any], why: str
                                                         ) -> None:
    with pytest.raises(ConfigError, match=why):
        campaign_from_mapping({**SMALL, **patch})


def test_the_plan_is_a_pure_function_of_the_file() -> None:
    c = campaign_from_mapping(SMALL)
    a, b = plan(c), plan(c)
    assert a == b and len(a) == c.n_flights == 6 and c.n_cells == 2
    assert len({t.seed for t in a}) == 6
    assert [dict(t.params)["mass"] for t in a] == [0.9] * 3 + [1.1] * 3
    assert all(0.5 <= dict(t.params)["drag"] <= 1.5 for t in a)
    # another seed draws other values; the grid stays
    other = plan(campaign_from_mapping({**SMALL, "campaign": {**SMALL["campaign"], "seed": 4}}))
    assert [t.params[1] for t in other] != [t.params[1] for t in a]


def test_one_and_two_local_workers_give_the_same_rows() -> None:
    tasks = plan(campaign_from_mapping(SMALL))
    one = list(run_local(tasks, fakeflight.fake_flight, workers=1))
    two = list(run_local(tasks, fakeflight.fake_flight, workers=2))
    assert _stable(one) == _stable(two) and len(one) == 6


def test_a_flight_that_raises_is_an_error_row_and_the_campaign_goes_on() -> None:
    rows = list(run_local(plan(campaign_from_mapping(SMALL)), fakeflight.raises_on_2, workers=2))
    assert len(rows) == 6
    bad = [r for r in rows if r["error"]]
    assert [r["index"] for r in bad] == [2] and "RuntimeError: boom" in bad[0]["error"]


def test_a_local_worker_that_dies_loses_no_flight(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("QUADINV_TEST_MARKER_DIR", str(tmp_path))
    tasks = plan(campaign_from_mapping(SMALL))
    rows = list(run_local(tasks, fakeflight.dies_once, workers=2))
    assert (tmp_path / "died").exists()
    assert _stable(rows) == _stable([fakeflight.fake_flight(t) for t in tasks])


@pytest.fixture(scope="module")
def cluster() -> Any:
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as lc, Client(lc) as client:
        yield client


@pytest.mark.slow
def test_dask_cluster_gives_the_rows_of_the_local_executor(cluster: Client) -> None:
    tasks = plan(campaign_from_mapping(SMALL))
    local = list(run_local(tasks, fakeflight.fake_flight, workers=1))
    dask = list(run_dask(tasks, fakeflight.fake_flight, cluster))
    assert _stable(dask) == _stable(local)
    assert len({r["worker"] for r in dask}) == 2  # both workers flew


@pytest.mark.slow
def test_a_dask_worker_killed_mid_campaign_loses_no_flight(cluster: Client, tmp_path: Path
                                                          ) -> None:
    cluster.run(lambda d=str(tmp_path): __import__("os").environ.__setitem__(
        "QUADINV_TEST_MARKER_DIR", d))
    tasks = plan(campaign_from_mapping(SMALL))
    rows = list(run_dask(tasks, fakeflight.dies_once, cluster))
    assert (tmp_path / "died").exists()  # a worker did die (the nanny restarts it)
    assert _stable(rows) == _stable([fakeflight.fake_flight(t) for t in tasks])
    assert not any(r["error"] for r in rows)


def test_a_killed_campaign_resumes_to_the_same_result(tmp_path: Path) -> None:
    c = campaign_from_mapping(SMALL)
    whole = run_campaign(c, tmp_path / "whole", fakeflight.fake_flight, workers=1)
    part = tmp_path / "part"
    first = run_campaign(c, part, fakeflight.fake_flight, workers=1, limit=4)
    assert first.flown == 4
    # a part file cut short by the kill is ignored: its flights are flown again
    (part / "parts" / "part-99999999.parquet").write_bytes(b"PAR1 truncated")
    with pytest.raises(QuadinvError, match="--resume"):
        run_campaign(c, part, fakeflight.fake_flight, workers=1)
    rest = run_campaign(c, part, fakeflight.fake_flight, workers=1, resume=True)
    assert (rest.skipped, rest.flown) == (4, 2)
    assert _stable(ResultsStore(part).rows()) == _stable(ResultsStore(tmp_path / "whole").rows())
    assert rest.cells == whole.cells
    assert (part / "flights.parquet").is_file() and (part / "errors.png").is_file()


def test_an_error_row_first_keeps_every_metric_column(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path)
    err = {"index": 0, "cell": 0, "error": "FlightError: x"}
    good = {"index": 1, "cell": 0, "error": "", "rms_3d_m": 0.01, "completed": True}
    store.append([err, good])
    rows = store.rows()
    assert rows[1]["rms_3d_m"] == 0.01 and rows[0]["rms_3d_m"] is None


def test_the_transport_is_a_validated_campaign_key() -> None:
    c = campaign_from_mapping(SMALL)
    assert c.header.transport == "inprocess" and plan(c)[0].transport == "inprocess"
    udp = campaign_from_mapping({**SMALL, "campaign": {**SMALL["campaign"], "transport": "udp"}})
    assert {t.transport for t in plan(udp)} == {"udp"}
    with pytest.raises(ConfigError, match="transport"):
        campaign_from_mapping({**SMALL, "campaign": {**SMALL["campaign"], "transport": "tcp"}})


def test_a_flight_gives_the_same_row_in_process_and_over_udp() -> None:
    import dataclasses

    from quadinv_mav.cli.campaign_flight import fly_task

    c = campaign_from_mapping({
        "campaign": {"name": "pair", "seed": 5, "flights_per_cell": 1, "missions": ["hover"],
                     "vehicle": "sih_quadx"},
        "perturb": {"mass": {"value": 1.08}, "inertia": {"value": 0.93}}})
    task = plan(c)[0]
    ours = fly_task(task)
    udp = fly_task(dataclasses.replace(task, transport="udp"))
    assert ours["error"] == udp["error"] == "" and ours["completed"] and udp["completed"]
    assert (ours["transport"], udp["transport"]) == ("inprocess", "udp")
    same = ("rms_x_m", "rms_y_m", "rms_z_m", "rms_3d_m", "max_x_m", "max_y_m", "max_z_m",
            "max_tilt_deg", "diverged", "landed", "failsafe", "p_mass", "p_inertia")
    assert {k: ours[k] for k in same} == {k: udp[k] for k in same}
    assert 0.0 < ours["rms_3d_m"] < 0.05  # a real flight: the heavier vehicle tracks, not 0
    # the pre-stream and the landing's end may take a few quanta more or less over UDP
    assert abs(ours["sim_duration_s"] - udp["sim_duration_s"]) < 0.5


def test_the_command_line_transport_overrides_the_file(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    import json

    from quadinv_mav.cli.main import main

    f = tmp_path / "one.toml"
    f.write_text('[campaign]\nname = "one"\nseed = 2\nflights_per_cell = 1\n'
                 'missions = ["hover"]\nvehicle = "sih_quadx"\ntransport = "inprocess"\n'
                 '[perturb.mass]\nvalue = 1.0\n')
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--quiet",
                 "--transport", "udp", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["flown"] == 1
    (row,) = ResultsStore(out).rows()
    assert row["transport"] == "udp" and row["completed"] and row["error"] == ""


def test_an_inprocess_link_refuses_an_emulator_not_in_lockstep() -> None:
    from quadinv_mav.cli.inprocess_link import InProcessLink
    from sim_bridge.bridge import SimConfig

    with pytest.raises(ValueError, match="lockstep"):
        InProcessLink(SimConfig.from_vehicle_file("sih_quadx", lockstep=False))
