"""`quadinv-mav replay` summary and export, through the CLI entry point."""

from __future__ import annotations

import csv
import io
import json

import pytest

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


def test_csv_export_without_types_has_the_columns_of_the_types_in_the_log(capsys, shared_log):
    from quadinv_mav.logs.tlog_reader import TlogReader

    path = shared_log("px4_quad_bench_2019-11-20_mavometer.tlog")
    rc, out, _ = _run(capsys, path, "--format", "csv")
    rows = list(csv.reader(io.StringIO(out)))
    reader = TlogReader(path, decode=None)
    list(reader.records())
    codec = reader.codec
    present = sorted(reader.stats.by_msgid)
    assert rc == 0 and len(rows) - 1 == 2115 and len(present) == 12  # not the 300+ of "all"
    assert {r[1] for r in rows[1:]} == {codec.name(i) for i in present}
    assert rows[0] == ["timestamp", "type", "sysid", "compid"] + [
        f"{codec.name(i)}.{f}" for i in present for f in codec.fieldnames(i)]


def test_json_export_with_wildcards_and_exclusions(capsys, shared_log):
    rc, out, _ = _run(capsys, shared_log("px4_quad_bench_2019-11-20_mavometer.tlog"),
                      "--format", "json", "--types", "SYS*", "--nottypes", "SYSTEM_TIME")
    lines = [json.loads(x) for x in out.splitlines()]
    assert rc == 0 and len(lines) == 77
    assert {x["meta"]["type"] for x in lines} == {"SYS_STATUS"}
    assert lines[0]["meta"]["srcSystem"] == 1 and "load" in lines[0]["data"]


def test_a_file_that_is_not_a_tlog_is_refused_in_one_line(capsys, tmp_path):
    bad = tmp_path / "junk.tlog"
    bad.write_bytes(bytes(range(256)) * 40)
    for extra in ((), ("--json",), ("--format", "csv"), ("--controller",)):
        rc, out, err = _run(capsys, bad, *extra)
        assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1
        assert "is not a tlog: no MAVLink record" in err and "its 10240 bytes" in err


def test_missing_log_and_unknown_type_are_one_line_errors(capsys, tmp_path, shared_log):
    rc, _, err = _run(capsys, tmp_path / "none.tlog")
    assert rc == 2 and "does not exist" in err
    rc, _, err = _run(capsys, shared_log("px4_quad_bench_2019-11-20_mavometer.tlog"),
                      "--format", "csv", "--types", "NO_SUCH_MSG")
    assert rc == 2 and "matches no message" in err
    for speed in ("0", "-2", "nan"):
        rc, _, err = _run(capsys, shared_log("px4_quad_bench_2019-11-20_mavometer.tlog"),
                          "--stream", "udpout:127.0.0.1:9", "--speed", speed)
        assert rc == 2 and "--speed must be > 0" in err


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


