"""Fuzz targets: one function of raw bytes per input surface, shared by ``tools/fuzz`` (atheris,
coverage-guided, millions of inputs) and ``tests/fuzz/test_fuzz.py`` (a few thousand, fixed
seeds, in CI).

A target returns normally for every input the code handles as it should: a value, or the
clear error it documents (``ConfigError``, ``LogFormatError``, ``CommandRejected``); anything
else it raises is a crash, and a broken invariant is an ``AssertionError``. Each target imports
what it tests in ``setup()`` (so that atheris instruments those modules) and has seed inputs
made from the project's real data (shared logs, mission files, command examples).

Targets (``TARGETS``): ``codec`` (frame parser and stream scanner), ``link`` (the link's frame
intake with the telemetry tracker listening), ``telemetry`` (TelemetryTracker fed well-framed
messages of random content), ``sim_inbound`` (the emulator's datagram handling, in process, no
socket), ``tlog`` (the tlog reader, summary and export), ``ulog`` (the ULog summary and
telemetry), ``mission_toml``, ``mission_json`` (the MQTT mission schema) and ``mqtt_command``.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import struct
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
LOCAL_DATA = REPO / "tests" / "data"
MISSIONS = REPO / "configs" / "missions"
_TMP = Path(tempfile.mkdtemp(prefix="quadinv-fuzz-"))


@dataclass
class Target:
    name: str
    setup: Callable[[], Callable[[bytes], None]]
    """Imports what the target tests and returns the function of one input."""
    seeds: Callable[[], list[bytes]]
    max_len: int = 4096
    state: dict[str, Any] = field(default_factory=dict)


def _tlog_frames(limit: int = 400) -> list[bytes]:
    """Raw MAVLink frames (the records' frames, without timestamps) of the local tlogs."""
    from quadinv_mav.logs.tlog_reader import TlogReader

    frames: list[bytes] = []
    for name in ("px4_quad_bench_2019-11-20_mavometer.tlog",
                 "ac_quad_2013-10-13_165851_mavlink-log.tlog"):
        reader = TlogReader(LOCAL_DATA / name, decode=None)
        seen: set[int] = set()
        for rec in reader.records():
            if rec[1] in seen and len(frames) % 7:
                continue
            seen.add(rec[1])
            frames.append(reader.frame(rec[7]))
            if len(frames) >= limit:
                break
    return frames


# --- codec ---------------------------------------------------------------------------------

def _codec_setup() -> Callable[[bytes], None]:
    from quadinv_mav.mavlink.codec import Codec, CodecError, frame_length
    from quadinv_mav.mavlink.codec_scan import FrameScanner

    codec = Codec("all")

    def one(data: bytes) -> None:
        f = codec.parse_frame(data)
        if f is not None:
            assert frame_length(data) is not None
            if f.crc_ok and codec.knows(f.msgid):
                try:
                    values = codec.decode(f.msgid, f.payload)
                except CodecError:
                    pass
                else:  # decoded values encode again to the same (zero-trimmed) payload
                    again = codec.pack_payload(f.msgid, values)
                    assert again.rstrip(b"\0") == (f.payload + bytes(len(again))
                                                   )[:len(again)].rstrip(b"\0")
        whole = FrameScanner(codec)
        frames = whole.feed(data) + whole.flush()
        split = FrameScanner(codec)
        cut = data[0] % (len(data) + 1) if data else 0
        parts = split.feed(data[:cut]) + split.feed(data[cut:]) + split.flush()
        assert [tuple(x) for x in parts] == [tuple(x) for x in frames]  # chunking is invisible
        # ... to the bytes skipped (their reasons can split differently at a feed boundary)
        assert sum(split.skipped.values()) == sum(whole.skipped.values())

    return one


def _frame_seeds() -> list[bytes]:
    frames = _tlog_frames()
    return [frames[i] + frames[i + 1] for i in range(0, len(frames) - 1, 2)] + [b"\xfd", b""]


# --- link + telemetry ----------------------------------------------------------------------

def _link_setup() -> Callable[[bytes], None]:
    from quadinv_mav.mavlink.link import MavLink
    from quadinv_mav.offboard.telemetry import TelemetryTracker

    link = MavLink("udpin:127.0.0.1:14999", heartbeat_hz=0)
    tracker = TelemetryTracker(lambda: 0.0)
    link.add_listener(tracker)
    taps: list[bytes] = []
    link.taps.append(lambda _d, frame: taps.append(frame))

    def one(data: bytes) -> None:
        taps.clear()
        link._on_bytes(data)
        assert all(isinstance(t, bytes) for t in taps)
        _use_tracker(tracker)

    return one


def _use_tracker(tracker: Any) -> None:
    """What the flight reads from the tracker after each message."""
    if tracker.has_state:
        tracker.state()
    tracker.tilt_rad()
    assert isinstance(tracker.mode_name, str) and isinstance(tracker.in_offboard, bool)
    assert isinstance(tracker.on_ground, bool)
    tracker.age_s(1.0)


_TRACKED = ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ATTITUDE", "ODOMETRY", "HIGHRES_IMU",
            "HEARTBEAT", "EXTENDED_SYS_STATE", "SYS_STATUS", "BATTERY_STATUS",
            "AUTOPILOT_VERSION", "STATUSTEXT")


