"""Where the test logs are: tests/data (permissive copies) or the shared data folder
(``$QUADINV_SHARED_DATA``, default ../shared/data) for the others.

``log_path(name)`` returns the path of a shared log, skipping the test with a reason when it is
absent, unless ``QUADINV_REQUIRE_SHARED_DATA=1`` (set by .ci/run), which makes it a failure.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LOCAL_DATA = REPO / "tests" / "data"
SHARED_DATA = Path(os.environ.get("QUADINV_SHARED_DATA") or REPO.parent / "shared" / "data")

TLOGS = (
    "ac357_quad_2018-09-17_phoenix.tlog",
    "ac401_quad_2020-03-06_quadcopter-dyn.tlog",
    "ac411_quad_2021-12-02_132613_zeroblocks_mavlink-logs.tlog",
    "ac411_quad_2021-12-02_132614_mavlink-logs.tlog",
    "ac_quad_2013-10-13_165851_mavlink-log.tlog",
    "px4_hexa_2022-06-02_drone_scripts.tlog",
    "px4_quad_bench_2019-11-20_mavometer.tlog",
)
ULOGS = (
    "px4_fmuv4pro_quad_appended_multiple_pyulog.ulg",
    "px4_fmuv5_quad_test_robologs.ulg",
    "px4_sitl_quad_events_pyulog.ulg",
)
LARGEST_TLOG = "px4_hexa_2022-06-02_drone_scripts.tlog"


def log_path(name: str) -> Path:
    """Path of test log ``name``: the local copy, else ../shared/data/{tlogs,ulogs}/name."""
    local = LOCAL_DATA / name
    if local.is_file():
        return local
    shared = SHARED_DATA / ("ulogs" if name.endswith(".ulg") else "tlogs") / name
    if shared.is_file():
        return shared
    reason = f"shared test log {shared} is absent (not redistributable, not in tests/data)"
    if os.environ.get("QUADINV_REQUIRE_SHARED_DATA") == "1":
        pytest.fail(reason + " and QUADINV_REQUIRE_SHARED_DATA=1")
    pytest.skip(reason)


def _params(names: tuple[str, ...]) -> list:
    return [pytest.param(n, id=n.rsplit(".", 1)[0],
                         marks=() if (LOCAL_DATA / n).is_file() else pytest.mark.shared_data)
            for n in names]


@pytest.fixture(params=_params(TLOGS))
def tlog(request: pytest.FixtureRequest) -> Path:
    """Each shared tlog in turn."""
    return log_path(request.param)


@pytest.fixture(params=_params(ULOGS))
def ulog(request: pytest.FixtureRequest) -> Path:
    """Each shared ULog in turn."""
    return log_path(request.param)


@pytest.fixture
def shared_log():
    """The ``log_path`` helper, for tests that need one particular log."""
    return log_path
