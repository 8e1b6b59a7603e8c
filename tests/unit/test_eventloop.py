"""The CLI's event loop choice: uvloop when installed, asyncio's on request or without it."""

from __future__ import annotations

import asyncio
import importlib.util
import logging

import pytest

from quadinv_mav.cli import eventloop

HAS_UVLOOP = importlib.util.find_spec("uvloop") is not None


async def _loop_type() -> str:
    return type(asyncio.get_running_loop()).__module__


def test_the_standard_loop_is_used_when_asked_for(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(eventloop.ENV, "asyncio")
    assert eventloop.loop_factory() is None
    assert eventloop.loop_name() == "asyncio"
    assert eventloop.run(_loop_type()).startswith("asyncio")


@pytest.mark.skipif(not HAS_UVLOOP, reason="uvloop is not installed (not on Windows)")
def test_uvloop_is_the_default_where_installed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(eventloop.ENV, raising=False)
    assert eventloop.loop_name() == "uvloop"
    assert eventloop.run(_loop_type()).startswith("uvloop")


def test_an_unknown_choice_falls_back_to_asyncio_with_a_warning(
        monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    monkeypatch.setenv(eventloop.ENV, "trio")
    with caplog.at_level(logging.WARNING, logger="quadinv_mav.cli.eventloop"):
        assert eventloop.loop_factory() is None
    assert "expected uvloop or asyncio" in caplog.text
