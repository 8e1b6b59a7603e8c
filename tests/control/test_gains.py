"""Gains: the paper's parameters as a pole placement, validation, shipped gain sets."""

import pytest

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.control.gains import Gains, channel_poles, gains_path, load_gains
from quadinv_mav.control.limits import load_limits


def _gains(**kw):
    base = dict(lambda1=(4.0, 10.0, 10.0, 4.0), r=(8.0, 20.0, 20.0, 8.0),
                k3=(16.0, 100.0, 100.0, 16.0), lambda2=(2.0, 2.0), s0=(4.0, 4.0), c3=(4.0, 4.0))
    base.update(kw)
    return Gains(**base)


def test_poles_are_minus_lambda_and_the_roots_of_s2_plus_r_s_plus_k3():
    p = channel_poles(2.0, 5.0, 6.0)  # (s + 2)(s + 2)(s + 3)
    assert sorted(z.real for z in p) == pytest.approx([-3.0, -2.0, -2.0])
    g = _gains()
    for i in range(6):
        lam = (g.lambda1 + g.lambda2)[i]
        k1 = (g.k1 + g.c1)[i]
        k2 = (g.k2 + g.c2)[i]
        k3 = (g.k3 + g.c3)[i]
        for z in g.channel(i):  # e'' + K1 e' + K2 e + K3 (e + lam int e) = 0
            assert abs(z**3 + k1 * z**2 + (k2 + k3) * z + k3 * lam) < 1e-9 * (1 + abs(z) ** 3)
            assert z.real < 0


@pytest.mark.parametrize("name", ["paper", "sih_quadx"])
def test_shipped_gain_sets_load_and_are_stable(name):
    g = load_gains(gains_path(name))
    load_limits(gains_path(name))
    assert all(z.real < 0 for poles in g.poles().values() for z in poles)


def test_sih_attitude_poles_are_slower_than_px4_rate_loop():
    g = load_gains(gains_path("sih_quadx"))
    assert max(abs(z) for z in g.poles()["phi"] + g.poles()["theta"]) < 13.0


def test_outer_loop_faster_than_attitude_is_rejected_naming_the_field():
    with pytest.raises(ConfigError, match="lambda2"):
        _gains(lambda2=(20.0, 20.0))


def test_negative_gain_in_toml_is_rejected_with_the_field_and_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(gains_path("paper").read_text().replace("lambda1 = [4.0,", "lambda1 = [-4.0,"))
    with pytest.raises(ConfigError, match=r"bad.toml: gains.lambda1\[0\]: -4.0 1/s must be > 0"):
        load_gains(p)


def test_unknown_and_missing_keys_are_rejected(tmp_path):
    p = tmp_path / "g.toml"
    p.write_text("[gains]\nlambda1 = [1, 1, 1, 1]\nrr = 1\n")
    with pytest.raises(ConfigError, match=r"gains\.rr: unknown key"):
        load_gains(p)
    p.write_text("[gains]\nlambda1 = [1, 1, 1, 1]\n")
    with pytest.raises(ConfigError, match=r"gains\.r: missing"):
        load_gains(p)


def test_limits_reject_inversion_tilt_below_demand_tilt(tmp_path):
    p = tmp_path / "g.toml"
    p.write_text("[limits]\nmax_tilt_deg = 50.0\ninversion_tilt_deg = 40.0\n")
    with pytest.raises(ConfigError, match="inversion_tilt_deg"):
        load_limits(p)
