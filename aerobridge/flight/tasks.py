"""A small owner for background tasks (py3.10 has no TaskGroup): spawn, log failures, cancel all."""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from typing import Any

from aerobridge.tasks import cancel_and_wait


class TaskOwner:
    """Holds strong references to its tasks; a task that dies with an error is logged, not lost."""

    def __init__(self, log: Any, event_prefix: str = "flight.task") -> None:
        self._log = log
        self._prefix = event_prefix
        self._tasks: set[asyncio.Task[Any]] = set()

    def spawn(self, coro: Coroutine[Any, Any, Any], name: str) -> asyncio.Task[Any]:
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._tasks.add(task)
        task.add_done_callback(self._done)
        return task

    def _done(self, task: asyncio.Task[Any]) -> None:
        self._tasks.discard(task)
        if task.cancelled():
            return
        err = task.exception()
        if err is not None:
            self._log.error(
                f"{self._prefix}.failed",
                task=task.get_name(),
                error=repr(err),
                exc_info=(type(err), err, err.__traceback__),
            )

    def __len__(self) -> int:
        return len(self._tasks)

    async def cancel_all(self) -> None:
        stuck = await cancel_and_wait(list(self._tasks))
        if stuck:
            self._log.error(f"{self._prefix}.not_ending", tasks=[t.get_name() for t in stuck])
