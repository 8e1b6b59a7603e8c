"""Offboard flight parameters (TOML table ``[offboard]``), validated at load time."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from quadinv_mav.config.spec import ConfigError, load_dataclass, param, read_toml


@dataclass(frozen=True)
class OffboardParams:
    """Loop rate, output mapping, PX4 sequence timing and safety limits of a flight."""

    rate_hz: float = param("Control loop rate (setpoint rate)", unit="Hz", default=250.0,
                           min=5.0, max=1000.0)
    rate_loop_bandwidth_rad_s: float = param(
        "Bandwidth b of the autopilot's body-rate loop: omega_cmd = omega + alpha / b; "
        "0 = from the autopilot's MC_*RATE_P/D/K and the vehicle (offboard/rate_loop.py)",
        unit="rad/s", default=0.0, min=0.0, max=500.0)
    fallback_bandwidth_rad_s: float = param(
        "Bandwidth used when it is 0 and the autopilot does not report its rate gains",
        unit="rad/s", default=12.0, min=0.01, max=500.0)
    max_roll_pitch_rate_rad_s: float = param("Clamp of roll/pitch rate commands", unit="rad/s",
                                             default=6.0, min=0.1, max=30.0)
    max_yaw_rate_rad_s: float = param("Clamp of the yaw rate command", unit="rad/s",
                                      default=3.0, min=0.1, max=30.0)
    thrust_min_norm: float = param("Smallest normalized thrust sent while flying", default=0.02,
                                   min=0.0, max=0.5)
    thrust_max_norm: float = param("Largest normalized thrust sent", default=1.0,
                                   min=0.1, max=1.0)
    hover_thrust_norm: float = param(
        "Measured hover thrust (PX4 MPC_THR_HOVER); 0 = from the vehicle's thrust model",
        default=0.0, min=0.0, max=1.0)
    prestream_s: float = param("Setpoints streamed before requesting offboard (PX4: > 1 s)",
                               unit="s", default=1.2, min=0.0, max=10.0)
    telemetry_timeout_s: float = param("Telemetry older than this holds the vehicle", unit="s",
                                       default=0.2, min=0.01, max=5.0)
    predict_max_horizon_s: float = param(
        "Latency compensation: the state is predicted forward over the telemetry's age, in "
        "the autopilot's time, up to this long (offboard/predict.py); 0 = off", unit="s",
        default=0.25, min=0.0, max=1.0)
    rate_loop_identification: bool = param(
        "Rates mode: identify the autopilot's rate-loop bandwidth per axis in flight from the "
        "body rates against the commands (offboard/rate_id.py) and use it in the mapping and "
        "the prediction instead of the computed or fallback one", default=False)
    hover_thrust_estimation: bool = param(
        "Learn the hover thrust in flight (PX4's hover thrust estimator on HIGHRES_IMU, "
        "offboard/hover.py) and map the law's thrust through it instead of the config's",
        default=False)
    stale_land_after_s: float = param("Telemetry stale this long after the hold: land",
                                      unit="s", default=1.0, min=0.0, max=30.0)
    geofence_radius_m: float = param("Horizontal distance from the start that lands the vehicle",
                                     unit="m", default=200.0, min=1.0, max=1e5)
    max_altitude_m: float = param("Height above the start that lands the vehicle", unit="m",
                                  default=120.0, min=1.0, max=1e4)
    max_tilt_deg: float = param("Measured tilt that aborts the mission (land)", unit="deg",
                                default=70.0, min=5.0, max=89.0)
    deadline_factor: float = param("A setpoint gap above this many periods is a missed deadline",
                                   default=1.5, min=1.05, max=10.0)
    tick_timeout_s: float = param(
        "Lockstep: wall time to wait for a tick acknowledgement before re-sending (a lost "
        "setpoint)", unit="s", default=0.1, min=0.005, max=30.0)
    lockstep_silence_s: float = param(
        "Lockstep: wall time without any tick acknowledgement after which the emulator counts "
        "as gone and the flight ends with an error", unit="s", default=5.0, min=0.5, max=60.0)
    command_deadline_s: float = param(
        "Flight-clock time an arming or mode command is re-sent for before it fails (a lossy "
        "link gets as many tries as fit; a heartbeat showing it done also ends it)", unit="s",
        default=10.0, min=0.5, max=120.0)
    command_resend_s: float = param(
        "Wait for a command's answer before its first re-send (each next wait 1.5 times "
        "longer)", unit="s", default=0.25, min=0.01, max=10.0)
    command_resend_max_s: float = param("Longest wait between two sends of a command",
                                        unit="s", default=1.0, min=0.01, max=30.0)
    land_timeout_s: float = param("Clock time allowed for landing and disarming", unit="s",
                                  default=60.0, min=1.0, max=600.0)


def load_offboard_params(path: str | Path | None = None) -> OffboardParams:
    """Defaults, or ``[offboard]`` of a TOML file."""
    if path is None:
        return OffboardParams()
    data = read_toml(path)
    try:
        return load_dataclass(OffboardParams, data.get("offboard", {}), path="offboard")
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
