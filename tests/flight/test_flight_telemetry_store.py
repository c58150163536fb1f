"""The telemetry store: waits wake on updates and time out on the injected clock."""

from __future__ import annotations

import asyncio

import pytest

from aerobridge.flight.errors import StaleTelemetry
from aerobridge.flight.telemetry import TelemetryStore
from aerobridge.flight.types import Position
from tests.flight.flight_fakes import ManualClock


async def test_wait_until_wakes_on_update() -> None:
    clock = ManualClock()
    store = TelemetryStore(clock)
    waiter = asyncio.ensure_future(
        store.wait_until(
            lambda: store.in_air.sample is not None and store.in_air.sample.value, 10.0
        )
    )
    await asyncio.sleep(0)
    store.put(store.in_air, False)
    await asyncio.sleep(0)
    assert not waiter.done()
    store.put(store.in_air, True)
    assert await asyncio.wait_for(waiter, 5.0) is True


async def test_wait_until_times_out_on_clock_time_only() -> None:
    clock = ManualClock()
    store = TelemetryStore(clock)
    waiter = asyncio.ensure_future(store.wait_until(lambda: False, 2.0))
    for _ in range(3):  # let the wait start its timer at t = 0
        await asyncio.sleep(0)
    await clock.advance(1.0)
    assert not waiter.done()
    await clock.advance(1.5)
    assert await asyncio.wait_for(waiter, 5.0) is False


async def test_predicate_error_ends_the_wait() -> None:
    store = TelemetryStore(ManualClock())
    flag = {"raise": False}

    def check() -> bool:
        if flag["raise"]:
            raise RuntimeError("lost")
        return False

    waiter = asyncio.ensure_future(store.wait_until(check, 10.0))
    await asyncio.sleep(0)
    flag["raise"] = True
    store.notify()
    with pytest.raises(RuntimeError, match="lost"):
        await asyncio.wait_for(waiter, 5.0)


async def test_stamps_and_freshness() -> None:
    clock = ManualClock(start_s=5.0)
    store = TelemetryStore(clock)
    with pytest.raises(StaleTelemetry, match="position: no sample"):
        store.fresh(store.position, 1.0)
    sample = store.put(store.position, Position(1.0, 2.0, 3.0, 4.0))
    assert sample.t_rx_s == 5.0 and store.position.count == 1
    assert store.fresh(store.position, 1.0).alt_rel_m == 4.0
    await clock.advance(1.5)
    with pytest.raises(StaleTelemetry, match=r"1\.50 s old"):
        store.fresh(store.position, 1.0)
