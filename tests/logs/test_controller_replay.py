"""Controller replay: state timeline from telemetry, the controller offline, the figure."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from quadinv_mav.cli.main import main
from quadinv_mav.logs.controller_replay import replay_controller
from quadinv_mav.logs.telemetry import Telemetry, load_telemetry
from quadinv_mav.logs.timeline import TimelineError, recorded_reference, state_timeline

PNG = b"\x89PNG\r\n\x1a\n"


def _synthetic(seconds: float = 20.0, hz: float = 10.0, yaw0: float = -0.2) -> Telemetry:
    t = np.arange(0.0, seconds, 1.0 / hz)
    one = np.ones_like(t)
    return Telemetry(
        source="synthetic", vehicle="test",
        pos_ned_m=(t, np.column_stack([t, 2 * t, -3 * t])),
        vel_ned_m_s=(t, np.column_stack([one, 2 * one, -3 * one])),
        euler_rad=(t, np.column_stack([0.1 * one, -0.05 * one, yaw0 + 0.02 * t])),
        omega_frd_rad_s=(t, np.column_stack([0 * one, 0 * one, 0.02 * one])),
        armed=(t, one[:, None]))


def test_state_timeline_converts_ned_frd_to_nwu_and_paper_angles():
    tl = state_timeline(_synthetic(), rate_hz=50.0)
    assert tl.t_s[1] - tl.t_s[0] == pytest.approx(0.02)
    k = len(tl.t_s) // 2
    t = tl.t_s[k]
    assert tuple(tl.pos_nwu_m[k]) == pytest.approx((t, -2 * t, 3 * t))
    assert tuple(tl.vel_nwu_m_s[k]) == pytest.approx((1.0, -2.0, 3.0))
    phi, theta, psi = tl.eta_rad[k]
    # near level the paper's phi = -roll, theta = pitch, psi = yaw (frames.py)
    assert phi == pytest.approx(-0.1, abs=0.01) and theta == pytest.approx(-0.05, abs=0.01)
    assert math.cos(psi - (-0.2 + 0.02 * t)) == pytest.approx(1.0, abs=1e-4)


def test_yaw_is_unwrapped_through_pi():
    tl = state_timeline(_synthetic(yaw0=3.0), rate_hz=50.0)
    psi = tl.eta_rad[:, 2]
    assert np.all(np.diff(psi) > 0) and psi[-1] - psi[0] == pytest.approx(0.02 * 19.9, abs=0.01)


def test_recorded_reference_differentiates_the_smoothed_trajectory():
    tl = state_timeline(_synthetic(), rate_hz=50.0)
    ref = recorded_reference(tl)
    mid = slice(100, -100)
    assert np.allclose(ref.vel[mid], (1.0, -2.0, 3.0), atol=1e-6)
    assert np.allclose(ref.acc[mid], 0.0, atol=1e-6)
    assert np.allclose(ref.psi_dot[mid], 0.02, atol=1e-3)


def test_a_log_without_state_is_refused_with_a_reason():
    tel = _synthetic()
    tel.euler_rad = None
    with pytest.raises(TimelineError, match="needs position, velocity, attitude"):
        state_timeline(tel)


# Measured at 562ea4e (2026-12-18), 20 Hz replay: the controller's mean normalised thrust over
# each flight (hover thrust / max thrust of the log's vehicle model), reported to 4 digits. The
# replay is deterministic: the bound (0.005) only absorbs a change in the last digit.
THRUST_NORM_MEAN = {
    "ac357_quad_2018-09-17_phoenix.tlog": 0.52, "ac401_quad_2020-03-06_quadcopter-dyn.tlog": 0.5307,
    "ac411_quad_2021-12-02_132613_zeroblocks_mavlink-logs.tlog": 0.5142,
    "ac411_quad_2021-12-02_132614_mavlink-logs.tlog": 0.513,
    "ac_quad_2013-10-13_165851_mavlink-log.tlog": 0.539,
    "px4_hexa_2022-06-02_drone_scripts.tlog": 0.4359,
}


def test_controller_replay_of_every_flight_log_is_finite_with_a_figure(tlog, tmp_path):
    tel = load_telemetry(tlog)
    if not tel.has_state():
        assert tlog.name == "px4_quad_bench_2019-11-20_mavometer.tlog"  # bench log, no state
        return
    fig = tmp_path / "replay.png"
    res = replay_controller(tlog, rate_hz=20.0, plot=fig)
    assert res["finite_fraction"] == 1.0 and res["samples"] > 100
    assert res["thrust_norm_mean"] == pytest.approx(THRUST_NORM_MEAN[tlog.name], abs=0.005)
    assert fig.read_bytes()[:8] == PNG


def test_controller_replay_of_every_ulog(ulog, tmp_path):
    fig = tmp_path / "replay.png"
    res = replay_controller(ulog, rate_hz=20.0, plot=fig)
    assert res["finite_fraction"] == 1.0 and res["samples"] > 50
    # measured at 562ea4e (2026-12-18), roll and pitch RMS against the autopilot's attitude
    # target, deg; +-10 % as for the hexa log below
    want = {"px4_fmuv4pro_quad_appended_multiple_pyulog.ulg": [0.841, 0.431],
            "px4_fmuv5_quad_test_robologs.ulg": [3.275, 1.29],
            "px4_sitl_quad_events_pyulog.ulg": [0.321, 0.44]}[ulog.name]
    assert res["controller_vs_autopilot_roll_pitch_rms_deg"] == pytest.approx(want, rel=0.1)
    assert fig.read_bytes()[:8] == PNG


@pytest.mark.shared_data
def test_px4_log_compares_controller_with_attitude_target(shared_log):
    res = replay_controller(shared_log("px4_hexa_2022-06-02_drone_scripts.tlog"), rate_hz=20.0)
    assert res["window"].startswith("longest armed span")
    assert res["duration_s"] > 200
    rp = res["controller_vs_autopilot_roll_pitch_rms_deg"]
    # measured at 562ea4e (2026-12-18): roll 13.797 deg, pitch 4.535 deg RMS; +-10 % (the replay
    # is deterministic: a change beyond that is a change of the controller or the timeline)
    assert rp == pytest.approx([13.797, 4.535], rel=0.1)
    assert len(res["controller_vs_autopilot_body_rate_rms_rad_s"]) == 3


def test_cli_controller_replay_prints_json_and_writes_the_png(capsys, tmp_path, shared_log):
    fig = tmp_path / "sitl.png"
    rc = main(["replay", str(shared_log("px4_sitl_quad_events_pyulog.ulg")), "--controller",
               "--json", "--plot", str(fig), "--rate", "25"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and res["rate_hz"] == 25.0 and res["figure"] == str(fig)
    assert fig.read_bytes()[:8] == PNG


def test_cli_controller_replay_on_a_log_without_state_is_one_line_error(capsys, shared_log):
    rc = main(["replay", str(shared_log("px4_quad_bench_2019-11-20_mavometer.tlog")),
               "--controller"])
    assert rc == 2 and "needs position, velocity, attitude" in capsys.readouterr().err


def test_controller_replay_against_a_mission_reference(shared_log):
    from quadinv_mav.config.vehicle import CONFIG_DIR

    res = replay_controller(shared_log("px4_sitl_quad_events_pyulog.ulg"), rate_hz=20.0,
                            mission=CONFIG_DIR / "missions" / "hover.toml")
    recorded = replay_controller(shared_log("px4_sitl_quad_events_pyulog.ulg"), rate_hz=20.0)
    assert res["reference"] == "mission" and res["finite_fraction"] == 1.0
    # the flight (climb to ~2.2 m, RTL) is not the mission (2.5 m, 10 s hover, land): the
    # reference differs from the recorded path by metres, the smoothed recording by millimetres
    assert recorded["ref_tracking_rms_m"] < 0.01 < 0.5 < res["ref_tracking_rms_m"] < 3.0


@pytest.mark.parametrize("name", [
    "px4_sitl_quad_events_pyulog.ulg",
    pytest.param("px4_hexa_2022-06-02_drone_scripts.tlog", marks=pytest.mark.shared_data)])
def test_controller_replay_sets_the_autopilots_position_target_and_outputs_beside_it(
        name, shared_log, tmp_path):
    fig = tmp_path / "replay.png"
    res = replay_controller(shared_log(name), rate_hz=20.0, plot=fig)
    # POSITION_TARGET_LOCAL_NED / vehicle_local_position_setpoint: the vehicle follows its
    # autopilot's target within a metre (the SITL flight within 0.2 m)
    assert res["position_target_fraction"] > 0.7
    assert 0.0 < res["autopilot_position_target_vs_vehicle_rms_m"] < (
        0.2 if name.endswith(".ulg") else 1.0)
    assert len(res["servo_outputs_mean"]) in (6, 8)  # the hexa's 6, the SITL's 8 outputs
    png = fig.read_bytes()
    assert png[:8] == PNG
    # five panels (the outputs too): 13 in at 90 dpi
    assert int.from_bytes(png[20:24], "big") == 13 * 90


def test_a_log_without_a_position_target_has_no_such_statistic(shared_log):
    res = replay_controller(shared_log("ac_quad_2013-10-13_165851_mavlink-log.tlog"),
                            rate_hz=20.0)
    assert "position_target_fraction" not in res and res["finite_fraction"] == 1.0
