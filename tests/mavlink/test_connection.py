"""Connection strings: pymavlink and MAVSDK syntax parse to the same normalized spec."""

from __future__ import annotations

import pytest

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.connection import ConnectionSpec, parse_connection


@pytest.mark.parametrize(("text", "expected"), [
    ("udpin:0.0.0.0:14540", ConnectionSpec("udpin", "0.0.0.0", 14540)),
    ("udpin://0.0.0.0:14540", ConnectionSpec("udpin", "0.0.0.0", 14540)),
    ("udp://:14540", ConnectionSpec("udpin", "", 14540)),
    ("udp:127.0.0.1:14550", ConnectionSpec("udpin", "127.0.0.1", 14550)),
    ("udpout:127.0.0.1:14580", ConnectionSpec("udpout", "127.0.0.1", 14580)),
    ("udpout://127.0.0.1:14580", ConnectionSpec("udpout", "127.0.0.1", 14580)),
    ("tcp:localhost:5760", ConnectionSpec("tcpout", "localhost", 5760)),
    ("tcp://localhost:5760", ConnectionSpec("tcpout", "localhost", 5760)),
    ("tcpout://10.0.0.2:5760", ConnectionSpec("tcpout", "10.0.0.2", 5760)),
    ("tcpin:0.0.0.0:5760", ConnectionSpec("tcpin", "0.0.0.0", 5760)),
    ("tcpin://:5760", ConnectionSpec("tcpin", "", 5760)),
    ("/dev/ttyUSB0", ConnectionSpec("serial", device="/dev/ttyUSB0", baud=57600)),
    ("/dev/ttyACM0,921600", ConnectionSpec("serial", device="/dev/ttyACM0", baud=921600)),
    ("serial:///dev/ttyAMA0:115200", ConnectionSpec("serial", device="/dev/ttyAMA0", baud=115200)),
    ("serial://COM3:57600", ConnectionSpec("serial", device="COM3", baud=57600)),
    ("/dev/ttyUSB0:921600", ConnectionSpec("serial", device="/dev/ttyUSB0", baud=921600)),
    ("COM3,115200", ConnectionSpec("serial", device="COM3", baud=115200)),
])
def test_both_syntaxes_parse_to_the_same_spec(text: str, expected: ConnectionSpec) -> None:
    assert parse_connection(text) == expected


def test_normalized_forms_round_trip_through_both_libraries_syntax() -> None:
    spec = parse_connection("udp://:14540")
    assert str(spec) == "udpin://0.0.0.0:14540"
    assert spec.pymavlink() == "udpin:0.0.0.0:14540"
    assert parse_connection(spec.pymavlink()) == parse_connection(spec.mavsdk())
    tcp = parse_connection("tcp:localhost:5760")
    assert tcp.mavsdk() == "tcpout://localhost:5760" and tcp.pymavlink() == "tcp:localhost:5760"
    ser = parse_connection("/dev/ttyUSB0,115200")
    assert ser.mavsdk() == "serial:///dev/ttyUSB0:115200"
    assert ser.pymavlink() == "/dev/ttyUSB0,115200"


def test_a_device_path_with_colons_keeps_them_and_takes_the_baud_after_the_last() -> None:
    dev = "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1.2:1.0-port0"
    assert parse_connection(dev) == ConnectionSpec("serial", device=dev, baud=57600)
    assert parse_connection(f"{dev},115200").baud == 115200
    assert parse_connection(f"serial://{dev}:921600") == ConnectionSpec(
        "serial", device=dev, baud=921600)


def test_baud_override_applies_to_serial_only() -> None:
    assert parse_connection("/dev/ttyUSB0", baud=921600).baud == 921600
    with pytest.raises(LinkError, match="only applies to a serial"):
        parse_connection("udpin:0.0.0.0:14540", baud=57600)
    with pytest.raises(LinkError, match="baud -3 out of range"):
        parse_connection("/dev/ttyUSB0", baud=-3)


@pytest.mark.parametrize(("text", "fragment"), [
    ("", "empty connection string"),
    ("udpin:0.0.0.0", "expected HOST:PORT"),
    ("udpin:0.0.0.0:99999", "port '99999'"),
    ("udpin:0.0.0.0:abc", "port 'abc'"),
    ("udpout::14540", "needs a host"),
    ("http://x:1", "unknown scheme 'http'"),
    ("14540", "not understood"),
    ("serial:///dev/ttyUSB0:10", "baud 10 out of range"),
])
def test_bad_connection_strings_name_the_problem(text: str, fragment: str) -> None:
    with pytest.raises(LinkError, match=fragment.replace("(", r"\(")) as info:
        parse_connection(text)
    assert "udpin" in str(info.value) or fragment in str(info.value)
