"""The shared-data helper: local copies first, skip with a reason, or fail when required."""

from __future__ import annotations

import pytest


def test_local_copies_are_used_before_the_shared_folder(shared_log):
    assert shared_log("px4_quad_bench_2019-11-20_mavometer.tlog").parent.name == "data"
    assert shared_log("px4_quad_bench_2019-11-20_mavometer.tlog").parent.parent.name == "tests"


def test_an_absent_shared_log_skips_with_a_reason_or_fails_when_required(
        shared_log, monkeypatch, tmp_path):
    monkeypatch.setitem(shared_log.__globals__, "SHARED_DATA", tmp_path)
    monkeypatch.delenv("QUADINV_REQUIRE_SHARED_DATA", raising=False)
    with pytest.raises(pytest.skip.Exception, match="is absent"):
        shared_log("px4_hexa_2022-06-02_drone_scripts.tlog")
    monkeypatch.setenv("QUADINV_REQUIRE_SHARED_DATA", "1")
    with pytest.raises(pytest.fail.Exception, match="QUADINV_REQUIRE_SHARED_DATA=1"):
        shared_log("px4_hexa_2022-06-02_drone_scripts.tlog")
