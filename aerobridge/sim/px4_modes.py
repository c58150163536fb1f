"""PX4 flight modes and their MAVLink ``custom_mode`` encoding (main << 16 | sub << 24)."""

from __future__ import annotations

import enum

# PX4 main modes (px4_custom_mode.h)
_MAIN_POSCTL = 3
_MAIN_AUTO = 4
_MAIN_OFFBOARD = 6
# PX4 AUTO sub modes
_SUB_TAKEOFF = 2
_SUB_LOITER = 3
_SUB_MISSION = 4
_SUB_RTL = 5
_SUB_LAND = 6


class Px4Mode(enum.Enum):
    """The modes the simulated autopilot flies; value is (main, sub)."""

    POSITION = (_MAIN_POSCTL, 0)
    HOLD = (_MAIN_AUTO, _SUB_LOITER)
    TAKEOFF = (_MAIN_AUTO, _SUB_TAKEOFF)
    MISSION = (_MAIN_AUTO, _SUB_MISSION)
    RTL = (_MAIN_AUTO, _SUB_RTL)
    LAND = (_MAIN_AUTO, _SUB_LAND)
    OFFBOARD = (_MAIN_OFFBOARD, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @staticmethod
    def from_main_sub(main: int, sub: int) -> Px4Mode | None:
        for mode in Px4Mode:
            if mode.value == (main, sub):
                return mode
        if main == _MAIN_POSCTL:
            return Px4Mode.POSITION  # POSCTL sub modes (orbit, slow) fly as position here
        return None

    @staticmethod
    def from_custom_mode(custom_mode: int) -> Px4Mode | None:
        return Px4Mode.from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
