"""`quadinv-mav identify` on real logs: plausible values, or a one-line refusal."""

from __future__ import annotations

from pathlib import Path

import pytest

from quadinv_mav.cli.main import main
from quadinv_mav.identify.vehicle_file import identify
from quadinv_mav.logs.telemetry import load_telemetry

DATA = Path(__file__).resolve().parents[1] / "data"


def test_hover_thrust_of_a_px4_sitl_log_agrees_with_px4s_own_estimate() -> None:
    ident = identify(load_telemetry(DATA / "px4_sitl_quad_events_pyulog.ulg"))
    assert ident.hover_thrust is not None and ident.px4_hover_thrust is not None
    # measured (2026-12-18): 0.4683 +- 0.0036 against PX4's hover_thrust_estimate 0.4754
    assert ident.hover_thrust.value == pytest.approx(ident.px4_hover_thrust, abs=0.015)


def _plausible_or_refused(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ident = identify(load_telemetry(path))
    if ident.hover_thrust is not None:
        assert 0.1 < ident.hover_thrust.value < 0.9, ident.hover_thrust
    if ident.drag_per_mass_1_s is not None:
        assert -0.5 < ident.drag_per_mass_1_s.value < 5.0, ident.drag_per_mass_1_s
    for axis, r in ident.rate_loop.items():
        assert 0.3 <= r.bandwidth_rad_s.value <= 300.0, (axis, r)
        assert 0.0 <= r.delay_s.value <= 0.1, (axis, r)
    rc = main(["identify", str(path)])
    out, err = capsys.readouterr()
    if rc == 0:
        assert out.startswith("# Identified by")
    else:
        assert rc == 2 and len(err.strip().splitlines()) == 1, err


def test_each_tlog_is_identified_plausibly_or_refused_in_one_line(
        tlog: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _plausible_or_refused(tlog, capsys)


def test_each_ulog_is_identified_plausibly_or_refused_in_one_line(
        ulog: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _plausible_or_refused(ulog, capsys)
