"""The approach planner: to the standoff on the handoff side, around the keep-out.

Plans are lists of straight legs (waypoints in local NED). Before vision has the board the
receiver is known only by GPS, so the keep-out the planner avoids is the column inflated by both
drones' GPS uncertainty (``aerobridge.control.search``). Every leg stays at least that radius from
the receiver's reported axis: a leg that would cut the column is replaced by a radial leg to a
safe circle, an arc of chords on it (the chord step is chosen so each chord's midpoint stays
outside), and a radial leg back out. Altitude changes happen only on vertical legs outside the
column, so the EBS is never above the receiver. The close-in from the standoff is the search's
and then the lock's (vertical, then horizontal, at the end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerobridge.control.keepout import KeepOut
from aerobridge.geometry import SIDE_AZIMUTH_DEG, HandoffSide, Vec3, handoff_pose, wrap_deg


@dataclass(frozen=True)
class Waypoint:
    p_ned_m: Vec3
    yaw_deg: float  # facing the receiver
    label: str


@dataclass(frozen=True)
class ApproachGeometry:
    side: HandoffSide
    vertical_separation_m: float
    horizontal_separation_m: float
    standoff_distance_m: float  # from the receiver's reported position
    standoff_height_m: float  # above the receiver's reported height
    keepout_radius_m: float  # the column the legs avoid (inflated while only GPS is known)

    def with_standoff(self, distance_m: float, keepout_radius_m: float) -> ApproachGeometry:
        return ApproachGeometry(
            self.side,
            self.vertical_separation_m,
            self.horizontal_separation_m,
            distance_m,
            self.standoff_height_m,
            keepout_radius_m,
        )


def bearing_deg(p_from_ned_m: Vec3, p_to_ned_m: Vec3) -> float:
    return math.degrees(
        math.atan2(p_to_ned_m[1] - p_from_ned_m[1], p_to_ned_m[0] - p_from_ned_m[0])
    )


def point_at(centre_ned_m: Vec3, azimuth_deg: float, radius_m: float, down_m: float) -> Vec3:
    a = math.radians(azimuth_deg)
    return np.array(
        [centre_ned_m[0] + radius_m * math.cos(a), centre_ned_m[1] + radius_m * math.sin(a), down_m]
    )


def _facing(p_ned_m: Vec3, p_receiver_ned_m: Vec3) -> float:
    if math.hypot(p_receiver_ned_m[0] - p_ned_m[0], p_receiver_ned_m[1] - p_ned_m[1]) < 1e-6:
        return 0.0
    return bearing_deg(p_ned_m, p_receiver_ned_m)


def chord_step_deg(arc_radius_m: float, clear_radius_m: float) -> float:
    """Largest arc step whose chord stays at least ``clear_radius_m`` from the centre."""
    ratio = min(1.0, clear_radius_m / arc_radius_m)
    # A chord over angle s comes within r*cos(s/2) of the centre; cap at 30 deg for smoothness.
    return min(30.0, math.degrees(2.0 * math.acos(ratio)) * 0.95)


def arc_legs(
    centre_ned_m: Vec3,
    from_azimuth_deg: float,
    to_azimuth_deg: float,
    radius_m: float,
    down_m: float,
    clear_radius_m: float,
    label: str = "arc",
) -> list[Vec3]:
    """Points along the shorter arc (excluding the start, including the end)."""
    sweep = wrap_deg(to_azimuth_deg - from_azimuth_deg)
    step = chord_step_deg(radius_m, clear_radius_m)
    n = max(1, math.ceil(abs(sweep) / step - 1e-9)) if abs(sweep) > 1e-9 else 0
    return [
        point_at(centre_ned_m, from_azimuth_deg + sweep * (i / n), radius_m, down_m)
        for i in range(1, n + 1)
    ]


def route_around(
    p_start_ned_m: Vec3, p_goal_ned_m: Vec3, keepout: KeepOut, safe_radius_m: float
) -> list[Vec3]:
    """Horizontal route from start to goal (both at the goal's altitude after the first leg is
    flown at the start's altitude) that never cuts ``keepout``. Returns points after the start."""
    clear = keepout.radius_m
    if keepout.segment_clear(p_start_ned_m, p_goal_ned_m):
        return [np.asarray(p_goal_ned_m, dtype=np.float64)]
    c = keepout.centre_ned_m
    down = float(p_goal_ned_m[2])
    az_start = (
        keepout.azimuth_deg(p_start_ned_m)
        if keepout.horizontal_distance(p_start_ned_m) > 1e-6
        else 0.0
    )
    az_goal = keepout.azimuth_deg(p_goal_ned_m)
    r_goal = keepout.horizontal_distance(p_goal_ned_m)
    radius = max(safe_radius_m, r_goal)
    points = [point_at(c, az_start, radius, float(p_start_ned_m[2]))]
    points += arc_legs(c, az_start, az_goal, radius, float(p_start_ned_m[2]), clear)
    if abs(down - float(p_start_ned_m[2])) > 1e-9:
        points.append(point_at(c, az_goal, radius, down))
    if abs(radius - r_goal) > 1e-9:
        points.append(np.asarray(p_goal_ned_m, dtype=np.float64))
    return points


def plan_approach(
    p_start_ned_m: Vec3,
    p_receiver_ned_m: Vec3,
    receiver_yaw_deg: float,
    geom: ApproachGeometry,
) -> list[Waypoint]:
    """To the standoff point on the handoff side: climb (or stay) at the higher of our height
    and the standoff height, fly round the column, then down (or up) to the standoff height
    there. Legs that would cross the column go round it on the standoff circle."""
    keepout = KeepOut(np.asarray(p_receiver_ned_m, dtype=np.float64), geom.keepout_radius_m)
    side_az = wrap_deg(receiver_yaw_deg + SIDE_AZIMUTH_DEG[geom.side])
    standoff_down = float(p_receiver_ned_m[2]) - geom.standoff_height_m
    start = np.asarray(p_start_ned_m, dtype=np.float64)
    cruise_down = min(standoff_down, float(start[2]))
    standoff = point_at(keepout.centre_ned_m, side_az, geom.standoff_distance_m, standoff_down)
    standoff_cruise = point_at(keepout.centre_ned_m, side_az, geom.standoff_distance_m, cruise_down)

    legs: list[tuple[Vec3, str]] = []
    if keepout.horizontal_distance(start) < geom.standoff_distance_m:
        # Close to (or inside) the column: first straight out along our own bearing.
        az = keepout.azimuth_deg(start) if keepout.horizontal_distance(start) > 1e-6 else side_az
        legs.append(
            (
                point_at(keepout.centre_ned_m, az, geom.standoff_distance_m, float(start[2])),
                "escape",
            )
        )
    here = legs[-1][0] if legs else start
    legs.append((np.array([here[0], here[1], cruise_down]), "climb"))
    here = legs[-1][0]
    for p in route_around(here, standoff_cruise, keepout, geom.standoff_distance_m):
        legs.append((p, "route"))
    legs.append((standoff, "standoff"))
    # Drop zero-length legs (already at the cruise height, etc.).
    out: list[Waypoint] = []
    prev = start
    for p, label in legs:
        if float(np.linalg.norm(p - prev)) < 1e-6:
            if out and label == "standoff":
                # Already there: the point takes the key name the mission looks for.
                out[-1] = Waypoint(out[-1].p_ned_m, out[-1].yaw_deg, label)
            elif not out and label == "standoff":
                out.append(Waypoint(p, _facing(p, p_receiver_ned_m), label))
            continue
        out.append(Waypoint(p, _facing(p, p_receiver_ned_m), label))
        prev = p
    return out


def go_round_carrot(
    p_ebs_ned_m: Vec3,
    p_receiver_ned_m: Vec3,
    receiver_yaw_deg: float,
    side: HandoffSide,
    radius_m: float,
    step_deg: float,
    down_m: float,
) -> tuple[Vec3, float]:
    """The next point on the safe arc toward the handoff side, and the remaining sweep (deg).

    The EBS goes round the receiver at ``radius_m`` (outside the keep-out), one carrot step at a
    time, never across the column."""
    az_now = bearing_deg(p_receiver_ned_m, p_ebs_ned_m)
    az_goal = wrap_deg(receiver_yaw_deg + SIDE_AZIMUTH_DEG[side])
    remaining = wrap_deg(az_goal - az_now)
    step = math.copysign(min(step_deg, abs(remaining)), remaining)
    return point_at(p_receiver_ned_m, az_now + step, radius_m, down_m), remaining


def glide_carrot(
    p_ebs_ned_m: Vec3,
    p_receiver_ned_m: Vec3,
    end_radius_m: float,
    pitch_down_deg: float,
    floor_down_m: float,
    step_m: float = 0.5,
    max_off_deg: float = 12.0,
) -> Vec3:
    """The next point in along the camera's line of sight (``pitch_down_deg`` below the
    horizon, toward the receiver), so the board stays mid-image while the EBS closes in.

    The carrot is at most ``step_m`` nearer than now, on the line, and never so near that the
    receiver would be more than ``max_off_deg`` below the line seen from our present height:
    with a slower climb or descent than the horizontal speed the EBS waits for its height
    instead of running under its own view, and if it overshot (PX4's velocity response lags)
    the carrot backs out until the board is in view again. ``floor_down_m``: never below this
    (the handoff height). The bearing is ours from the receiver: the glide is radial."""
    r_now = math.hypot(*(p_ebs_ned_m[0:2] - p_receiver_ned_m[0:2]))
    above_now = float(p_receiver_ned_m[2] - p_ebs_ned_m[2])
    steepest = math.tan(math.radians(min(89.0, pitch_down_deg + max_off_deg)))
    r_t = max(end_radius_m, r_now - step_m, above_now / steepest)
    down = min(
        floor_down_m, float(p_receiver_ned_m[2]) - r_t * math.tan(math.radians(pitch_down_deg))
    )
    return point_at(p_receiver_ned_m, bearing_deg(p_receiver_ned_m, p_ebs_ned_m), r_t, down)


def side_error_deg(
    p_ebs_ned_m: Vec3, p_receiver_ned_m: Vec3, receiver_yaw_deg: float, side: HandoffSide
) -> float:
    """How far round the receiver the EBS is from its handoff side (signed, degrees)."""
    az_now = bearing_deg(p_receiver_ned_m, p_ebs_ned_m)
    return wrap_deg(receiver_yaw_deg + SIDE_AZIMUTH_DEG[side] - az_now)


def backoff_point(p_ebs_ned_m: Vec3, p_receiver_ned_m: Vec3, up_m: float, out_m: float) -> Vec3:
    """Up and radially away from the receiver: never toward the column."""
    az = bearing_deg(p_receiver_ned_m, p_ebs_ned_m)
    r = math.hypot(p_ebs_ned_m[0] - p_receiver_ned_m[0], p_ebs_ned_m[1] - p_receiver_ned_m[1])
    return point_at(p_receiver_ned_m, az, r + out_m, float(p_ebs_ned_m[2]) - up_m)


def lookout_point(
    p_ebs_ned_m: Vec3,
    ebs_yaw_deg: float,
    p_receiver_ned_m: Vec3,
    radius_m: float,
    camera_pitch_down_deg: float,
) -> Vec3:
    """Where to look for a receiver lost from view: on the line from it to the EBS, on the
    camera's slope above it, at ``radius_m`` or where the EBS already is if that is further --
    never nearer the receiver than the EBS is (the EBS flies there blind). Exactly above or
    below it: out the way the EBS faces from (any other offset, however small, gives the way out:
    a fallback at 5 cm sent the leg nearer the axis first, found by the property test)."""
    away = np.asarray(p_ebs_ned_m[0:2], dtype=np.float64) - p_receiver_ned_m[0:2]
    r_now = math.hypot(float(away[0]), float(away[1]))
    if r_now < 1e-9:
        yaw = math.radians(ebs_yaw_deg)
        away, r_now = np.array([-math.cos(yaw), -math.sin(yaw)]), 0.0
    else:
        away = away / r_now
    r = max(radius_m, r_now)
    slope = math.tan(math.radians(camera_pitch_down_deg))
    return np.array(
        [
            float(p_receiver_ned_m[0] + away[0] * r),
            float(p_receiver_ned_m[1] + away[1] * r),
            float(p_receiver_ned_m[2]) - r * slope,
        ]
    )


def handoff_target(
    p_receiver_ned_m: Vec3, receiver_yaw_deg: float, geom: ApproachGeometry
) -> tuple[Vec3, float]:
    pose = handoff_pose(
        p_receiver_ned_m,
        receiver_yaw_deg,
        geom.side,
        geom.vertical_separation_m,
        geom.horizontal_separation_m,
    )
    return pose.p_ned_m, pose.yaw_deg
