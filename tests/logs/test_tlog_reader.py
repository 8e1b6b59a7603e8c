"""The robust tlog reader: real logs against pymavlink, corrupt logs, fuzzing."""

from __future__ import annotations

import math
import os
import random
from collections import Counter, defaultdict
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
import itertools

from pymavlink import mavutil

from quadinv_mav.errors import LogFormatError
from quadinv_mav.logs.messages import REPLAY_MESSAGES
from quadinv_mav.logs.tlog import TlogWriter
from quadinv_mav.logs.tlog_reader import TlogReader
from quadinv_mav.mavlink.codec import Codec, frame_length

T0 = 1_700_000_000_000_000

# Where pymavlink 2.4.50 (MAVLINK20=1) and this reader differ on the shared logs, and why.
DOCUMENTED_DIFFERENCES = {
    # pymavlink returns BAD_DATA for frames that fail their CRC or cannot be framed; we skip them
    # and account the bytes in stats.skipped instead.
    "BAD_DATA": "skipped and accounted",
    # msgid 300 (PROTOCOL_VERSION) is not in pymavlink's dialects: counted in stats.unknown.
    "UNKNOWN_300": "unknown msgid",
}
# mavometer: after a v2 frame pymavlink over-reads one byte into an 11-byte v1 record and turns
# a valid AUTOPILOT_VERSION into BAD_DATA; we frame each record by its own length.
EXTRA_HERE = {"px4_quad_bench_2019-11-20_mavometer.tlog": {"AUTOPILOT_VERSION": 1}}


def _pymavlink_messages(path: Path) -> list:
    mlog = mavutil.mavlink_connection(str(path), robust_parsing=True)
    out = []
    while (m := mlog.recv_match(blocking=False)) is not None:
        out.append(m)
    return out


def _record_bytes(data: bytes, reader: TlogReader) -> int:
    return sum(8 + (frame_length(data, m.offset + 8) or 0) for m in reader)


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def test_counts_per_type_agree_with_pymavlink_except_where_documented(tlog):
    theirs = Counter(m.get_type() for m in _pymavlink_messages(tlog))
    reader = TlogReader(tlog, decode=None)
    list(reader.records())
    mine = Counter({reader.codec.name(k): v for k, v in reader.stats.by_msgid.items()})
    extra = EXTRA_HERE.get(tlog.name, {})
    for name in set(theirs) | set(mine):
        if name in DOCUMENTED_DIFFERENCES:
            assert mine[name] == 0
            continue
        assert mine[name] == theirs[name] + extra.get(name, 0), name
    assert theirs["UNKNOWN_300"] == reader.stats.unknown[300]


def test_every_byte_is_a_good_record_or_skipped_with_a_reason(tlog):
    reader = TlogReader(tlog)
    data = tlog.read_bytes()
    good = _record_bytes(data, reader)
    assert good + reader.stats.skipped_bytes() == len(data)
    assert reader.stats.messages > 1000
    assert not reader.stats.time_outliers  # real jumps and gaps are not damaged timestamps


def test_decoded_values_are_identical_to_pymavlink_for_every_message(tlog):
    reader = TlogReader(tlog, decode="all")
    mine: dict[tuple, list] = defaultdict(list)
    for m in reader:
        mine[(m.t_us, reader.codec.name(m.msgid), m.sysid, m.compid, m.seq)].append(m.values)
    compared = Counter()
    for pm in _pymavlink_messages(tlog):
        name = pm.get_type()
        if name in DOCUMENTED_DIFFERENCES:
            continue
        key = (round(pm._timestamp * 1e6), name, pm.get_srcSystem(), pm.get_srcComponent(),
               pm.get_seq())
        candidates = mine.get(key)
        assert candidates, key
        values = tuple(getattr(pm, f) for f in pm.get_fieldnames())
        assert any(all(_same(a, b) for a, b in zip(c, values, strict=True)) for c in candidates), (
            name, values)
        compared[name] += 1
    replay_types = set(REPLAY_MESSAGES) & set(compared)
    assert replay_types, "a log without any message the replay uses"


