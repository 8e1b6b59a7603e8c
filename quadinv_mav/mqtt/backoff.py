"""Jittered exponential backoff for reconnects ("equal jitter": half fixed, half random)."""

from __future__ import annotations

import asyncio
import random
from dataclasses import dataclass, field


@dataclass
class Backoff:
    initial_s: float = 0.1
    max_s: float = 10.0
    factor: float = 2.0
    rng: random.Random = field(default_factory=random.Random)
    attempt: int = 0

    def __post_init__(self) -> None:
        if not 0.0 < self.initial_s <= self.max_s:
            raise ValueError("backoff: need 0 < initial_s <= max_s")
        if self.factor < 1.0:
            raise ValueError("backoff: factor must be >= 1")

    def next_delay_s(self) -> float:
        """The delay before the next attempt, in [d/2, d] with d = min(max, initial*factor^n)."""
        d = min(self.max_s, self.initial_s * self.factor ** min(self.attempt, 64))
        self.attempt += 1
        return d / 2.0 + self.rng.uniform(0.0, d / 2.0)

    def reset(self) -> None:
        self.attempt = 0

    async def sleep(self, delay_s: float) -> None:
        """Wait before the next attempt (a seam for tests that must order events exactly)."""
        await asyncio.sleep(delay_s)
