"""The fast codec against pymavlink, both ways, on every message of the dialects."""

from __future__ import annotations

import math
import os
import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import all as pm_all
from pymavlink.dialects.v20 import common as pm_common

from quadinv_mav.mavlink.codec import Codec, CodecError
from quadinv_mav.mavlink.codec_scan import FrameScanner

HOT = ("ODOMETRY", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU", "SYSTEM_TIME",
       "SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET", "HEARTBEAT", "ATTITUDE",
       "STATUSTEXT", "COMMAND_LONG", "PARAM_VALUE")


def _pm_parser(module):
    mav = module.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True
    return mav


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _pm_values(msg):
    return tuple(getattr(msg, name) for name in msg.get_fieldnames())


@pytest.mark.parametrize("dialect,module", [("common", pm_common), ("all", pm_all)])
def test_decode_matches_pymavlink_on_random_payloads_of_every_message(dialect, module):
    codec = Codec(dialect)
    rng = random.Random(5)
    mav = _pm_parser(module)
    checked = 0
    for msgid, cls in module.mavlink_map.items():
        size = struct.calcsize(cls.unpacker.format)
        for trim in (size, rng.randint(1, size)):  # full and zero-trimmed/short payloads
            payload = bytes(rng.getrandbits(8) for _ in range(trim))
            frame = codec.frame(msgid, payload, seq=3, sysid=7, compid=9)
            msg = mav.parse_char(frame)
            assert msg is not None and msg.get_type() == cls.msgname, cls.msgname
            mine = codec.decode(msgid, frame[10:-2])
            theirs = _pm_values(msg)
            assert codec.fieldnames(msgid) == tuple(msg.get_fieldnames())
            assert all(_same(a, b) for a, b in zip(mine, theirs, strict=True)), cls.msgname
            checked += 1
    assert checked == 2 * len(module.mavlink_map)


def _nice_values(codec: Codec, msgid: int, rng: random.Random) -> tuple:
    """Decoded random payload with NaNs and non-ASCII text replaced (so that both round-trip)."""
    spec = codec.spec(msgid)
    values = list(codec.decode(msgid, bytes(rng.getrandbits(8) for _ in range(spec.size))))
    for i, v in enumerate(values):
        if isinstance(v, float) and not math.isfinite(v):
            values[i] = 1.5
        elif isinstance(v, list):
            values[i] = [1.5 if isinstance(x, float) and not math.isfinite(x) else x for x in v]
        elif isinstance(v, str):
            # TEST_TYPES.c is a single char (struct "c"): exactly one byte
            keep = 1 if (spec.name, spec.fieldnames[i]) == ("TEST_TYPES", "c") else 5
            values[i] = ("".join(c for c in v if c.isalnum()) or "x")[:keep]
    return tuple(values)


@pytest.mark.parametrize("dialect,module", [("common", pm_common), ("all", pm_all)])
def test_encode_is_byte_identical_to_pymavlink_for_every_message(dialect, module):
    codec = Codec(dialect)
    rng = random.Random(11)
    mav = module.MAVLink(None, srcSystem=42, srcComponent=190)
    for msgid, cls in module.mavlink_map.items():
        values = _nice_values(codec, msgid, rng)
        args = [v.encode() if isinstance(v, str) else v for v in values]
        mav.seq = 17
        theirs = cls(*args).pack(mav)
        mine = codec.encode(msgid, values, seq=17, sysid=42, compid=190)
        assert mine == theirs, cls.msgname


@pytest.mark.parametrize("name", HOT)
def test_hot_messages_round_trip_through_pymavlink_parser(name):
    codec = Codec("common")
    msgid = codec.msgid(name)
    rng = random.Random(msgid)
    values = _nice_values(codec, msgid, rng)
    mav = _pm_parser(pm_common)
    msg = mav.parse_char(codec.encode(msgid, values, seq=200, sysid=1, compid=1))
    assert msg.get_type() == name
    assert (msg.get_seq(), msg.get_srcSystem(), msg.get_srcComponent()) == (200, 1, 1)
    assert all(_same(a, b) for a, b in zip(values, _pm_values(msg), strict=True))


def test_mavlink1_frame_is_what_pymavlink_force_mavlink1_sends():
    codec = Codec("common")
    mav = pm_common.MAVLink(None, srcSystem=1, srcComponent=1)
    theirs = pm_common.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3).pack(
        mav, force_mavlink1=True)
    mine = codec.encode(0, (2, 12, 129, 6 << 16, 4, 3), mavlink1=True)
    assert mine == theirs and mine[0] == 0xFE
    frame = codec.parse_frame(mine)
    assert frame is not None and frame.version == 1 and frame.crc_ok
    assert codec.decode(0, frame.payload) == (2, 12, 129, 6 << 16, 4, 3)


def test_payload_trailing_zeros_are_trimmed_but_one_byte_is_kept():
    codec = Codec("common")
    frame = codec.encode(2, (0, 0))  # SYSTEM_TIME all zero
    assert frame[1] == 1 and len(frame) == 10 + 1 + 2
    assert codec.decode(2, codec.parse_frame(frame).payload) == (0, 0)


