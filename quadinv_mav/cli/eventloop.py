"""The event loop the long-running commands run on: uvloop where it is installed, else asyncio's.

uvloop (libuv) answers a UDP datagram in about half the time of asyncio's selector loop on
this machine (an echo round trip 33 us against 58 us, docs/BENCHMARKS.md), and in a lockstep
flight that round trip is paid once per quantum. ``QUADINV_EVENT_LOOP=asyncio`` selects the
standard loop (for comparison, or where uvloop misbehaves); uvloop is not available on Windows.
"""

from __future__ import annotations

import asyncio
import importlib
import logging
import os
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

T = TypeVar("T")
ENV = "QUADINV_EVENT_LOOP"
logger = logging.getLogger(__name__)


def loop_factory() -> Callable[[], asyncio.AbstractEventLoop] | None:
    """uvloop's ``new_event_loop`` unless disabled or missing (None = asyncio's default)."""
    choice = os.environ.get(ENV, "uvloop").strip().lower()
    if choice == "asyncio":
        return None
    if choice != "uvloop":
        logger.warning("%s=%r: expected uvloop or asyncio; using asyncio", ENV, choice)
        return None
    try:
        uvloop = importlib.import_module("uvloop")
    except ImportError:
        return None
    factory: Callable[[], asyncio.AbstractEventLoop] = uvloop.new_event_loop
    return factory


def loop_name() -> str:
    """``uvloop`` or ``asyncio``: what :func:`run` will use."""
    return "asyncio" if loop_factory() is None else "uvloop"


def run(coro: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run`` on the loop of :func:`loop_factory`."""
    with asyncio.Runner(loop_factory=loop_factory()) as runner:
        return runner.run(coro)
