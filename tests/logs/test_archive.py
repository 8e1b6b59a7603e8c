"""`replay` over an archive: one row per file, error rows for the corrupt ones, the same rows
on local workers and on a Dask LocalCluster."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import LOCAL_DATA, SHARED_DATA
from distributed import Client, LocalCluster

from quadinv_mav.campaign.executors import map_dask, map_local
from quadinv_mav.cli.main import main
from quadinv_mav.logs.archive import archive_error_row, archive_row, expand


@pytest.fixture
def archive(tmp_path: Path) -> Path:
    """tests/data and shared/data's logs, plus three corrupt files, in one folder tree."""
    root = tmp_path / "archive"
    (root / "local").mkdir(parents=True)
    for f in LOCAL_DATA.glob("*"):
        if f.suffix in (".tlog", ".ulg"):
            shutil.copy(f, root / "local" / f.name)
    shared = sorted(SHARED_DATA.glob("*/*.tlog")) + sorted(SHARED_DATA.glob("*/*.ulg"))
    if not shared:
        reason = f"shared logs absent in {SHARED_DATA}"
        if os.environ.get("QUADINV_REQUIRE_SHARED_DATA") == "1":
            pytest.fail(reason)
        pytest.skip(reason)
    (root / "shared").mkdir()
    for f in shared:
        shutil.copy(f, root / "shared" / f.name)
    bad = root / "corrupt"
    bad.mkdir()
    (bad / "garbage.tlog").write_bytes(os.urandom(4096))
    (bad / "empty.tlog").write_bytes(b"")
    ulg = next(LOCAL_DATA.glob("*.ulg"))
    (bad / "cut.ulg").write_bytes(ulg.read_bytes()[:100])
    return root


def test_an_archive_gives_one_row_per_file_and_error_rows_for_the_corrupt(
        archive: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = expand([str(archive / "**" / "*.*")])
    out = tmp_path / "summary.parquet"
    assert main(["replay", str(archive), "--summary", str(out), "--workers", "2"]) == 0
    rows = pq.read_table(out).to_pylist()
    assert sorted(r["file"] for r in rows) == sorted(str(f) for f in files)
    errors = {Path(r["file"]).name for r in rows if r["error"]}
    assert errors == {"garbage.tlog", "empty.tlog", "cut.ulg"}
    good = [r for r in rows if not r["error"]]
    assert all(r["messages"] > 0 and r["duration_s"] > 0 and r["vehicle"] for r in good)
    px4 = {Path(r["file"]).name: r for r in good}["px4_sitl_quad_events_pyulog.ulg"]
    assert px4["firmware"].startswith("1.15") and "AUTO_TAKEOFF" in px4["flight_modes"]
    assert "3 unreadable" in capsys.readouterr().out


def test_a_dask_cluster_reads_an_archive_into_the_same_rows(archive: Path) -> None:
    files = [str(f) for f in expand([str(archive)])]
    local = sorted(map_local(files, archive_row, 1, archive_error_row), key=lambda r: r["file"])
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as lc, Client(lc) as client:
        dask = sorted(map_dask(files, archive_row, client, archive_error_row),
                      key=lambda r: r["file"])

    def stable(rows: list[dict]) -> str:  # type: ignore[type-arg]
        return json.dumps([{k: v for k, v in r.items() if k not in ("runtime_s", "worker")}
                           for r in rows], default=str, sort_keys=True)
    assert stable(dask) == stable(local)


def test_a_glob_that_matches_nothing_is_one_line_of_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path / "*.tlog")]) == 2
    assert "no such file" in capsys.readouterr().err
