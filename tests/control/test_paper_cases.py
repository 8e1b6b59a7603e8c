"""The paper's three cases (section 6) as regression tests, and the `paper` command."""

import json

import pytest

from quadinv_mav.cli.main import main
from quadinv_mav.config.spec import ConfigError
from quadinv_mav.paper.cases import metrics, run_case

pytestmark = pytest.mark.slow  # each case is 25 000 RK4 steps under the controller (2-4 s)


# Measured at 562ea4e (2026-12-18), 1 kHz, pure and compiled builds alike (the runs are
# deterministic): max position error per axis (x, y, z), m. Bounds are MARGIN x these: a 3x
# regression fails (the old 1 mm bound let a 20x one in Case 1 pass). Case 3's z (0.88 mm, the
# disturbance's residue) gets 1.5x, so its bound stays inside the 2 mm the case is known for.
MAX_POS_ERR_M = {1: (4.33e-5, 1.08e-5, 5.80e-7), 2: (4.33e-5, 4.38e-8, 1.48e-10),
                 3: (6.98e-5, 1.95e-5, 8.81e-4)}
MARGIN = 3.0
CASE3_Z_MARGIN = 1.5


@pytest.fixture(scope="module")
def case_metrics():
    return {n: metrics(n, run_case(n)) for n in (1, 2, 3)}


def test_case1_tracks_within_0_13_millimetres_on_every_axis(case_metrics):
    m = case_metrics[1]
    for axis, measured in enumerate(MAX_POS_ERR_M[1]):
        assert m["max_pos_err_m"][axis] <= MARGIN * measured, axis
    assert max(m["final_pos_err_m"]) <= MARGIN * 3.94e-7  # measured 3.94e-7 m (x)
    assert m["max_abs_tau_nm"][2] < 1e-9  # no yaw torque needed (Fig. 6; measured 4e-17)


def test_case2_x_move_leaves_roll_untouched(case_metrics):
    m = case_metrics[2]
    assert m["max_abs_phi_rad"] <= MARGIN * 3.15e-7  # measured 3.15e-7 rad
    for axis, measured in enumerate(MAX_POS_ERR_M[2]):
        assert m["max_pos_err_m"][axis] <= MARGIN * measured, axis
    # tau_phi is not zero: it cancels the rotor gyroscopic term Jp theta' Omega (Jp = 2);
    # measured 0.280 N m against 2.301 on theta (0.122)
    assert 0.05 * m["max_abs_tau_nm"][1] < m["max_abs_tau_phi_nm"] < 0.2 * m["max_abs_tau_nm"][1]


def test_case3_rejects_the_input_disturbance_within_1_3_millimetres(case_metrics):
    m = case_metrics[3]
    x, y, z = MAX_POS_ERR_M[3]
    assert m["max_pos_err_m"][0] <= MARGIN * x and m["max_pos_err_m"][1] <= MARGIN * y
    assert m["max_pos_err_m"][2] <= CASE3_Z_MARGIN * z
    assert max(m["max_abs_tau_nm"]) <= 3.0  # measured 2.27 N m (theta)


def test_case3_without_the_observer_misses_by_centimetres(tmp_path):
    """The disturbance observer, not gain, is what rejects Case 3's 5 rad/s input."""
    from quadinv_mav.control.gains import gains_path

    p = tmp_path / "no_obs.toml"
    p.write_text(gains_path("paper").read_text().replace(
        "observer_bandwidth_rad_s = 40.0", "observer_bandwidth_rad_s = 0.0"))
    m = metrics(3, run_case(3, gains=p))
    # measured 21.7 mm without it, against 0.88 mm with it
    assert m["max_pos_err_m"][2] > 0.5 * 2.17e-2


def test_paper_command_prints_the_json_keys(capsys, tmp_path):
    png = tmp_path / "c1.png"
    assert main(["paper", "--case", "1", "--json", "--duration", "2", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("case", "rms_pos_err_m", "max_pos_err_m", "max_att_err_rad", "max_abs_u_n",
                "max_abs_tau_nm", "max_abs_phi_rad", "max_abs_tau_phi_nm"):
        assert key in out
    assert out["case"] == 1 and len(out["max_pos_err_m"]) == 3
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(("args", "field"), [
    (["--rate", "100"], "rate_hz"), (["--rate", "inf"], "rate_hz"), (["--rate", "nan"], "rate_hz"),
    (["--duration", "0"], "duration_s"), (["--duration", "nan"], "duration_s"),
    (["--gains", "no_such_gains"], "no such file"),
])
def test_paper_command_refuses_bad_arguments_with_one_line(capsys, args, field):
    assert main(["paper", "--case", "1", *args]) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_unknown_case_is_a_config_error():
    with pytest.raises(ConfigError, match="case"):
        run_case(4)


@pytest.mark.parametrize("rate_hz", [250.0, 50.0])
def test_paper_gains_keep_case3_within_spec_at_offboard_loop_rates(rate_hz):
    """The same controller sampled like the offboard loop (the plant still integrates the
    disturbance continuously, RK4 over each held command)."""
    from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
    from quadinv_mav.control.controller import DynamicInversionController
    from quadinv_mav.control.gains import gains_path, load_gains
    from quadinv_mav.control.limits import load_limits
    from quadinv_mav.model.disturbance import paper_case3
    from quadinv_mav.model.quadrotor import PaperQuadrotor
    from quadinv_mav.paper.cases import CASES, case_trajectory
    from quadinv_mav.paper.simulate import simulate

    v, gp = load_vehicle(vehicle_path("paper")), gains_path("paper")
    ctl = DynamicInversionController(v, load_gains(gp), load_limits(gp))
    r = simulate(ctl, PaperQuadrotor(v, paper_case3), case_trajectory(CASES[3], 25.0),
                 (0.0,) * 12, rate_hz=rate_hz, duration_s=25.0)
    m = metrics(3, r)
    # measured z 0.882 mm (250 Hz) and 0.880 mm (50 Hz), x 0.080 / 0.210 mm; tau 2.27 / 2.32 N m
    assert max(m["max_pos_err_m"]) <= CASE3_Z_MARGIN * 8.82e-4
    assert max(m["max_abs_tau_nm"]) <= 3.0