@pytest.mark.shared_data
def test_the_known_oddities_of_the_shared_logs_are_reported(shared_log):
    zero = TlogReader(shared_log("ac411_quad_2021-12-02_132613_zeroblocks_mavlink-logs.tlog"))
    list(zero.records())
    assert zero.stats.skipped == {"zero_fill": 3842 + 889}
    assert [round((a - b) / 1e6) for _, a, b in zero.stats.time_jumps] == [523, 488]
    px4 = TlogReader(shared_log("px4_hexa_2022-06-02_drone_scripts.tlog"), decode=None)
    list(px4.records())
    assert px4.stats.bad_crc_by_msgid == {109: 475}  # SiK RADIO_STATUS with len 8
    assert px4.stats.skipped["bad_crc"] == 475 * (8 + 10 + 8 + 2)
    assert any(b - a > 600e6 for a, b in px4.stats.gaps)  # the 672 s logging gap
    signed = TlogReader(shared_log("ac401_quad_2020-03-06_quadcopter-dyn.tlog"), decode=None)
    list(signed.records())
    assert signed.stats.signed == 1 and signed.stats.v2 == 1 and not signed.stats.skipped
    mixed = TlogReader(shared_log("px4_quad_bench_2019-11-20_mavometer.tlog"), decode=None)
    list(mixed.records())
    assert (mixed.stats.v1, mixed.stats.v2) == (81, 2034)
    assert mixed.stats.by_msgid[340] == 74  # UTM_GLOBAL_POSITION, v2-only, not UNKNOWN


# --- synthetic corruption ---------------------------------------------------------------------

def _clean_log(tmp_path: Path, n: int = 50) -> tuple[Path, list[bytes]]:
    codec = Codec("common")
    path = tmp_path / "clean.tlog"
    frames = []
    with TlogWriter(path) as log:
        for i in range(n):
            if i % 5 == 0:
                f = codec.encode(0, (2, 12, 129, 6 << 16, 4, 3), seq=i, mavlink1=True)
            else:
                f = codec.encode(30, (i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0), seq=i)
            frames.append(f)
            log.write(f, T0 + i * 10_000)
    return path, frames


def test_mixed_v1_v2_with_every_kind_of_damage_is_read_and_accounted(tmp_path):
    path, frames = _clean_log(tmp_path)
    data = bytearray(path.read_bytes())
    rec = [8 + len(f) for f in frames]
    offs = [sum(rec[:i]) for i in range(len(rec))]
    data[offs[3] + 8 + 12] ^= 0xFF  # bad CRC in record 3
    signed_frame = bytearray(frames[7])
    signed_frame[2] |= 1  # mark record 7 signed, then add a 13-byte signature after its CRC
    codec = Codec("common")
    body = bytes(signed_frame[:-2])
    from quadinv_mav.mavlink.codec import crc_x25
    crc = crc_x25(bytes([codec.crc_extras[30]]), crc_x25(body[1:]))
    signed_rec = data[offs[7]:offs[7] + 8] + body + crc.to_bytes(2, "little") + bytes(range(13))
    unknown = (T0 + 75_000).to_bytes(8, "big") + bytes(
        [0xFD, 2, 0, 0, 0, 1, 1, 0x2C, 0x01, 0x00, 9, 9, 0x12, 0x34])
    backwards = (T0 - 5_000_000).to_bytes(8, "big") + frames[8]
    out = (bytes(data[:offs[7]]) + signed_rec + unknown + bytes(data[offs[8]:offs[20]])
           + b"\x00" * 500 + b"garbage!" + backwards + bytes(data[offs[20]:]) + frames[0][:5])
    reader = TlogReader(out, dialect="common")
    msgs = list(reader)
    s = reader.stats
    assert s.bad_crc_by_msgid == {30: 1}
    assert s.skipped == {"bad_crc": rec[3], "unknown_msgid": len(unknown),
                         "zero_fill": 500 + 8, "truncated": 5}
    assert s.unknown == {300: 1} and s.signed == 1
    assert len(msgs) == 50 - 1 + 1 and s.v1 == 10
    # the one record stamped 5 s back, between records at their own times, is a damaged
    # timestamp: it takes its predecessor's time (a real jump back that lasts: next test)
    assert s.time_outliers == [(out.index(backwards), T0 - 5_000_000)]
    assert s.time_backwards == 0 and not s.time_jumps and not s.gaps
    assert s.t_min_us == T0 and s.t_max_us == T0 + 49 * 10_000
    assert _record_bytes(out, reader) + s.skipped_bytes() == len(out)