def _telemetry_setup() -> Callable[[bytes], None]:
    """Every input is a sequence of (type byte, payload) made into well-framed messages (good
    CRC), so that the tracker sees every field value, NaN and infinities included."""
    from quadinv_mav.mavlink.codec import Codec
    from quadinv_mav.mavlink.link import MavLink
    from quadinv_mav.offboard.telemetry import TelemetryTracker

    codec = Codec("common")
    ids = [codec.msgid(n) for n in _TRACKED]
    sizes = [codec.spec(i).size for i in ids]
    link = MavLink("udpin:127.0.0.1:14999", heartbeat_hz=0)
    box: dict[str, Any] = {}

    def one(data: bytes) -> None:
        tracker = box["t"] = TelemetryTracker(lambda: 0.0, target_sysid=1)
        link._listeners = [tracker]
        p = 0
        while p < len(data):
            k = data[p] % len(ids)
            payload = data[p + 1:p + 1 + sizes[k]]
            p += 1 + sizes[k]
            link._on_bytes(codec.frame(ids[k], payload, sysid=1, compid=1))
            _use_tracker(tracker)

    return one


def _telemetry_seeds() -> list[bytes]:
    from quadinv_mav.mavlink.codec import Codec

    codec = Codec("common")
    out = []
    for f in _tlog_frames():
        fr = codec.parse_frame(f)
        if fr is None or codec.name(fr.msgid) not in _TRACKED:
            continue
        out.append(bytes([_TRACKED.index(codec.name(fr.msgid))]) + fr.payload)
    return [b"".join(out[i:i + 6]) for i in range(0, len(out), 6)] + [
        bytes([0]) + struct.pack("<I6f", 1, math.nan, 0, 0, 0, 0, 0)]


# --- the emulator's inbound datagrams ------------------------------------------------------

class _Transport:
    """Stands in for the UDP socket: counts what the bridge sends."""

    def __init__(self) -> None:
        self.sent = 0

    def sendto(self, data: bytes, addr: Any) -> None:
        assert isinstance(data, bytes) and len(data) <= 65507
        self.sent += 1

    def is_closing(self) -> bool:
        return False

    def get_extra_info(self, name: str) -> Any:
        return ("127.0.0.1", 14580) if name == "sockname" else None


_INBOUND = ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED",
            "SET_POSITION_TARGET_GLOBAL_INT", "SET_ACTUATOR_CONTROL_TARGET", "COMMAND_LONG",
            "COMMAND_INT", "PARAM_SET", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "HEARTBEAT",
            "MANUAL_CONTROL", "TIMESYNC", "PING", "MISSION_REQUEST_LIST", "SYSTEM_TIME")
BRIDGE_REUSE = 32
"""A fresh emulator every this many inputs (one costs about 20 ms to build); a crash is re-run
on a fresh one to tell whether it needs the state the inputs before it left."""


