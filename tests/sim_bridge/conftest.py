"""Fixtures of the emulator tests."""

from __future__ import annotations

from collections.abc import AsyncIterator

import pytest
from simclient import LockstepClient, start

from sim_bridge import SimBridge


@pytest.fixture
async def lockstep() -> AsyncIterator[tuple[SimBridge, LockstepClient]]:
    """An emulator (sih_quadx, lockstep, free port) and a raw pymavlink client talking to it."""
    sim, client, tr = await start()
    try:
        yield sim, client
    finally:
        await sim.aclose()
        tr.close()
