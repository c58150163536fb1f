"""Test doubles for the flight tests: a virtual clock."""

from __future__ import annotations

import asyncio


class VirtualClock:
    """Simulated time: ``sleep`` advances ``now`` at once (after yielding to the loop), so timed
    logic runs deterministically and instantly."""

    def __init__(self, start_s: float = 100.0) -> None:
        self.t_s = start_s

    def now(self) -> float:
        return self.t_s

    async def sleep(self, duration_s: float) -> None:
        await asyncio.sleep(0)
        self.t_s += max(0.0, duration_s)

    def advance(self, duration_s: float) -> None:
        self.t_s += duration_s


class ManualClock:
    """Time moves only when the test calls ``advance``; sleepers wake when their deadline passes."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.t_s = start_s
        self._changed = asyncio.Condition()

    def now(self) -> float:
        return self.t_s

    async def sleep(self, duration_s: float) -> None:
        deadline = self.t_s + duration_s
        async with self._changed:
            await self._changed.wait_for(lambda: self.t_s >= deadline)

    async def advance(self, duration_s: float) -> None:
        self.t_s += duration_s
        async with self._changed:
            self._changed.notify_all()
        # Let woken sleepers run before the test looks at the result.
        for _ in range(5):
            await asyncio.sleep(0)
