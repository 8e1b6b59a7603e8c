"""`quadinv-mav bench --only faults`: every case flies and reports its keys (the figures are
the benchmark's; here two short cases check what the rows say)."""

from __future__ import annotations

from pathlib import Path

import pytest

from quadinv_mav.bench import SECTIONS, faults
from quadinv_mav.cli.fault_flight import FaultCase

pytestmark = [pytest.mark.io, pytest.mark.slow]

_SHORT = """
[mission]
name = "bench_short"
[[mission.segment]]
to_position_ned_m = [0.0, 0.0, -1.0]
duration_s = 2.0
[[mission.segment]]
hover_s = 4.0
"""


def test_the_faults_benchmark_reports_each_case_and_the_rates(tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    assert "faults" in SECTIONS
    mission = tmp_path / "short.toml"
    mission.write_text(_SHORT)
    monkeypatch.setattr(faults, "MISSION", str(mission))
    monkeypatch.setattr(faults, "CASES", (
        FaultCase("baseline"),
        FaultCase("loss_50", link=(("SIM_FI_LOSS", 0.5), ("SIM_FI_IN_LOSS", 0.5))),
        FaultCase("dropout_2s", mid=(("SIM_FI_TLM_OFF", 2.0),), at_mission_s=3.0)))
    out = faults.run()
    assert out["faults_cases"] == ["baseline", "loss_50", "dropout_2s"]
    for case in out["faults_cases"]:
        for key in faults._KEYS:
            assert f"faults_{case}_{key}" in out
        assert out[f"faults_{case}_error"] == ""
        assert out[f"faults_{case}_landed"] is True
        assert out[f"faults_{case}_flyaway"] is False
    assert out["faults_baseline_completed"] is True
    assert out["faults_baseline_did"] == "landed (mission complete), PX4 AUTO.LAND"
    assert out["faults_loss_50_completed"] is True
    # 2 s without telemetry: hold after 0.2 s, land 1 s later (stale_land_after_s)
    assert out["faults_dropout_2s_completed"] is False
    assert out["faults_dropout_2s_safely_landed"] is True
    assert out["faults_dropout_2s_did"].startswith("held, landed (telemetry stale")
    assert out["faults_completion_rate"] == pytest.approx(2 / 3, abs=1e-3)
    assert out["faults_safe_rate"] == 1.0
    assert out["faults_flyaways"] == 0 and out["faults_lost_attitude"] == 0
