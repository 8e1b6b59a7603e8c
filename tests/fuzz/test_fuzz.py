"""Every fuzz target (tests/fuzz/targets.py) for a bounded number of inputs with fixed seeds,
and the inputs the fuzzer found that crashed or hung the code, each a regression test.

With atheris installed (the test extras, where its wheel exists) each target runs
coverage-guided through ``tools/fuzz TARGET N --seed S`` in a child process (libFuzzer ends its
process); without it, Hypothesis draws the inputs (random bytes and mutated seeds,
derandomized like the rest of the suite). Millions of inputs: ``tools/fuzz TARGET N``
(docs/FUZZING.md).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.fuzz.targets import REPO, TARGETS

HAVE_ATHERIS = importlib.util.find_spec("atheris") is not None
REGRESSIONS = Path(__file__).parent / "regressions"
INPUTS = {"sim_inbound": 1000, "tlog": 1000, "ulog": 800}
"""Inputs per target in CI (the slow ones fewer); the others 2000."""
SEED = 1


@pytest.mark.skipif(not HAVE_ATHERIS, reason="atheris not installed: the Hypothesis run covers")
@pytest.mark.parametrize("name", sorted(TARGETS))
def test_fuzz_target_finds_no_crash_and_no_hang(name):
    n = INPUTS.get(name, 2000)
    artifacts = REPO / "fuzz-artifacts" / name
    proc = subprocess.run([sys.executable, str(REPO / "tools" / "fuzz"), name, str(n),
                           "--seed", str(SEED), "--artifacts", str(artifacts)],
                          capture_output=True, text=True, cwd=REPO, env=dict(os.environ))
    figures = json.loads(proc.stdout.strip().splitlines()[-1])
    assert (figures["crashes"], figures["hangs"]) == (0, 0), proc.stderr[-4000:]
    assert figures["inputs"] == n and proc.returncode == 0


@pytest.mark.skipif(HAVE_ATHERIS, reason="atheris installed: the coverage-guided run covers")
@pytest.mark.parametrize("name", sorted(TARGETS))
def test_fuzz_target_with_hypothesis_finds_no_crash(name):
    target = TARGETS[name]
    one = target.setup()
    seeds = [s[:target.max_len] for s in target.seeds()]

    @settings(max_examples=INPUTS.get(name, 2000) // 10, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.binary(max_size=target.max_len) | st.sampled_from(seeds))
    def run(data: bytes) -> None:
        one(data)

    run()


def test_every_target_has_seeds_from_real_data():
    for target in TARGETS.values():
        seeds = target.seeds()
        assert len(seeds) >= 3 and any(len(s) > 50 for s in seeds), target.name


# --- what the fuzzer found -----------------------------------------------------------------

def test_a_ulog_whose_definitions_end_in_a_cut_message_is_summarised_not_looped_for_ever():
    """465 bytes (found by the ulog target): the definitions end in a message whose claimed
    size runs past the end; pyulog 1.3.0 seeks back by that size and reads it again for ever
    (main hung on it). Run in a child with a generous guard, so that a regression fails."""
    path = REGRESSIONS / "ulog_definitions_cut_by_the_end.ulg"
    proc = subprocess.run([sys.executable, "-m", "quadinv_mav.cli.main", "replay", str(path),
                           "--json"], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s["messages"] == 0 and s["skipped"] == {"truncated": 221, "corrupt": 1}
    assert s["vehicles"][0]["hardware"] == "PX4_SITL"


def test_a_ulog_whose_release_info_is_not_an_integer_is_summarised():
    """Found by the ulog target: ``ver_sw_release`` logged as char[4] made ``int()`` raise."""
    from quadinv_mav.logs.ulog import summarize_ulog

    s = summarize_ulog(REGRESSIONS / "ulog_release_info_not_an_integer.ulg")
    assert s["vehicles"][0]["firmware"] == repr(b"\x00\x00\x0f\x01")
    json.dumps(s)


def test_the_stream_scanner_finds_the_same_frames_whatever_the_feed_boundaries():
    """Found by the codec target: a frame of a message the dialect lacks that ended exactly at
    the end of a feed was taken as well-framed and skipped whole, and with it the start of a
    good SYSTEM_TIME frame inside it; fed at once the frame was found."""
    from quadinv_mav.mavlink.codec import Codec
    from quadinv_mav.mavlink.codec_scan import FrameScanner

    data = (REGRESSIONS / "scanner_unknown_frame_at_a_feed_boundary.bin").read_bytes()
    codec = Codec("all")
    whole = FrameScanner(codec)
    frames = whole.feed(data) + whole.flush()
    assert [(f.msgid, len(f.payload)) for f in frames] == [(2, 10)]
    for cut in range(len(data) + 1):
        split = FrameScanner(codec)
        parts = split.feed(data[:cut]) + split.feed(data[cut:]) + split.flush()
        assert [tuple(f) for f in parts] == [tuple(f) for f in frames], cut
        assert sum(split.skipped.values()) == sum(whole.skipped.values()) == len(data) - 22


def test_a_tlog_ending_in_a_v2_magic_16_to_19_bytes_before_its_end_is_read():
    """Found by the tlog target (main's ``replay`` too): resynchronising onto a candidate
    record 16-19 bytes before the end read its MAVLink 2 msgid past the end (IndexError)."""
    from quadinv_mav.logs.tlog_reader import TlogReader

    found = (REGRESSIONS / "tlog_v2_magic_17_bytes_before_the_end.tlog").read_bytes()
    reader = TlogReader(found)
    assert len(list(reader.records())) == 60 == reader.stats.messages
    good = (REPO / "tests" / "data" / "px4_quad_bench_2019-11-20_mavometer.tlog").read_bytes()
    head = good[:2000]
    stamp = good[:8]  # a plausible record time, so that the candidate is looked at
    for tail in range(8, 12):
        data = head + b"\x00" + stamp + b"\xfd" + bytes(tail - 1)
        reader = TlogReader(data)
        recs = list(reader.records())
        frames = sum(8 + len(reader.frame(r[7])) for r in recs)  # the window is the bytes
        assert frames + reader.stats.skipped_bytes() == len(data) and len(recs) > 10


def test_a_ulog_whose_text_info_is_logged_as_bytes_prints_as_json():
    """Found by the ulog target: ``ver_sw`` logged as uint8_t[40] reached the summary as bytes
    and ``replay --json`` died in json.dumps."""
    path = REGRESSIONS / "ulog_git_info_as_bytes.ulg"
    proc = subprocess.run([sys.executable, "-m", "quadinv_mav.cli.main", "replay", str(path),
                           "--json"], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr
    v = json.loads(proc.stdout)["vehicles"][0]
    assert v["git"] == "cb09dde606861b90e38b1682eebd3fd91be17ab7"


def test_a_mission_file_that_is_not_utf8_is_one_config_error(tmp_path):
    """Found by the mission_toml target: tomllib decodes the whole file first, and its
    UnicodeDecodeError went past read_toml as a traceback."""
    from quadinv_mav.config.spec import ConfigError
    from quadinv_mav.control.mission import load_mission

    text = (REPO / "configs" / "missions" / "hover.toml").read_bytes()
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(text.replace(b"[mission]", b"# \x93quoted\x94\n[mission]", 1))
    with pytest.raises(ConfigError, match=r"latin1.toml: invalid TOML: not UTF-8 text \(byte "):
        load_mission(bad)
    rc = subprocess.run([sys.executable, "-m", "quadinv_mav.cli.main", "fly", "--connect",
                         "udpout:127.0.0.1:9", "--mission", str(bad)], capture_output=True,
                        text=True, timeout=120, cwd=REPO)
    assert rc.returncode == 2 and "Traceback" not in rc.stderr
    assert "not UTF-8 text" in rc.stderr.strip().splitlines()[-1]
