"""Connection and bind errors quote what the user typed and always say what went wrong."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

import pytest

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.connection import parse_connection
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.transport import explain_bind_error
from sim_bridge.bridge import SimBridge, SimConfig


@pytest.mark.parametrize(("text", "message"), [
    ("udp:14540", "connection 'udp:14540': expected HOST:PORT after udp: (to listen on every "
                  "interface: udp:0.0.0.0:14540)"),
    ("udp://14540", "connection 'udp://14540': expected HOST:PORT after udp:// (to listen on "
                    "every interface: udp://:14540)"),
    ("tcpin:5760", "connection 'tcpin:5760': expected HOST:PORT after tcpin: (to listen on "
                   "every interface: tcpin:0.0.0.0:5760)"),
    ("udpout:14540", "connection 'udpout:14540': expected HOST:PORT after udpout:"),
    ("tcp::5760", "connection 'tcp::5760': tcp needs a host to send to"),
])
def test_a_missing_host_is_explained_with_the_scheme_the_user_typed(text: str,
                                                                   message: str) -> None:
    with pytest.raises(LinkError) as info:
        parse_connection(text)
    assert str(info.value) == message


def test_the_spec_keeps_the_users_text_for_messages_but_compares_normalized() -> None:
    spec = parse_connection(" udp:127.0.0.1:14540 ")
    assert spec.label() == "udp:127.0.0.1:14540" and str(spec) == "udpin://127.0.0.1:14540"
    assert spec == parse_connection("udpin://127.0.0.1:14540")


async def test_a_bind_error_quotes_the_udp_string_not_udpin() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        with pytest.raises(LinkError) as info:
            async with MavLink(f"udp:127.0.0.1:{port}", heartbeat_hz=0):
                pass
    text = str(info.value)
    assert text.startswith(f"udp:127.0.0.1:{port}: address 127.0.0.1:{port} is already in use")
    assert "udpin" not in text


@pytest.mark.parametrize("exc", [OSError("getaddrinfo() returned empty list"), OSError()])
def test_an_os_error_without_errno_is_described_never_none(exc: OSError) -> None:
    text = str(explain_bind_error(parse_connection("udpin:127.0.0.1:14540"), exc))
    assert "None" not in text
    assert text.startswith("udpin:127.0.0.1:14540: cannot bind 127.0.0.1:14540: ")
    assert text.endswith(str(exc) or "OSError")


async def test_the_emulators_bind_error_never_ends_in_none(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    loop = asyncio.get_running_loop()

    async def no_address(*_a: Any, **_k: Any) -> Any:
        raise OSError("getaddrinfo() returned empty list")

    monkeypatch.setattr(loop, "create_datagram_endpoint", no_address)
    cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=14999, gcs_link=False)
    with pytest.raises(LinkError) as info:
        async with SimBridge(cfg):
            pass
    assert str(info.value).startswith("sim: cannot bind UDP port 14999 on 127.0.0.1: "
                                      "getaddrinfo() returned empty list (another simulator")


async def test_the_emulators_port_in_use_names_the_errno_text() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=port, gcs_link=False)
        with pytest.raises(LinkError) as info:
            async with SimBridge(cfg):
                pass
    assert f"port {port} on 127.0.0.1: Address already in use" in str(info.value)
