"""The streaming readers give exactly what reading the whole file gave: the tlog reader in
chunks of any size against the same bytes in memory, the ULog summary's counting pyulog and its
zero-run skip against pyulog's own full parse, the streamed ULog tail walk against the walk over
the bytes."""

from __future__ import annotations

import dataclasses
import io
import random
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import quadinv_mav.logs.ulog as ulog_mod
from quadinv_mav.errors import LogFormatError
from quadinv_mav.logs.tlog_reader import LOOKAHEAD, TlogReader
from quadinv_mav.logs.ulog import open_ulog, summarize_ulog, truncated_tail
from tests.logs.conftest import LOCAL_DATA


def _read(source: Path | bytes, **kw: int) -> tuple[str, str]:
    """Every record and the stats, as text (NaN payload values compare equal that way)."""
    reader = TlogReader(source, **kw)
    return repr(list(reader.records())), repr(dataclasses.asdict(reader.stats))


@pytest.mark.parametrize("chunk", [2 * LOOKAHEAD, 5003, 1 << 16])
def test_a_tlog_read_in_chunks_equals_the_whole_file_in_memory(tlog, chunk):
    assert _read(tlog, chunk_bytes=chunk) == _read(tlog.read_bytes())


def _mutate(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    for _ in range(rng.randrange(1, 40)):
        j = rng.randrange(len(out) + 1)
        k = rng.randrange(5)
        if k == 0 and out:
            out[min(j, len(out) - 1)] ^= 1 << rng.randrange(8)
        elif k == 1:
            out[j:j] = rng.randbytes(rng.randrange(1, 9000))
        elif k == 2:
            out[j:j] = bytes(rng.randrange(1, 9000))  # zero fill, longer than a chunk
        elif k == 3:
            out[j:j] = bytes([rng.choice((0xFD, 0xFE))]) * rng.randrange(1, 5000)
        else:
            del out[j:j + rng.randrange(1, 3000)]
    return bytes(out)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), chunk=st.integers(2 * LOOKAHEAD, 3 * LOOKAHEAD))
def test_a_damaged_tlog_read_in_chunks_equals_the_whole_file(tmp_path, seed, chunk):
    src = (LOCAL_DATA / "px4_quad_bench_2019-11-20_mavometer.tlog").read_bytes()
    rng = random.Random(seed)
    data = _mutate(src[:rng.randrange(1, len(src))], rng)
    path = tmp_path / "damaged.tlog"
    path.write_bytes(data)
    assert _read(path, chunk_bytes=chunk) == _read(data)


def test_a_tlog_probe_finds_the_first_record_and_refuses_what_is_no_tlog(tmp_path):
    src = (LOCAL_DATA / "px4_quad_bench_2019-11-20_mavometer.tlog").read_bytes()
    first = TlogReader(src)
    assert first.first_record_offset() == 0
    first.check_is_tlog()
    assert first.stats.messages == 0  # the probe leaves the reader as it was
    late = tmp_path / "late.tlog"
    late.write_bytes(bytes(range(256)) * 1000 + src)  # 256 kB of garbage first
    assert TlogReader(late, chunk_bytes=8192).first_record_offset() == 256_000
    assert TlogReader(late).first_record_offset(limit=100_000) is None
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(bytes(range(256)) * 8000)
    with pytest.raises(LogFormatError, match=r"is not a tlog: no MAVLink record .* first 1 MiB"):
        TlogReader(junk).check_is_tlog()
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    TlogReader(empty).check_is_tlog()  # an empty log is a log


def test_the_counting_ulog_counts_what_a_full_pyulog_parse_holds(ulog):
    from pyulog import ULog

    full = ULog(str(ulog))
    counting = open_ulog(ulog, topics=["vehicle_status"], count_others=True)
    expect = [(d.name, d.multi_id, len(d.data["timestamp"]), int(d.data["timestamp"][0]),
               int(d.data["timestamp"][-1])) for d in full.data_list]
    assert counting.counted == expect
    assert [d.name for d in counting.data_list] == ["vehicle_status"]
    assert counting.last_timestamp == full.last_timestamp
    assert counting.file_corruption == full.file_corruption


def _with_zeros(src: bytes, at: int, n: int) -> bytes:
    return src[:at] + bytes(n) + src[at:]


@pytest.mark.parametrize("where", ["end", "middle", "header"])
def test_skipping_a_zero_run_leaves_pyulogs_result_as_it_was(tmp_path, where):
    """pyulog steps through zeros one byte at a time; the skip lands where it would."""
    from pyulog import ULog

    src = (LOCAL_DATA / "px4_sitl_quad_events_pyulog.ulg").read_bytes()
    at = {"end": len(src), "middle": len(src) // 2 + 1, "header": 1500}[where]
    for n in (1, 2, 3, 4, 7, 4096 + 5):
        path = tmp_path / f"z{n}.ulg"
        path.write_bytes(_with_zeros(src, at, n))
        plain = ULog(str(path))
        ours = open_ulog(path)
        assert [(d.name, d.multi_id, len(d.data["timestamp"])) for d in ours.data_list] == [
            (d.name, d.multi_id, len(d.data["timestamp"])) for d in plain.data_list]
        for a, b in zip(ours.data_list, plain.data_list, strict=True):
            assert all(a.data[k].tobytes() == b.data[k].tobytes() for k in b.data)
        assert (ours.file_corruption, ours.last_timestamp, len(ours.dropouts)) == (
            plain.file_corruption, plain.last_timestamp, len(plain.dropouts))


def _tail_in_memory(data: bytes, appended: list[int]) -> int:
    """The walk as it was, over the whole file in memory."""
    n, p = len(data), 16
    for seg_end in [*sorted(o for o in appended if 16 < o < n), n]:
        while n - p >= 3 and p + 3 + (data[p] | data[p + 1] << 8) <= seg_end:
            p += 3 + (data[p] | data[p + 1] << 8)
        if seg_end < n:
            p = seg_end
    return max(n - p, 0)


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=400) | st.lists(st.sampled_from([0, 0, 0, 1, 3, 255]),
                                               max_size=400).map(bytes),
       appended=st.lists(st.integers(0, 420), max_size=3), chunk=st.sampled_from([7, 64, 1 << 20]))
def test_the_streamed_ulog_tail_walk_equals_the_walk_in_memory(data, appended, chunk):
    old = ulog_mod._TAIL_CHUNK
    ulog_mod._TAIL_CHUNK, ulog_mod._ZEROS = chunk, bytes(chunk)
    try:
        assert truncated_tail(io.BytesIO(data), appended) == _tail_in_memory(data, appended)
    finally:
        ulog_mod._TAIL_CHUNK, ulog_mod._ZEROS = old, bytes(old)


def test_a_ulog_summary_is_the_same_with_a_zero_block_of_66_mib(tmp_path):
    """pyulog and the tail walk cross 66 MiB of zeros (an hour before the skip) as 4 kB."""
    src = (LOCAL_DATA / "px4_sitl_quad_events_pyulog.ulg").read_bytes()
    small = tmp_path / "small.ulg"
    small.write_bytes(_with_zeros(src, len(src) // 2 + 1, 4099))
    big = tmp_path / "big.ulg"
    big.write_bytes(_with_zeros(src, len(src) // 2 + 1, 4099 + 3 * (22 << 20)))  # same framing
    a, b = summarize_ulog(small), summarize_ulog(big)
    for s in (a, b):
        s.pop("file"), s.pop("bytes")
    assert a == b and a["skipped"] == {"corrupt": 1} and a["messages"] > 28_000
