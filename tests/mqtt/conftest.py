"""Fixtures: a real mosquitto broker per test (started on a free port, stopped after)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from mqtt_testkit import MOSQUITTO, Broker, FencedCommander


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    if not os.path.exists(MOSQUITTO):
        pytest.fail("mosquitto is not installed (apt-get install -y mosquitto)")
    b = Broker(tmp_path)
    b.start()
    try:
        yield b
    finally:
        b.stop()


@pytest.fixture
def commander() -> FencedCommander:
    return FencedCommander()


@pytest.fixture(autouse=True)
def _no_mqtt_credentials_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests say what they connect with; a developer's own settings must not leak in."""
    monkeypatch.delenv("QUADINV_MQTT_PASSWORD", raising=False)
    monkeypatch.delenv("QUADINV_MQTT_CA_FILE", raising=False)
