"""PX4 encodings the vehicle must get exactly right: custom_mode, bytewise params, intervals."""

from __future__ import annotations

import pytest

from aerobridge.sim import px4_telemetry as tm
from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.px4_params import (
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    ParamStore,
    decode_value,
    encode_value,
)


@pytest.mark.parametrize(
    ("mode", "custom_mode"),
    [
        (Px4Mode.HOLD, 0x03040000),
        (Px4Mode.TAKEOFF, 0x02040000),
        (Px4Mode.LAND, 0x06040000),
        (Px4Mode.RTL, 0x05040000),
        (Px4Mode.MISSION, 0x04040000),
        (Px4Mode.POSITION, 0x00030000),
        (Px4Mode.OFFBOARD, 0x00060000),
    ],
)
def test_custom_mode_is_main_shl_16_or_sub_shl_24(mode: Px4Mode, custom_mode: int) -> None:
    assert mode.custom_mode == custom_mode
    assert Px4Mode.from_custom_mode(custom_mode) is mode


def test_unknown_modes_decode_to_none_and_posctl_sub_modes_to_position() -> None:
    assert Px4Mode.from_main_sub(1, 0) is None  # MANUAL: not flown here
    assert Px4Mode.from_main_sub(3, 1) is Px4Mode.POSITION


def test_int_params_are_bytewise_and_floats_plain() -> None:
    store = ParamStore({"MAV_SYS_ID": 3, "MIS_TAKEOFF_ALT": 4.25})
    sysid = store.lookup("MAV_SYS_ID")
    alt = store.lookup("MIS_TAKEOFF_ALT")
    assert sysid is not None and sysid.param_type == MAV_PARAM_TYPE_INT32
    assert alt is not None and alt.param_type == MAV_PARAM_TYPE_REAL32
    raw = encode_value(sysid)
    assert raw != 3.0  # int32 bytes reinterpreted, not a C cast
    assert decode_value(raw, MAV_PARAM_TYPE_INT32) == 3.0
    assert encode_value(alt) == 4.25
    with pytest.raises(KeyError):
        store.set("NOT_A_PARAM", 1.0)


def test_stream_schedule_defaults_and_set_message_interval() -> None:
    sched = tm.StreamSchedule()
    counts: dict[str, int] = {}
    for tick in range(tm.TICK_HZ):  # one second
        for name in sched.due(tick):
            counts[name] = counts.get(name, 0) + 1
    assert counts["HEARTBEAT"] == 1
    assert counts["ATTITUDE"] == 50
    assert 30 <= counts["GLOBAL_POSITION_INT"] <= 50
    assert counts["EXTENDED_SYS_STATE"] == 5
    assert 1 <= counts["SYS_STATUS"] <= 2 and counts["BATTERY_STATUS"] == 1
    assert sched.set_interval(30, 100_000)  # ATTITUDE at 10 Hz
    assert sched.periods["ATTITUDE"] == 10
    assert sched.set_interval(30, -1) and sched.periods["ATTITUDE"] == 0
    assert sched.set_interval(30, 0) and sched.periods["ATTITUDE"] == 2
    assert not sched.set_interval(9999, 1000)
