"""`doctor` and `fly`'s preflight: findings judged by the reported PX4 version's rules.

Pure rule tests first (the values PX4 would report), then the findings against the emulator:
`doctor` reads them over MAVLink, `doctor --fix` sets what it recommends, and `fly` in lockstep
refuses a failing finding before it arms, and the emulator (PX4's failsafe framework) shows
the rules of PX4 >= 1.14 the findings rest on.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import pytest
from offboard_sim import fly_lockstep, free_udp_port, mission

from quadinv_mav.cli.doctor import diagnose
from quadinv_mav.offboard.flight import Flight
from quadinv_mav.offboard.preflight import Finding, blocking, check_params, mission_extent_of
from quadinv_mav.offboard.preflight_link import ParamChange, PreflightRefused, gate, refusal_text
from sim_bridge.bridge import SimBridge, SimConfig

PX4_1_13, PX4_1_14, PX4_1_16 = (1, 13, 3), (1, 14, 3), (1, 16, 0)
SITL = {"COM_RCL_EXCEPT": 0, "NAV_RCL_ACT": 2, "COM_RC_IN_MODE": 1, "NAV_DLL_ACT": 0,
        "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0}
SHORT_HOP = {"mission": {"name": "short_hop", "segment": [
    {"to_position_ned_m": [0.0, 0.0, -1.0], "duration_s": 2.0}, {"hover_s": 1.0},
    {"land": True, "speed_m_s": 0.5}]}}


def _by(values: dict[str, float | int | None], version: tuple[int, int, int] | None,
        rc_present: bool | None = False) -> dict[str, Finding]:
    return {f.name: f for f in check_params(values, version, rc_present=rc_present)}


# --- manual-control loss -------------------------------------------------------------------

def test_px4_1_16_without_a_radio_has_no_rc_loss_finding() -> None:
    """The issue's case: PX4 1.16 SITL, COM_RCL_EXCEPT 0, NAV_RCL_ACT 2, no radio flies."""
    by = _by(SITL, PX4_1_16)
    f = by["COM_RCL_EXCEPT"]
    assert f.verdict == "ok" and f.fix == ()
    assert "already absent at arming" in f.explanation and "Return" in f.explanation
    assert "_manual_control_lost_at_arming" in f.source and "failsafe.cpp" in f.source
    assert blocking(list(by.values())) == []


def test_px4_1_14_with_a_radio_warns_and_recommends_offboard_and_hold() -> None:
    f = _by(SITL, PX4_1_14, rc_present=True)["COM_RCL_EXCEPT"]
    assert f.verdict == "warn" and f.fix == (("COM_RCL_EXCEPT", 6),)
    assert f.fix_command == "param set COM_RCL_EXCEPT 6"


def test_the_fix_keeps_the_mission_bit() -> None:
    f = _by({**SITL, "COM_RCL_EXCEPT": 1}, PX4_1_13)["COM_RCL_EXCEPT"]
    assert f.fix == (("COM_RCL_EXCEPT", 7),)


def test_px4_1_13_without_a_radio_fails_offboard_on_rc_loss() -> None:
    f = _by(SITL, PX4_1_13)["COM_RCL_EXCEPT"]
    assert f.verdict == "fail" and f.fix == (("COM_RCL_EXCEPT", 6),)
    assert "state_machine_helper.cpp set_nav_state" in f.source
    assert "as soon as it is in offboard" in f.explanation


@pytest.mark.parametrize(("values", "rc", "verdict"), [
    ({"COM_RCL_EXCEPT": 4}, False, "warn"),   # offboard excepted, our stale-telemetry Hold not
    ({"NAV_RCL_ACT": 0}, False, "warn"),      # 1.13's "disabled": no action on RC loss
    ({}, True, "warn"),                       # a radio that may be lost later
    ({"COM_RCL_EXCEPT": 6}, False, "ok"),
])
def test_px4_1_13_rc_loss_short_of_a_certain_failsafe_warns(
        values: dict[str, int], rc: bool, verdict: str) -> None:
    assert _by({**SITL, **values}, PX4_1_13, rc)["COM_RCL_EXCEPT"].verdict == verdict


