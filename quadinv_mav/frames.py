"""Every frame conversion of the project, in one place.

Frames
------
* PX4 / MAVLink: world **NED** (x north, y east, z down), body **FRD** (x forward, y right,
  z down); quaternions ``q_ned_frd = (w, x, y, z)`` rotate FRD vectors into NED.
* Controller (the paper's model, eqs 11 and 15, which is z-up): world **NWU** (x north,
  y west, z up), body **FLU** (x forward, y left, z up). NWU/FLU is NED/FRD turned by pi about
  x, so vectors convert by flipping the signs of y and z and a quaternion converts by flipping
  the signs of its y and z components.
* The paper's angles ``(phi, theta, psi)`` are the *negatives* of intrinsic X-Y-Z Euler angles
  of ``R_nwu_flu = Rx(-phi) Ry(-theta) Rz(-psi)`` (PITFALLS 1): with this reading eq 15's thrust
  direction ``(-sin theta, cos theta sin phi, cos theta cos phi)`` is exactly the body z axis,
  and it does not depend on psi. Near level, phi = -PX4 roll, theta = PX4 pitch,
  psi = PX4 yaw.

All functions are scalar pure Python on tuples (they sit on the control hot path).
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


# --- vectors -------------------------------------------------------------------------------

def ned_to_nwu(v_ned: Vec3) -> Vec3:
    """World vector NED -> NWU (position, velocity, acceleration, force)."""
    return (v_ned[0], -v_ned[1], -v_ned[2])


nwu_to_ned = ned_to_nwu  # the map is its own inverse
frd_to_flu = ned_to_nwu  # body vectors (rates, torques) flip the same way
flu_to_frd = ned_to_nwu


# --- quaternions ---------------------------------------------------------------------------

def q_ned_frd_to_nwu_flu(q_ned_frd: Quat) -> Quat:
    """Attitude quaternion NED<-FRD -> NWU<-FLU (conjugation by a pi turn about x)."""
    w, x, y, z = q_ned_frd
    return (w, x, -y, -z)


q_nwu_flu_to_ned_frd = q_ned_frd_to_nwu_flu


def quat_normalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not n > 1e-12 or not math.isfinite(n):
        raise ValueError(f"quaternion {q!r} has no direction")
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_to_rotmat(q: Quat) -> Mat3:
    """Rotation matrix of a unit quaternion (w, x, y, z); rotates body vectors into world."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def rotmat_to_quat(r: Mat3) -> Quat:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method)."""
    tr = r[0][0] + r[1][1] + r[2][2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    elif r[0][0] > r[1][1] and r[0][0] > r[2][2]:
        s = math.sqrt(1.0 + r[0][0] - r[1][1] - r[2][2]) * 2
        q = ((r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s)
    elif r[1][1] > r[2][2]:
        s = math.sqrt(1.0 + r[1][1] - r[0][0] - r[2][2]) * 2
        q = ((r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s)
    else:
        s = math.sqrt(1.0 + r[2][2] - r[0][0] - r[1][1]) * 2
        q = ((r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s)
    q = quat_normalize(q)
    return q if q[0] >= 0 else (-q[0], -q[1], -q[2], -q[3])


def frd_to_ned(q_ned_frd: Quat, v_frd: Vec3) -> Vec3:
    """A body FRD vector (e.g. ODOMETRY's body velocity) expressed in world NED."""
    r = quat_to_rotmat(q_ned_frd)
    x, y, z = v_frd
    return (r[0][0] * x + r[0][1] * y + r[0][2] * z,
            r[1][0] * x + r[1][1] * y + r[1][2] * z,
            r[2][0] * x + r[2][1] * y + r[2][2] * z)


# --- the paper's angles --------------------------------------------------------------------

def paper_angles_to_rotmat_nwu_flu(phi: float, theta: float, psi: float) -> Mat3:
    """R_nwu_flu = Rx(-phi) Ry(-theta) Rz(-psi) (PITFALLS 1)."""
    ca, sa = math.cos(phi), -math.sin(phi)
    cb, sb = math.cos(theta), -math.sin(theta)
    cc, sc = math.cos(psi), -math.sin(psi)
    return (
        (cb * cc, -cb * sc, sb),
        (ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb),
        (sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb),
    )


def rotmat_nwu_flu_to_paper_angles(r: Mat3) -> Vec3:
    """(phi, theta, psi) in rad from R_nwu_flu; theta in [-pi/2, pi/2]."""
    sb = max(-1.0, min(1.0, r[0][2]))
    a = math.atan2(-r[1][2], r[2][2])
    c = math.atan2(-r[0][1], r[0][0])
    return (-a, -math.asin(sb), -c)


def q_ned_frd_to_paper_angles(q_ned_frd: Quat) -> Vec3:
    """PX4 attitude quaternion -> the paper's (phi, theta, psi) in rad."""
    return rotmat_nwu_flu_to_paper_angles(quat_to_rotmat(q_ned_frd_to_nwu_flu(q_ned_frd)))


def paper_angles_to_q_ned_frd(phi: float, theta: float, psi: float) -> Quat:
    """The paper's (phi, theta, psi) in rad -> PX4 attitude quaternion (w >= 0)."""
    q_nwu_flu = rotmat_to_quat(paper_angles_to_rotmat_nwu_flu(phi, theta, psi))
    return q_nwu_flu_to_ned_frd(q_nwu_flu)


def thrust_axis_nwu(phi: float, theta: float) -> Vec3:
    """Body z axis in NWU: the paper's eq 15 thrust direction."""
    return (-math.sin(theta), math.cos(theta) * math.sin(phi), math.cos(theta) * math.cos(phi))


# --- angular rates -------------------------------------------------------------------------

def paper_rates_to_omega_flu(phi: float, theta: float, psi: float,
                             dphi: float, dtheta: float, dpsi: float) -> Vec3:
    """Body rates in FLU (rad/s) from the paper's angle rates: omega = W(eta) eta_dot."""
    del phi
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (
        -ct * cp * dphi + sp * dtheta,
        -ct * sp * dphi - cp * dtheta,
        st * dphi - dpsi,
    )


def omega_flu_to_paper_rates(phi: float, theta: float, psi: float,
                             wx: float, wy: float, wz: float) -> Vec3:
    """The paper's angle rates (rad/s) from body FLU rates; singular at |theta| = 90 deg."""
    del phi
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    dphi = (-cp * wx - sp * wy) / ct
    dtheta = sp * wx - cp * wy
    dpsi = st * dphi - wz
    return (dphi, dtheta, dpsi)


def omega_frd_to_paper_rates(phi: float, theta: float, psi: float, omega_frd_rad_s: Vec3) -> Vec3:
    wx, wy, wz = frd_to_flu(omega_frd_rad_s)
    return omega_flu_to_paper_rates(phi, theta, psi, wx, wy, wz)


def paper_rates_to_omega_frd(phi: float, theta: float, psi: float,
                             dphi: float, dtheta: float, dpsi: float) -> Vec3:
    return flu_to_frd(paper_rates_to_omega_flu(phi, theta, psi, dphi, dtheta, dpsi))


def paper_torque_to_torque_flu(phi: float, theta: float, psi: float, tau_paper: Vec3) -> Vec3:
    """Body FLU torque (N m) whose generalised force on (phi, theta, psi) is ``tau_paper``.

    Power balance: tau_paper . eta_dot = tau_flu . omega with omega = W eta_dot, so
    tau_paper = W^T tau_flu and tau_flu = W^-T tau_paper.
    """
    del phi
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    tphi, ttheta, tpsi = tau_paper
    # W = [[-ct cp, sp, 0], [-ct sp, -cp, 0], [st, 0, -1]]; solve W^T x = tau.
    # Row 3 of W^T: -x3 = tpsi
    x3 = -tpsi
    # Rows 1-2: [[-ct cp, -ct sp], [sp, -cp]] [x1, x2] = [tphi - st x3, ttheta]
    b1 = tphi - st * x3
    # determinant = ct cp^2 + ct sp^2 = ct
    x1 = (-cp * b1 + ct * sp * ttheta) / ct
    x2 = (-sp * b1 - ct * cp * ttheta) / ct
    return (x1, x2, x3)


def torque_flu_to_paper_torque(phi: float, theta: float, psi: float, tau_flu: Vec3) -> Vec3:
    """Generalised torque on (phi, theta, psi) of a body FLU torque: W^T tau_flu."""
    del phi
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    x1, x2, x3 = tau_flu
    return (-ct * cp * x1 - ct * sp * x2 + st * x3, sp * x1 - cp * x2, -x3)


# --- PX4 Euler angles (for display and logs) -----------------------------------------------

def q_ned_frd_to_euler_zyx(q_ned_frd: Quat) -> Vec3:
    """PX4's (roll, pitch, yaw) in rad, ZYX Tait-Bryan, from q_ned_frd."""
    w, x, y, z = q_ned_frd
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return (roll, pitch, yaw)


def euler_zyx_to_q_ned_frd(roll: float, pitch: float, yaw: float) -> Quat:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


# --- geodetic -> local NED (logs without LOCAL_POSITION_NED) --------------------------------

EARTH_RADIUS_M = 6_378_137.0


def geodetic_to_local_ned(lat_deg: float, lon_deg: float, alt_m: float,
                          ref_lat_deg: float, ref_lon_deg: float, ref_alt_m: float) -> Vec3:
    """Local NED position (m) of a WGS84 point about a reference point (equirectangular,
    good to centimetres over a few km; altitude up -> z down)."""
    lat0 = math.radians(ref_lat_deg)
    north = math.radians(lat_deg - ref_lat_deg) * EARTH_RADIUS_M
    east = math.radians(wrap_pi_deg(lon_deg - ref_lon_deg)) * EARTH_RADIUS_M * math.cos(lat0)
    return (north, east, -(alt_m - ref_alt_m))


def local_ned_to_geodetic(p_ned_m: Vec3, ref_lat_deg: float, ref_lon_deg: float,
                          ref_alt_m: float) -> Vec3:
    """Inverse of :func:`geodetic_to_local_ned`: (lat_deg, lon_deg, alt_m)."""
    lat0 = math.radians(ref_lat_deg)
    lat = ref_lat_deg + math.degrees(p_ned_m[0] / EARTH_RADIUS_M)
    lon = ref_lon_deg + math.degrees(p_ned_m[1] / (EARTH_RADIUS_M * math.cos(lat0)))
    return (lat, lon, ref_alt_m - p_ned_m[2])


def wrap_pi_deg(a_deg: float) -> float:
    """Angle in degrees wrapped to [-180, 180)."""
    return (a_deg + 180.0) % 360.0 - 180.0