def _sim_setup() -> Callable[[bytes], None]:
    """Byte 0 even: the rest is one raw datagram. Odd: a sequence of (type byte, payload)
    frames with good CRCs (setpoints, commands, parameters) in one datagram."""
    from quadinv_mav.mavlink.codec import Codec
    from sim_bridge.bridge import API_RATES_HZ, SimBridge, SimConfig, _Link

    codec = Codec("common")
    ids = [codec.msgid(n) for n in _INBOUND]
    sizes = [codec.spec(i).size for i in ids]
    cfg = SimConfig.from_vehicle_file("sih_quadx", lockstep=True, api_port=0)
    box: dict[str, Any] = {"n": 0}

    def fresh() -> tuple[Any, Any]:
        bridge = SimBridge(cfg)
        link = _Link(bridge, "api", ("127.0.0.1", 14540), API_RATES_HZ)
        link.transport = _Transport()  # type: ignore[assignment]
        bridge.links.append(link)
        bridge.api = link
        return bridge, link

    def datagram(data: bytes) -> bytes:
        if not data or data[0] % 2 == 0:
            return data[1:]
        frames = []
        p, seq = 1, 0
        while p < len(data):
            k = data[p] % len(ids)
            payload = data[p + 1:p + 1 + sizes[k]]
            p += 1 + sizes[k]
            frames.append(codec.frame(ids[k], payload, seq=seq, sysid=255, compid=190))
            seq += 1
        return b"".join(frames)

    def feed(bridge: Any, link: Any, dgram: bytes) -> None:
        # what _Link.datagram_received does, without its catch-all (a crash must show)
        fp = bridge.fast_path
        if fp is None or not fp.datagram(bridge, link, dgram, ("127.0.0.1", 14540)):
            bridge._on_datagram(link, dgram, ("127.0.0.1", 14540))
        bridge.flush()
        t = bridge.truth
        assert all(math.isfinite(x) for x in (*t.position_ned_m, *t.q_ned_frd))

    def one(data: bytes) -> None:
        if box["n"] % BRIDGE_REUSE == 0:
            box["bridge"], box["link"] = fresh()
        box["n"] += 1
        dgram = datagram(data)
        try:
            feed(box["bridge"], box["link"], dgram)
        except Exception as exc:
            bridge, link = fresh()
            try:
                feed(bridge, link, dgram)
            except Exception:
                raise
            raise AssertionError(f"crash only after earlier inputs (state): {exc!r}") from exc

    return one


