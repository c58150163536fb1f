"""Frames and transforms shared by every subsystem. Pure functions, no I/O.

Frames (named in variables when it matters):
- NED: local north-east-down, metres, origin at a chosen WGS84 reference point.
- body FRD: forward-right-down, attached to a vehicle, yaw measured from north, clockwise.
- camera: OpenCV optical frame, x right, y down, z forward (out of the lens).
- board: the receiver's marker plate, x toward the receiver's right, y toward its front, z up.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt
import pymap3d

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

Vec3 = npt.NDArray[np.float64]
Mat3 = npt.NDArray[np.float64]

HandoffSide = Literal["back", "front", "left", "right"]

# Azimuth of each handoff side, in the receiver's body frame (0 = ahead, clockwise).
SIDE_AZIMUTH_DEG: dict[str, float] = {"front": 0.0, "right": 90.0, "back": 180.0, "left": -90.0}


def wrap_deg(angle_deg: float) -> float:
    """Wrap to [-180, 180)."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def wrap_rad(angle_rad: float) -> float:
    """Wrap to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class GeoPoint:
    """A WGS84 position; the altitude is above mean sea level (AMSL), as PX4 reports it."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


def ned_from_geodetic(point: GeoPoint, origin: GeoPoint) -> Vec3:
    """Local NED of ``point`` relative to ``origin`` (ellipsoidal WGS84, via pymap3d)."""
    n, e, d = pymap3d.geodetic2ned(
        point.lat_deg,
        point.lon_deg,
        point.alt_amsl_m,
        origin.lat_deg,
        origin.lon_deg,
        origin.alt_amsl_m,
    )
    return np.array([float(n), float(e), float(d)])


def geodetic_from_ned(p_ned_m: Vec3, origin: GeoPoint) -> GeoPoint:
    """The WGS84 point at local NED ``p_ned_m`` from ``origin``."""
    lat, lon, alt = pymap3d.ned2geodetic(
        float(p_ned_m[0]),
        float(p_ned_m[1]),
        float(p_ned_m[2]),
        origin.lat_deg,
        origin.lon_deg,
        origin.alt_amsl_m,
    )
    return GeoPoint(float(lat), float(lon), float(alt))


@functools.cache
def _rotation() -> type[Rotation]:
    """scipy's Rotation, imported on first use: scipy.spatial is a third of every command's
    start-up (0.36 s of 1.5 s), and most commands never rotate anything."""
    from scipy.spatial.transform import Rotation

    return Rotation


def R_ned_body(roll_deg: float, pitch_deg: float, yaw_deg: float) -> Mat3:
    """Rotation taking body-FRD vectors to NED (aerospace ZYX Euler angles)."""
    rot = _rotation().from_euler("ZYX", [yaw_deg, pitch_deg, roll_deg], degrees=True)
    return np.asarray(rot.as_matrix(), dtype=np.float64)


def R_body_cam(pitch_down_deg: float, yaw_deg: float = 0.0) -> Mat3:
    """Rotation taking camera (OpenCV) vectors to body FRD for a camera pitched down.

    At zero pitch the optical axis (cam z) is body forward, cam x is body right, cam y body down.
    """
    # Columns: the camera axes expressed in body FRD, before pitching.
    r_level = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    # Pitching the nose down is a negative rotation about body y (right) in FRD.
    r_mount = _rotation().from_euler("ZY", [yaw_deg, -pitch_down_deg], degrees=True).as_matrix()
    return np.asarray(r_mount @ r_level, dtype=np.float64)


def yaw_from_R(r_ned_body: Mat3) -> float:
    """Heading in degrees of a body rotation (ZYX yaw)."""
    return float(math.degrees(math.atan2(r_ned_body[1, 0], r_ned_body[0, 0])))


def rotate_yaw(vec_xy: tuple[float, float], yaw_deg: float) -> tuple[float, float]:
    """Rotate a horizontal vector by ``yaw_deg`` (body forward/right -> north/east)."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    x, y = vec_xy
    return (c * x - s * y, s * x + c * y)


@dataclass(frozen=True)
class HandoffPose:
    """Where the EBS must hold, in local NED, and the yaw that faces the receiver."""

    p_ned_m: Vec3
    yaw_deg: float


def handoff_pose(
    p_receiver_ned_m: Vec3,
    receiver_yaw_deg: float,
    side: HandoffSide = "back",
    vertical_separation_m: float = 0.5,
    horizontal_separation_m: float = 0.5,
) -> HandoffPose:
    """The EBS hold pose: ``horizontal_separation_m`` out on ``side`` of the receiver and
    ``vertical_separation_m`` above it, yawed to face the receiver."""
    azimuth_deg = receiver_yaw_deg + SIDE_AZIMUTH_DEG[side]
    north, east = rotate_yaw((horizontal_separation_m, 0.0), azimuth_deg)
    p = np.asarray(p_receiver_ned_m, dtype=np.float64) + np.array(
        [north, east, -vertical_separation_m]
    )
    return HandoffPose(p_ned_m=p, yaw_deg=wrap_deg(azimuth_deg + 180.0))
