"""The paper's three cases (section 6) as regression tests, and the `paper` command."""

import json

import pytest

from quadinv_mav.cli.main import main
from quadinv_mav.config.spec import ConfigError
from quadinv_mav.paper.cases import metrics, run_case

pytestmark = pytest.mark.slow  # each case is 25 000 RK4 steps under the controller (2-4 s)


@pytest.fixture(scope="module")
def case_metrics():
    return {n: metrics(n, run_case(n)) for n in (1, 2, 3)}


def test_case1_tracks_within_one_millimetre_on_every_axis(case_metrics):
    m = case_metrics[1]
    assert max(m["max_pos_err_m"]) <= 1e-3
    assert max(m["final_pos_err_m"]) <= 1e-5
    assert m["max_abs_tau_nm"][2] < 1e-9  # no yaw torque needed (Fig. 6)


def test_case2_x_move_leaves_roll_untouched(case_metrics):
    m = case_metrics[2]
    assert m["max_abs_phi_rad"] <= 1e-5
    assert m["max_pos_err_m"][1] <= 1e-6 and m["max_pos_err_m"][2] <= 1e-6
    assert m["max_pos_err_m"][0] <= 1e-3
    # tau_phi is not zero: it cancels the rotor gyroscopic term Jp theta' Omega (Jp = 2)
    assert m["max_abs_tau_phi_nm"] < 0.2 * m["max_abs_tau_nm"][1]


def test_case3_rejects_the_input_disturbance_within_two_millimetres(case_metrics):
    m = case_metrics[3]
    assert max(m["max_pos_err_m"]) <= 2e-3
    assert max(m["max_abs_tau_nm"]) <= 3.0


def test_case3_without_the_observer_misses_by_centimetres(tmp_path):
    """The disturbance observer, not gain, is what rejects Case 3's 5 rad/s input."""
    from quadinv_mav.control.gains import gains_path

    p = tmp_path / "no_obs.toml"
    p.write_text(gains_path("paper").read_text().replace(
        "observer_bandwidth_rad_s = 40.0", "observer_bandwidth_rad_s = 0.0"))
    m = metrics(3, run_case(3, gains=p))
    assert m["max_pos_err_m"][2] > 1e-2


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
    assert max(m["max_pos_err_m"]) <= 2e-3 and max(m["max_abs_tau_nm"]) <= 3.0
