"""Typed values crossing the controller boundary: state in, reference in, output out.

Frames (see quadinv_mav/frames.py): world NWU (z up, the paper's frame), body FLU, attitude as
the paper's angles eta = (phi, theta, psi). Adapters convert from/to PX4's NED/FRD.
"""

from __future__ import annotations

from dataclasses import dataclass

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class State:
    """Vehicle state as the controller sees it (controller frame)."""

    pos_nwu_m: Vec3
    vel_nwu_m_s: Vec3
    eta_rad: Vec3
    """The paper's angles (phi, theta, psi)."""
    eta_dot_rad_s: Vec3
    """Their time derivatives."""


@dataclass(frozen=True, slots=True)
class Reference:
    """Flat-output reference: position and yaw with the derivatives the feed-forward needs."""

    pos_nwu_m: Vec3
    vel_nwu_m_s: Vec3 = ZERO3
    acc_nwu_m_s2: Vec3 = ZERO3
    jerk_nwu_m_s3: Vec3 = ZERO3
    snap_nwu_m_s4: Vec3 = ZERO3
    psi_rad: float = 0.0
    psi_dot_rad_s: float = 0.0
    psi_ddot_rad_s2: float = 0.0


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """What the controller commands, and the internals worth logging.

    ``tau_nm`` is the generalised torque on (phi, theta, psi) (paper eqs 16 and 22, with
    g = I^-1, PITFALLS 4); ``frames.paper_torque_to_torque_flu`` turns it into a body torque.
    """

    thrust_n: float
    tau_nm: Vec3
    eta_d_rad: Vec3
    """Attitude demand (phi_d, theta_d, psi_d) as angles."""
    eta_d_dot_rad_s: Vec3
    eta_d_ddot_rad_s2: Vec3
    eta_ddot_cmd_rad_s2: Vec3
    """Commanded angular acceleration v_b (phi, theta, psi rows of eq 29, incl. V_r)."""
    r1: tuple[float, float, float, float]
    """Filtered inner-loop error (z, phi, theta, psi), eq 25."""
    r2: tuple[float, float]
    """Filtered outer-loop error (x, y), eq 43."""
    v_r: tuple[float, float]
    """Robustifying term (v_r_phi, v_r_theta), Theorem 1."""
    rotor_speed_sum_rad_s: float
    """Omega = w2 + w4 - w1 - w3 used by the inversion (paper eq 16)."""
    thrust_saturated: bool = False
    tilt_saturated: bool = False
    integrator_frozen: bool = False
