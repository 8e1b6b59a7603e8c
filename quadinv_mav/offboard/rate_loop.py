"""The autopilot's body-rate loop bandwidth, from its PX4 parameters and the vehicle model.

PX4's rate controller gives a normalized torque ``K (P e - D alpha)`` (e = rate error, alpha
the measured angular acceleration, D on measurement); the mixer turns a unit of it into
``eff`` N m (quadinv_mav.config.mixer). With inertia I: ``(I + K D eff) alpha = K P eff e``,
a first-order loop of bandwidth ``b = K P eff / (I + K D eff)`` rad/s. The rates output mode
uses ``b`` per axis: ``omega_cmd = omega + alpha_cmd / b``.

Example: the SIH quadrotor (P 0.15, D 0.003, eff 2 N m, I 0.025) gives 9.7 rad/s; PX4's
measured closed loop is 13-17 rad/s with the integrator helping (PX4_EMULATION.md).
"""

from __future__ import annotations

import logging

from quadinv_mav.config.mixer import Mixer
from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.params import read_param
from quadinv_mav.offboard.output import RatesMapper
from quadinv_mav.offboard.params import OffboardParams

log = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]
AXES = ("ROLLRATE", "PITCHRATE", "YAWRATE")


def rate_loop_bandwidth(vehicle: VehicleParams, p: Vec3, d: Vec3, k: Vec3) -> Vec3:
    """Per-axis (roll, pitch, yaw) bandwidth in rad/s of PX4's rate loop on this vehicle."""
    e = Mixer(vehicle).effectiveness
    eff = (e.roll_nm, e.pitch_nm, e.yaw_nm)
    inertia = vehicle.inertia_kg_m2
    out = []
    for i in range(3):
        out.append(k[i] * p[i] * eff[i] / (inertia[i] + k[i] * d[i] * eff[i]))
    return (out[0], out[1], out[2])


async def read_rate_loop_bandwidth(link: MavLink, target: Target,
                                   vehicle: VehicleParams) -> Vec3 | None:
    """Read MC_*RATE_P/D/K from the autopilot; None when any is missing."""
    vals: dict[str, float] = {}
    for axis in AXES:
        for g in ("P", "D", "K"):
            name = f"MC_{axis}_{g}"
            v = await read_param(link, target, name)
            if v is None:
                log.info("parameter %s not available: rate-loop bandwidth from the config", name)
                return None
            vals[name] = float(v)

    def trio(g: str) -> Vec3:
        return (vals[f"MC_ROLLRATE_{g}"], vals[f"MC_PITCHRATE_{g}"], vals[f"MC_YAWRATE_{g}"])

    return rate_loop_bandwidth(vehicle, trio("P"), trio("D"), trio("K"))


async def configure_rate_mapping(link: MavLink, target: Target, vehicle: VehicleParams,
                                 params: OffboardParams, mapper: RatesMapper) -> None:
    """The rates mapping's bandwidth: ``[offboard] rate_loop_bandwidth_rad_s`` when given,
    else from the autopilot's rate gains, else ``fallback_bandwidth_rad_s`` (logged)."""
    if params.rate_loop_bandwidth_rad_s > 0:
        return
    b = await read_rate_loop_bandwidth(link, target, vehicle)
    if b is None or not all(v > 0 for v in b):
        f = params.fallback_bandwidth_rad_s
        log.warning("autopilot rate gains unknown: assuming a %.1f rad/s rate loop", f)
        b = (f, f, f)
    mapper.set_bandwidth(b)
    log.info("rate-loop bandwidth roll/pitch/yaw %.2f / %.2f / %.2f rad/s", *b)
