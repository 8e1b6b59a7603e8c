"""Builders of the telemetry payloads (the schema of docs/MQTT.md in code).

A flight may publish any mapping, but these builders fix the field names and units so that
every producer (``fly``, the emulator's ground truth) and the monitor agree. World vectors are
PX4 local NED, body vectors FRD; the controller's internals keep its own frame (NWU world, the
paper's angles) and say so in the names. Non-finite values are sent as null by the adapter.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from quadinv_mav.control.types import ControlOutput, Reference
from quadinv_mav.frames import Quat, Vec3, nwu_to_ned, q_ned_frd_to_euler_zyx


def _r(v: float, nd: int = 4) -> float:
    return round(v, nd) if math.isfinite(v) else v


def _vec(v: tuple[float, ...], nd: int = 4) -> list[float]:
    return [_r(float(x), nd) for x in v]


def state_payload(
    *,
    t_s: float,
    position_ned_m: Vec3,
    velocity_ned_m_s: Vec3,
    q_ned_frd: Quat,
    omega_frd_rad_s: Vec3 | None = None,
    mode: str,
    armed: bool,
    battery_v: float | None = None,
    battery_remaining_pct: float | None = None,
    health: Mapping[str, bool] | None = None,
) -> dict[str, Any]:
    """Vehicle state: t_s is the flight clock (simulated time in lockstep), s."""
    roll, pitch, yaw = q_ned_frd_to_euler_zyx(q_ned_frd)
    out: dict[str, Any] = {
        "t_s": _r(t_s, 4),
        "position_ned_m": _vec(position_ned_m),
        "velocity_ned_m_s": _vec(velocity_ned_m_s),
        "q_ned_frd": _vec(q_ned_frd, 6),
        "euler_deg": _vec((math.degrees(roll), math.degrees(pitch), math.degrees(yaw)), 3),
        "mode": mode,
        "armed": bool(armed),
    }
    if omega_frd_rad_s is not None:
        out["omega_frd_rad_s"] = _vec(omega_frd_rad_s)
    if battery_v is not None:
        out["battery_v"] = _r(battery_v, 3)
    if battery_remaining_pct is not None:
        out["battery_remaining_pct"] = _r(battery_remaining_pct, 1)
    if health is not None:
        out["health"] = {str(k): bool(v) for k, v in health.items()}
    return out


def control_payload(
    *,
    t_s: float,
    output: ControlOutput,
    reference: Reference,
    position_ned_m: Vec3 | None = None,
) -> dict[str, Any]:
    """The controller's internals; ``position_error_m`` = |reference - position| if given."""
    ref_ned = nwu_to_ned(reference.pos_nwu_m)
    out: dict[str, Any] = {
        "t_s": _r(t_s, 4),
        "ref_position_ned_m": _vec(ref_ned),
        "ref_velocity_ned_m_s": _vec(nwu_to_ned(reference.vel_nwu_m_s)),
        "ref_psi_paper_rad": _r(reference.psi_rad, 5),
        "thrust_n": _r(output.thrust_n),
        "tau_paper_nm": _vec(output.tau_nm, 5),
        "eta_d_paper_rad": _vec(output.eta_d_rad, 5),
        # eq 25's filtered errors mix units: z in m/s, the angles in rad/s (one field each)
        "r1_z_nwu_m_s": _r(output.r1[0], 5),
        "r1_eta_paper_rad_s": _vec(output.r1[1:], 5),
        "r2_xy_nwu_m_s": _vec(output.r2, 5),
        "v_r_paper_rad_s2": _vec(output.v_r, 5),
        "rotor_speed_sum_rad_s": _r(output.rotor_speed_sum_rad_s, 3),
        "thrust_saturated": output.thrust_saturated,
        "tilt_saturated": output.tilt_saturated,
        "integrator_frozen": output.integrator_frozen,
    }
    if position_ned_m is not None:
        out["position_error_m"] = _r(math.dist(ref_ned, position_ned_m))
    return out


def stats_payload(
    *,
    t_s: float,
    loop_rate_hz: float,
    period_mean_ms: float,
    period_max_ms: float,
    compute_mean_us: float,
    deadline_misses: int,
    telemetry_age_ms: float | None = None,
    extra: Mapping[str, float | int] | None = None,
) -> dict[str, Any]:
    """Loop statistics over the last reporting window."""
    out: dict[str, Any] = {
        "t_s": _r(t_s, 4),
        "loop_rate_hz": _r(loop_rate_hz, 2),
        "period_mean_ms": _r(period_mean_ms, 3),
        "period_max_ms": _r(period_max_ms, 3),
        "compute_mean_us": _r(compute_mean_us, 2),
        "deadline_misses": int(deadline_misses),
    }
    if telemetry_age_ms is not None:
        out["telemetry_age_ms"] = _r(telemetry_age_ms, 3)
    if extra:
        out.update({str(k): v for k, v in extra.items()})
    return out


def ground_truth_payload(
    *,
    t_s: float,
    position_ned_m: Vec3,
    velocity_ned_m_s: Vec3,
    q_ned_frd: Quat,
    omega_frd_rad_s: Vec3,
) -> dict[str, Any]:
    """The emulator's true rigid-body state (what the vehicle really did)."""
    roll, pitch, yaw = q_ned_frd_to_euler_zyx(q_ned_frd)
    return {
        "t_s": _r(t_s, 4),
        "position_ned_m": _vec(position_ned_m),
        "velocity_ned_m_s": _vec(velocity_ned_m_s),
        "q_ned_frd": _vec(q_ned_frd, 6),
        "euler_deg": _vec((math.degrees(roll), math.degrees(pitch), math.degrees(yaw)), 3),
        "omega_frd_rad_s": _vec(omega_frd_rad_s),
    }
