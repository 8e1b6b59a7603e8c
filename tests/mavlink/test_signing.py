"""MAVLink 2 signing (quadinv_mav/mavlink/signing.py): the frame rules, pymavlink as the peer."""

from __future__ import annotations

import asyncio
import hashlib
import logging
import os
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")  # mavutil's dialect: MAVLink 2 (it can sign)
from pymavlink.dialects.v20 import common as mavlink2

from quadinv_mav.mavlink.codec import Codec
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.signing import (
    ENV_KEY,
    NEW_STREAM_WINDOW,
    SigningError,
    SigningKey,
    SigningState,
    Verdict,
    load_key_file,
    now_timestamp,
    resolve_key,
    write_key_file,
)

KEY = SigningKey(bytes(range(1, 33)))
OTHER = SigningKey(bytes(range(2, 34)))
T0 = 400_000_000_000  # about 2016 in 10 us ticks since 2015
CODEC = Codec("common")


def _hb_values() -> list[int]:
    return [mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 4, 3]


def _signed(state: SigningState, seq: int = 0, sysid: int = 1, compid: int = 1) -> bytes:
    return CODEC.encode(0, _hb_values(), seq=seq, sysid=sysid, compid=compid, signer=state)


def test_signature_block_is_link_id_timestamp_and_sha256_of_key_and_frame() -> None:
    state = SigningState(KEY, link_id=5, clock=lambda: T0, initial_timestamp=T0)
    frame = _signed(state)
    assert frame[2] & 1  # the signed flag, covered by the CRC
    assert frame[-13] == 5
    assert int.from_bytes(frame[-12:-6], "little") == T0 + 1  # strictly after the last
    assert frame[-6:] == hashlib.sha256(KEY.secret + frame[:-6]).digest()[:6]
    assert _signed(state)[-12:-6] == (T0 + 2).to_bytes(6, "little")


def test_timestamp_is_10_us_ticks_since_2015() -> None:
    assert now_timestamp(1_420_070_400.0) == 0
    assert now_timestamp(1_420_070_401.5) == 150_000
    assert now_timestamp(0.0) == 0  # a clock before 2015 never gives a negative stamp


def test_a_replayed_signed_frame_old_timestamp_is_rejected() -> None:
    tx = SigningState(KEY, clock=lambda: T0, initial_timestamp=T0)
    rx = SigningState(KEY, clock=lambda: T0, initial_timestamp=T0)
    first, second = _signed(tx), _signed(tx)
    assert rx.check(second) is Verdict.OK
    assert rx.check(second) is Verdict.REPLAY  # the same frame again
    assert rx.check(first) is Verdict.REPLAY  # an older one of the same stream
    assert rx.rejected == {"replay": 2}
    # another link id or another component is another stream with its own timestamps
    other_link = SigningState(KEY, link_id=1, clock=lambda: T0, initial_timestamp=T0)
    assert rx.check(_signed(other_link)) is Verdict.OK


def test_a_new_stream_more_than_a_minute_behind_is_rejected() -> None:
    rx = SigningState(KEY, initial_timestamp=T0, clock=lambda: T0)
    late = SigningState(KEY, initial_timestamp=T0 - NEW_STREAM_WINDOW - 10, clock=lambda: 0)
    assert rx.check(_signed(late, sysid=7)) is Verdict.STALE_STREAM
    recent = SigningState(KEY, initial_timestamp=T0 - NEW_STREAM_WINDOW + 10, clock=lambda: 0)
    assert rx.check(_signed(recent, sysid=8)) is Verdict.OK


def test_wrong_key_and_tampered_frames_are_bad_signatures_and_do_not_move_the_stream() -> None:
    rx = SigningState(KEY, clock=lambda: T0, initial_timestamp=T0)
    forged = SigningState(OTHER, clock=lambda: T0 + 10**9, initial_timestamp=T0 + 10**9)
    assert rx.check(_signed(forged)) is Verdict.BAD_SIGNATURE
    assert rx.streams == {} and rx.timestamp == T0  # a forged far-future stamp changes nothing
    good = bytearray(_signed(SigningState(KEY, clock=lambda: T0, initial_timestamp=T0)))
    good[10] ^= 0x01  # one payload bit
    assert rx.check(bytes(good)) is Verdict.BAD_SIGNATURE
    unsigned = CODEC.encode(0, _hb_values())
    assert rx.check(unsigned) is Verdict.UNSIGNED
    assert rx.rejected == {"bad_signature": 2}


