"""Live re-stream: the vehicle's frames arrive unchanged at a UDP endpoint."""

from __future__ import annotations

import asyncio
import socket
from collections import Counter

import pytest

from quadinv_mav.logs.restream import restream_async
from quadinv_mav.logs.tlog_reader import TlogReader
from quadinv_mav.mavlink.codec import Codec
from quadinv_mav.mavlink.codec_scan import FrameScanner


class _Sink(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.scanner = FrameScanner(Codec("all"))
        self.frames: list = []

    def datagram_received(self, data: bytes, addr) -> None:
        self.frames += self.scanner.feed(data)


@pytest.mark.io
async def test_restream_sends_every_vehicle_frame_and_no_gcs_frame(shared_log):
    path = shared_log("px4_quad_bench_2019-11-20_mavometer.tlog")
    loop = asyncio.get_running_loop()
    tr, sink = await loop.create_datagram_endpoint(_Sink, local_addr=("127.0.0.1", 0),
                                                   family=socket.AF_INET)
    tr.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    port = tr.get_extra_info("sockname")[1]
    try:
        sent = await restream_async(TlogReader(path), f"udpout:127.0.0.1:{port}", speed=1e6,
                                    nottypes=["PARAM_VALUE"])
        for _ in range(200):
            if len(sink.frames) >= sent:
                break
            await asyncio.sleep(0.01)
    finally:
        tr.close()
    reader = TlogReader(path, decode=None)
    expected = Counter((m.sysid, m.msgid) for m in reader
                       if m.sysid == 1 and reader.codec.name(m.msgid) != "PARAM_VALUE")
    got = Counter((f.sysid, f.msgid) for f in sink.frames)
    assert sent == sum(expected.values()) == 2020 - 630  # vehicle 1/1 minus PARAM_VALUE
    assert got == expected and not sink.scanner.skipped


@pytest.mark.io
def test_cli_stream_sends_the_vehicle_frames(shared_log, capsys):
    from quadinv_mav.cli.main import main

    path = shared_log("px4_quad_bench_2019-11-20_mavometer.tlog")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        rc = main(["replay", str(path), "--stream", f"udpout:127.0.0.1:{port}", "--speed",
                   "1e6", "--types", "HEARTBEAT,SYS_STATUS"])
        sock.setblocking(False)
        scanner = FrameScanner(Codec("all"))
        frames = []
        while True:
            try:
                frames += scanner.feed(sock.recv(65536))
            except BlockingIOError:
                break
    assert rc == 0 and "sent 154 messages" in capsys.readouterr().err
    assert Counter(f.msgid for f in frames) == {0: 77, 1: 77}  # the vehicle's, not the GCS's


@pytest.mark.io
async def test_restream_keeps_the_recorded_pace_scaled_and_cuts_pauses(tmp_path):
    from quadinv_mav.logs.tlog import TlogWriter

    codec = Codec("common")
    t0 = 1_765_000_000_000_000
    stamps = [t0 + 100_000 * k for k in range(11)]  # 10 Hz for 1 s
    stamps += [t0 + 61_000_000 + 100_000 * k for k in range(3)]  # after a 60 s logging pause
    stamps += [t0 - 10_000_000 + 100_000 * k for k in range(2)]  # the clock jumps back 71 s
    path = tmp_path / "paced.tlog"
    with TlogWriter(path) as log:
        for i, t in enumerate(stamps):
            log.write(codec.encode(0, (2, 12, 129, 6 << 16, 4, 3), seq=i), t)
    now = [100.0]
    woke: list[float] = []

    async def sleep(s: float) -> None:  # simulated time: no wall-clock dependence
        now[0] += s
        woke.append(now[0])

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        sent = await restream_async(TlogReader(path), f"udpout:127.0.0.1:{sink.getsockname()[1]}",
                                    speed=4.0, clock=lambda: now[0], sleep=sleep)
    assert sent == 16
    # 4x faster: 25 ms apart; the 60 s pause is cut to max_pause_s (5 s) / 4; after the jump
    # back the pace re-anchors at once
    expected = [100.0 + 0.025 * k for k in range(1, 11)] + [101.5, 101.525, 101.55, 101.575]
    assert woke == pytest.approx(expected, abs=1e-9)
