"""STATUSTEXT as PX4's mavlink stream sends it (streams/STATUSTEXT.hpp): ids and chunks."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.io


async def test_texts_over_50_characters_arrive_in_chunks_with_one_id(lockstep) -> None:
    sim, client = lockstep
    long = "".join(chr(ord("a") + i % 26) for i in range(120))
    sim.statustext("short one", 6)
    sim.statustext(long, 2)
    sim.statustext("x" * 50, 4)  # exactly one chunk
    sim.flush()
    await client.command(520)  # a round trip: what was sent before it has arrived
    msgs = [m for m in client.log if m.get_type() == "STATUSTEXT"]
    first = msgs[0].id
    assert [(m.id - first, m.chunk_seq, len(m.text)) for m in msgs] == [
        (0, 0, 9), (1, 0, 50), (1, 1, 50), (1, 2, 20), (2, 0, 50)]
    assert "".join(m.text for m in msgs[1:4]) == long
    assert {m.severity for m in msgs[1:4]} == {2}


async def test_texts_are_cut_at_px4s_126_characters(lockstep) -> None:
    sim, client = lockstep
    sim.statustext("y" * 200, 4)
    sim.flush()
    await client.command(520)
    msgs = [m for m in client.log if m.get_type() == "STATUSTEXT"]
    assert [len(m.text) for m in msgs] == [50, 50, 26] and [m.chunk_seq for m in msgs] == [0, 1, 2]