def test_accepting_a_newer_timestamp_moves_ours_forward() -> None:
    rx = SigningState(KEY, clock=lambda: T0, initial_timestamp=T0)
    ahead = SigningState(KEY, clock=lambda: T0 + 5000, initial_timestamp=T0 + 5000)
    assert rx.check(_signed(ahead)) is Verdict.OK
    assert rx.next_timestamp() == T0 + 5002  # after the peer's T0 + 5001


def test_we_sign_and_pymavlink_verifies() -> None:
    state = SigningState(KEY)
    peer = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    peer.robust_parsing = True
    peer.signing.secret_key = KEY.secret
    peer.signing.timestamp = now_timestamp()
    msgs = peer.parse_buffer(_signed(state, seq=1, sysid=1, compid=191)
                             + CODEC.sign(mavlink2.MAVLink(None, 1, 191).ping_encode(
                                 5, 6, 0, 0).pack(mavlink2.MAVLink(None, 1, 191)), state))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "PING"]
    assert (peer.signing.goodsig_count, peer.signing.badsig_count) == (2, 0)
    wrong = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    wrong.robust_parsing = True
    wrong.signing.secret_key = OTHER.secret
    assert [m.get_type() for m in wrong.parse_buffer(_signed(state))] == ["BAD_DATA"]


def test_pymavlink_signs_and_we_verify() -> None:
    peer = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    peer.signing.secret_key = KEY.secret
    peer.signing.sign_outgoing = True
    peer.signing.link_id = 2
    peer.signing.timestamp = now_timestamp()
    frames = [peer.heartbeat_encode(2, 12, 0, 0, 4).pack(peer) for _ in range(3)]
    rx = SigningState(KEY)
    assert [rx.check(f) for f in frames] == [Verdict.OK] * 3
    assert rx.check(frames[1]) is Verdict.REPLAY
    assert rx.streams == {(1, 1, 2): peer.signing.timestamp - 1}


def test_key_file_holds_64_hex_digits(tmp_path: Path) -> None:
    path = tmp_path / "key"
    write_key_file(path, KEY)
    assert path.stat().st_mode & 0o077 == 0
    assert load_key_file(path) == KEY
    path.write_text("  " + KEY.secret.hex().upper() + "\n\n")
    assert load_key_file(path) == KEY
    for bad, why in (("abc", "64 hexadecimal digits, found 3"), ("zz" * 32, "not hexadecimal")):
        path.write_text(bad)
        with pytest.raises(SigningError, match=why) as exc:
            load_key_file(path)
        assert bad not in str(exc.value)  # the file's text is never echoed
    with pytest.raises(SigningError, match="No such file"):
        load_key_file(tmp_path / "missing")


def test_key_from_the_environment_and_never_in_repr() -> None:
    env = {ENV_KEY: KEY.secret.hex()}
    assert resolve_key(None, env) == KEY
    assert resolve_key(None, {}) is None
    with pytest.raises(SigningError, match=rf"\${ENV_KEY}: .*64"):
        resolve_key(None, {ENV_KEY: "12"})
    for text in (repr(KEY), str(KEY), repr(SigningState(KEY))):
        assert KEY.secret.hex() not in text and KEY.fingerprint in text