def test_px4_1_14_rc_loss_action_disabled_is_no_failsafe_even_with_a_radio() -> None:
    f = _by({**SITL, "NAV_RCL_ACT": 0}, PX4_1_14, rc_present=True)["COM_RCL_EXCEPT"]
    assert f.verdict == "ok" and "takes no action" in f.explanation


def test_rc_input_disabled_has_no_rc_loss_failsafe() -> None:
    f = _by({**SITL, "COM_RC_IN_MODE": 4}, PX4_1_14, rc_present=True)["COM_RCL_EXCEPT"]
    assert f.verdict == "ok" and "COM_RC_IN_MODE 4" in f.explanation


def test_an_unknown_version_is_judged_by_the_1_14_rules_and_says_so() -> None:
    f = _by(SITL, None, rc_present=None)["COM_RCL_EXCEPT"]
    assert f.verdict == "ok" and "unknown version" in f.explanation
    assert "no radio reported" in f.explanation


@pytest.mark.parametrize("version", [PX4_1_13, PX4_1_14, PX4_1_16])
def test_offboard_and_hold_excepted_is_ready(version: tuple[int, int, int]) -> None:
    by = _by({**SITL, "COM_RCL_EXCEPT": 6, "COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 4}, version)
    assert {f.verdict for f in by.values()} == {"ok"}


# --- data link, offboard loss ---------------------------------------------------------------

def test_data_link_action_warns_that_this_client_is_no_ground_station() -> None:
    f = _by({**SITL, "NAV_DLL_ACT": 2}, PX4_1_16)["NAV_DLL_ACT"]
    assert f.verdict == "warn" and f.fix_command == "param set NAV_DLL_ACT 0"
    assert "refuses to arm" in f.explanation and "onboard controller" in f.explanation
    assert "Commander::dataLinkCheck" in f.source


def test_px4_1_13_data_link_loss_matters_in_hold_only() -> None:
    f = _by({**SITL, "NAV_DLL_ACT": 1}, PX4_1_13)["NAV_DLL_ACT"]
    assert f.verdict == "warn" and "offboard ignores the loss" in f.explanation
    assert "Hold (this client's stale-telemetry fallback)" in f.explanation


@pytest.mark.parametrize(("value", "why"), [(0.0, "at 0 offboard is never available"),
                                            (0.05, "a single late packet fails safe"),
                                            (5.0, "a dead client keeps control too long")])
def test_com_of_loss_t_out_of_range_says_why(value: float, why: str) -> None:
    assert why in _by({**SITL, "COM_OF_LOSS_T": value}, PX4_1_16)["COM_OF_LOSS_T"].explanation


@pytest.mark.parametrize(("name", "value"), [("COM_OF_LOSS_T", 0.0), ("COM_OF_LOSS_T", 10.0),
                                             ("COM_OBL_RC_ACT", 6), ("COM_OBL_RC_ACT", 7)])
def test_risky_offboard_loss_settings_warn_with_a_fix(name: str, value: float) -> None:
    f = _by({**SITL, name: value}, PX4_1_14)[name]
    assert f.verdict == "warn" and f.fix and f.fix[0][0] == name


def test_offboard_loss_to_position_without_a_radio_falls_back_to_return() -> None:
    f = _by(SITL, PX4_1_16)["COM_OBL_RC_ACT"]
    assert f.verdict == "ok" and "falls back to Return" in f.explanation
    assert "checkModeFallback" in f.source


def test_px4_1_13_judges_com_obl_act_too() -> None:
    by = _by({**SITL, "COM_RCL_EXCEPT": 6, "COM_OBL_ACT": 3}, PX4_1_13)
    assert by["COM_OBL_ACT"].verdict == "warn" and "Terminate" in by["COM_OBL_ACT"].explanation
    assert "COM_OBL_ACT" not in _by({**SITL, "COM_OBL_ACT": 3}, PX4_1_14)


def test_loss_actions_are_named_as_px4_names_them() -> None:
    by = _by({"COM_RCL_EXCEPT": 0, "NAV_RCL_ACT": 6, "NAV_DLL_ACT": 3}, PX4_1_13)
    assert "RC-loss action Disarm" in by["NAV_RCL_ACT"].explanation  # 6 = Disarm since 1.13
    assert "data-link-loss action Land" in by["NAV_DLL_ACT"].explanation


def test_missing_parameters_are_unknown_not_ok() -> None:
    assert {f.verdict for f in check_params({}, PX4_1_14)} == {"unknown"}


# --- the gate and the changes ---------------------------------------------------------------

def test_a_failing_finding_refuses_with_the_one_line_fix() -> None:
    findings = check_params(SITL, PX4_1_13, rc_present=False)
    with pytest.raises(PreflightRefused) as e:
        gate(findings, force=False)
    text = str(e.value)
    assert "\n" not in text and text.startswith("refusing to fly: COM_RCL_EXCEPT = 0")
    assert "`param set COM_RCL_EXCEPT 6`" in text and "--force" in text
    assert text == refusal_text(blocking(findings))


def test_force_flies_a_failing_finding_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        gate(check_params(SITL, PX4_1_13, rc_present=False), force=True)
    assert "--force: flying despite COM_RCL_EXCEPT" in caplog.text


def test_a_change_counts_only_when_param_value_echoes_it() -> None:
    assert ParamChange("COM_RCL_EXCEPT", 0, 6, 6).ok
    lost = ParamChange("COM_RCL_EXCEPT", 0, 6, None)
    assert not lost.ok and "no PARAM_VALUE" in lost.text()
    kept = ParamChange("COM_OF_LOSS_T", 0.0, 1.0, 0.0)
    assert not kept.ok and "did not take it" in kept.text()


# --- against the emulator --------------------------------------------------------------------

def _sim(port: int, version: tuple[int, int, int], params: tuple[tuple[str, float], ...] = ()
         ) -> SimBridge:
    return SimBridge(SimConfig.from_vehicle_file(
        "sih_quadx", api_port=0, api_target=("127.0.0.1", port), gcs_link=False,
        px4_version=version, px4_params=params))


@pytest.mark.io
async def test_doctor_reads_the_emulators_parameters_over_mavlink() -> None:
    port = free_udp_port()
    async with _sim(port, PX4_1_14):  # its defaults: COM_RCL_EXCEPT 0, NAV_RCL_ACT 2
        report = await diagnose(f"udpin://127.0.0.1:{port}", timeout_s=5.0)
    assert report["ok"] and report["autopilot_version"] == "1.14.3"
    assert report["rc_present"] is False  # SYS_STATUS without the RC_RECEIVER bit
    by = {p["name"]: p for p in report["params"]}
    assert by["COM_RCL_EXCEPT"]["value"] == 0 and by["COM_RCL_EXCEPT"]["verdict"] == "ok"
    assert by["NAV_RCL_ACT"]["value"] == 2
    assert set(by) == {"COM_RCL_EXCEPT", "NAV_RCL_ACT", "NAV_DLL_ACT", "COM_OF_LOSS_T",
                       "COM_OBL_RC_ACT"}  # COM_OBL_ACT is judged on PX4 <= 1.13 only
    assert "not possible on PX4 1.14.3" in report["actuator_output"]
    b = report["rate_loop_bandwidth_rad_s"]
    assert b is not None and 5.0 < b[0] < 30.0


@pytest.mark.io
async def test_doctor_fix_sets_what_it_recommends_and_confirms_it() -> None:
    port = free_udp_port()
    async with _sim(port, PX4_1_13, (("NAV_DLL_ACT", 2),)) as sim:
        before = await diagnose(f"udpin://127.0.0.1:{port}", timeout_s=5.0)
        fixed = await diagnose(f"udpin://127.0.0.1:{port}", timeout_s=5.0, fix=True)
        values = {n: sim.params[n] for n in ("COM_RCL_EXCEPT", "NAV_DLL_ACT")}
    assert not before["ok"] and before["changes"] == []
    assert [(c["name"], c["old"], c["new"], c["ok"]) for c in fixed["changes"]] == [
        ("COM_RCL_EXCEPT", 0, 6, True), ("NAV_DLL_ACT", 2, 0, True)]
    assert values == {"COM_RCL_EXCEPT": 6, "NAV_DLL_ACT": 0}
    assert fixed["ok"] and {p["verdict"] for p in fixed["params"]} == {"ok"}


@pytest.mark.io
async def test_fly_refuses_px4_1_13_without_the_offboard_exception_before_arming() -> None:
    armed: list[bool] = []
    with pytest.raises(PreflightRefused, match="param set COM_RCL_EXCEPT 6"):
        await fly_lockstep("sih_quadx", mission(SHORT_HOP), px4_version=PX4_1_13,
                           extra_px4_params=(("COM_RCL_EXCEPT", 0),),
                           during=lambda f, sim: armed.append(sim.autopilot.commander.armed))
    assert armed and not any(armed)  # the emulator was heard, and never armed


@pytest.mark.io
async def test_px4_1_16_without_a_radio_flies_with_com_rcl_except_0() -> None:
    """The issue's case against the emulator (PX4's failsafe framework): no finding, no
    failsafe, the mission completes."""
    failsafes: list[str | None] = []
    f = await fly_lockstep("sih_quadx", mission(SHORT_HOP), px4_version=PX4_1_16,
                           extra_px4_params=(("COM_RCL_EXCEPT", 0),),
                           during=lambda fl, sim: failsafes.append(
                               sim.autopilot.commander.failsafe))
    rcl = {x.name: x for x in f.flight.preflight}["COM_RCL_EXCEPT"]
    assert rcl.value == 0 and rcl.verdict == "ok"
    assert f.result.mission_completed and not f.result.failsafe
    assert failsafes and set(failsafes) == {None}


def _radio_until_mission_s(t_s: float) -> Callable[[Flight, SimBridge], None]:
    """A `during` hook: MANUAL_CONTROL at 20 Hz (simulated) from before arming until ``t_s``
    into the mission, then none (the radio is lost)."""
    last, mission_t0 = [-1.0], [-1.0]

    def hook(fl: Flight, sim: SimBridge) -> None:
        t = sim.autopilot.time_s
        if fl.phase == "mission" and mission_t0[0] < 0:
            mission_t0[0] = t
        if (mission_t0[0] >= 0 and t - mission_t0[0] > t_s) or t - last[0] < 0.05:
            return
        last[0] = t
        fl.link.send(fl.link.mav.manual_control_encode(1, 0, 0, 500, 0, 0))

    return hook


@pytest.mark.io
@pytest.mark.parametrize(("rcl_except", "lost"), [(0, True), (6, False)])
async def test_a_radio_lost_in_offboard_is_the_failsafe_the_warning_names(
        rcl_except: int, lost: bool) -> None:
    """COM_RCL_EXCEPT 0 with a radio connected at arming warns; the emulator, following PX4,
    fails safe when that radio goes in offboard. With the fix (6) the flight completes."""
    hop = {"mission": {**SHORT_HOP["mission"], "segment": [
        SHORT_HOP["mission"]["segment"][0], {"hover_s": 4.0}, SHORT_HOP["mission"]["segment"][2]]}}
    finding = _by({**SITL, "COM_RCL_EXCEPT": rcl_except}, PX4_1_14, rc_present=True)
    assert finding["COM_RCL_EXCEPT"].verdict == ("warn" if lost else "ok")
    failsafes: list[str | None] = []
    radio = _radio_until_mission_s(1.0)

    def during(fl: Flight, sim: SimBridge) -> None:
        radio(fl, sim)
        failsafes.append(sim.autopilot.commander.failsafe)

    f = await fly_lockstep("sih_quadx", mission(hop), px4_version=PX4_1_14,
                           extra_px4_params=(("COM_RCL_EXCEPT", rcl_except),), during=during)
    assert ("Manual control lost" in failsafes) is lost
    assert f.result.mission_completed is not lost


@pytest.mark.io
async def test_the_same_flight_with_the_fix_completes() -> None:
    f = await fly_lockstep("sih_quadx", mission(SHORT_HOP), px4_version=PX4_1_13)
    assert [x.verdict for x in f.flight.preflight if x.name == "COM_RCL_EXCEPT"] == ["ok"]
    assert f.result.mission_completed and not f.result.failsafe
    assert f.result.landed and f.result.disarmed


# --- geofence against the mission -------------------------------------------------------------

GOES_6_M = {"mission": {"name": "goes_6_m", "segment": [
    {"to_position_ned_m": [0.0, 0.0, -2.0], "duration_s": 2.0},
    {"to_position_ned_m": [6.0, 0.0, -2.0], "duration_s": 3.0},
    {"to_position_ned_m": [0.0, 0.0, -2.0], "duration_s": 3.0},
    {"land": True, "speed_m_s": 0.5}]}}


def test_mission_extent_covers_moves_and_circles() -> None:
    e = mission_extent_of(mission(GOES_6_M))
    assert (e.max_horizontal_m, e.max_altitude_m) == pytest.approx((6.0, 2.0))
    circle = mission({"mission": {"name": "c", "start_position_ned_m": [0.0, 0.0, 0.0],
                                  "segment": [
        {"to_position_ned_m": [0.0, 0.0, -3.0], "duration_s": 2.0},
        {"circle_radius_m": 2.5, "speed_m_s": 2.0, "turns": 1.0}]}})
    e = mission_extent_of(circle)
    assert e.max_horizontal_m == pytest.approx(5.0) and e.max_altitude_m == pytest.approx(3.0)


@pytest.mark.parametrize(("hor", "ver", "verdict", "fix"), [
    (0.0, 0.0, "ok", ()),                                  # both limits off
    (50.0, 50.0, "ok", ()),
    (4.0, 0.0, "fail", (("GF_MAX_HOR_DIST", 11.0),)),      # inside the mission: 6 + 5 m
    (9.0, 0.0, "warn", (("GF_MAX_HOR_DIST", 11.0),)),      # less than 5 m beyond it
    (50.0, 1.5, "fail", (("GF_MAX_VER_DIST", 7.0),)),
])
def test_a_geofence_inside_the_mission_fails_with_a_fence_that_covers_it(
        hor: float, ver: float, verdict: str, fix: tuple[tuple[str, float], ...]) -> None:
    f = check_params({**SITL, "GF_ACTION": 2, "GF_MAX_HOR_DIST": hor, "GF_MAX_VER_DIST": ver},
                     PX4_1_16, extent=mission_extent_of(mission(GOES_6_M)))[-1]
    assert (f.name, f.verdict, f.fix) == ("GF_ACTION", verdict, fix)
    assert "Geofence::isCloserThanMaxDistToHome" in f.source
    if verdict == "fail":
        assert "switches to Hold when the vehicle gets there" in f.explanation


def test_a_warning_only_geofence_is_no_failsafe() -> None:
    f = check_params({**SITL, "GF_ACTION": 1, "GF_MAX_HOR_DIST": 1.0}, PX4_1_16,
                     extent=mission_extent_of(mission(GOES_6_M)))[-1]
    assert f.verdict == "ok" and "no failsafe" in f.explanation


@pytest.mark.io
@pytest.mark.parametrize(("limit_m", "force"), [(4.0, False), (4.0, True), (11.0, False)])
async def test_the_geofence_finding_against_the_emulator(limit_m: float, force: bool) -> None:
    """A 4 m fence round a 6 m mission: fly refuses; forced, the emulator (PX4's geofence and
    failsafe rules) breaches and holds; the fence the fix proposes (11 m) flies it through."""
    failsafes: list[str | None] = []
    fly = fly_lockstep("sih_quadx", mission(GOES_6_M), px4_version=PX4_1_16,
                       extra_px4_params=(("GF_MAX_HOR_DIST", limit_m),), preflight_force=force,
                       during=lambda fl, sim: failsafes.append(
                           sim.autopilot.commander.failsafe))
    if limit_m < 6.0 and not force:
        with pytest.raises(PreflightRefused, match="`param set GF_MAX_HOR_DIST 11`"):
            await fly
        return
    f = await fly
    assert ("Geofence breached" in failsafes) is (limit_m < 6.0)
    assert f.result.mission_completed is (limit_m >= 6.0)
