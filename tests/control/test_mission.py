"""Missions: the shipped files, full validation naming the field, trajectories from them."""

import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.control.mission import (
    LAND_BEYOND_M,
    load_mission,
    mission_from_mapping,
    mission_path,
)
from quadinv_mav.control.paths import DESCENT_RAMP_S

SHIPPED = ["paper_case1", "paper_case2", "paper_case3", "hover", "square"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_missions_load_and_end_at_rest(name):
    m = load_mission(mission_path(name))
    tr = m.trajectory((0.0, 0.0, 0.0), 0.0)
    end = tr.reference_at(tr.duration_s + 1.0)
    assert end.vel_nwu_m_s == (0.0, 0.0, 0.0)
    assert m.name == name


def test_paper_case1_mission_is_the_papers_move_in_nwu():
    tr = load_mission(mission_path("paper_case1")).trajectory()
    assert tr.duration_s == 25.0
    assert tr.reference_at(20.0).pos_nwu_m == pytest.approx((20.0, 5.0, 10.0))
    assert tr.phases == ("move0", "hover1")


def test_paper_case3_names_its_disturbance():
    assert load_mission(mission_path("paper_case3")).disturbance == "paper_case3"


def test_hover_mission_starts_at_the_current_position_and_lands_past_the_ground():
    m = load_mission(mission_path("hover"))
    with pytest.raises(ConfigError, match="start_position_ned_m"):
        m.trajectory()
    tr = m.trajectory((0.5, 0.25, 0.0), 0.3)
    assert tr.reference_at(0.0).pos_nwu_m == (0.5, -0.25, -0.0)
    assert tr.reference_at(10.0).pos_nwu_m == pytest.approx((0.0, 0.0, 2.5))
    assert tr.phases[-1].startswith("land")
    assert tr.reference_at(5.0).psi_rad == pytest.approx(0.3)
    # the land segment descends at its 0.5 m/s through the expected ground (z = 0) and on,
    # LAND_BEYOND_M below it: it ends at the touchdown the flight detects, not at a height
    land = tr.pieces[-1]
    assert tr.reference_at(tr.duration_s).pos_nwu_m[2] == pytest.approx(-LAND_BEYOND_M)
    at_ground = land.t0_s + DESCENT_RAMP_S / 2 + 2.5 / 0.5
    ref = tr.reference_at(at_ground)
    assert ref.pos_nwu_m[2] == pytest.approx(0.0, abs=1e-9)
    assert ref.vel_nwu_m_s == pytest.approx((0.0, 0.0, -0.5))
    assert ref.acc_nwu_m_s2 == pytest.approx((0.0, 0.0, 0.0))


def test_a_land_segment_must_be_the_last_and_descend_faster_than_the_touchdown_threshold():
    with pytest.raises(ConfigError, match=r"segment\[0\].land: a land segment must be the last"):
        mission_from_mapping(_m({"land": True}, {"hover_s": 1.0}))
    with pytest.raises(ConfigError, match=r"segment\[1\].speed_m_s"):
        mission_from_mapping(_m({"hover_s": 1.0}, {"land": True, "speed_m_s": 0.2}))


def _m(*segments, **header):
    return {"mission": {"name": "t", **header, "segment": list(segments)}}


@pytest.mark.parametrize(("data", "field"), [
    (_m({"to_position_ned_m": [1, 2]}), r"mission.segment\[0\].to_position_ned_m: expected 3"),
    (_m({"to_position_ned_m": [1, 2, 3]}), r"segment\[0\].*duration_s"),
    (_m({"to_position_ned_m": [1, 2, 3], "speed_m_s": -1}), r"segment\[0\].speed_m_s"),
    (_m({"hover_s": 1}, {"hover_s": "x"}), r"segment\[1\].hover_s"),
    (_m({"land": False}), r"segment\[0\].land"),
    (_m({"hover_s": 1, "land": True}), r"segment\[0\]: a segment needs exactly one"),
    (_m({"fly": 1}), r"segment\[0\]: a segment needs exactly one"),
    (_m({"hover_s": 1, "speed": 2}), r"segment\[0\].speed: unknown key"),
    (_m(), r"mission.segment: expected a non-empty list"),
    (_m({"hover_s": 1}, disturbance="wind"), r"mission.disturbance: 'wind' is not one of"),
    (_m({"hover_s": 1}, start_position_ned_m=[0, 0, float("nan")]), r"start_position_ned_m"),
    ({"mission": {"segment": [{"hover_s": 1}]}}, r"mission.name: missing"),
    ({"mission": [1, 2]}, r"mission: expected a table"),
    # vanishing durations and speeds: a clear error, not a division by zero or an overflow
    (_m({"to_position_ned_m": [1, 2, 3], "duration_s": 1e-300}), r"segment\[0\].duration_s"),
    (_m({"to_position_ned_m": [1, 2, 3], "speed_m_s": 1e-300}), r"segment\[0\].speed_m_s"),
    (_m({"hover_s": 1e-300}), r"segment\[0\].hover_s"),
    (_m({"hover_s": 10**5000}), r"segment\[0\].hover_s: out of range"),  # no OverflowError
    (_m({"to_position_ned_m": [1, 2, -10**400], "duration_s": 2}), r"to_position_ned_m\[2\]"),
])
def test_bad_missions_are_rejected_naming_the_field(data, field):
    with pytest.raises(ConfigError, match=field):
        mission_from_mapping(data)


def test_mapping_may_be_the_table_itself():
    m = mission_from_mapping({"name": "t", "segment": [{"hover_s": 2.0}]})
    assert m.trajectory((0, 0, -1)).duration_s == 2.0


def test_invalid_toml_file_is_a_config_error(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text("[mission\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_mission(p)


json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
        st.sampled_from(["name", "segment", "to_position_ned_m", "hover_s", "land", "speed_m_s",
                         "duration_s", "yaw_deg", "disturbance", "start_position_ned_m", "x"]),
        inner, max_size=5),
    max_leaves=20,
)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["name", "segment", "description", "start_yaw_deg"]),
                       json_values, max_size=4))
