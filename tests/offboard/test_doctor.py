"""`doctor`: the failsafe parameters are read from the autopilot and explained."""

from __future__ import annotations

import pytest
from offboard_sim import free_udp_port

from quadinv_mav.cli.doctor import diagnose
from quadinv_mav.offboard.preflight import check_params
from sim_bridge.bridge import SimBridge, SimConfig


def _verdicts(values: dict[str, float | int | None]) -> dict[str, str]:
    return {f.name: f.verdict for f in check_params(values)}


def test_px4_sitl_defaults_fail_on_rc_loss_and_say_what_to_set() -> None:
    findings = check_params({"COM_RCL_EXCEPT": 0, "NAV_RCL_ACT": 2, "NAV_DLL_ACT": 0,
                             "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0})
    by = {f.name: f for f in findings}
    assert by["COM_RCL_EXCEPT"].verdict == "fail"
    assert "COM_RCL_EXCEPT 6" in by["COM_RCL_EXCEPT"].explanation
    assert by["NAV_RCL_ACT"].verdict == "fail" and "Return" in by["NAV_RCL_ACT"].explanation
    assert by["COM_OF_LOSS_T"].verdict == "ok"


def test_offboard_and_hold_excepted_is_ready() -> None:
    v = _verdicts({"COM_RCL_EXCEPT": 6, "NAV_RCL_ACT": 2, "NAV_DLL_ACT": 0,
                   "COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 4})
    assert set(v.values()) == {"ok"}


def test_offboard_only_exception_warns_about_hold() -> None:
    assert _verdicts({"COM_RCL_EXCEPT": 4, "NAV_RCL_ACT": 2})["COM_RCL_EXCEPT"] == "warn"


@pytest.mark.parametrize(("name", "value"), [("COM_OF_LOSS_T", 0.0), ("COM_OF_LOSS_T", 10.0),
                                             ("COM_OBL_RC_ACT", 6), ("NAV_DLL_ACT", 2)])
def test_risky_loss_settings_warn(name: str, value: float) -> None:
    assert _verdicts({name: value})[name] == "warn"


def test_loss_actions_are_named_as_px4_names_them() -> None:
    by = {f.name: f for f in check_params({"COM_RCL_EXCEPT": 0, "NAV_RCL_ACT": 6,
                                           "NAV_DLL_ACT": 3})}
    assert "RC-loss action Disarm" in by["NAV_RCL_ACT"].explanation  # 6 = Disarm since 1.13
    assert by["NAV_RCL_ACT"].verdict == "fail"
    assert "data-link-loss action Land" in by["NAV_DLL_ACT"].explanation


def test_missing_parameters_are_unknown_not_ok() -> None:
    assert set(_verdicts({}).values()) == {"unknown"}


@pytest.mark.io
async def test_doctor_reads_the_emulators_parameters_over_mavlink() -> None:
    port = free_udp_port()
    cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0, api_target=("127.0.0.1", port),
                                      gcs_link=False, px4_params=(("COM_RCL_EXCEPT", 6),))
    async with SimBridge(cfg):
        report = await diagnose(f"udpin://127.0.0.1:{port}", timeout_s=5.0)
    assert report["ok"] and report["autopilot_version"] == "1.14.3"
    by = {p["name"]: p for p in report["params"]}
    assert by["COM_RCL_EXCEPT"]["value"] == 6 and by["NAV_RCL_ACT"]["value"] == 2
    assert "not possible on PX4 1.14.3" in report["actuator_output"]
    b = report["rate_loop_bandwidth_rad_s"]
    assert b is not None and 5.0 < b[0] < 30.0
