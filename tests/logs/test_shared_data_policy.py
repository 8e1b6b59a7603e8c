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


def test_every_copied_log_has_its_licence_text_beside_it():
    from pathlib import Path

    local_data = Path(__file__).resolve().parents[1] / "data"
    attribution = (local_data / "ATTRIBUTION.md").read_text()
    logs = sorted(p.name for p in local_data.iterdir() if p.suffix in (".tlog", ".ulg"))
    assert len(logs) == 4
    for name in logs:
        row = next(line for line in attribution.splitlines() if line.startswith(f"| `{name}`"))
        licence = row.split("`LICENSES/")[1].split("`")[0] if "LICENSES/" in row else None
        if licence is None:  # "as above": the row before names it
            assert "as above" in row
            continue
        text = (local_data / "LICENSES" / licence).read_text()
        assert "Copyright (c)" in text and ("MIT License" in text or "Redistribution" in text)
