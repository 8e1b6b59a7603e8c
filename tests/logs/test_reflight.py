"""Re-flight determinism: a `demo`/`fly` tlog flown again in lockstep gives the same commands."""

from __future__ import annotations

import json

import pytest

from quadinv_mav.cli.main import main
from quadinv_mav.logs.reflight import command_stream, compare_streams
from quadinv_mav.logs.tlog import LINK_OUTGOING, TlogWriter
from quadinv_mav.mavlink.codec import Codec

T0 = 1_765_000_000_000_000


def _flight(path, thrusts, *, land_after=None):
    codec = Codec("common")
    with TlogWriter(path) as log:
        def out(msgid, values, i):
            log.write(codec.encode(msgid, values, seq=i), T0 + 4000 * i, LINK_OUTGOING)

        out(82, (0, 1, 1, 128, [0.0] * 4, 0.0, 0.0, 0.0, 0.0), 0)  # idle before arming
        out(76, (1, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0), 1)  # arm
        for i, thr in enumerate(thrusts):
            out(82, (i, 1, 1, 128, [0.0] * 4, 0.1, 0.0, 0.0, thr), 2 + i)
            if land_after == i:
                out(76, (1, 1, 176, 0, 1.0, 4.0, 6.0, 0, 0, 0, 0), 2 + i)  # AUTO.LAND


def test_identical_commands_are_recognised_and_a_changed_one_is_located(tmp_path):
    a, b, c = tmp_path / "a.tlog", tmp_path / "b.tlog", tmp_path / "c.tlog"
    thr = [0.5 + 0.001 * i for i in range(20)]
    _flight(a, thr, land_after=14)
    _flight(b, thr, land_after=14)
    _flight(c, [*thr[:9], 0.9, *thr[10:]], land_after=14)
    same = compare_streams(command_stream(a), command_stream(b))
    assert same["identical"] and same["mission_setpoints"] == [15, 15]
    assert same["tail_a"] == 5 and same["mission_start"] == [1, 1]
    diff = compare_streams(command_stream(a), command_stream(c))
    assert not diff["identical"] and not diff["prefix_identical"]
    assert diff["first_difference"] == 9


def test_a_mission_that_ends_later_is_prefix_identical_only(tmp_path):
    a, b = tmp_path / "a.tlog", tmp_path / "b.tlog"
    thr = [0.5] * 20
    _flight(a, thr, land_after=10)
    _flight(b, thr, land_after=12)
    r = compare_streams(command_stream(a), command_stream(b))
    assert r["prefix_identical"] and not r["identical"] and r["first_difference"] == 11


@pytest.fixture(scope="module")
def demo_tlog(tmp_path_factory):
    """A `demo` flight of the hover mission on sih_quadx in lockstep, with its tlog."""
    log = tmp_path_factory.mktemp("demo") / "flight.tlog"
    assert main(["demo", "--mission", "hover", "--vehicle", "sih_quadx", "--log", str(log),
                 "--no-figure", "--quiet", "--json"]) == 0
    return log


@pytest.mark.io
@pytest.mark.slow
def test_reflying_a_demo_tlog_reproduces_the_controllers_commands(demo_tlog, capsys):
    capsys.readouterr()
    rc = main(["replay", str(demo_tlog), "--reflight", "--vehicle", "sih_quadx", "--json"])
    r = json.loads(capsys.readouterr().out)
    assert rc == 0 and r["mission"] == "hover"  # from summary.json beside the tlog
    # Every decision of a lockstep flight is taken at a tick (mission start after arming,
    # lift-off, completion, the hand-over to PX4 land): the mission's ~20 s of 250 Hz
    # setpoints are bit-identical and equally many, from the arm command to the land command.
    assert r["identical"] and r["first_difference"] is None, r
    a, b = r["mission_setpoints"]
    assert a == b and a > 4000
    # Not compared: the setpoints' time fields (`same_times`). They are the emulator's boot
    # time, which ran on the wall clock (20 ms idle grants) until our stream started.


@pytest.mark.io
@pytest.mark.slow
def test_controller_replay_of_our_own_flight_reproduces_its_commands(demo_tlog, capsys):
    capsys.readouterr()
    rc = main(["replay", str(demo_tlog), "--controller", "--mission", "hover", "--vehicle",
               "sih_quadx", "--json"])
    r = json.loads(capsys.readouterr().out)
    assert rc == 0 and r["window"].startswith("longest armed span")
    # lockstep tlogs are stamped with simulated time: the record times are the time axis as
    # they are (no re-mapping onto the vehicle clock, which wall-clock stamps needed)
    assert not any("vehicle clock" in n for n in r["notes"]), r["notes"]
    assert r["ref_tracking_rms_m"] < 0.005  # the flight's own tracking error (mm)
    assert r["controller_vs_sent_thrust_rms"] < 0.02  # offline = what fly sent, at 50 Hz
    assert max(r["controller_vs_sent_body_rate_rms_rad_s"]) < 0.01


@pytest.mark.io
@pytest.mark.slow
def test_summary_of_our_own_lockstep_flight(demo_tlog, capsys):
    capsys.readouterr()
    assert main(["replay", str(demo_tlog), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    px4 = next(v for v in s["vehicles"] if v["autopilot"] == "PX4")
    client = next(v for v in s["vehicles"] if v["type"] == "ONBOARD_CONTROLLER")
    assert (px4["sysid"], px4["compid"], client["compid"]) == (1, 1, 191)
    # record stamps = recording start + simulated time: the log lasts as long as the vehicle's
    # clock ran (the hover flight ~24 s), not the few seconds of wall time it took
    assert px4["vehicle_clock_s"] > 20.0
    # (the vehicle's clock also ran, at wall pace, through discovery's 1.1 s listening window
    # before the first tick, which the record stamps count as the start)
    assert abs(s["duration_s"] - px4["vehicle_clock_s"]) < 1.3
    assert ("OFFBOARD", True) in [(e["mode"], e["armed"]) for e in s["timeline"]]
    assert s["by_type"]["SET_ATTITUDE_TARGET"] > 5000 and not s["skipped"]


@pytest.mark.io
@pytest.mark.slow
def test_two_lockstep_actuator_flights_send_identical_mission_setpoints(tmp_path, capsys):
    """PX4 1.13 (the actuators output) streams ODOMETRY with body-frame velocities and
    HIGHRES_IMU at their own rates: the state must not depend on when those happen to arrive
    (they differed in the last float bits before, from setpoint 18-23 on in 3 of 5 runs)."""
    logs = [tmp_path / f"f{i}" / "flight.tlog" for i in range(2)]
    for log in logs:
        assert main(["demo", "--mission", "paper_case1", "--vehicle", "paper", "--output",
                     "actuators", "--log", str(log), "--no-figure", "--quiet", "--json"]) == 0
    capsys.readouterr()
    r = compare_streams(command_stream(logs[0]), command_stream(logs[1]))
    assert r["identical"] and r["mission_setpoints"] == [6251, 6251], r


def test_reflight_of_a_log_without_our_setpoints_is_refused_before_flying(capsys, shared_log):
    rc = main(["replay", str(shared_log("ac_quad_2013-10-13_165851_mavlink-log.tlog")),
               "--reflight", "--mission", "hover"])
    assert rc == 2 and "holds no setpoints sent by a client" in capsys.readouterr().err