def test_char_fields_decode_to_str_cut_at_first_nul():
    codec = Codec("common")
    payload = codec.pack_payload(253, (6, "abc", 0, 0))
    assert codec.decode(253, payload[:1] + b"ab\x00zz" + payload[6:]) == (6, "ab", 0, 0)


def test_field_lookup_by_name():
    codec = Codec("common")
    assert codec.msgid("odometry") == 331 and codec.name(331) == "ODOMETRY"
    assert codec.fieldnames(331)[codec.field_index(331, "q")] == "q"
    assert codec.decode_dict(2, codec.pack_payload(2, (5, 7))) == {
        "time_unix_usec": 5, "time_boot_ms": 7}


def test_bad_use_raises_codec_errors_naming_the_problem():
    codec = Codec("common")
    with pytest.raises(CodecError, match="SET_ATTITUDE_TARGET takes 9 values"):
        codec.encode(82, (1, 2, 3) + (0,) * 7)
    with pytest.raises(CodecError, match="not in dialect"):
        codec.encode(60000, ())
    with pytest.raises(CodecError, match="has no field 'nope'"):
        codec.field_index(0, "nope")
    with pytest.raises(CodecError, match="unknown MAVLink dialect"):
        Codec("px5")
    with pytest.raises(CodecError, match="does not exist in MAVLink 1"):
        codec.encode(331, _nice_values(codec, 331, random.Random(1)), mavlink1=True)


def test_parse_frame_flags_a_corrupted_crc():
    codec = Codec("common")
    good = codec.encode(30, (1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    bad = good[:12] + bytes([good[12] ^ 0xFF]) + good[13:]
    assert codec.parse_frame(good).crc_ok is True
    assert codec.parse_frame(bad).crc_ok is False
    assert codec.parse_frame(good[:-1]) is None


# --- the stream scanner ----------------------------------------------------------------------

def _frames(codec: Codec, n: int) -> list[bytes]:
    return [codec.encode(30, (i, 0.1 * i, 0.2, 0.3, 0.0, 0.0, 0.0), seq=i) for i in range(n)]


def test_scanner_resynchronises_on_garbage_and_counts_it_by_reason():
    codec = Codec("common")
    frames = _frames(codec, 4)
    bad = bytearray(frames[2])
    bad[14] ^= 0x55
    stream = b"\x01\x02\x03" + frames[0] + frames[1] + bytes(bad) + frames[3] + b"\x00" * 5
    scanner = FrameScanner(codec)
    got = scanner.feed(stream)
    assert [f.seq for f in got] == [0, 1, 3]
    assert scanner.skipped == {"garbage": 3 + 5, "bad_crc": len(bad)}


def test_scanner_joins_frames_split_across_feeds():
    codec = Codec("common")
    stream = b"".join(_frames(codec, 10))
    scanner = FrameScanner(codec)
    got = []
    for i in range(0, len(stream), 7):
        got += scanner.feed(stream[i:i + 7])
    assert [f.seq for f in got] == list(range(10)) and not scanner.skipped


def test_scanner_skips_a_well_formed_frame_of_an_unknown_message():
    codec = Codec("common")
    frames = _frames(codec, 2)
    unknown = bytes([0xFD, 2, 0, 0, 0, 1, 1, 0x2C, 0x01, 0x00, 9, 9, 0x12, 0x34])  # msgid 300
    scanner = FrameScanner(codec)
    got = scanner.feed(frames[0] + unknown + frames[1])
    assert len(got) == 2
    assert scanner.skipped == {"unknown_msgid": len(unknown)} and scanner.unknown == {300: 1}


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600), st.integers(0, 50))
def test_scanner_never_raises_and_accounts_every_byte(noise, cut):
    codec = Codec("common")
    frames = _frames(codec, 3)
    stream = noise[:cut] + frames[0] + noise[cut:] + frames[1] + frames[2]
    scanner = FrameScanner(codec)
    got = scanner.feed(stream) + scanner.flush()
    good = sum(len(codec.encode(f.msgid, codec.decode(f.msgid, f.payload), seq=f.seq))
               for f in got)
    assert good + sum(scanner.skipped.values()) == len(stream)
    assert [f.seq for f in got][-2:] == [1, 2]


def test_scanner_returns_signed_frames_with_their_flag_and_v1_frames():
    codec = Codec("common")
    v2 = bytearray(codec.encode(30, (7, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0), seq=1))
    v2[2] |= 1  # signed: the CRC covers the header with the flag, then 13 signature bytes
    from quadinv_mav.mavlink.codec import crc_x25
    body = bytes(v2[:-2])
    crc = crc_x25(bytes([codec.crc_extras[30]]), crc_x25(body[1:]))
    signed = body + crc.to_bytes(2, "little") + bytes(range(13))
    v1 = codec.encode(0, (2, 12, 129, 0, 4, 3), seq=2, mavlink1=True)
    scanner = FrameScanner(codec)
    got = scanner.feed(signed + v1)
    assert [(f.msgid, f.version, f.signed, f.seq) for f in got] == [(30, 2, True, 1),
                                                                   (0, 1, False, 2)]
    assert codec.decode(30, got[0].payload)[0] == 7 and not scanner.skipped
