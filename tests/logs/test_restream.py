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
