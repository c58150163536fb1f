"""The approach planner: vertical-then-horizontal (V-H) to the handoff, around the keep-out.

Plans are lists of straight legs (waypoints in local NED). Every leg stays at least the keep-out
radius from the receiver's vertical axis: a leg that would cut the column is replaced by a radial
leg to a safe circle, an arc of chords on it (the chord step is chosen so each chord's midpoint
stays outside), and a radial leg back out. Altitude changes happen only on vertical legs outside
the column, so the EBS is never above the receiver.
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
    standoff_distance_m: float
    standoff_extra_altitude_m: float
    acquire_distance_m: float
    search_extra_altitude_m: float
    keepout_radius_m: float
    keepout_margin_m: float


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
    """The V-H approach: to the standoff point on the handoff side at the higher altitude, down
    to the search height (the handoff height plus ``search_extra_altitude_m``) still at the
    standoff distance, then horizontally in to the acquisition point. Legs that would cross the
    column go round it on the standoff circle."""
    keepout = KeepOut(
        np.asarray(p_receiver_ned_m, dtype=np.float64),
        geom.keepout_radius_m + geom.keepout_margin_m,
    )
    side_az = wrap_deg(receiver_yaw_deg + SIDE_AZIMUTH_DEG[geom.side])
    handoff_down = float(p_receiver_ned_m[2]) - geom.vertical_separation_m
    low_down = handoff_down - min(geom.search_extra_altitude_m, geom.standoff_extra_altitude_m)
    high_down = handoff_down - geom.standoff_extra_altitude_m
    standoff_high = point_at(keepout.centre_ned_m, side_az, geom.standoff_distance_m, high_down)
    standoff_low = point_at(keepout.centre_ned_m, side_az, geom.standoff_distance_m, low_down)
    acquire = point_at(keepout.centre_ned_m, side_az, geom.acquire_distance_m, low_down)

    start = np.asarray(p_start_ned_m, dtype=np.float64)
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
    # Climb (or descend) to the standoff altitude before any horizontal leg near the receiver.
    here = legs[-1][0] if legs else start
    legs.append((np.array([here[0], here[1], min(high_down, float(here[2]))]), "climb"))
    here = legs[-1][0]
    for p in route_around(here, standoff_high, keepout, geom.standoff_distance_m):
        legs.append((p, "route"))
    legs[-1] = (standoff_high, "standoff_high")
    legs.append((standoff_low, "standoff_low"))
    legs.append((acquire, "acquire"))
    # Drop zero-length legs (already at the standoff altitude, etc.).
    out: list[Waypoint] = []
    prev = start
    for p, label in legs:
        if float(np.linalg.norm(p - prev)) < 1e-6:
            if out and label not in ("climb", "route"):
                # Already there: the point takes the key name the mission looks for.
                out[-1] = Waypoint(out[-1].p_ned_m, out[-1].yaw_deg, label)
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


def search_points(
    p_receiver_ned_m: Vec3,
    side_azimuth_deg: float,
    view_distance_m: float,
    down_m: float,
    step_m: float,
    radius_m: float,
    clear_radius_m: float,
) -> list[Vec3]:
    """Viewpoints of the expanding search, for candidate receiver positions on a grid of
    ``step_m`` within ``radius_m`` of the reported position: each ``view_distance_m`` out from
    its candidate on the handoff side, so the camera, facing the same way from every point, looks
    straight at that candidate.

    Order: the nominal viewpoint first, then rows across the approach from the nearest row
    inward (a lawnmower that only ever advances toward the receiver): a receiver displaced toward
    the EBS enters the view ahead before the EBS reaches it. Viewpoints never go past the
    reported position (the far side is seen from the near side, or found by the go-round), and
    none comes within ``clear_radius_m`` of it."""
    side = np.array(
        [math.cos(math.radians(side_azimuth_deg)), math.sin(math.radians(side_azimuth_deg)), 0.0]
    )
    across = np.array([-side[1], side[0], 0.0])
    n = int(radius_m // step_m)
    base = np.array([p_receiver_ned_m[0], p_receiver_ned_m[1], down_m])
    rows: list[list[Vec3]] = []
    for i in range(n, -n - 1, -1):  # along the side: nearest row (largest offset) first
        along = i * step_m + view_distance_m
        row = [
            base + along * side + j * step_m * across
            for j in range(-n, n + 1)
            if math.hypot(i, j) * step_m <= radius_m + 1e-9
        ]
        row = [p for p in row if math.hypot(*(p[0:2] - base[0:2])) >= clear_radius_m]
        if along < clear_radius_m or not row:
            continue
        rows.append(row if len(rows) % 2 == 0 else row[::-1])
    nominal = base + view_distance_m * side
    pts = [nominal] + [p for row in rows for p in row if not np.allclose(p, nominal)]
    return pts


@dataclass(frozen=True)
class SearchPoint:
    p_ned_m: Vec3
    yaw_deg: float
    look: bool  # dwell and look here (False: a transit point between sides)


def search_route(
    p_receiver_ned_m: Vec3,
    side_azimuth_deg: float,
    view_distance_m: float,
    down_m: float,
    step_m: float,
    radius_m: float,
    clear_radius_m: float,
    sides: int = 4,
) -> list[SearchPoint]:
    """The whole coarse search: a lawnmower (``search_points``) from the handoff side, then from
    each of the other sides in turn. Between sides the EBS backs out the way it came in (ground
    it has already looked over) to a circle outside every candidate position plus the keep-out,
    and goes round on that circle in chords that stay outside it."""
    outer = view_distance_m + radius_m + clear_radius_m
    route: list[SearchPoint] = []
    for k in range(sides):
        az = wrap_deg(side_azimuth_deg + 360.0 * k / sides)
        facing = wrap_deg(az + 180.0)
        if k > 0:
            prev_az = wrap_deg(side_azimuth_deg + 360.0 * (k - 1) / sides)
            route.append(
                SearchPoint(point_at(p_receiver_ned_m, prev_az, outer, down_m), facing, False)
            )
            for p in arc_legs(
                p_receiver_ned_m, prev_az, az, outer, down_m, radius_m + clear_radius_m
            ):
                route.append(SearchPoint(p, bearing_deg(p, p_receiver_ned_m), False))
        pts = search_points(
            p_receiver_ned_m, az, view_distance_m, down_m, step_m, radius_m, clear_radius_m
        )
        route += [SearchPoint(p, facing, True) for p in pts]
    return route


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
