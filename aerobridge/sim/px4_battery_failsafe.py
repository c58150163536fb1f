"""PX4 v1.16's battery failsafe, as the simulated autopilot runs it (no I/O).

PX4 grades the battery by BAT_LOW_THR / BAT_CRIT_THR / BAT_EMERGEN_THR (0.15 / 0.07 / 0.05 of
capacity) and acts per COM_LOW_BAT_ACT (``failsafe.cpp``, ``fromBatteryWarningActParam``):
0 warns only (PX4's default), 2 lands at critical, 3 returns at critical and lands at emergency.
Before a failsafe action it holds for COM_FAIL_ACT_T (5 s). Measured on SIH (PX4 v1.16.0,
``SIM_BAT_MIN_PCT`` lowered in flight): with COM_LOW_BAT_ACT 3, Hold for 5 s after the critical
level, then Return; with 2, as the app hears it (PX4 events through MAVSDK): "Low battery level,
return advised", "Critical battery level: switching to Land in 5 seconds", "Emergency battery
level: switching to Land", LAND 5 s after the critical level. The texts of the Return case and of
a warning-only level follow that pattern (not heard).

Warnings only escalate while armed (PX4 latches them); a disarm clears them. Assumed, not
measured: a vehicle already in the action's mode (or landing when asked to return) is left alone.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.px4_params import ParamStore

MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_WARNING = 4


class BatteryWarning(enum.IntEnum):
    NONE = 0
    LOW = 1
    CRITICAL = 2
    EMERGENCY = 3


_LEVEL = {
    BatteryWarning.CRITICAL: "Critical battery level",
    BatteryWarning.EMERGENCY: "Emergency battery level",
}
_MODE_NAME = {Px4Mode.LAND: "Land", Px4Mode.RTL: "Return"}
LOW_TEXT = "Low battery level, return advised"


def announcement(level: BatteryWarning, action: Px4Mode | None, delay_s: float) -> str:
    """What PX4 says on reaching ``level`` (its event text)."""
    if level == BatteryWarning.LOW:
        return LOW_TEXT
    if action is None:
        return f"{_LEVEL[level]}, land now"
    after = f" in {delay_s:g} seconds" if delay_s > 0 else ""
    return f"{_LEVEL[level]}: switching to {_MODE_NAME[action]}{after}"


def warning_level(remaining_percent: float, params: ParamStore) -> BatteryWarning:
    r = remaining_percent / 100.0
    if r < params.get("BAT_EMERGEN_THR"):
        return BatteryWarning.EMERGENCY
    if r < params.get("BAT_CRIT_THR"):
        return BatteryWarning.CRITICAL
    if r < params.get("BAT_LOW_THR"):
        return BatteryWarning.LOW
    return BatteryWarning.NONE


def action_for(level: BatteryWarning, com_low_bat_act: int) -> Px4Mode | None:
    """The mode PX4 switches to at this warning level, or None (a warning only)."""
    if level < BatteryWarning.CRITICAL:
        return None
    if com_low_bat_act == 2:
        return Px4Mode.LAND
    if com_low_bat_act == 3:
        return Px4Mode.RTL if level == BatteryWarning.CRITICAL else Px4Mode.LAND
    if com_low_bat_act == 1:  # Return (older PX4 value, still handled by failsafe.cpp)
        return Px4Mode.RTL
    return None


@dataclass
class _Pending:
    mode: Px4Mode
    at_s: float


class BatteryFailsafe:
    """Call ``update`` every autopilot step; it switches modes through ``enter``."""

    def __init__(
        self,
        params: ParamStore,
        say: Callable[[int, str], None],
        enter: Callable[[Px4Mode, float], None],
    ) -> None:
        self.params = params
        self._say = say
        self._enter = enter
        self.level = BatteryWarning.NONE
        self._pending: _Pending | None = None

    def reset(self) -> None:
        self.level = BatteryWarning.NONE
        self._pending = None

    def update(self, t_s: float, remaining_percent: float, mode: Px4Mode, flying: bool) -> None:
        level = warning_level(remaining_percent, self.params)
        if level > self.level:
            self.level = level
            action = action_for(level, int(self.params.get("COM_LOW_BAT_ACT")))
            pending = self._pending
            # An escalation while a switch is already counting down keeps its time (PX4: the
            # emergency's Land came when the critical level's 5 s were up).
            delay = 0.0 if pending is not None else max(0.0, self.params.get("COM_FAIL_ACT_T"))
            severity = (
                MAV_SEVERITY_WARNING if level == BatteryWarning.LOW else MAV_SEVERITY_CRITICAL
            )
            self._say(severity, announcement(level, action, delay))
            if action is not None and flying and not _satisfied(mode, action):
                if pending is None and delay > 0.0:
                    self._enter(Px4Mode.HOLD, t_s)
                at_s = pending.at_s if pending is not None else t_s + delay
                self._pending = _Pending(action, at_s)
        p = self._pending
        if p is not None and t_s >= p.at_s:
            self._pending = None
            if flying and not _satisfied(mode, p.mode):
                self._enter(p.mode, t_s)


def _satisfied(mode: Px4Mode, action: Px4Mode) -> bool:
    return mode == action or (action == Px4Mode.RTL and mode == Px4Mode.LAND)