def test_a_world_readable_key_file_is_warned_about(tmp_path: Path,
                                                   caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "key"
    path.write_text(KEY.secret.hex())
    path.chmod(0o644)
    with caplog.at_level(logging.WARNING, logger="quadinv_mav.mavlink.signing"):
        assert load_key_file(path) == KEY
    assert "readable by other users" in caplog.text and KEY.secret.hex() not in caplog.text


# --- the link (quadinv_mav/mavlink/link.py) with pymavlink's signing as the peer ------------

@pytest.mark.io
async def test_signed_link_accepts_only_the_peers_correctly_signed_frames(udp_port: int) -> None:
    """A pymavlink autopilot that signs (mav.signing, as mavutil.setup_signing sets it up):
    our link hands on its signed frames, drops unsigned and wrongly signed ones, and signs
    what it sends so that pymavlink accepts it."""
    got: list[str] = []
    loop = asyncio.get_running_loop()
    received: list[bytes] = []
    two = asyncio.Event()

    class Peer(asyncio.DatagramProtocol):
        def datagram_received(self, data: bytes, addr: object) -> None:
            received.append(data)
            if len(received) >= 2:
                two.set()

    tr, _ = await loop.create_datagram_endpoint(Peer, local_addr=("127.0.0.1", 0))
    signer = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key = KEY.secret
    signer.signing.sign_outgoing = True
    signer.signing.timestamp = now_timestamp()
    unsigned = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    forger = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    forger.signing.secret_key = OTHER.secret
    forger.signing.sign_outgoing = True
    forger.signing.timestamp = now_timestamp()
    tap: list[bytes] = []
    link = MavLink(f"udpin://127.0.0.1:{udp_port}", heartbeat_hz=0,
                   signing=SigningState(KEY), tap=lambda d, f: tap.append(f) if d == "in" else None)
    async with link:
        link.add_listener(lambda m: got.append(m.get_type()))
        dst = ("127.0.0.1", udp_port)
        tr.sendto(unsigned.attitude_encode(1, 0, 0, 0, 0, 0, 0).pack(unsigned), dst)
        tr.sendto(forger.attitude_encode(2, 0, 0, 0, 0, 0, 0).pack(forger), dst)
        tr.sendto(unsigned.radio_status_encode(200, 190, 90, 0, 0, 0, 0).pack(unsigned), dst)
        ok = signer.attitude_encode(3, 0, 0, 0, 0, 0, 0).pack(signer)
        tr.sendto(ok, dst)
        tr.sendto(ok, dst)  # replayed
        fut = link.expect(lambda m: m.get_type() == "PING")
        tr.sendto(signer.ping_encode(9, 1, 0, 0).pack(signer), dst)
        await asyncio.wait_for(fut, 2.0)
        link.send(link.mav.ping_encode(10, 2, 1, 1))
        link.send_values(mavlink2.MAVLINK_MSG_ID_PING, [11, 3, 1, 1])
        await asyncio.wait_for(two.wait(), 2.0)
    tr.close()
    assert got == ["RADIO_STATUS", "ATTITUDE", "PING"]
    assert link.rx_rejected == {"unsigned": 1, "bad_signature": 1, "replay": 1}
    assert link.rx_unsigned_accepted == 1
    assert tap[1] == ok and tap[1][2] & 1  # recorded as received, signature included
    verifier = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    verifier.robust_parsing = True
    verifier.signing.secret_key = KEY.secret
    verifier.signing.timestamp = now_timestamp()
    msgs = [m for d in received for m in verifier.parse_buffer(d)]
    assert [(m.get_type(), m.time_usec) for m in msgs] == [("PING", 10), ("PING", 11)]
    assert verifier.signing.goodsig_count == 2


def test_mavutil_setup_signing_peer_both_ways(tmp_path: Path) -> None:
    """pymavlink's own API, ``mavutil`` connection ``setup_signing`` (its link id and its
    initial timestamp from the clock): frames it signs verify here, and frames signed here
    pass its check (with no unsigned callback, it refuses everything else)."""
    from pymavlink import mavutil

    out = tmp_path / "peer.raw"
    out.write_bytes(b"")  # mavutil opens an existing file as a log (else: a serial port)
    peer = mavutil.mavlink_connection(str(out), write=True, source_system=1, source_component=1)
    peer.setup_signing(KEY.secret, sign_outgoing=True)
    for _ in range(3):
        peer.mav.heartbeat_send(2, 12, 0, 0, 4)
    peer.close()
    data = out.read_bytes()
    assert data[:1] == b"\xfd", "mavutil loaded its MAVLink 1 dialect (MAVLINK20 unset)"
    frames, off = [], 0
    while off < len(data):
        n = 10 + data[off + 1] + 2 + 13
        frames.append(data[off:off + n])
        off += n
    rx = SigningState(KEY)
    assert [rx.check(f) for f in frames] == [Verdict.OK] * 3
    ours = tmp_path / "ours.raw"
    state = SigningState(KEY)
    ours.write_bytes(b"".join(_signed(state, seq=i) for i in range(4)))
    for key, expected in ((KEY, 4), (OTHER, 0)):
        reader = mavutil.mavlink_connection(str(ours), notimestamps=True)
        reader.setup_signing(key.secret, sign_outgoing=False)
        got = 0
        while reader.recv_match(type="HEARTBEAT") is not None:
            got += 1
        reader.close()
        assert got == expected, key


def test_the_watchdogs_keepalive_frames_are_signed_from_its_thread() -> None:
    """``encode_values`` (the stall watchdog thread's frames) signs too; timestamps stay
    strictly increasing when two threads sign at once."""
    import threading

    link = MavLink("udpout://127.0.0.1:9", signing=SigningState(KEY))  # never opened
    frames: list[bytes] = []

    def burst() -> None:
        for _ in range(500):
            frames.append(link.encode_values(mavlink2.MAVLINK_MSG_ID_PING, [1, 2, 0, 0]))

    threads = [threading.Thread(target=burst) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stamps = [int.from_bytes(f[-12:-6], "little") for f in frames]
    assert len(set(stamps)) == 1000  # no two frames share a timestamp
    rx = SigningState(KEY)
    assert all(rx.check(f) is Verdict.OK for f in sorted(frames, key=lambda f: f[-12:-6][::-1]))
