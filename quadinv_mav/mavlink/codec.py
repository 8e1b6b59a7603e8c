"""Fast MAVLink 2 (and 1) codec built from pymavlink's dialect metadata.

Per message id the codec precompiles one ``struct.Struct`` for the full (extensions
included) little-endian payload and two small generated functions that move values between
pymavlink's field order (``fieldnames``: XML order, extensions last) and the wire order (sorted
by type size). CRCs are X.25 (CRC-16/MCRF4XX) from fastcrc, seeded with the dialect's
``crc_extra``.

Values follow pymavlink exactly: ints, floats, ``str`` for ``char[]`` (cut at the first NUL,
ASCII with replacement), lists for other arrays; a payload shorter than the message
(MAVLink 2 zero trimming, or a v1 frame without extensions) is zero-filled, a longer one is cut.

Frame layout (MAVLink 2): ``FD len incompat compat seq sysid compid msgid(3 LE) payload crc(2 LE)
[signature(13)]``; MAVLink 1: ``FE len seq sysid compid msgid payload crc``. Frames are signed
when a signer (quadinv_mav/mavlink/signing.py) is given; parsing never verifies signatures.
"""

from __future__ import annotations

import importlib
import re
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

from fastcrc import crc16

from quadinv_mav.errors import QuadinvError

crc_x25: Callable[..., int] = crc16.mcrf4xx
"""``crc_x25(data, initial=0xFFFF) -> int``: MAVLink's X.25 CRC (CRC-16/MCRF4XX)."""

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_LEN_V1 = 6
HEADER_LEN_V2 = 10
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01

DIALECTS: tuple[str, ...] = ("common", "ardupilotmega", "all", "development", "standard",
                             "minimal")

_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_HEADER_V1 = struct.Struct("<BBBBBB")
_CRC = struct.Struct("<H")
_TOKEN = re.compile(r"(\d*)([a-zA-Z?])")
_HEAD_V2 = struct.Struct("<10B").unpack_from
_HEAD_V1 = struct.Struct("<6B").unpack_from
_new_frame = tuple.__new__


class CodecError(QuadinvError):
    """A message id, field or value the dialect cannot encode or decode."""


class Signer(Protocol):
    """What the codec needs to sign a frame (quadinv_mav/mavlink/signing.py SigningState)."""

    def signature(self, signed_body: bytes) -> bytes: ...


class Frame(NamedTuple):
    """One MAVLink frame split into its parts (payload as received, not zero-filled)."""

    msgid: int
    sysid: int
    compid: int
    seq: int
    payload: bytes
    version: int
    """1 or 2."""
    signed: bool
    crc_ok: bool | None
    """None when the dialect has no crc_extra for ``msgid`` (unverifiable)."""


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """What the codec knows about one message id."""

    msgid: int
    name: str
    fieldnames: tuple[str, ...]
    crc_extra: int
    size: int
    """Full payload length in bytes, extensions included."""
    struct: struct.Struct
    unpack: Callable[[bytes], tuple[Any, ...]]
    """Full-size payload -> values in ``fieldnames`` order."""
    unpack_from: Callable[[Any, int], tuple[Any, ...]]
    """(buffer, offset) -> values, for a full-size payload inside a larger buffer (no copy)."""
    pack: Callable[[Sequence[Any]], bytes]
    """Values in ``fieldnames`` order -> full-size payload."""


def _to_bytes(v: Any) -> bytes:
    if isinstance(v, str):
        return v.encode("ascii", errors="replace")
    return bytes(v)


def _to_str(b: bytes) -> str:
    return b.split(b"\x00", 1)[0].decode("ascii", errors="replace")


