"""``cancel_and_wait`` ends a task even where one ``cancel()`` is lost.

The loss is real on Python 3.10-3.11: a task looping on ``asyncio.wait_for`` over a busy stream
(a camera read at frame rate) returns the data and drops the cancel that lands as the read
completes. Measured with this very loop on 3.11.7: one cancel lost in 90 of 200 trials.
"""

from __future__ import annotations

import asyncio
import random
import time

import pytest

from aerobridge import tasks
from aerobridge.tasks import cancel_and_wait


async def _busy_stream_reader(q: asyncio.Queue[bytes], rng: random.Random) -> None:
    while True:
        await asyncio.wait_for(q.get(), 2.0)
        await asyncio.to_thread(time.sleep, rng.uniform(0.0, 0.001))  # the frame's processing


async def _producer(q: asyncio.Queue[bytes], rng: random.Random) -> None:
    while True:
        await asyncio.sleep(rng.uniform(0.0, 0.002))
        q.put_nowait(b"frame")


async def test_a_reader_on_a_busy_stream_always_ends(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tasks, "CANCEL_WAIT_S", 0.05)  # the retries' pace, not their number
    # Each try loses its cancel with about the same chance here (0.45: 1 of 300 trials needed
    # 9 tries), so 10 tries failed this test about once in 120 runs (a fresh-clone CI run met
    # it); 30 test the mechanism, not that tail (the app keeps 10: aerobridge/tasks.py).
    monkeypatch.setattr(tasks, "CANCEL_TRIES", 30)
    rng = random.Random(7)
    for _ in range(25):
        q: asyncio.Queue[bytes] = asyncio.Queue()
        producer = asyncio.create_task(_producer(q, rng))
        reader = asyncio.create_task(_busy_stream_reader(q, rng), name="reader")
        await asyncio.sleep(rng.uniform(0.005, 0.02))
        stuck = await cancel_and_wait([reader])
        assert stuck == [] and reader.done()
        assert await cancel_and_wait([producer]) == []


async def test_results_and_errors_of_ended_tasks_are_dropped() -> None:
    async def fails() -> None:
        raise ValueError("boom")

    async def returns() -> int:
        return 3

    tasks = [asyncio.create_task(fails()), asyncio.create_task(returns())]
    await asyncio.sleep(0)
    assert await cancel_and_wait(tasks) == []
    assert all(t.done() for t in tasks)
