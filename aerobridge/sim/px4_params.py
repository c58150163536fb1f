"""The few PX4 parameters the simulated autopilot keeps, with PX4's bytewise MAVLink encoding."""

from __future__ import annotations

import struct
from dataclasses import dataclass

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass
class Param:
    name: str
    value: float
    param_type: int  # MAV_PARAM_TYPE_*


# PX4 v1.16 names and defaults (RTL_RETURN_ALT: v1.16's 30 m).
_DEFAULTS: tuple[tuple[str, float, int], ...] = (
    ("MIS_TAKEOFF_ALT", 2.5, MAV_PARAM_TYPE_REAL32),
    ("RTL_RETURN_ALT", 30.0, MAV_PARAM_TYPE_REAL32),
    ("RTL_DESCEND_ALT", 10.0, MAV_PARAM_TYPE_REAL32),
    ("COM_OF_LOSS_T", 1.0, MAV_PARAM_TYPE_REAL32),
    ("COM_OBL_RC_ACT", 0.0, MAV_PARAM_TYPE_INT32),
    ("COM_DISARM_LAND", 2.0, MAV_PARAM_TYPE_REAL32),
    ("COM_DISARM_PRFLT", 10.0, MAV_PARAM_TYPE_REAL32),
    ("COM_LOW_BAT_ACT", 0.0, MAV_PARAM_TYPE_INT32),
    ("COM_FAIL_ACT_T", 5.0, MAV_PARAM_TYPE_REAL32),
    ("BAT_LOW_THR", 0.15, MAV_PARAM_TYPE_REAL32),
    ("BAT_CRIT_THR", 0.07, MAV_PARAM_TYPE_REAL32),
    ("BAT_EMERGEN_THR", 0.05, MAV_PARAM_TYPE_REAL32),
    ("MPC_XY_CRUISE", 5.0, MAV_PARAM_TYPE_REAL32),
    ("MPC_Z_V_AUTO_UP", 3.0, MAV_PARAM_TYPE_REAL32),
    ("MPC_Z_V_AUTO_DN", 1.5, MAV_PARAM_TYPE_REAL32),
    ("MPC_TKO_SPEED", 1.5, MAV_PARAM_TYPE_REAL32),
    ("MPC_LAND_SPEED", 0.7, MAV_PARAM_TYPE_REAL32),
    ("MPC_LAND_ALT1", 10.0, MAV_PARAM_TYPE_REAL32),
    ("MPC_LAND_ALT2", 5.0, MAV_PARAM_TYPE_REAL32),
    ("MPC_LAND_ALT3", 1.0, MAV_PARAM_TYPE_REAL32),
    ("MPC_LAND_CRWL", 0.3, MAV_PARAM_TYPE_REAL32),
    ("MPC_ACC_HOR", 3.0, MAV_PARAM_TYPE_REAL32),
    ("MPC_JERK_AUTO", 4.0, MAV_PARAM_TYPE_REAL32),
    ("NAV_ACC_RAD", 2.0, MAV_PARAM_TYPE_REAL32),
    ("MAV_SYS_ID", 1.0, MAV_PARAM_TYPE_INT32),
    ("MAV_TYPE", 2.0, MAV_PARAM_TYPE_INT32),
    ("SYS_AUTOSTART", 10016.0, MAV_PARAM_TYPE_INT32),
)


class ParamStore:
    """Name -> value, in a stable order (the MAVLink param index)."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._params: dict[str, Param] = {n: Param(n, v, t) for n, v, t in _DEFAULTS}
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self._params)

    def names(self) -> list[str]:
        return list(self._params)

    def get(self, name: str) -> float:
        return self._params[name].value

    def lookup(self, name: str) -> Param | None:
        return self._params.get(name)

    def by_index(self, index: int) -> Param | None:
        names = self.names()
        return self._params[names[index]] if 0 <= index < len(names) else None

    def index_of(self, name: str) -> int:
        return self.names().index(name)

    def set(self, name: str, value: float) -> Param:
        """Set a known parameter; ints are rounded. Raises KeyError for an unknown name."""
        p = self._params[name]
        p.value = float(round(value)) if p.param_type == MAV_PARAM_TYPE_INT32 else float(value)
        return p


def encode_value(p: Param) -> float:
    """PARAM_VALUE's float field: PX4 sends int32 bytes reinterpreted as a float (bytewise)."""
    if p.param_type == MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(p.value)))[0])
    return p.value


def decode_value(raw: float, param_type: int) -> float:
    """The inverse of ``encode_value`` for a PARAM_SET's float field."""
    if param_type in (MAV_PARAM_TYPE_INT32, 1, 2, 3, 4, 5):
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)