def test_damaged_timestamps_are_replaced_and_listed_not_stretching_the_log(tmp_path):
    path, frames = _clean_log(tmp_path)
    clean = TlogReader(path, dialect="common")
    times = [m.t_us for m in clean]
    data = bytearray(path.read_bytes())
    offs = [sum(8 + len(f) for f in frames[:i]) for i in range(len(frames))]
    data[offs[10]] ^= 0x40  # bit 62 of record 10's time: 146 000 years later
    data[offs[20] + 4] ^= 0x08  # bit 27 of record 20 (+134 s) ...
    data[offs[21] + 3] ^= 0x01  # ... and bit 32 of record 21 (+72 min): a run of two
    data[offs[30] + 7] ^= 0x08  # bit 3 (8 us): not an outlier, a recorded time
    reader = TlogReader(bytes(data), dialect="common")
    msgs = list(reader)
    s = reader.stats
    assert len(msgs) == 50 and not s.skipped
    assert s.time_outliers == [(offs[i], int.from_bytes(data[offs[i]:offs[i] + 8], "big"))
                               for i in (10, 20, 21)]
    # an outlier takes the previous record's time (link id kept); nothing else moves
    expected = list(times)
    expected[10], expected[20], expected[21] = times[9], times[19], times[19]
    expected[30] ^= 8
    assert [m.t_us for m in msgs] == expected
    assert (s.t_min_us, s.t_max_us) == (times[0], times[-1])
    assert not s.gaps and not s.time_jumps and s.time_backwards == 0


def test_a_damaged_first_timestamp_takes_the_next_records_time(tmp_path):
    path, _frames = _clean_log(tmp_path)
    times = [m.t_us for m in TlogReader(path, dialect="common")]
    data = bytearray(path.read_bytes())
    data[1] ^= 0x04  # bit 50 of the first record's time: 36 years later
    reader = TlogReader(bytes(data), dialect="common")
    got = [m.t_us for m in reader]
    s = reader.stats
    assert s.time_outliers == [(0, times[0] ^ (1 << 50))]
    assert got == [times[1], *times[1:]] and (s.t_min_us, s.t_max_us) == (times[1], times[-1])
    assert not s.gaps and not s.time_jumps and s.time_backwards == 0
    # a first record a few seconds before the rest is a real gap, not damage
    late = bytearray(path.read_bytes())
    late[0:8] = (times[0] - 5_000_000).to_bytes(8, "big")
    reader = TlogReader(bytes(late), dialect="common")
    first, *_ = (m.t_us for m in reader)  # the whole log is read: stats are complete
    assert first == times[0] - 5_000_000 and not reader.stats.time_outliers


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 49), st.integers(20, 63))
def test_one_flipped_timestamp_bit_never_moves_the_time_span(record, bit):
    codec = Codec("common")
    stamps = [T0 + 10_000 * i for i in range(50)]
    frames = [codec.encode(30, (i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0), seq=i) for i in range(50)]
    edge = record in (0, 49)  # no neighbour on one side: only > 3 days is damage there
    if edge and bit < 38:
        bit += 18
    data = b"".join((t ^ (1 << bit) if i == record else t).to_bytes(8, "big") + f
                    for i, (t, f) in enumerate(zip(stamps, frames, strict=True)))
    reader = TlogReader(data, dialect="common")
    assert len(list(reader.records())) == 50
    s = reader.stats
    assert [off for off, _ in s.time_outliers] == [record * (8 + len(frames[0]))]
    assert (s.t_min_us, s.t_max_us) == (stamps[0] if record else stamps[1],
                                        stamps[-1] if record < 49 else stamps[-2])
    assert not s.gaps and not s.time_jumps


def test_a_real_jump_back_or_gap_is_not_taken_for_a_damaged_timestamp(tmp_path):
    codec = Codec("common")
    path = tmp_path / "jumps.tlog"
    stamps = [T0 + 10_000 * i for i in range(10)] + [T0 - 500_000_000 + 10_000 * i
                                                      for i in range(10)]
    stamps += [stamps[-1] + 600_000_000 + 10_000 * i for i in range(10)]
    with TlogWriter(path) as log:
        for i, t in enumerate(stamps):
            log.write(codec.encode(30, (i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0), seq=i), t)
    reader = TlogReader(path, dialect="common")
    assert [m.t_us for m in reader] == stamps
    s = reader.stats
    assert not s.time_outliers and s.time_backwards == 1
    rec = path.stat().st_size // 30  # records of equal length
    assert s.time_jumps == [(10 * rec, stamps[9], stamps[10])]
    assert s.gaps == [(stamps[19], stamps[20])]


