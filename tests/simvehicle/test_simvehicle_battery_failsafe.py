"""The simulated autopilot's battery failsafe against what PX4 v1.16 SIH did (COM_LOW_BAT_ACT 3,
SIM_BAT_MIN_PCT lowered in flight): warnings by level, a 5 s hold (COM_FAIL_ACT_T), then the
action; and the pure rules alone."""

from __future__ import annotations

import pytest

from aerobridge.sim.px4_battery_failsafe import (
    BatteryFailsafe,
    BatteryWarning,
    action_for,
    warning_level,
)
from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.px4_params import ParamStore
from tests.simvehicle.test_simvehicle_modes import airborne, make, mode, run, run_until


@pytest.mark.parametrize(
    ("percent", "level"),
    [
        (50.0, BatteryWarning.NONE),
        (14.9, BatteryWarning.LOW),
        (6.9, BatteryWarning.CRITICAL),
        (4.9, BatteryWarning.EMERGENCY),
    ],
)
def test_warning_levels_are_pxs_thresholds(percent: float, level: BatteryWarning) -> None:
    assert warning_level(percent, ParamStore()) is level


@pytest.mark.parametrize(
    ("act", "critical", "emergency"),
    [
        (0, None, None),
        (2, Px4Mode.LAND, Px4Mode.LAND),
        (3, Px4Mode.RTL, Px4Mode.LAND),
    ],
)
def test_actions_follow_com_low_bat_act(
    act: int, critical: Px4Mode | None, emergency: Px4Mode | None
) -> None:
    assert action_for(BatteryWarning.LOW, act) is None
    assert action_for(BatteryWarning.CRITICAL, act) is critical
    assert action_for(BatteryWarning.EMERGENCY, act) is emergency


def test_a_vehicle_already_returning_is_left_alone() -> None:
    entered: list[Px4Mode] = []
    fs = BatteryFailsafe(
        ParamStore({"COM_LOW_BAT_ACT": 3}), lambda _s, _t: None, lambda m, _t: entered.append(m)
    )
    fs.update(0.0, 6.0, Px4Mode.RTL, flying=True)
    fs.update(10.0, 6.0, Px4Mode.RTL, flying=True)
    assert entered == []
    assert fs.level is BatteryWarning.CRITICAL


def test_critical_battery_holds_then_returns() -> None:
    v = airborne(make(COM_LOW_BAT_ACT=3.0))
    v.autopilot.status_texts.clear()
    v.battery_drain(6.0, 20.0)

    def texts() -> list[str]:
        return [t for _, t in v.autopilot.status_texts]

    t_critical = run_until(v, lambda: len(texts()) == 2, 10.0, "critical")
    assert t_critical == pytest.approx((100.0 - 7.0) / 20.0, abs=0.5)  # 20 %/s from ~100 %
    assert texts() == [
        "Low battery level, return advised",
        "Critical battery level: switching to Return in 5 seconds",
    ]
    assert mode(v) == Px4Mode.HOLD
    t_rtl = run_until(v, lambda: mode(v) == Px4Mode.RTL, 10.0, "return")
    assert t_rtl == pytest.approx(5.0, abs=0.1)  # COM_FAIL_ACT_T
    run(v, 3.0)
    assert 5.0 < v.battery_percent < 6.0  # the fault stops at 6 %; the hover load goes on
    assert mode(v) == Px4Mode.RTL


def test_default_com_low_bat_act_only_warns() -> None:
    v = airborne(make())
    v.battery_drain(4.0, 50.0)
    run(v, 8.0)
    assert mode(v) == Px4Mode.HOLD
    texts = [t for _, t in v.autopilot.status_texts]
    assert texts[-1] == "Emergency battery level, land now"
    assert not any("switching" in t for t in texts)


def test_com_low_bat_act_2_lands_when_the_critical_levels_5_s_are_up() -> None:
    # PX4 v1.16 SIH, the receiver of the receiver_lands_low_battery scenario: "Critical battery
    # level: switching to Land in 5 seconds", the emergency level 1 s later, LAND at 5 s.
    v = airborne(make(COM_LOW_BAT_ACT=2.0))
    z0 = float(v.truth.p_ned_m[2])
    v.autopilot.status_texts.clear()
    v.battery_drain(3.0, 2.0)
    run_until(v, lambda: v.battery_percent < 7.0, 60.0, "critical")
    t_land = run_until(v, lambda: mode(v) == Px4Mode.LAND, 10.0, "land")
    assert t_land == pytest.approx(5.0, abs=0.1)
    texts = [t for _, t in v.autopilot.status_texts]
    assert texts == [
        "Low battery level, return advised",
        "Critical battery level: switching to Land in 5 seconds",
        "Emergency battery level: switching to Land",
    ]
    run(v, 3.0)
    assert float(v.truth.p_ned_m[2]) > z0 + 1.0  # coming down
