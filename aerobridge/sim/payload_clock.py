"""A clock that runs faster than the host's, so a 5 s payload cycle takes a fraction of that.

Both the simulated board and the driver under test take the same ``ScaledClock``: every deadline
is counted in board time, only the wall-clock duration shrinks.
"""

from __future__ import annotations

import asyncio
import time


class ScaledClock:
    """Monotonic time multiplied by ``speed`` (``speed=10``: 1 s of board time in 0.1 s)."""

    def __init__(self, speed: float = 1.0) -> None:
        if speed <= 0:
            raise ValueError("speed must be positive")
        self.speed = speed
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speed

    async def sleep(self, duration_s: float) -> None:
        await asyncio.sleep(max(0.0, duration_s) / self.speed)
