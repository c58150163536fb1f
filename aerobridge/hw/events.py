"""Events a ``PayloadClient`` publishes, and the subscription stream that carries them."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

from aerobridge.hw.protocol import FaultCode, SlidePosition


@dataclass(frozen=True)
class SlideChanged:
    t_s: float
    position: SlidePosition


@dataclass(frozen=True)
class IrChanged:
    t_s: float
    ir_mask: int


@dataclass(frozen=True)
class FaultReported:
    t_s: float
    code: FaultCode
    detail: int


@dataclass(frozen=True)
class BatteryDispensed:
    t_s: float
    slot: int


@dataclass(frozen=True)
class BoardBooted:
    """The board's boot id changed: it reset and lost its state (slide homes closed)."""

    t_s: float
    boot_id: int
    reason: str


@dataclass(frozen=True)
class BoardSilenced:
    t_s: float
    silent_for_s: float


@dataclass(frozen=True)
class BoardResponding:
    t_s: float


@dataclass(frozen=True)
class LinkLost:
    """The serial port failed (USB unplug, socket closed); the transport is reconnecting."""

    t_s: float
    reason: str


@dataclass(frozen=True)
class LinkRestored:
    t_s: float
    gap_s: float


PayloadEvent = (
    SlideChanged
    | IrChanged
    | FaultReported
    | BatteryDispensed
    | BoardBooted
    | BoardSilenced
    | BoardResponding
    | LinkLost
    | LinkRestored
)


class EventStream:
    """One subscriber's events, in order; ``async for`` over it, ``close()`` to unsubscribe.

    A subscriber that stops reading loses the oldest events rather than stalling the driver;
    ``dropped`` counts them.
    """

    def __init__(self, maxsize: int, on_close: Callable[[EventStream], None]) -> None:
        self._queue: asyncio.Queue[PayloadEvent] = asyncio.Queue(maxsize)
        self._on_close = on_close
        self.dropped = 0

    def put(self, event: PayloadEvent) -> None:
        if self._queue.full():
            self._queue.get_nowait()
            self.dropped += 1
        self._queue.put_nowait(event)

    async def get(self) -> PayloadEvent:
        return await self._queue.get()

    def drain(self) -> list[PayloadEvent]:
        """Everything queued so far, without waiting."""
        out: list[PayloadEvent] = []
        while not self._queue.empty():
            out.append(self._queue.get_nowait())
        return out

    def close(self) -> None:
        self._on_close(self)

    def __aiter__(self) -> EventStream:
        return self

    async def __anext__(self) -> PayloadEvent:
        return await self._queue.get()

    def __enter__(self) -> EventStream:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
