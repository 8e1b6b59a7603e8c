"""Pure parts of the offboard loop: output mapping, thrust model, safety, deadline monitor,
telemetry -> State conversion. No network."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from quadinv_mav import frames
from quadinv_mav.config.mixer import Mixer
from quadinv_mav.config.spec import ConfigError
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.types import ControlOutput
from quadinv_mav.errors import FlightError
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.offboard.deadline import DeadlineMonitor
from quadinv_mav.offboard.flight import FlightResult
from quadinv_mav.offboard.output import ActuatorsMapper, RatesMapper, ThrustModel
from quadinv_mav.offboard.params import OffboardParams, load_offboard_params
from quadinv_mav.offboard.px4 import check_actuator_output_supported
from quadinv_mav.offboard.record import FlightRecord
from quadinv_mav.offboard.safety import SafetySupervisor
from quadinv_mav.offboard.telemetry import TelemetryTracker, px4_version

SIH = load_vehicle(vehicle_path("sih_quadx"))
PAPER = load_vehicle(vehicle_path("paper"))


def out(thrust_n: float, tau: tuple[float, float, float]) -> ControlOutput:
    z = (0.0, 0.0, 0.0)
    return ControlOutput(thrust_n, tau, z, z, z, z, (0.0,) * 4, (0.0, 0.0), (0.0, 0.0), 0.0)


def test_hover_thrust_maps_to_the_vehicles_hover_command() -> None:
    m = RatesMapper(SIH, OffboardParams())
    sp = m.map(out(SIH.weight_n, (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert sp.thrust_norm == pytest.approx(9.81 / 20.0)
    assert sp.thrust_n == pytest.approx(9.81)
    assert sp.omega_cmd_frd_rad_s == (0.0, 0.0, 0.0)


def test_measured_hover_thrust_rescales_the_linear_model() -> None:
    tm = ThrustModel(SIH, hover_thrust_norm=0.55)
    assert tm.normalized(SIH.weight_n) == pytest.approx(0.55)
    assert tm.normalized(2 * SIH.weight_n) == pytest.approx(1.1)
    assert tm.thrust_n(0.55) == pytest.approx(SIH.weight_n)


def test_rate_command_is_current_rate_plus_acceleration_over_bandwidth() -> None:
    p = OffboardParams(rate_loop_bandwidth_rad_s=10.0)
    m = RatesMapper(SIH, p)
    # level, yaw 0: the paper's phi torque is minus the FLU x torque (PITFALLS 1)
    tau_paper = (0.05, 0.0, 0.0)
    tau_flu = frames.paper_torque_to_torque_flu(0.0, 0.0, 0.0, tau_paper)
    sp = m.map(out(9.81, tau_paper), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    alpha_x_flu = tau_flu[0] / SIH.inertia_kg_m2[0]
    assert abs(alpha_x_flu) == pytest.approx(2.0)
    assert sp.omega_cmd_frd_rad_s[0] == pytest.approx(alpha_x_flu / 10.0)  # FRD x = FLU x
    assert sp.torque_frd_nm == pytest.approx(frames.flu_to_frd(tau_flu))
    # with a current rate the command starts from it
    sp2 = m.map(out(9.81, (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0), (0.3, -0.2, 0.1))
    assert sp2.omega_cmd_frd_rad_s == pytest.approx((0.3, -0.2, 0.1), abs=1e-3)


def test_gyroscopic_term_is_compensated_in_the_acceleration() -> None:
    # spinning about y and z: omega x I omega is nonzero about x for unequal inertia
    m = RatesMapper(PAPER, OffboardParams(rate_loop_bandwidth_rad_s=1.0))
    w_frd = (0.0, 0.5, 0.4)
    wx, wy, wz = frames.frd_to_flu(w_frd)
    ix, iy, iz = PAPER.inertia_kg_m2
    gyro_x = wy * iz * wz - wz * iy * wy
    assert gyro_x != 0.0
    sp = m.map(out(9.81, (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0), w_frd)
    cmd_flu = frames.frd_to_flu(sp.omega_cmd_frd_rad_s)
    assert cmd_flu[0] == pytest.approx(wx - gyro_x / ix)


def test_rate_commands_and_thrust_are_clamped_and_flagged() -> None:
    m = RatesMapper(SIH, OffboardParams(max_roll_pitch_rate_rad_s=2.0, thrust_max_norm=0.8))
    sp = m.map(out(100.0, (5.0, 5.0, 0.0)), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert max(abs(v) for v in sp.omega_cmd_frd_rad_s[:2]) == pytest.approx(2.0)
    assert sp.thrust_norm == 0.8 and sp.saturated


def test_actuator_controls_reproduce_the_torque_through_the_mixer() -> None:
    m = ActuatorsMapper(SIH, OffboardParams())
    tau_paper = (0.3, -0.2, 0.05)
    eta = (0.05, -0.1, 0.4)
    sp = m.map(out(12.0, tau_paper), eta, (0.0, 0.0, 0.0))
    r, p, y, t = sp.controls
    phys = Mixer(SIH).physical_from_normalized(r, p, y, t)
    tau_frd = frames.flu_to_frd(frames.paper_torque_to_torque_flu(*eta, tau_paper))
    assert phys[:3] == pytest.approx(tau_frd)
    assert phys[3] == pytest.approx(12.0)
    assert sp.omega_cmd_frd_rad_s == (0.0, 0.0, 0.0)


def test_actuator_output_is_refused_on_px4_1_14_and_allowed_on_1_13() -> None:
    px4 = Target(1, 1, mavlink2.MAV_AUTOPILOT_PX4, mavlink2.MAV_TYPE_QUADROTOR)
    with pytest.raises(FlightError, match=r"PX4 1\.14\.3.*ignores SET_ACTUATOR_CONTROL_TARGET"):
        check_actuator_output_supported(px4, (1, 14, 3))
    check_actuator_output_supported(px4, (1, 13, 2))
    check_actuator_output_supported(px4, None)
    assert px4_version(0x010E0300) == (1, 14, 3)


def test_stale_telemetry_holds_then_lands_after_the_bound() -> None:
    p = OffboardParams(telemetry_timeout_s=0.1, stale_land_after_s=0.5)
    s = SafetySupervisor(p, (0.0, 0.0, 0.0))
    here = (0.0, 0.0, -2.0)
    assert s.check(1.0, 0.01, here, 0.0).action == "ok"
    assert s.check(1.2, 0.2, here, 0.0).action == "hold"
    assert s.check(1.6, 0.6, here, 0.0).action == "hold"
    v = s.check(1.7, 0.7, here, 0.0)
    assert v.action == "land" and "telemetry stale" in v.reason
    assert s.check(1.8, 0.01, here, 0.0).action == "ok"  # fresh again: the timer restarts
    assert s.check(1.9, 0.2, here, 0.0).action == "hold"


@pytest.mark.parametrize(("pos", "tilt", "fragment"), [
    ((150.0, 150.0, -5.0), 0.0, "geofence"),
    ((0.0, 0.0, -130.0), 0.0, "altitude limit"),
    ((0.0, 0.0, -5.0), math.radians(75), "tilt 75 deg"),
])
def test_limits_land_the_vehicle(pos: tuple[float, float, float], tilt: float,
                                 fragment: str) -> None:
    v = SafetySupervisor(OffboardParams(), (0.0, 0.0, 0.0)).check(0.0, 0.0, pos, tilt)
    assert v.action == "land" and fragment in v.reason


def test_deadline_monitor_counts_missed_periods_and_jitter() -> None:
    mon = DeadlineMonitor(0.004, 1.5)
    t = 0.0
    for _ in range(100):
        mon.record_send(t, t, 100e-6)
        t += 0.004
    mon.record_send(t + 0.016, t + 0.016, 100e-6)  # a 20 ms gap: 4 periods missed
    st = mon.stats()
    assert st.missed_deadlines == 4
    assert st.jitter_p50_ms == pytest.approx(0.0, abs=1e-9)
    assert st.latency_p50_us == pytest.approx(100.0)
    assert st.rate_hz == pytest.approx(100 / (0.4 + 0.016), rel=1e-6)  # 100 intervals


def test_offboard_params_reject_out_of_range_values_by_name(tmp_path: Path) -> None:
    f = tmp_path / "o.toml"
    f.write_text("[offboard]\nrate_hz = 0.5\n")
    with pytest.raises(ConfigError, match=r"offboard\.rate_hz: 0\.5 Hz must be >= 5"):
        load_offboard_params(f)


def _msg(encode: str, *args: object) -> object:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    m = getattr(mav, encode)(*args)
    m.pack(mav)
    return m


def test_tracker_converts_ned_frd_telemetry_to_the_controller_frame() -> None:
    clock = [0.0]
    tr = TelemetryTracker(lambda: clock[0])
    q = frames.paper_angles_to_q_ned_frd(0.1, -0.2, 0.3)
    omega_frd = frames.paper_rates_to_omega_frd(0.1, -0.2, 0.3, 0.01, 0.02, 0.03)
    tr(_msg("local_position_ned_encode", 10, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3))
    assert not tr.has_state
    tr(_msg("attitude_quaternion_encode", 10, *q, *omega_frd))
    assert tr.has_state and tr.state_ready.is_set()
    s = tr.state()
    assert s.pos_nwu_m == pytest.approx((1.0, -2.0, 3.0))
    assert s.vel_nwu_m_s == pytest.approx((0.1, -0.2, 0.3), abs=1e-6)
    assert s.eta_rad == pytest.approx((0.1, -0.2, 0.3), abs=1e-6)
    assert s.eta_dot_rad_s == pytest.approx((0.01, 0.02, 0.03), abs=1e-6)
    clock[0] = 0.5
    assert tr.age_s(0.5) == pytest.approx(0.5)


def test_tracker_rotates_odometry_body_velocity_to_ned() -> None:
    tr = TelemetryTracker(lambda: 0.0)
    q = frames.euler_zyx_to_q_ned_frd(0.0, 0.0, math.pi / 2)  # facing east
    tr(_msg("odometry_encode", 1, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
            0.0, 0.0, -1.0, q, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, [math.nan] * 21, [math.nan] * 21))
    assert tr.vel_ned_m_s == pytest.approx((0.0, 2.0, 0.0), abs=1e-6)  # forward = east


def test_tracker_reads_armed_mode_and_landed_state_from_the_autopilot_only() -> None:
    tr = TelemetryTracker(lambda: 0.0)
    armed = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED | mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    tr(_msg("heartbeat_encode", 2, 12, armed, 6 << 16, 4))
    assert tr.armed and tr.in_offboard
    tr(_msg("heartbeat_encode", 18, 8, 0, 0, 4))  # another onboard controller: ignored
    assert tr.armed
    tr(_msg("extended_sys_state_encode", 0, mavlink2.MAV_LANDED_STATE_ON_GROUND))
    assert tr.on_ground


def test_tracker_keeps_battery_and_sensor_health_from_sys_and_battery_status() -> None:
    tr = TelemetryTracker(lambda: 0.0)
    gyro, gps = mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO, mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    tr(_msg("sys_status_encode", gyro | gps, gyro | gps, gyro, 250, 15_800, 120, 87,
            0, 0, 0, 0, 0, 0))
    assert tr.battery_v == pytest.approx(15.8) and tr.battery_remaining_pct == 87.0
    assert tr.health == {"3d_gyro": True, "gps": False}  # present sensors only, by name
    cells = [4100, 4050, 4000, 3950] + [0xFFFF] * 6  # UINT16_MAX: no such cell
    tr(_msg("battery_status_encode", 0, 1, 3, 2500, cells, 120, -1, -1, 80))
    assert tr.battery_v == pytest.approx(16.1) and tr.battery_remaining_pct == 80.0
    tr(_msg("battery_status_encode", 1, 1, 3, 2500, [3000] + [0xFFFF] * 9, 0, -1, -1, 5))
    assert tr.battery_v == pytest.approx(16.1)  # a second battery is not the main one
    tr(_msg("sys_status_encode", gyro, gyro, gyro, 250, 0xFFFF, -1, -1, 0, 0, 0, 0, 0, 0))
    # "not sent" values keep the last known battery
    assert tr.battery_v == pytest.approx(16.1) and tr.battery_remaining_pct == 80.0
    assert tr.health == {"3d_gyro": True}


class _SysTime:
    def __init__(self, t_ms: int) -> None:
        self.time_boot_ms = t_ms

    def get_type(self) -> str:
        return "SYSTEM_TIME"


async def test_lockstep_tick_is_a_system_time_that_advances_time() -> None:
    import asyncio

    from quadinv_mav.offboard.clock import LockstepClock
    c = LockstepClock()
    c.on_message(_SysTime(4))
    assert await c.wait_tick(0.01) and c.now() == pytest.approx(0.004)
    c.on_message(_SysTime(4))  # the 1 Hz SYSTEM_TIME repeating the quantum's time
    assert not await c.wait_tick(0.01)
    asyncio.get_running_loop().call_later(0.001, c.on_message, _SysTime(8))
    assert await c.wait_tick(1.0) and c.acks == 2


def test_odometry_and_highres_imu_alone_give_the_state_until_the_primary_streams_come() -> None:
    clock = [0.0]
    tr = TelemetryTracker(lambda: clock[0])
    q = frames.paper_angles_to_q_ned_frd(0.05, 0.1, -0.2)
    tr(_msg("odometry_encode", 1, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_NED,
            4.0, -1.0, -6.0, q, 0.5, 0.0, -0.2, 0.3, 0.2, 0.1, [math.nan] * 21,
            [math.nan] * 21))
    assert tr.has_state  # no LOCAL_POSITION_NED, no ATTITUDE_QUATERNION
    s = tr.state()
    assert s.pos_nwu_m == pytest.approx((4.0, 1.0, 6.0))
    assert s.vel_nwu_m_s == pytest.approx((0.5, 0.0, 0.2), abs=1e-6)
    assert s.eta_rad == pytest.approx((0.05, 0.1, -0.2), abs=1e-6)
    assert tr.omega_frd_rad_s == pytest.approx((0.3, 0.2, 0.1))
    tr(_msg("highres_imu_encode", 2, 0, 0, -9.8, -0.01, 0.02, 0.03, 0, 0, 0, 0, 0, 0, 0, 0))
    assert tr.omega_frd_rad_s == pytest.approx((-0.01, 0.02, 0.03))  # the gyro's body rates
    clock[0] = 0.01
    tr(_msg("attitude_quaternion_encode", 10, *q, 0.4, 0.5, 0.6))
    tr(_msg("highres_imu_encode", 12, 0, 0, -9.8, -0.01, 0.02, 0.03, 0, 0, 0, 0, 0, 0, 0, 0))
    assert tr.omega_frd_rad_s == pytest.approx((0.4, 0.5, 0.6))  # the fresh primary wins


def test_a_flight_without_mission_samples_gives_null_errors_in_strict_json() -> None:
    rms, mx = FlightRecord().errors()
    assert all(math.isnan(v) for v in (*rms, *mx))
    res = FlightResult(
        mission="m", output="rates", lockstep=True, rms_pos_err_m=rms, max_pos_err_m=mx,
        loop_rate_hz=250.0, missed_deadlines=0, landed=True, disarmed=True,
        mission_completed=False, failsafe="Ctrl-C", duration_s=3.0, jitter_p50_ms=0.0,
        jitter_p99_ms=0.0, latency_p50_us=math.nan, latency_p99_us=0.0, watchdog_sends=0,
        setpoints_sent=10, telemetry_rates_hz={}, autopilot_version="1.14.3")
    d = json.loads(json.dumps(res.to_json(), allow_nan=False))
    assert d["rms_pos_err_m"] == [None, None, None] and d["max_pos_err_m"] == [None] * 3
    assert d["latency_p50_us"] is None and d["loop_rate_hz"] == 250.0
