"""Helpers shared by the test folders (tests/ is on sys.path through tests/conftest.py)."""

from __future__ import annotations

import socket


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def short_hop_toml(hover_s: float = 1.0) -> str:
    """A mission file's text: 1 m up in 2 s, hover ``hover_s``, land at 0.5 m/s."""
    return f"""
[mission]
name = "short_hop"
description = "1 m up in 2 s, hover {hover_s:g} s, land"

[[mission.segment]]
to_position_ned_m = [0.0, 0.0, -1.0]
duration_s = 2.0

[[mission.segment]]
hover_s = {hover_s!r}

[[mission.segment]]
land = true
speed_m_s = 0.5
"""