def _sim_seeds() -> list[bytes]:
    from quadinv_mav.mavlink.codec import Codec

    codec = Codec("common")
    att = codec.spec(codec.msgid("SET_ATTITUDE_TARGET")).pack(
        (1000, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], 0.1, 0.2, 0.3, 0.5, [0.0, 0.0, 0.0]))
    arm = codec.spec(codec.msgid("COMMAND_LONG")).pack(
        (1, 1, 400, 0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    mode = codec.spec(codec.msgid("COMMAND_LONG")).pack(
        (1, 1, 176, 0, 1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    pset = codec.spec(codec.msgid("PARAM_SET")).pack((1, 1, b"SIM_FI_LOSS", 0.1, 9))
    i = _INBOUND.index
    return [
        b"\x01" + bytes([i("SET_ATTITUDE_TARGET")]) + att,
        b"\x01" + bytes([i("COMMAND_LONG")]) + arm + bytes([i("SET_ATTITUDE_TARGET")]) + att,
        b"\x01" + bytes([i("COMMAND_LONG")]) + mode,
        b"\x01" + bytes([i("PARAM_SET")]) + pset,
        b"\x00" + codec.frame(codec.msgid("SET_ATTITUDE_TARGET"), att, sysid=255, compid=190),
        b"\x00" + b"".join(_tlog_frames(20)),
    ]


# --- logs ----------------------------------------------------------------------------------

def _tlog_setup() -> Callable[[bytes], None]:
    from quadinv_mav.errors import LogFormatError
    from quadinv_mav.logs.export import export, select_msgids
    from quadinv_mav.logs.summary import summarize_tlog
    from quadinv_mav.logs.tlog_reader import LOOKAHEAD, TlogReader
    from quadinv_mav.mavlink.codec import Codec

    path = _TMP / "fuzz.tlog"
    codec = Codec("all")

    def one(data: bytes) -> None:
        reader = TlogReader(data, codec=codec)
        recs = list(reader.records())
        st = reader.stats
        good = sum(_record_len(data, r[7]) for r in recs)
        assert good + st.skipped_bytes() == len(data)  # every byte good or skipped
        path.write_bytes(data)
        chunked = TlogReader(path, codec=codec, chunk_bytes=2 * LOOKAHEAD)
        assert repr(list(chunked.records())) == repr(recs)  # streaming is invisible
        try:
            chunked.check_is_tlog()
        except LogFormatError:
            assert not recs or recs[0][7] >= 1 << 20
        summary = summarize_tlog(TlogReader(data, codec=codec))
        json.dumps(summary)
        out = io.StringIO()
        reader = TlogReader(data, codec=codec)
        export(reader, select_msgids(reader, None, None), "json", out)
        for line in out.getvalue().splitlines():
            json.loads(line)

    return one


def _record_len(data: bytes, off: int) -> int:
    from quadinv_mav.mavlink.codec import frame_length

    return 8 + (frame_length(data, off + 8) or 0)


def _tlog_seeds() -> list[bytes]:
    out = []
    for name in ("px4_quad_bench_2019-11-20_mavometer.tlog",
                 "ac_quad_2013-10-13_165851_mavlink-log.tlog"):
        data = (LOCAL_DATA / name).read_bytes()
        out += [data[i:i + 3000] for i in range(0, 60_000, 20_000)]
    return out


def _ulog_setup() -> Callable[[bytes], None]:
    from quadinv_mav.errors import LogFormatError
    from quadinv_mav.logs.telemetry import telemetry_from_ulog
    from quadinv_mav.logs.ulog import summarize_ulog

    path = _TMP / "fuzz.ulg"

    def one(data: bytes) -> None:
        path.write_bytes(data)
        try:
            summary = summarize_ulog(path)
        except LogFormatError:
            return
        json.dumps(summary)
        assert summary["messages"] == sum(summary["by_type"].values())
        with contextlib.suppress(LogFormatError):
            telemetry_from_ulog(path)

    return one


def _ulog_seeds() -> list[bytes]:
    out = []
    for name in ("px4_sitl_quad_events_pyulog.ulg",
                 "px4_fmuv4pro_quad_appended_multiple_pyulog.ulg"):
        data = (LOCAL_DATA / name).read_bytes()
        out += [data[:6000], data[:12000]]
    return out


# --- missions and commands -----------------------------------------------------------------

def _check_mission(mission: Any) -> None:
    """What ``fly`` does with an accepted mission: its trajectory, sampled."""
    traj = mission.trajectory((0.0, 0.0, -1.0), 0.0)
    d = traj.duration_s
    assert d >= 0.0
    for t in (0.0, d / 2, d):
        ref = traj.reference_at(t)
        assert all(math.isfinite(x) for x in ref.pos_nwu_m), ref


def _mission_toml_setup() -> Callable[[bytes], None]:
    from quadinv_mav.config.spec import ConfigError
    from quadinv_mav.control.mission import load_mission

    path = _TMP / "fuzz_mission.toml"

    def one(data: bytes) -> None:
        path.write_bytes(data)
        try:
            mission = load_mission(path)
        except ConfigError:
            return
        _check_mission(mission)

    return one


def _mission_json_setup() -> Callable[[bytes], None]:
    from quadinv_mav.config.spec import ConfigError
    from quadinv_mav.control.mission import mission_from_mapping
    from quadinv_mav.mqtt.jsonio import PayloadError, decode_json
    from quadinv_mav.mqtt.mission_schema import validate_mission

    def one(data: bytes) -> None:
        try:
            table = validate_mission(decode_json(data))
        except (ConfigError, PayloadError):
            return
        _check_mission(mission_from_mapping({"mission": table}))

    return one


def _mission_seeds(as_json: bool) -> list[bytes]:
    import tomllib

    out = []
    for p in sorted(MISSIONS.glob("*.toml")):
        text = p.read_bytes()
        out.append(json.dumps(tomllib.loads(text.decode())["mission"]).encode() if as_json
                   else text)
    return out


def _command_setup() -> Callable[[bytes], None]:
    from quadinv_mav.mqtt.commands import CommandRejected, parse_command

    def one(data: bytes) -> None:
        try:
            parsed = parse_command(data)
        except CommandRejected as exc:
            assert isinstance(exc.reason, str) and exc.reason
            return
        assert parsed.command is not None

    return one


def _command_seeds() -> list[bytes]:
    import tomllib

    hover = tomllib.loads((MISSIONS / "hover.toml").read_text())["mission"]
    docs = [{"id": "g1", "command": "goto", "position_ned_m": [5, -3, -10], "speed_m_s": 2},
            {"id": 7, "command": "hold"}, {"id": "l", "command": "land"},
            {"command": "abort", "id": "x"},
            {"id": "m1", "command": "mission", "mission": hover}]
    return [json.dumps(d).encode() for d in docs]


TARGETS: dict[str, Target] = {t.name: t for t in (
    Target("codec", _codec_setup, _frame_seeds, 1024),
    Target("link", _link_setup, _frame_seeds, 1024),
    Target("telemetry", _telemetry_setup, _telemetry_seeds, 1024),
    Target("sim_inbound", _sim_setup, _sim_seeds, 1400),
    Target("tlog", _tlog_setup, _tlog_seeds, 8192),
    Target("ulog", _ulog_setup, _ulog_seeds, 16384),
    Target("mission_toml", _mission_toml_setup, lambda: _mission_seeds(False), 4096),
    Target("mission_json", _mission_json_setup, lambda: _mission_seeds(True), 4096),
    Target("mqtt_command", _command_setup, _command_seeds, 4096),
)}


def write_seeds(target: Target, directory: Path) -> Path:
    """The target's seed inputs as files in ``directory`` (a libFuzzer corpus)."""
    directory.mkdir(parents=True, exist_ok=True)
    for i, seed in enumerate(target.seeds()):
        (directory / f"seed-{i:03d}").write_bytes(seed[:target.max_len])
    return directory


def cleanup() -> None:
    for p in _TMP.iterdir():
        p.unlink()
    os.rmdir(_TMP)
