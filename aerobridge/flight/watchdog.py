"""Offboard setpoint staleness watchdog.

MAVSDK re-sends the last setpoint at 20 Hz by itself, so a stalled mission loop would keep the
vehicle flying its last velocity until PX4's own offboard-loss timeout (which only sees MAVLink,
and MAVLink keeps flowing). This watchdog watches the *caller*: with no fresh setpoint for
``stale_s`` it trips, the owner commands zero velocity, and ``brake_s`` later HOLD.

``SetpointWatchdog`` is pure (times are passed in); ``run_watchdog`` is the small task that polls
it on an injected clock and calls the owner's actions.
"""

from __future__ import annotations

import enum
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

from aerobridge.clock import Clock


class WatchdogState(enum.Enum):
    IDLE = "idle"  # not watching (offboard not active)
    WATCHING = "watching"
    BRAKING = "braking"  # tripped: zero velocity commanded, HOLD pending
    HELD = "held"  # HOLD commanded; done until start() again


class WatchdogAction(enum.Enum):
    NONE = "none"
    SEND_ZERO = "send_zero"
    HOLD = "hold"


@dataclass
class SetpointWatchdog:
    stale_s: float
    brake_s: float
    state: WatchdogState = WatchdogState.IDLE
    last_feed_s: float = field(default=float("-inf"))
    tripped_at_s: float | None = None

    def start(self, now_s: float) -> None:
        """Begin watching; the setpoint sent with offboard start counts as the first feed."""
        self.state = WatchdogState.WATCHING
        self.last_feed_s = now_s
        self.tripped_at_s = None

    def stop(self) -> None:
        self.state = WatchdogState.IDLE

    def feed(self, now_s: float) -> bool:
        """Record a fresh setpoint. False if the watchdog has already tripped (too late)."""
        if self.state is not WatchdogState.WATCHING:
            return False
        self.last_feed_s = now_s
        return True

    def age_s(self, now_s: float) -> float:
        return now_s - self.last_feed_s

    def poll(self, now_s: float) -> WatchdogAction:
        """Advance on time alone; each action is returned exactly once."""
        if self.state is WatchdogState.WATCHING and self.age_s(now_s) > self.stale_s:
            self.state = WatchdogState.BRAKING
            self.tripped_at_s = now_s
            return WatchdogAction.SEND_ZERO
        if (
            self.state is WatchdogState.BRAKING
            and self.tripped_at_s is not None
            and now_s - self.tripped_at_s >= self.brake_s
        ):
            self.state = WatchdogState.HELD
            return WatchdogAction.HOLD
        return WatchdogAction.NONE


async def run_watchdog(
    watchdog: SetpointWatchdog,
    clock: Clock,
    period_s: float,
    on_zero: Callable[[float], Awaitable[None]],
    on_hold: Callable[[], Awaitable[None]],
) -> None:
    """Poll ``watchdog`` every ``period_s`` until it has held or been stopped.

    ``on_zero`` gets the setpoint age at the trip. Exceptions from the actions propagate, so the
    task owner sees them.
    """
    while watchdog.state in (WatchdogState.WATCHING, WatchdogState.BRAKING):
        await clock.sleep(period_s)
        now_s = clock.now()
        action = watchdog.poll(now_s)
        if action is WatchdogAction.SEND_ZERO:
            await on_zero(watchdog.age_s(now_s))
        elif action is WatchdogAction.HOLD:
            await on_hold()
