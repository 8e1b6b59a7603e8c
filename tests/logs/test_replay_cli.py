"""`quadinv-mav replay` summary and export, through the CLI entry point."""

from __future__ import annotations

import csv
import io
import json

from quadinv_mav.cli.main import main


def _run(capsys, *argv) -> tuple[int, str, str]:
    rc = main(["replay", *map(str, argv)])
    out, err = capsys.readouterr()
    return rc, out, err


def test_json_summary_of_the_mixed_v1_v2_bench_log(capsys, shared_log):
    rc, out, _ = _run(capsys, shared_log("px4_quad_bench_2019-11-20_mavometer.tlog"), "--json")
    s = json.loads(out)
    assert rc == 0
    assert s["messages"] == 2115 and s["by_type"]["TIMESYNC"] == 774
    assert s["by_type"]["UTM_GLOBAL_POSITION"] == 74 and s["unknown_msgids"] == {"300": 1}
    assert s["skipped"] == {"unknown_msgid": 42}
    assert abs(s["duration_s"] - 93.0) < 0.1
    px4 = [v for v in s["vehicles"] if v["autopilot"] == "PX4"]
    assert px4 == [{"sysid": 1, "compid": 1, "autopilot": "PX4", "type": "QUADROTOR",
                    "firmware": "1.10.0 dev", "heartbeats": 77, "messages": 2020}]
    assert [e["armed"] for e in s["timeline"]] == [False]


def test_arming_and_mode_timeline_of_an_ardupilot_flight(capsys, shared_log):
    rc, out, _ = _run(capsys, shared_log("ac_quad_2013-10-13_165851_mavlink-log.tlog"), "--json")
    s = json.loads(out)
    armed = [e for e in s["timeline"] if e["armed"]]
    assert rc == 0 and armed and "AUTO" in [e["mode"] for e in s["timeline"]]
    assert s["vehicles"][0]["autopilot"] == "ARDUPILOTMEGA"


def test_csv_export_of_one_type_has_its_fields_as_columns(capsys, shared_log):
    rc, out, err = _run(capsys, shared_log("ac_quad_2013-10-13_165851_mavlink-log.tlog"),
                        "--format", "csv", "--types", "ATTITUDE")
    rows = list(csv.reader(io.StringIO(out)))
    assert rc == 0 and rows[0][:6] == ["timestamp", "type", "sysid", "compid", "time_boot_ms",
                                       "roll"]
    assert len(rows) - 1 == 2743 and {r[1] for r in rows[1:]} == {"ATTITUDE"}
    assert "exported 2743 messages" in err


def test_json_export_with_wildcards_and_exclusions(capsys, shared_log):
    rc, out, _ = _run(capsys, shared_log("px4_quad_bench_2019-11-20_mavometer.tlog"),
                      "--format", "json", "--types", "SYS*", "--nottypes", "SYSTEM_TIME")
    lines = [json.loads(x) for x in out.splitlines()]
    assert rc == 0 and len(lines) == 77
    assert {x["meta"]["type"] for x in lines} == {"SYS_STATUS"}
    assert lines[0]["meta"]["srcSystem"] == 1 and "load" in lines[0]["data"]


def test_a_file_of_garbage_is_summarised_not_a_traceback(capsys, tmp_path):
    bad = tmp_path / "junk.tlog"
    bad.write_bytes(bytes(range(256)) * 40)
    rc, out, _ = _run(capsys, bad, "--json")
    s = json.loads(out)
    assert rc == 0 and s["messages"] == 0 and sum(s["skipped"].values()) == 256 * 40


def test_missing_log_and_unknown_type_are_one_line_errors(capsys, tmp_path, shared_log):
    rc, _, err = _run(capsys, tmp_path / "none.tlog")
    assert rc == 2 and "does not exist" in err
    rc, _, err = _run(capsys, shared_log("px4_quad_bench_2019-11-20_mavometer.tlog"),
                      "--format", "csv", "--types", "NO_SUCH_MSG")
    assert rc == 2 and "matches no message" in err


def test_overview_figure_of_a_tlog_and_a_ulog(capsys, tmp_path, shared_log):
    for name in ("ac_quad_2013-10-13_165851_mavlink-log.tlog", "px4_sitl_quad_events_pyulog.ulg"):
        fig = tmp_path / f"{name}.png"
        rc, out, _ = _run(capsys, shared_log(name), "--json", "--plot", fig)
        assert rc == 0 and json.loads(out)["figure"] == str(fig)
        assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_summary_type_filters_restrict_the_per_type_tables(capsys, shared_log):
    rc, out, _ = _run(capsys, shared_log("px4_quad_bench_2019-11-20_mavometer.tlog"), "--json",
                      "--types", "SYS*,HEARTBEAT", "--nottypes", "SYSTEM_TIME")
    s = json.loads(out)
    assert rc == 0 and s["by_type"] == {"HEARTBEAT": 172, "SYS_STATUS": 77}
    assert s["messages"] == 2115