def test_an_unreadable_file_is_one_clear_error(tmp_path):
    with pytest.raises(LogFormatError, match="cannot read tlog"):
        TlogReader(tmp_path / "missing.tlog")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=3000))
def test_random_bytes_never_crash_and_are_accounted(noise):
    reader = TlogReader(noise, dialect="common")
    n = _record_bytes(noise, reader)
    assert n + reader.stats.skipped_bytes() == len(noise)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.integers(0, 2**32 - 1), st.sampled_from(["flip", "zero", "cut", "insert", "dup"]))
def test_mutated_real_log_never_crashes_and_keeps_most_messages(shared_log, seed, how):
    data = bytearray(shared_log("px4_quad_bench_2019-11-20_mavometer.tlog").read_bytes())
    rng = random.Random(seed)
    for _ in range(5):
        i = rng.randrange(len(data))
        k = rng.randint(1, 300)
        if how == "flip":
            data[i] ^= 1 << rng.randrange(8)
        elif how == "zero":
            data[i:i + k] = bytes(len(data[i:i + k]))
        elif how == "cut":
            del data[i:i + k]
        elif how == "insert":
            data[i:i] = rng.randbytes(k)
        else:
            data[i:i] = data[i:i + k]
    reader = TlogReader(bytes(data))
    good = _record_bytes(bytes(data), reader)
    assert good + reader.stats.skipped_bytes() == len(data)
    assert reader.stats.messages >= 2115 - 5 * 12


def test_resync_works_on_a_log_with_boot_relative_timestamps(tmp_path):
    codec = Codec("common")
    path = tmp_path / "boot.tlog"
    with TlogWriter(path) as log:
        for i in range(20):
            log.write(codec.encode(30, (i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0), seq=i), 4 * i * 1000)
    data = path.read_bytes()
    rec = len(data) // 20
    damaged = data[:5 * rec] + b"\x01\xfd\x07" * 30 + data[5 * rec:]
    reader = TlogReader(damaged, dialect="common")
    assert len(list(reader)) == 20 and reader.stats.skipped == {"garbage": 90}
    st = reader.stats  # a first record stamped 0 starts the time span like any other
    assert (st.t_first_us, st.t_min_us, st.t_max_us, st.t_last_us) == (0, 0, 76_000, 76_000)


def test_progress_is_reported_up_to_the_whole_file(shared_log):
    calls: list[tuple[int, int]] = []
    path = shared_log("ac_quad_2013-10-13_165851_mavlink-log.tlog")
    reader = TlogReader(path, decode=None, progress=lambda done, total: calls.append((done, total)))
    list(reader.records())
    size = path.stat().st_size
    assert len(calls) >= 2 and calls[-1] == (size, size)
    assert all(a < b for (a, _), (b, _) in itertools.pairwise(calls))


def test_pymavlinks_v1_dialect_trap_is_documented_and_avoided_here(shared_log):
    """Without MAVLINK20, pymavlink keeps the v1 dialect when the first frame is v1 and turns
    the later v2-only UTM_GLOBAL_POSITION (340) into UNKNOWN_340 (docs/LOGS.md); we do not."""
    import json
    import subprocess
    import sys

    path = shared_log("px4_quad_bench_2019-11-20_mavometer.tlog")
    script = (
        "import collections, json, sys\n"
        "from pymavlink import mavutil\n"
        "m = mavutil.mavlink_connection(sys.argv[1], robust_parsing=True)\n"
        "c = collections.Counter()\n"
        "while (x := m.recv_match(blocking=False)) is not None:\n"
        "    c[x.get_type()] += 1\n"
        "print(json.dumps(c))\n")
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    out = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True,
                         text=True, env=env, timeout=60, check=True).stdout
    theirs = json.loads(out)
    assert theirs.get("UNKNOWN_340") == 74 and "UTM_GLOBAL_POSITION" not in theirs
    reader = TlogReader(path, decode=None)
    list(reader.records())
    assert reader.stats.by_msgid[340] == 74 and 340 not in reader.stats.unknown