def _build_spec(cls: Any) -> MessageSpec:
    """Generate the unpack/pack functions for one pymavlink message class."""
    st = struct.Struct(cls.unpacker.format)
    tokens = _TOKEN.findall(cls.unpacker.format.lstrip("<"))
    wire_names = list(cls.ordered_fieldnames)
    if len(tokens) != len(wire_names):
        raise CodecError(f"{cls.msgname}: format {cls.unpacker.format!r} does not match fields")
    # Expression that produces each wire field from the unpacked tuple ``t``.
    wire_expr: list[str] = []
    pack_args: dict[int, str] = {}
    pos = 0
    for j, (count_s, code) in enumerate(tokens):
        n = int(count_s) if count_s else 1
        if code in "sc":
            wire_expr.append(f"_s(t[{pos}])")
            pos += 1 if code == "s" else n
        elif cls.lengths[j] > 1:
            wire_expr.append(f"list(t[{pos}:{pos + n}])")
            pos += n
        else:
            wire_expr.append(f"t[{pos}]")
            pos += n
    for i, _name in enumerate(cls.fieldnames):
        j = cls.orders[i]
        code = tokens[j][1]
        if code == "c":
            pack_args[j] = f"(_b(v[{i}]) or b'\\x00')[:1]"
        elif code == "s":
            pack_args[j] = f"_b(v[{i}])"
        elif cls.lengths[j] > 1:
            pack_args[j] = f"*v[{i}]"
        else:
            pack_args[j] = f"v[{i}]"
    out_expr = ", ".join(wire_expr[cls.orders[i]] for i in range(len(cls.fieldnames)))
    pack_expr = ", ".join(pack_args[j] for j in range(len(tokens)))
    src = (
        f"def unpack(p, _u=_st.unpack, _s=_s):\n    t = _u(p)\n    return ({out_expr},)\n"
        f"def unpack_from(b, o, _u=_st.unpack_from, _s=_s):\n    t = _u(b, o)\n"
        f"    return ({out_expr},)\n"
        f"def pack(v, _p=_st.pack, _b=_b):\n    return _p({pack_expr})\n"
    )
    ns: dict[str, Any] = {"_st": st, "_s": _to_str, "_b": _to_bytes}
    exec(compile(src, f"<codec {cls.msgname}>", "exec"), ns)
    if all(wire_expr[cls.orders[i]] == f"t[{i}]" for i in range(len(cls.fieldnames))) and (
            len(wire_expr) == len(st.unpack(bytes(st.size)))):
        # wire order is field order and every field is a plain scalar: struct alone does it
        ns["unpack"], ns["unpack_from"] = st.unpack, st.unpack_from
    return MessageSpec(
        msgid=cls.id, name=cls.msgname, fieldnames=tuple(cls.fieldnames),
        crc_extra=cls.crc_extra, size=st.size, struct=st, unpack=ns["unpack"],
        unpack_from=ns["unpack_from"], pack=ns["pack"],
    )


