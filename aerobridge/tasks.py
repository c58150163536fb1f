"""Ending asyncio tasks for sure.

One ``task.cancel()`` is not always enough on Python 3.10-3.11: ``asyncio.wait_for`` returns the
inner result and drops a cancellation that lands while the inner awaitable completes (fixed in
3.12, CPython gh-86296). A camera read under ``wait_for`` at 30 frames a second hit that window
often enough that an EBS whose mission had ended sat until the simulator killed it (9 of 38
runs of the suite of 2026-12-21 exited -9, 20-30 s after their mission ended). Measured on 3.11.7 with a reader looping on
``wait_for`` over a busy stream (``tests/test_tasks.py``'s loop): one cancel lost in 90 of 200.
Each try loses its cancel with about that chance, so on such a reader ten tries still leave it
running about once in 3000 calls (0.45^10; 2026-12-24). More tries would cost a truly blocked
task's caller (an abort that must go on sending setpoints) more time: not changed yet.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterable
from typing import Any

CANCEL_TRIES = 10
CANCEL_WAIT_S = 0.5  # per try; the loop's own (real) time, whatever the mission's clock


async def cancel_and_wait(tasks: Iterable[asyncio.Task[Any]]) -> list[asyncio.Task[Any]]:
    """Cancel ``tasks`` and wait until they end, cancelling again any that go on; their
    results and exceptions are dropped. Returns those still running after every try."""
    given = list(tasks)
    pending = {t for t in given if not t.done()}
    for _ in range(CANCEL_TRIES):
        if not pending:
            break
        for task in pending:
            task.cancel()
        _, pending = await asyncio.wait(pending, timeout=CANCEL_WAIT_S)
    for task in given:
        if task.done() and not task.cancelled():
            task.exception()  # retrieved: no "exception was never retrieved" at exit
    return sorted(pending, key=lambda t: t.get_name())