def test_any_json_mission_is_accepted_or_refused_with_a_config_error(data):
    try:
        m = mission_from_mapping(data)
    except ConfigError:
        return
    tr = m.trajectory((0.0, 0.0, 0.0), 0.0)
    assert tr.duration_s > 0.0


coord = st.floats(-50, 50)
segment = st.one_of(
    st.builds(lambda p, d: {"to_position_ned_m": list(p), "duration_s": d},
              st.tuples(coord, coord, coord), st.floats(0.5, 20)),
    st.builds(lambda p, v, y: {"to_position_ned_m": list(p), "speed_m_s": v, "yaw_deg": y},
              st.tuples(coord, coord, coord), st.floats(0.2, 10), st.floats(-360, 360)),
    st.builds(lambda h: {"hover_s": h}, st.floats(0.1, 10)),
)


@settings(max_examples=100, deadline=None)
@given(st.lists(segment, min_size=0, max_size=5), st.booleans())
@example([{"to_position_ned_m": [0.0, 0.0, -1.0], "speed_m_s": 1.0},
          # found by CI: a 5 um move at 3 m/s used to last 2 us
          {"to_position_ned_m": [0.0, 0.0, 5.291867004761161e-06], "speed_m_s": 3.0,
           "yaw_deg": 0.0}], True)
def test_random_valid_missions_give_continuous_trajectories(segments, lands):
    segments = [*segments, {"land": True}] if lands or not segments else segments
    m = mission_from_mapping(_m(*segments, start_position_ned_m=[0.0, 0.0, -1.0]))
    tr = m.trajectory()
    assert tr.duration_s == pytest.approx(sum(p.duration_s for p in tr.pieces))
    for p in tr.pieces[1:]:
        a, b = tr.reference_at(p.t0_s - 1e-9), tr.reference_at(p.t0_s + 1e-9)
        assert a.pos_nwu_m == pytest.approx(b.pos_nwu_m, abs=1e-5)
        assert a.vel_nwu_m_s == pytest.approx(b.vel_nwu_m_s, abs=1e-5)
    end = tr.reference_at(tr.duration_s)
    if "land" in segments[-1]:  # past the ground (z = 0 NWU), or from below it, at rest
        z0 = tr.pieces[-1].p0_nwu_m[2]
        assert end.pos_nwu_m[2] == pytest.approx(min(z0, 0.0) - LAND_BEYOND_M, abs=1e-9)
        assert tr.reference_at(tr.duration_s - 1e-9).vel_nwu_m_s[2] == pytest.approx(0.0,
                                                                                      abs=1e-5)


def test_a_tiny_move_given_by_speed_lasts_at_least_one_second():
    m = mission_from_mapping(_m({"to_position_ned_m": [0.0, 0.0, -1.000005], "speed_m_s": 3.0},
                                start_position_ned_m=[0.0, 0.0, -1.0]))
    assert m.trajectory().duration_s == pytest.approx(1.0)


def test_a_move_given_by_speed_with_a_large_yaw_turn_turns_at_half_a_radian_per_second():
    m = mission_from_mapping(_m({"to_position_ned_m": [1.0, 0.0, -1.0], "speed_m_s": 1.0,
                                 "yaw_deg": 180.0}, start_position_ned_m=[0.0, 0.0, -1.0]))
    assert m.trajectory().duration_s == pytest.approx(math.pi / 0.5)
