"""Pure watchdog logic and its task, on simulated time."""

from __future__ import annotations

import pytest

from aerobridge.flight.watchdog import (
    SetpointWatchdog,
    WatchdogAction,
    WatchdogState,
    run_watchdog,
)
from tests.flight.flight_fakes import VirtualClock


def test_fresh_feeds_never_trip() -> None:
    wd = SetpointWatchdog(stale_s=0.3, brake_s=0.5)
    wd.start(0.0)
    t = 0.0
    for _ in range(100):
        t += 0.25
        assert wd.poll(t) is WatchdogAction.NONE
        assert wd.feed(t)
    assert wd.state is WatchdogState.WATCHING


def test_trip_then_hold_after_brake_each_once() -> None:
    wd = SetpointWatchdog(stale_s=0.3, brake_s=0.5)
    wd.start(10.0)
    assert wd.poll(10.29) is WatchdogAction.NONE
    assert wd.poll(10.31) is WatchdogAction.SEND_ZERO
    assert wd.state.value == "braking"
    assert wd.poll(10.5) is WatchdogAction.NONE
    assert wd.poll(10.82) is WatchdogAction.HOLD
    assert wd.state.value == "held"
    assert wd.poll(20.0) is WatchdogAction.NONE


def test_feed_after_trip_is_refused() -> None:
    wd = SetpointWatchdog(stale_s=0.3, brake_s=0.5)
    wd.start(0.0)
    assert wd.poll(1.0) is WatchdogAction.SEND_ZERO
    assert not wd.feed(1.0)
    assert wd.poll(1.6) is WatchdogAction.HOLD


def test_idle_and_stopped_watchdog_do_nothing() -> None:
    wd = SetpointWatchdog(stale_s=0.3, brake_s=0.5)
    assert wd.poll(1e6) is WatchdogAction.NONE
    assert not wd.feed(0.0)
    wd.start(0.0)
    wd.stop()
    assert wd.poll(100.0) is WatchdogAction.NONE


def test_restart_clears_trip() -> None:
    wd = SetpointWatchdog(stale_s=0.3, brake_s=0.0)
    wd.start(0.0)
    assert wd.poll(1.0) is WatchdogAction.SEND_ZERO
    assert wd.poll(1.0) is WatchdogAction.HOLD
    wd.start(2.0)
    assert wd.feed(2.1)
    assert wd.poll(2.2) is WatchdogAction.NONE


async def test_task_zero_then_hold_on_clock_time() -> None:
    clock = VirtualClock(start_s=0.0)
    wd = SetpointWatchdog(stale_s=0.3, brake_s=0.5)
    events: list[tuple[str, float]] = []

    async def on_zero(age_s: float) -> None:
        events.append(("zero", clock.now()))
        assert age_s > 0.3

    async def on_hold() -> None:
        events.append(("hold", clock.now()))

    wd.start(clock.now())
    await run_watchdog(wd, clock, 0.05, on_zero, on_hold)
    assert [e[0] for e in events] == ["zero", "hold"]
    t_zero, t_hold = events[0][1], events[1][1]
    assert t_zero == pytest.approx(0.35, abs=0.051)
    assert t_hold - t_zero == pytest.approx(0.5, abs=0.051)
    assert wd.state is WatchdogState.HELD


async def test_task_exits_when_stopped_without_acting() -> None:
    wd = SetpointWatchdog(stale_s=0.3, brake_s=0.5)
    called: list[str] = []

    async def on_zero(_age_s: float) -> None:
        called.append("zero")

    async def on_hold() -> None:
        called.append("hold")

    wd.start(0.0)

    class FeedingClock(VirtualClock):
        async def sleep(self, duration_s: float) -> None:
            await super().sleep(duration_s)
            if self.t_s < 5.0:
                assert wd.feed(self.t_s)
            else:
                wd.stop()

    await run_watchdog(wd, FeedingClock(0.0), 0.1, on_zero, on_hold)
    assert called == []
