"""The emulator's hot paths equal their readable references bit for bit (no network).

``Autopilot.step`` runs PX4's rate controller and the mixer's unsaturated case inline; the
reference here composes ``RateController.update``, ``Mixer.mix_ex`` and ``RigidBody.step``
exactly as the step did before it was fused. Telemetry frames are packed by the bridge's own
framer (ODOMETRY with precompiled covariances); they must equal ``Codec.encode``'s bytes.
"""

from __future__ import annotations

import math

import pytest

from quadinv_mav.config.spec import read_toml
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.mavlink.codec import Codec
from sim_bridge import SimBridge, SimConfig
from sim_bridge.autopilot import Autopilot, Setpoint
from sim_bridge.modes import Mode
from sim_bridge.params import ParamStore

_Z3 = (0.0, 0.0, 0.0)
_Z4 = (0.0, 0.0, 0.0, 0.0)


def _reference_step(ap: Autopilot) -> None:
    """Autopilot.step as composed before the fusion (outer loop, rate loop, mixer, body)."""
    cmd = ap.commander
    n = ap._step_count
    if n % ap.outer_div == 0:
        ap._outer(ap.outer_div * ap.dt)
    ap._step_count = n + 1
    b = ap.body
    if cmd.armed:
        if ap._direct_actuators:
            c = ap.setpoint.controls  # type: ignore[union-attr]
            ap.torque_sp = (c[0], c[1], c[2])
            ap.thrust_sp = c[3]
        else:
            ap.torque_sp = ap.rate_ctrl.update(ap.dt, (b.wx, b.wy, b.wz), ap.rate_sp,
                                               ap._sat_pos, ap._sat_neg, cmd.landed)
        tr, tp, ty = ap.torque_sp
        u, saturated = ap.mixer.mix_ex(tr, tp, ty, ap.thrust_sp)
        if saturated:
            ap._saturation(u)
        elif ap._sat_any:
            ap._sat_pos = ap._sat_neg = (False, False, False)
            ap._sat_any = False
        if ap.dist_case == 3 and not b.on_ground:
            s = math.sin(5.0 * (ap.time_us - ap.dist_t0_us) * 1e-6)
            d = 0.01 * s
            ap.motor_cmd = u
            b.step(ap.dt, u, _Z3, (d, d, d), ap.wind_ned, s)
            ap.time_us += ap.dt_us
            return
    else:
        u = _Z4
        if ap._step_count % ap.outer_div == 1:
            ap.rate_ctrl.reset()
    ap.motor_cmd = u
    b.step(ap.dt, u, _Z3, _Z3, ap.wind_ned, 0.0)
    ap.time_us += ap.dt_us


def _autopilot(name: str) -> Autopilot:
    path = vehicle_path(name)
    vehicle = load_vehicle(path)
    params = ParamStore(dict(read_toml(path).get("px4_params", {})))
    params.set("MPC_THR_HOVER", round(vehicle.hover_thrust_norm, 4))
    return Autopilot(vehicle, params)


def _state(ap: Autopilot) -> tuple[object, ...]:
    b = ap.body
    return (ap.time_us, b.px, b.py, b.pz, b.vx, b.vy, b.vz, b.qw, b.qx, b.qy, b.qz, b.wx, b.wy,
            b.wz, b.ax, b.ay, b.az, tuple(b.u), b.on_ground, ap.motor_cmd, ap.torque_sp,
            ap.thrust_sp, tuple(ap.rate_ctrl.integral), tuple(ap.rate_ctrl._alpha),
            ap._sat_pos, ap._sat_neg, ap.commander.landed)


def _setpoint(k: int) -> Setpoint:
    t = k * 0.001
    phase = (k // 700) % 4
    if phase == 0:  # gentle rates
        return Setpoint("rates", rates_frd=(0.8 * math.sin(3 * t), 0.5 * math.cos(2 * t), 0.3),
                        thrust=0.55)
    if phase == 1:  # saturating rates and full thrust: desaturation and anti-windup
        return Setpoint("rates", rates_frd=(6.0 * math.sin(9 * t), -4.0, 2.0), thrust=0.97)
    if phase == 2:  # out-of-range thrust: the mixer clips
        return Setpoint("rates", rates_frd=(0.0, 0.2, -0.1), thrust=1.2)
    return Setpoint("attitude", q_ned_frd=(math.cos(0.2), math.sin(0.2), 0.0, 0.0),
                    thrust=0.2, yaw_rate_rad_s=0.2)  # low thrust: sinks, lands, takes off


@pytest.mark.parametrize("vehicle", ["sih_quadx", "paper"])
def test_fused_step_equals_the_rate_loop_mixer_and_body_composed(vehicle: str) -> None:
    fused, ref = _autopilot(vehicle), _autopilot(vehicle)
    for ap in (fused, ref):
        ap.body.reset((0.0, 0.0, -1.0))
        ap.commander.landed = False
        ap.commander.armed = True
        ap.commander.mode = Mode.OFFBOARD
    saturated = landed = 0
    for k in range(6000):
        if k == 3000:
            for ap in (fused, ref):
                ap.params.set("SIM_DIST_CASE", 3)
                ap.params.set("SIM_WIND_N", 2.0)
                ap.params.set("SIM_GUST_STD", 1.0)
        if k == 5000:
            for ap in (fused, ref):
                ap.commander.armed = False  # disarmed: motors off, rate loop reset
        sp = _setpoint(k)
        fused.setpoint = ref.setpoint = sp
        fused.step()
        _reference_step(ref)
        assert _state(fused) == _state(ref), f"step {k}"
        saturated += fused._sat_any
        landed += fused.body.on_ground
    assert saturated > 100 and landed > 10  # the scenario reached both special cases


async def test_telemetry_frames_equal_the_codecs_encoding() -> None:
    cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0, api_target=("127.0.0.1", 9),
                                      gcs_link=False)
    codec = Codec("common")
    async with SimBridge(cfg) as sim:
        link = sim.links[0]
        sim.autopilot.body.reset((1.5, -2.0, -3.0), yaw_rad=0.7)
        for version in ((1, 14, 3), (1, 13, 0)):  # ODOMETRY's two velocity frames
            object.__setattr__(sim.config, "px4_version", version)
            for mid, build in sim.telemetry.builders.items():
                values = build()
                seq = (link.seq + 1) & 0xFF
                assert sim._frame(link, mid, values) == codec.encode(
                    mid, values, seq=seq, sysid=sim.sysid, compid=1), codec.name(mid)