class Codec:
    """Encoder/decoder for one pymavlink dialect (``common`` for PX4, ``ardupilotmega``/``all``).

    Message specs are compiled lazily on first use and cached per codec.
    """

    def __init__(self, dialect: str = "common") -> None:
        if dialect not in DIALECTS:
            raise CodecError(f"unknown MAVLink dialect {dialect!r}: choose one of {DIALECTS}")
        module = importlib.import_module(f"pymavlink.dialects.v20.{dialect}")
        self.dialect = dialect
        self._classes: dict[int, Any] = dict(module.mavlink_map)
        self._ids_by_name: dict[str, int] = {c.msgname: i for i, c in self._classes.items()}
        self._specs: dict[int, MessageSpec] = {}
        self.crc_extras: dict[int, int] = {i: c.crc_extra for i, c in self._classes.items()}
        """msgid -> crc_extra for every message of the dialect."""
        self._extra_bytes: dict[int, bytes] = {i: bytes((x,)) for i, x in self.crc_extras.items()}

    # --- metadata ----------------------------------------------------------------------------

    def spec(self, msgid: int) -> MessageSpec:
        """The compiled spec of ``msgid``; CodecError if the dialect does not define it."""
        s = self._specs.get(msgid)
        if s is None:
            cls = self._classes.get(msgid)
            if cls is None:
                raise CodecError(f"message id {msgid} is not in dialect {self.dialect!r}")
            s = self._specs[msgid] = _build_spec(cls)
        return s

    def knows(self, msgid: int) -> bool:
        return msgid in self._classes

    def msgid(self, name: str) -> int:
        """Message id of ``name`` (e.g. ``"ODOMETRY"`` -> 331)."""
        try:
            return self._ids_by_name[name.upper()]
        except KeyError:
            raise CodecError(f"message {name!r} is not in dialect {self.dialect!r}") from None

    def name(self, msgid: int) -> str:
        cls = self._classes.get(msgid)
        return cls.msgname if cls is not None else f"UNKNOWN_{msgid}"

    def fieldnames(self, msgid: int) -> tuple[str, ...]:
        """Field names in pymavlink's order (the order of ``decode`` and ``encode`` values)."""
        return self.spec(msgid).fieldnames

    def field_index(self, msgid: int, field: str) -> int:
        """Index of ``field`` in the value tuple of ``msgid``."""
        try:
            return self.spec(msgid).fieldnames.index(field)
        except ValueError:
            raise CodecError(f"{self.name(msgid)} has no field {field!r}") from None

    # --- payloads ------------------------------------------------------------------------------

    def decode(self, msgid: int, payload: bytes) -> tuple[Any, ...]:
        """Payload bytes -> field values in ``fieldnames`` order (zero-filled if short)."""
        s = self._specs.get(msgid) or self.spec(msgid)
        n = len(payload)
        if n != s.size:
            payload = payload[:s.size] if n > s.size else payload + bytes(s.size - n)
        return s.unpack(payload)

    def decode_dict(self, msgid: int, payload: bytes) -> dict[str, Any]:
        """Like :meth:`decode`, as ``{field: value}``."""
        s = self._specs.get(msgid) or self.spec(msgid)
        return dict(zip(s.fieldnames, self.decode(msgid, payload), strict=True))

    def pack_payload(self, msgid: int, values: Sequence[Any]) -> bytes:
        """Field values in ``fieldnames`` order -> the full, untrimmed payload."""
        s = self._specs.get(msgid) or self.spec(msgid)
        if len(values) != len(s.fieldnames):
            raise CodecError(f"{s.name} takes {len(s.fieldnames)} values {s.fieldnames}, "
                             f"got {len(values)}")
        try:
            return s.pack(values)
        except (struct.error, TypeError) as exc:
            raise CodecError(f"{s.name}: cannot pack {values!r}: {exc}") from None

    # --- frames --------------------------------------------------------------------------------

    def encode(self, msgid: int, values: Sequence[Any], *, seq: int = 0, sysid: int = 1,
               compid: int = 1, mavlink1: bool = False, signer: Signer | None = None) -> bytes:
        """Field values (``fieldnames`` order) -> one complete frame.

        MAVLink 2 by default, with the payload's trailing zeros trimmed (at least one byte
        kept, as pymavlink and the C library do). ``mavlink1=True`` gives a v1 frame with the
        full untrimmed payload, as pymavlink's ``force_mavlink1`` does (msgid must be < 256).
        ``signer`` (a :class:`~quadinv_mav.mavlink.signing.SigningState`) signs the v2 frame.
        """
        s = self._specs.get(msgid) or self.spec(msgid)
        try:
            payload = s.pack(values)
        except (struct.error, TypeError, IndexError) as exc:
            if len(values) != len(s.fieldnames):
                raise CodecError(f"{s.name} takes {len(s.fieldnames)} values {s.fieldnames}, "
                                 f"got {len(values)}") from None
            raise CodecError(f"{s.name}: cannot pack {values!r} as {s.fieldnames}: {exc}") from None
        if len(values) != len(s.fieldnames):
            raise CodecError(f"{s.name} takes {len(s.fieldnames)} values {s.fieldnames}, "
                             f"got {len(values)}")
        if mavlink1:
            return self.frame(msgid, payload, seq=seq, sysid=sysid, compid=compid, mavlink1=True)
        payload = payload.rstrip(b"\x00") or b"\x00"
        body = _HEADER_V2.pack(MAGIC_V2, len(payload), 0 if signer is None else IFLAG_SIGNED,
                               0, seq & 0xFF, sysid, compid, msgid & 0xFFFF, msgid >> 16
                               ) + payload
        body += _CRC.pack(crc_x25(self._extra_bytes[msgid], crc_x25(body[1:])))
        return body if signer is None else body + signer.signature(body)

    def sign(self, frame: bytes, signer: Signer) -> bytes:
        """An unsigned MAVLink 2 ``frame`` (e.g. packed by pymavlink) signed by ``signer``: the
        signed flag set, the CRC recomputed over the new header, the signature appended. A v1
        frame cannot be signed and is returned as it is; CodecError for a frame of a message
        the dialect lacks or a frame already signed."""
        if not frame or frame[0] != MAGIC_V2:
            return frame
        if len(frame) < HEADER_LEN_V2 + 2 or frame[2] & IFLAG_SIGNED \
                or len(frame) != HEADER_LEN_V2 + frame[1] + 2:
            raise CodecError("sign: not one whole unsigned MAVLink 2 frame")
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        xb = self._extra_bytes.get(msgid)
        if xb is None:
            raise CodecError(f"message id {msgid} is not in dialect {self.dialect!r}")
        end = len(frame) - 2
        body = frame[:2] + bytes((frame[2] | IFLAG_SIGNED,)) + frame[3:end]
        body += _CRC.pack(crc_x25(xb, crc_x25(body[1:])))
        return body + signer.signature(body)

    def frame(self, msgid: int, payload: bytes, *, seq: int = 0, sysid: int = 1,
              compid: int = 1, mavlink1: bool = False, signer: Signer | None = None) -> bytes:
        """A packed payload -> one complete frame (v2 payloads are zero-trimmed; ``signer``
        signs a v2 frame)."""
        xb = self._extra_bytes.get(msgid)
        if xb is None:
            raise CodecError(f"message id {msgid} is not in dialect {self.dialect!r}")
        if mavlink1:
            if msgid > 255:
                raise CodecError(f"{self.name(msgid)} (id {msgid}) does not exist in MAVLink 1")
            head = _HEADER_V1.pack(MAGIC_V1, len(payload), seq & 0xFF, sysid, compid, msgid)
        else:
            payload = payload.rstrip(b"\x00") or b"\x00"
            head = _HEADER_V2.pack(MAGIC_V2, len(payload),
                                   0 if signer is None else IFLAG_SIGNED, 0, seq & 0xFF, sysid,
                                   compid, msgid & 0xFFFF, msgid >> 16)
        body = head + payload
        body += _CRC.pack(crc_x25(xb, crc_x25(body[1:])))
        return body if signer is None or mavlink1 else body + signer.signature(body)

    def parse_frame(self, buf: bytes, offset: int = 0) -> Frame | None:
        """Parse the frame starting at ``buf[offset]``; None if it is incomplete or not a frame.

        The CRC is checked (``crc_ok``); nothing is decoded.
        """
        n = len(buf) - offset
        if n < 8:
            return None
        magic = buf[offset]
        if magic == MAGIC_V2:
            if n < HEADER_LEN_V2 + 2:
                return None
            _m, plen, incompat, _c, seq, sysid, compid, m0, m1, m2 = _HEAD_V2(buf, offset)
            signed = bool(incompat & IFLAG_SIGNED)
            start = offset + HEADER_LEN_V2
            end = start + plen
            if n < HEADER_LEN_V2 + plen + 2 + (SIGNATURE_LEN if signed else 0):
                return None
            msgid = m0 | m1 << 8 | m2 << 16
            version = 2
        elif magic == MAGIC_V1:
            _m, plen, seq, sysid, compid, msgid = _HEAD_V1(buf, offset)
            start = offset + HEADER_LEN_V1
            end = start + plen
            if n < HEADER_LEN_V1 + plen + 2:
                return None
            version, signed = 1, False
        else:
            return None
        xb = self._extra_bytes.get(msgid)
        crc_ok: bool | None = None
        if xb is not None:
            crc_ok = crc_x25(xb, crc_x25(buf[offset + 1:end])) == (buf[end] | buf[end + 1] << 8)
        return _new_frame(Frame, (msgid, sysid, compid, seq, bytes(buf[start:end]), version,
                                  signed, crc_ok))


def frame_length(buf: bytes, offset: int = 0) -> int | None:
    """Total length of the frame at ``buf[offset]`` from its header, or None if not a frame start
    or the header is incomplete."""
    if len(buf) - offset < 3:
        return None
    magic = buf[offset]
    if magic == MAGIC_V2:
        return HEADER_LEN_V2 + buf[offset + 1] + 2 + (
            SIGNATURE_LEN if buf[offset + 2] & IFLAG_SIGNED else 0)
    if magic == MAGIC_V1:
        return HEADER_LEN_V1 + buf[offset + 1] + 2
    return None

