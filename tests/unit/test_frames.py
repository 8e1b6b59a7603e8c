"""Round-trip and consistency properties of the one frames module."""

import math

from hypothesis import given
from hypothesis import strategies as st

from quadinv_mav import frames as fr

ang = st.floats(-1.4, 1.4)
yaw = st.floats(-3.1, 3.1)
rate = st.floats(-10, 10)
vec = st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))


def _close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


@given(vec)
def test_ned_nwu_round_trip(v):
    assert fr.nwu_to_ned(fr.ned_to_nwu(v)) == v
    assert fr.ned_to_nwu(v)[2] == -v[2]


@given(ang, ang, yaw)
def test_paper_angles_round_trip_through_px4_quaternion(phi, theta, psi):
    q = fr.paper_angles_to_q_ned_frd(phi, theta, psi)
    assert abs(sum(c * c for c in q) - 1) < 1e-12
    assert _close(fr.q_ned_frd_to_paper_angles(q), (phi, theta, psi), 1e-9)


@given(ang, ang, yaw)
def test_body_z_axis_is_the_papers_thrust_direction(phi, theta, psi):
    r = fr.paper_angles_to_rotmat_nwu_flu(phi, theta, psi)
    z_axis = (r[0][2], r[1][2], r[2][2])
    assert _close(z_axis, fr.thrust_axis_nwu(phi, theta), 1e-12)


def test_small_angles_match_px4_roll_pitch_yaw_signs():
    q = fr.paper_angles_to_q_ned_frd(0.01, 0.02, 0.03)
    roll, pitch, yaw_ = fr.q_ned_frd_to_euler_zyx(q)
    assert math.isclose(roll, -0.01, abs_tol=1e-3)
    assert math.isclose(pitch, 0.02, abs_tol=1e-3)
    assert math.isclose(yaw_, 0.03, abs_tol=1e-3)


@given(ang, ang, yaw, rate, rate, rate)
def test_rates_round_trip(phi, theta, psi, a, b, c):
    w = fr.paper_rates_to_omega_frd(phi, theta, psi, a, b, c)
    assert _close(fr.omega_frd_to_paper_rates(phi, theta, psi, w), (a, b, c), 1e-7)


@given(ang, ang, yaw, rate, rate, rate)
def test_body_rates_match_numerical_derivative_of_attitude(phi, theta, psi, a, b, c):
    h = 1e-6
    r0 = fr.paper_angles_to_rotmat_nwu_flu(phi, theta, psi)
    r1 = fr.paper_angles_to_rotmat_nwu_flu(phi + a * h, theta + b * h, psi + c * h)
    # skew(omega) = R^T dR/dt
    dr = [[(r1[i][j] - r0[i][j]) / h for j in range(3)] for i in range(3)]
    s = [[sum(r0[k][i] * dr[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    omega_num = (s[2][1], s[0][2], s[1][0])
    assert _close(fr.paper_rates_to_omega_flu(phi, theta, psi, a, b, c), omega_num, 1e-3)


@given(ang, ang, yaw, vec, rate, rate, rate)
def test_torque_mapping_preserves_power(phi, theta, psi, tau, a, b, c):
    tau_flu = fr.paper_torque_to_torque_flu(phi, theta, psi, tau)
    assert _close(fr.torque_flu_to_paper_torque(phi, theta, psi, tau_flu), tau, 1e-6)
    w = fr.paper_rates_to_omega_flu(phi, theta, psi, a, b, c)
    p_paper = tau[0] * a + tau[1] * b + tau[2] * c
    p_body = sum(x * y for x, y in zip(tau_flu, w, strict=True))
    assert math.isclose(p_paper, p_body, rel_tol=1e-6, abs_tol=1e-6)


@given(st.floats(-3, 3), st.floats(-1.5, 1.5), st.floats(-3, 3))
def test_px4_euler_round_trip(r, p, y):
    q = fr.euler_zyx_to_q_ned_frd(r, p, y)
    assert _close(fr.q_ned_frd_to_euler_zyx(q), (r, p, y), 1e-7)


@given(ang, ang, yaw)
def test_quaternion_matrix_round_trip(phi, theta, psi):
    r = fr.paper_angles_to_rotmat_nwu_flu(phi, theta, psi)
    r2 = fr.quat_to_rotmat(fr.rotmat_to_quat(r))
    assert all(_close(r[i], r2[i], 1e-12) for i in range(3))


@given(ang, ang, yaw, rate, rate, rate)
def test_body_velocity_to_ned_matches_the_nwu_flu_rotation(r, p, y, a, b, c):
    q = fr.euler_zyx_to_q_ned_frd(r, p, y)
    v_ned = fr.frd_to_ned(q, (a, b, c))
    # the same vector rotated in the controller's frames, then flipped back
    r_nwu = fr.quat_to_rotmat(fr.q_ned_frd_to_nwu_flu(q))
    v_flu = fr.frd_to_flu((a, b, c))
    v_nwu = [sum(r_nwu[i][j] * v_flu[j] for j in range(3)) for i in range(3)]
    assert _close(v_ned, fr.nwu_to_ned((v_nwu[0], v_nwu[1], v_nwu[2])))
    assert math.isclose(math.dist(v_ned, (0, 0, 0)), math.dist((a, b, c), (0, 0, 0)),
                        abs_tol=1e-9)


@given(st.floats(-80, 80), st.floats(-179, 179), st.floats(-100, 3000),
       st.floats(-3000, 3000), st.floats(-3000, 3000), st.floats(-500, 500))
def test_geodetic_local_ned_round_trip(lat0, lon0, alt0, n, e, d):
    lat, lon, alt = fr.local_ned_to_geodetic((n, e, d), lat0, lon0, alt0)
    back = fr.geodetic_to_local_ned(lat, lon, alt, lat0, lon0, alt0)
    assert all(abs(a - b) < 1e-6 for a, b in zip(back, (n, e, d), strict=True))


def test_one_degree_of_latitude_is_about_111_km_north():
    n, e, d = fr.geodetic_to_local_ned(46.0, 7.0, 510.0, 45.0, 7.0, 500.0)
    assert abs(n - 111_319.5) < 1.0 and e == 0.0 and d == -10.0
