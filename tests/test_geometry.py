from __future__ import annotations

import numpy as np
import pytest

from aerobridge.geometry import (
    GeoPoint,
    R_body_cam,
    R_ned_body,
    geodetic_from_ned,
    handoff_pose,
    ned_from_geodetic,
    wrap_deg,
)


def test_ned_roundtrip() -> None:
    origin = GeoPoint(47.397742, 8.545594, 488.0)
    p = np.array([12.5, -7.25, -3.0])
    back = ned_from_geodetic(geodetic_from_ned(p, origin), origin)
    assert np.allclose(back, p, atol=1e-6)


def test_camera_45_down_axis_points_forward_and_down() -> None:
    r = R_body_cam(45.0)
    optical_axis_body = r @ np.array([0.0, 0.0, 1.0])
    assert np.allclose(optical_axis_body, [np.sqrt(0.5), 0.0, np.sqrt(0.5)])
    assert np.allclose(r @ np.array([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])


def test_body_rotation_yaw() -> None:
    r = R_ned_body(0.0, 0.0, 90.0)
    assert np.allclose(r @ np.array([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])


@pytest.mark.parametrize(
    ("side", "yaw", "expect_ne", "expect_yaw"),
    [
        ("back", 0.0, (-0.5, 0.0), 0.0),
        ("front", 0.0, (0.5, 0.0), -180.0),
        ("right", 90.0, (-0.5, 0.0), 0.0),
    ],
)
def test_handoff_pose(
    side: str, yaw: float, expect_ne: tuple[float, float], expect_yaw: float
) -> None:
    hp = handoff_pose(np.array([10.0, 5.0, -20.0]), yaw, side)  # type: ignore[arg-type]
    assert np.allclose(hp.p_ned_m, [10.0 + expect_ne[0], 5.0 + expect_ne[1], -20.5], atol=1e-9)
    assert wrap_deg(hp.yaw_deg - expect_yaw) == pytest.approx(0.0, abs=1e-9)
