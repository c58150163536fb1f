"""The downwash model against the paper's Section 3 numbers and the flight result's shape."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from aerobridge.sim.downwash import (
    Airframe,
    CalibrationPoint,
    DownwashParams,
    calibration_table,
    downwash_effect,
    fit_params,
    overlap_fraction,
    stand_outflow_below_m_s,
    stand_thrust_gf,
)


@pytest.mark.parametrize("point", calibration_table(), ids=lambda p: p.what)
def test_fit_reproduces_paper_numbers(point: CalibrationPoint) -> None:
    assert abs(point.model - point.paper) <= point.tolerance


def test_stand_numbers_explicitly() -> None:
    assert stand_thrust_gf(0.15, 0.0) == pytest.approx(1200.0, abs=10.0)
    assert stand_thrust_gf(0.15, 0.5) == pytest.approx(1000.0, abs=20.0)
    assert stand_thrust_gf(0.60, 0.5) > 1150.0  # little change at 60 cm
    assert stand_outflow_below_m_s(0.15, 1.0) == pytest.approx(14.0, abs=0.5)
    assert stand_outflow_below_m_s(0.30, 0.0) == pytest.approx(9.6, abs=0.2)


def test_thrust_loss_grows_with_overlap_and_shrinks_with_separation() -> None:
    for alt in (0.15, 0.30, 0.45, 0.60):
        t = [stand_thrust_gf(alt, ov) for ov in (0.0, 0.5, 1.0)]
        assert t[0] > t[1] > t[2]
    for ov in (0.5, 1.0):
        t = [stand_thrust_gf(alt, ov) for alt in (0.15, 0.30, 0.45, 0.60)]
        assert all(a < b for a, b in itertools.pairwise(t))


def test_shipped_constants_are_the_fit() -> None:
    fitted = fit_params()
    shipped = DownwashParams()
    assert fitted.jet_spread == pytest.approx(shipped.jet_spread, rel=0.02, abs=0.005)
    assert fitted.jet_decay_length_m == pytest.approx(shipped.jet_decay_length_m, rel=0.02)
    assert fitted.thrust_loss_gain == pytest.approx(shipped.thrust_loss_gain, rel=0.02)


def test_handoff_pose_is_about_half_overlap() -> None:
    lower = Airframe(np.zeros(3), 0.0)
    upper = Airframe(np.array([-0.5, 0.0, -0.5]), 0.0)
    assert overlap_fraction(upper, lower, DownwashParams()) == pytest.approx(0.5, abs=0.05)


def test_no_effect_on_the_upper_drone() -> None:
    lower = Airframe(np.zeros(3), 0.0)
    upper = Airframe(np.array([0.0, 0.0, -0.5]), 0.0)
    effect = downwash_effect(lower, upper)  # the "upper" argument is below: nothing
    assert effect.thrust_scale == 1.0
    assert effect.buffet_sigma_m_s2 == 0.0


def test_disturbance_is_largest_right_beneath_and_falls_off() -> None:
    lower = Airframe(np.zeros(3), 0.0)
    below = [
        downwash_effect(Airframe(np.array([0.0, 0.0, -z]), 0.0), lower).buffet_sigma_m_s2
        for z in (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)
    ]
    assert all(a > b for a, b in itertools.pairwise(below))
    aside = [
        downwash_effect(Airframe(np.array([x, 0.0, -1.5]), 0.0), lower).buffet_sigma_m_s2
        for x in (0.0, 0.5, 1.0, 2.0)
    ]
    assert all(a > b for a, b in itertools.pairwise(aside))
    assert aside[-1] < 0.01 * aside[0]


def test_coaxial_close_loses_thrust_handoff_pose_little() -> None:
    lower = Airframe(np.zeros(3), 0.0)
    coaxial = downwash_effect(Airframe(np.array([0.0, 0.0, -0.3]), 0.0), lower)
    handoff = downwash_effect(Airframe(np.array([-0.5, 0.0, -0.5]), 0.0), lower)
    assert coaxial.thrust_scale < 0.9
    assert handoff.thrust_scale > 0.95
    # The weak (rear) rotors pull the drone toward the upper drone's side.
    assert handoff.accel_ned_m_s2[0] < 0.0
