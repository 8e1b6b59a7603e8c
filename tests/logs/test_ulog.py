"""ULog summary and telemetry through pyulog, on every shared ULog and on damaged copies."""

from __future__ import annotations

import json
import random

import pytest

from quadinv_mav.cli.main import main
from quadinv_mav.errors import LogFormatError
from quadinv_mav.logs.telemetry import telemetry_from_ulog
from quadinv_mav.logs.ulog import summarize_ulog

# topic sample counts from ../shared/data/ulogs/README.md (pyulog 1.3.0)
FACTS = {
    "px4_fmuv5_quad_test_robologs.ulg": {"vehicle_attitude": 113, "vehicle_local_position": 91,
                                         "vehicle_attitude_setpoint": 107,
                                         "actuator_outputs": 91},
    "px4_fmuv4pro_quad_appended_multiple_pyulog.ulg": {"vehicle_attitude": 306,
                                                       "sensor_combined": 2373},
    "px4_sitl_quad_events_pyulog.ulg": {"trajectory_setpoint": 157,
                                        "vehicle_local_position_setpoint": 313,
                                        "vehicle_attitude_setpoint": 624,
                                        "vehicle_rates_setpoint": 1548, "actuator_outputs": 313},
}
DURATIONS = {"px4_fmuv5_quad_test_robologs.ulg": 9.1,
             "px4_fmuv4pro_quad_appended_multiple_pyulog.ulg": 9.8,
             "px4_sitl_quad_events_pyulog.ulg": 31.1}


def test_ulog_summary_matches_the_documented_topic_counts(ulog):
    s = summarize_ulog(ulog)
    for topic, n in FACTS[ulog.name].items():
        assert s["by_type"][topic] == n, topic
    assert s["messages"] == sum(s["by_type"].values())
    assert s["duration_s"] == pytest.approx(DURATIONS[ulog.name], abs=0.1)
    v = s["vehicles"][0]  # the tlog summary's identity keys, from MAV_SYS_ID/COMP_ID/TYPE
    assert (v["sysid"], v["compid"], v["autopilot"], v["type"]) == (1, 1, "PX4", "QUADROTOR")
    assert s["vehicles"][0]["firmware"].startswith(
        {"px4_fmuv5_quad_test_robologs.ulg": "1.12.3",
         "px4_fmuv4pro_quad_appended_multiple_pyulog.ulg": "1.6.0",
         "px4_sitl_quad_events_pyulog.ulg": "1.15.0"}[ulog.name])


def test_sitl_flight_timeline_shows_takeoff_and_rtl(capsys, shared_log):
    rc = main(["replay", str(shared_log("px4_sitl_quad_events_pyulog.ulg")), "--json"])
    s = json.loads(capsys.readouterr().out)
    modes = [(e["armed"], e["mode"]) for e in s["timeline"]]
    assert rc == 0 and (True, "AUTO_TAKEOFF") in modes and (True, "AUTO_RTL") in modes
    assert modes[-1][0] is False


def test_ulog_telemetry_has_the_state_channels(ulog):
    tel = telemetry_from_ulog(ulog)
    assert tel.has_state()
    assert tel.pos_ned_m[1].shape[1] == 3 and tel.att_target_euler_rad is not None


# Measured at 562ea4e (2026-12-18), pyulog 1.x: seed -> (messages, skipped, duration_s) of the
# summary of the damaged copy (None: refused); the undamaged log has 6852 messages, 9.78 s.
# Seeds 0, 3, 6, 9 cut the file, 1, 4, 7, 10 overwrite 20 x 64 random bytes, the rest zeros.
DAMAGED: dict[int, tuple[int, dict[str, int], float] | None] = {
    0: (6852, {"truncated": 8351}, 9.78), 1: (73, {"corrupt": 1}, 0.669),
    2: (0, {"corrupt": 1}, 0.0), 3: (1292, {"truncated": 12}, 1.961),
    4: (0, {"corrupt": 1}, 0.0), 5: (1242, {"corrupt": 1}, 2.102),
    6: (6518, {"truncated": 73}, 9.302), 7: (0, {"corrupt": 1}, 0.0),
    8: (0, {"corrupt": 1}, 0.0), 9: (3409, {"truncated": 23}, 4.935),
    10: (45, {"corrupt": 1}, 9.008), 11: (5101, {"corrupt": 1}, 9.299),
}


@pytest.mark.parametrize("seed", range(12))
def test_a_damaged_ulog_is_summarised_or_refused_in_one_line(tmp_path, shared_log, seed):
    data = bytearray(shared_log("px4_fmuv4pro_quad_appended_multiple_pyulog.ulg").read_bytes())
    rng = random.Random(seed)
    if seed % 3 == 0:
        data = data[:rng.randrange(len(data))]
    else:
        for _ in range(20):
            i = rng.randrange(len(data))
            data[i:i + 64] = rng.randbytes(64) if seed % 3 == 1 else bytes(64)
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(bytes(data))
    want = DAMAGED[seed]
    if want is None:
        with pytest.raises(LogFormatError, match="cannot read ULog"):
            summarize_ulog(bad)
        return
    s = summarize_ulog(bad)
    messages, skipped, duration_s = want
    # what is left is counted exactly and the damage is accounted for, never silently dropped
    assert (s["messages"], s["skipped"]) == (messages, skipped)
    assert s["messages"] == sum(s["by_type"].values()) <= 6852  # the undamaged log's count
    assert s["duration_s"] == pytest.approx(duration_s, abs=1e-3) and duration_s <= 9.78


def test_a_ulog_cut_short_reports_its_incomplete_last_message(tmp_path, shared_log):
    from quadinv_mav.logs.ulog import truncated_tail

    data = shared_log("px4_sitl_quad_events_pyulog.ulg").read_bytes()
    assert summarize_ulog(shared_log("px4_sitl_quad_events_pyulog.ulg"))["skipped"] == {}
    for cut in (len(data) // 2, len(data) // 3 + 7, len(data) - 1):
        bad = tmp_path / f"cut{cut}.ulg"
        bad.write_bytes(data[:cut])
        s = summarize_ulog(bad)
        k = s["skipped"].get("truncated", 0)
        assert 0 < k < 1 << 16
        # cut again where the incomplete message starts: the same messages, nothing skipped
        whole = tmp_path / f"whole{cut}.ulg"
        whole.write_bytes(data[:cut - k])
        again = summarize_ulog(whole)
        assert again["skipped"] == {} and again["by_type"] == s["by_type"]
        assert truncated_tail(data[:cut - k], []) == 0


def test_the_appended_data_offsets_are_reported_and_not_taken_for_truncation(shared_log):
    s = summarize_ulog(shared_log("px4_fmuv4pro_quad_appended_multiple_pyulog.ulg"))
    assert s["appended_offsets"] == [434369, 451825, 469281] and s["skipped"] == {}


def test_ulog_summary_type_filters_select_topics(capsys, shared_log):
    rc = main(["replay", str(shared_log("px4_sitl_quad_events_pyulog.ulg")), "--json",
               "--types", "vehicle_att*", "--nottypes", "*setpoint"])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0 and list(s["by_type"]) == ["vehicle_attitude"]
    assert s["messages"] > s["by_type"]["vehicle_attitude"]  # the total stays the total