def _damaged(kind: str, tmp_path, shared_log):
    """A damaged copy of a real log (or a non-log path) of the given kind."""
    import random

    rng = random.Random(7)
    src = shared_log("ac_quad_2013-10-13_165851_mavlink-log.tlog").read_bytes()
    ulg = shared_log("px4_sitl_quad_events_pyulog.ulg").read_bytes()
    path = tmp_path / f"{kind}.{'ulg' if 'ulg' in kind else 'tlog'}"
    data = bytearray(src)
    if kind == "truncated":
        data = data[:len(src) // 2 + 5]
    elif kind == "zero_filled":
        data[100_000:140_000] = bytes(40_000)
    elif kind == "random":
        data = bytearray(rng.randbytes(200_000))
    elif kind == "flipped_bits":
        for _ in range(300):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    elif kind == "half_ulg":
        data = bytearray(ulg[:len(ulg) // 2])
    elif kind == "empty_tlog" or kind == "empty_ulg":
        data = bytearray()
    elif kind == "directory":
        path.mkdir()
        return path
    elif kind == "missing":
        return path
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("kind", ["truncated", "zero_filled", "random", "flipped_bits",
                                  "half_ulg", "empty_tlog", "empty_ulg", "directory", "missing"])
def test_a_corrupt_input_gives_a_clear_report_never_a_traceback(kind, capsys, tmp_path,
                                                                shared_log):
    path = _damaged(kind, tmp_path, shared_log)
    rc, out, err = _run(capsys, path, "--json")
    assert "Traceback" not in out + err
    if kind in ("directory", "missing", "empty_ulg", "random"):
        assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1
        # a directory is an archive (one row per log in it): this one holds none
        assert {"directory": "no .tlog or .ulg file in", "missing": "does not exist",
                "empty_ulg": "cannot read ULog", "random": "is not a tlog"}[kind] in err
        return
    s = json.loads(out)
    assert rc == 0
    size = path.stat().st_size
    if kind == "half_ulg":
        # pyulog reads a cut ULog silently; the summary says it is cut and the flight shorter
        assert 0 < s["skipped"]["truncated"] < 1 << 16 and 5 < s["duration_s"] < 31.1
        return
    skipped = sum(s["skipped"].values())
    good = {"truncated": 0.49, "zero_filled": 0.9, "flipped_bits": 0.9, "empty_tlog": 0.0}[kind]
    assert s["messages"] >= good * 16187 and skipped <= size
    if kind == "truncated":
        assert 0 < s["skipped"]["truncated"] <= 5 + 280
    elif kind == "zero_filled":
        assert s["skipped"]["zero_fill"] >= 39_000
    elif kind == "flipped_bits":
        # the CRC does not cover timestamps: flipped time bits are outliers, not 1e5 years
        assert s["time_outliers"] > 0 and s["duration_s"] == pytest.approx(570.8, abs=0.1)
        assert s["skipped"]["bad_crc"] > 0 and not s["gaps"]
    else:
        assert s["messages"] == 0 and s["skipped"] == {} and s["bytes"] == 0
    rc, text, err = _run(capsys, path)  # the text report says the same in words
    assert rc == 0 and "skipped:" in text and "Traceback" not in text + err
    rc, out, err = _run(capsys, path, "--format", "csv")
    assert rc == 0 and len(out.splitlines()) == s["messages"] + 1  # the header row too


@pytest.mark.parametrize("kind", ["truncated", "zero_filled", "flipped_bits", "half_ulg",
                                  "random"])
def test_controller_replay_of_a_corrupt_log_is_finite_or_one_line(kind, capsys, tmp_path,
                                                                  shared_log):
    path = _damaged(kind, tmp_path, shared_log)
    rc, out, err = _run(capsys, path, "--controller", "--json", "--rate", "20")
    assert "Traceback" not in out + err
    if kind == "random":
        assert rc == 2 and "is not a tlog" in err and len(err.strip().splitlines()) == 1
        return
    res = json.loads(out)
    assert rc == 0 and res["finite_fraction"] == 1.0 and res["samples"] > 100


@pytest.mark.shared_data
def test_px4_summary_has_vehicles_modes_rates_and_the_logging_gap(capsys, shared_log):
    from quadinv_mav.logs.tlog_reader import TlogReader

    path = shared_log("px4_hexa_2022-06-02_drone_scripts.tlog")
    rc, out, _ = _run(capsys, path, "--json")
    s = json.loads(out)
    assert rc == 0 and s["duration_s"] == pytest.approx(2460.8, abs=0.1)  # shared README
    assert [(v["sysid"], v["compid"], v["autopilot"], v["type"]) for v in s["vehicles"]] == [
        (1, 1, "PX4", "HEXAROTOR"), (255, 190, "INVALID", "GCS")]
    assert s["vehicles"][0]["firmware"] == "1.11.3 official"
    assert {e["mode"] for e in s["timeline"]} == {"POSCTL", "MANUAL", "LOITER", "ALTCTL"}
    assert any(e["armed"] for e in s["timeline"]) and not s["timeline"][-1]["armed"]
    assert [round(g["length_s"]) for g in s["gaps"]] == [672]
    # rate per type: (count - 1) over the span between its first and last record
    reader = TlogReader(path, decode=None)
    att = [m.t_us for m in reader if m.msgid == 30]
    assert s["by_type"]["ATTITUDE"] == len(att) == 11813
    assert s["rates_hz"]["ATTITUDE"] == pytest.approx((len(att) - 1) / ((att[-1] - att[0]) / 1e6),
                                                      abs=0.01)


def test_progress_bar_on_stderr_when_asked_and_none_by_default_off_a_terminal(capsys,
                                                                             shared_log):
    path = shared_log("ac_quad_2013-10-13_165851_mavlink-log.tlog")
    rc, out, err = _run(capsys, path, "--json", "--progress")
    assert rc == 0 and json.loads(out)["messages"] == 16187
    frames = err.split("\r")
    assert len(frames) >= 2 and frames[-1].rstrip().endswith("100.0%")
    assert f"reading {path.name} [" in err and err.endswith("\n")
    rc, out, err = _run(capsys, path, "--json")  # stderr is not a terminal under pytest
    assert rc == 0 and err == ""


@pytest.mark.parametrize("name", ["px4_sitl_quad_events_pyulog.ulg",
                                  "px4_fmuv4pro_quad_appended_multiple_pyulog.ulg"])
@pytest.mark.parametrize("controller", [False, True])
def test_a_ulog_parse_draws_the_progress_bar_too(capsys, shared_log, name, controller):
    path = shared_log(name)
    rc, out, err = _run(capsys, path, "--json", "--progress",
                        *(("--controller",) if controller else ()))
    assert rc == 0 and json.loads(out)
    frames = err.split("\r")
    assert len(frames) >= 2 and frames[-1].rstrip().endswith("100.0%")
    assert f"reading {path.name} [" in err and err.endswith("\n")


@pytest.mark.io
@pytest.mark.parametrize("name, extra", [
    ("ac_quad_2013-10-13_165851_mavlink-log.tlog", {}),
    # pymavlink loses one AUTOPILOT_VERSION after a v2 frame (docs/LOGS.md)
    ("px4_quad_bench_2019-11-20_mavometer.tlog", {"AUTOPILOT_VERSION": 1})])
def test_json_export_equals_mavlogdumps_json_message_for_message(name, extra, capsys,
                                                                 shared_log):
    import os
    import subprocess
    import sys
    from pathlib import Path

    path = shared_log(name)
    dump = Path(sys.executable).parent / "mavlogdump.py"
    out = subprocess.run([sys.executable, str(dump), "--format", "json", str(path)],
                         capture_output=True, text=True, timeout=120, check=True,
                         env={**os.environ, "MAVLINK20": "1"}).stdout
    theirs = [x for x in map(json.loads, (ln for ln in out.splitlines() if ln.startswith("{")))
              if x["meta"]["type"] != "BAD_DATA" and not x["meta"]["type"].startswith("UNKNOWN")]
    rc, out, _ = _run(capsys, path, "--format", "json")
    ours = [json.loads(ln) for ln in out.splitlines()]
    assert rc == 0 and len(ours) == len(theirs) + sum(extra.values())
    left = dict(extra)
    it = iter(theirs)
    for mine in ours:
        if left.get(mine["meta"]["type"]):
            left[mine["meta"]["type"]] -= 1  # the documented extra: not in pymavlink's
            continue
        other = next(it)
        assert mine["meta"]["type"] == other["meta"]["type"]
        # pymavlink computes tusec * 1e-6, we tusec / 1e6: the same microsecond
        assert mine["meta"]["timestamp"] == pytest.approx(other["meta"]["timestamp"], abs=1e-6)
        # mavlogdump prints NaN (not JSON); we write null, so that the lines are valid JSON
        assert _nan_as_null(other["data"]) == mine["data"], mine["meta"]
    assert not any(left.values())


def _nan_as_null(v):
    import math

    if isinstance(v, float) and math.isnan(v):
        return None
    if isinstance(v, dict):
        return {k: _nan_as_null(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_nan_as_null(x) for x in v]
    return v
