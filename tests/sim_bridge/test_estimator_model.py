"""The px4 estimate model (sim_bridge/estimator.py) on a scripted autopilot, without sockets."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from sim_bridge.estimator import EstimateModel
from sim_bridge.params import ParamStore

QUANTUM_US = 4000


@dataclass
class _Body:
    px: float = 0.0
    py: float = 0.0
    pz: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    qw: float = 1.0
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    wx: float = 0.0
    wy: float = 0.0
    wz: float = 0.0


@dataclass
class _Commander:
    armed: bool = True


@dataclass
class _Autopilot:
    time_us: int = 0
    body: _Body = field(default_factory=_Body)
    commander: _Commander = field(default_factory=_Commander)


def _quiet(**extra: float) -> ParamStore:
    """The model on with every random term off (only delay, rate, offset, drift act)."""
    p = ParamStore({"SIM_EST_MODE": 1, "SIM_EST_VH_STD": 0.0, "SIM_EST_VV_STD": 0.0,
                    "SIM_EST_P_NOISE": 0.0, "SIM_EST_V_NOISE": 0.0, "SIM_EST_Z_DRIFT": 0.0})
    for k, v in extra.items():
        p.set(k, v)
    return p


def _fly_line(m: EstimateModel, ap: _Autopilot, seconds: float, v_n_m_s: float = 2.0
              ) -> list[tuple[int, float, float]]:
    """Move north at ``v_n_m_s``; per quantum (t_us, true north, reported north)."""
    out = []
    for _ in range(int(seconds * 1e6 / QUANTUM_US)):
        ap.body.px = v_n_m_s * ap.time_us * 1e-6
        ap.body.vx = v_n_m_s
        m.update(ap)
        out.append((ap.time_us, ap.body.px, m.output[0][0]))
        ap.time_us += QUANTUM_US
    return out


def test_the_model_is_off_by_default() -> None:
    assert not EstimateModel(ParamStore()).enabled


def test_reported_state_is_the_truth_of_the_configured_delay_ago() -> None:
    m = EstimateModel(_quiet(SIM_EST_DELAY_MS=24.0, SIM_EST_RATE_HZ=250.0))
    ap = _Autopilot()
    rows = _fly_line(m, ap, 1.0)
    for t_us, _, reported in rows[10:]:
        assert reported == pytest.approx(2.0 * (t_us - 24_000) * 1e-6, abs=1e-12)


def test_output_changes_only_at_the_estimator_rate() -> None:
    m = EstimateModel(_quiet(SIM_EST_DELAY_MS=0.0, SIM_EST_RATE_HZ=125.0))
    rows = _fly_line(m, _Autopilot(), 0.5)
    reported = [r for _, _, r in rows]
    # 250 Hz quanta, 125 Hz output: every value is reported for two quanta
    assert all(reported[i] == reported[i + 1] for i in range(0, len(reported) - 1, 2))
    assert all(reported[i] != reported[i + 1] for i in range(1, len(reported) - 1, 2))


def test_altitude_offset_and_drift_move_the_estimated_ground() -> None:
    m = EstimateModel(_quiet(SIM_EST_DELAY_MS=0.0, SIM_EST_RATE_HZ=250.0, SIM_EST_Z_OFF=-0.5,
                             SIM_EST_Z_DRIFT=-0.02))
    ap = _Autopilot(commander=_Commander(armed=False))
    m.update(ap)
    assert m.output[0][2] == pytest.approx(-0.5)  # disarmed: offset, no drift yet
    ap.commander.armed = True
    ap.time_us += QUANTUM_US
    m.update(ap)  # the next quantum sees the arming
    for _ in range(2500):  # 10 s armed, standing on the true ground (z = 0)
        ap.time_us += QUANTUM_US
        m.update(ap)
    assert m.output[0][2] == pytest.approx(-0.5 - 0.02 * 10.0, abs=1e-9)
    assert m.output[1][2] == pytest.approx(-0.02)  # the velocity agrees with the drift


def test_wander_has_the_configured_size_and_is_consistent_with_the_velocity_error() -> None:
    p = ParamStore({"SIM_EST_MODE": 1, "SIM_EST_P_NOISE": 0.0, "SIM_EST_V_NOISE": 0.0,
                    "SIM_EST_Z_DRIFT": 0.0, "SIM_EST_DELAY_MS": 0.0, "SIM_EST_RATE_HZ": 250.0})
    m = EstimateModel(p)
    ap = _Autopilot()
    pos, vel = [], []
    for _ in range(250 * 600):  # 10 min of hover
        m.update(ap)
        pos.append(m.output[0])
        vel.append(m.output[1])
        ap.time_us += QUANTUM_US
    vh = [v[0] for v in vel]
    std_v = math.sqrt(sum(x * x for x in vh) / len(vh))
    # the Gauss-Markov velocity error's std is SIM_EST_VH_STD (0.25 m/s) within sampling error
    assert std_v == pytest.approx(p["SIM_EST_VH_STD"], rel=0.25)
    # its leaky integral: var_p = s^2 tau_v tau_p^2 / (tau_v + tau_p) (continuous-time value)
    s, tv, tp = p["SIM_EST_VH_STD"], p["SIM_EST_V_TAU"], p["SIM_EST_P_TAU"]
    expected_p = s * math.sqrt(tv * tp * tp / (tv + tp))
    pn = [q[0] for q in pos]
    std_p = math.sqrt(sum(x * x for x in pn) / len(pn))
    assert std_p == pytest.approx(expected_p, rel=0.35)
    # consistent: the reported position moves at the reported velocity error (minus the leak)
    dt = QUANTUM_US * 1e-6
    for k in range(1000, 1100):
        step = (pn[k + 1] - pn[k]) / dt
        assert step == pytest.approx(vh[k] - pn[k] / tp, abs=2e-3)


def test_the_same_seed_gives_the_same_estimate_and_another_seed_another() -> None:
    def run(seed: int) -> list[tuple[int, float, float]]:
        m = EstimateModel(ParamStore({"SIM_EST_MODE": 1, "SIM_FI_SEED": seed}))
        return _fly_line(m, _Autopilot(), 2.0)

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_arming_restarts_the_errors_from_zero() -> None:
    m = EstimateModel(ParamStore({"SIM_EST_MODE": 1, "SIM_EST_DELAY_MS": 0.0,
                                  "SIM_EST_RATE_HZ": 250.0, "SIM_EST_Z_DRIFT": 0.0}))
    ap = _Autopilot()
    _fly_line(m, ap, 5.0, v_n_m_s=0.0)
    assert m.error_ned_m != (0.0, 0.0, 0.0)
    ap.commander.armed = False
    m.update(ap)
    assert m.error_ned_m == (0.0, 0.0, 0.0)
    assert m.output[0] == (0.0, 0.0, 0.0)  # disarmed: the delayed truth, no noise
