"""The approach planner and the keep-out, including property tests from any start position."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aerobridge.control.approach import (
    ApproachGeometry,
    arc_legs,
    backoff_point,
    go_round_carrot,
    plan_approach,
    search_points,
    side_error_deg,
)
from aerobridge.control.keepout import KeepOut
from aerobridge.geometry import SIDE_AZIMUTH_DEG, HandoffSide, handoff_pose, wrap_deg

GEOM = ApproachGeometry(
    side="back",
    vertical_separation_m=0.5,
    horizontal_separation_m=0.5,
    standoff_distance_m=2.5,
    standoff_extra_altitude_m=2.0,
    acquire_distance_m=1.0,
    search_extra_altitude_m=0.5,
    keepout_radius_m=0.40,
    keepout_margin_m=0.05,
)

coord = st.floats(-60.0, 60.0, allow_nan=False)
small = st.floats(-3.0, 3.0, allow_nan=False)
yaw = st.floats(-180.0, 180.0, allow_nan=False)
side: st.SearchStrategy[HandoffSide] = st.sampled_from(["back", "front", "left", "right"])


def test_segment_distance() -> None:
    k = KeepOut(np.zeros(3), 0.4)
    assert math.isclose(k.segment_distance(np.array([-1.0, 0.3, 0]), np.array([1.0, 0.3, 5])), 0.3)
    assert not k.segment_clear(np.array([-1.0, 0.3, 0]), np.array([1.0, 0.3, 0]))
    assert k.segment_clear(np.array([-1.0, 0.5, 0]), np.array([1.0, 0.5, 0]))
    assert math.isclose(k.segment_distance(np.array([1.0, 0, 0]), np.array([2.0, 0, 0])), 1.0)


def _check_plan(start: np.ndarray, rec: np.ndarray, ryaw: float, s: HandoffSide) -> None:
    geom = ApproachGeometry(**{**GEOM.__dict__, "side": s})
    plan = plan_approach(start, rec, ryaw, geom)
    keep = KeepOut(rec, geom.keepout_radius_m)
    pts = [start] + [w.p_ned_m for w in plan]
    first = 0
    if keep.contains(start):
        # Starting inside the column: the first leg only leads outward (radially).
        a, b = pts[0], pts[1]
        assert plan[0].label == "escape"
        assert keep.horizontal_distance(b) > keep.horizontal_distance(a)
        assert keep.segment_distance(a, b) >= keep.horizontal_distance(a) - 1e-3
        first = 1
    for a, b in zip(pts[first:-1], pts[first + 1 :], strict=True):
        assert keep.segment_distance(a, b) >= geom.keepout_radius_m - 1e-9, plan
    # Vertical, then horizontal: the low standoff is straight below the high one, at the
    # handoff height, and the close-in is level and ends on the handoff side.
    labels = [w.label for w in plan]
    assert labels[-3:] == ["standoff_high", "standoff_low", "acquire"]
    high, low, acq = (w.p_ned_m for w in plan[-3:])
    assert np.allclose(high[:2], low[:2]) and high[2] < low[2]
    assert math.isclose(low[2], rec[2] - geom.vertical_separation_m - geom.search_extra_altitude_m)
    assert math.isclose(acq[2], low[2])
    assert math.isclose(keep.horizontal_distance(low), geom.standoff_distance_m)
    assert math.isclose(keep.horizontal_distance(acq), geom.acquire_distance_m)
    az = keep.azimuth_deg(acq)
    assert abs(wrap_deg(az - (ryaw + SIDE_AZIMUTH_DEG[s]))) < 1e-6
    # Every waypoint faces the receiver.
    for w in plan:
        if keep.horizontal_distance(w.p_ned_m) > 1e-3:
            bearing = math.degrees(math.atan2(rec[1] - w.p_ned_m[1], rec[0] - w.p_ned_m[0]))
            assert abs(wrap_deg(w.yaw_deg - bearing)) < 1e-6


@settings(max_examples=300, deadline=None)
@given(coord, coord, st.floats(-30.0, 0.0), coord, coord, st.floats(-20.0, -3.0), yaw, side)
def test_no_planned_path_enters_keepout_from_any_start(
    sn: float, se: float, sd: float, rn: float, re: float, rd: float, ryaw: float, s: HandoffSide
) -> None:
    _check_plan(np.array([sn, se, sd]), np.array([rn, re, rd]), ryaw, s)


@settings(max_examples=300, deadline=None)
@given(small, small, st.floats(-15.0, 0.0), yaw, side)
def test_no_planned_path_enters_keepout_from_starts_near_the_receiver(
    dn: float, de: float, sd: float, ryaw: float, s: HandoffSide
) -> None:
    rec = np.array([5.0, -3.0, -8.0])
    _check_plan(
        rec + np.array([dn, de, 0.0]) * np.array([1, 1, 0]) + np.array([0, 0, sd + 8.0]),
        rec,
        ryaw,
        s,
    )


def test_plan_from_the_far_side_goes_round() -> None:
    rec = np.array([20.0, 0.0, -8.0])
    # Receiver faces north (yaw 0): its back is to the south, but we come from the north.
    plan = plan_approach(np.array([40.0, 0.0, -8.0]), rec, 0.0, GEOM)
    labels = [w.label for w in plan]
    assert "route" in labels  # the arc around the column
    assert labels[-3:] == ["standoff_high", "standoff_low", "acquire"]
    assert plan[-1].p_ned_m[0] < rec[0]  # ends south of the receiver


def test_acquire_end_matches_handoff_geometry() -> None:
    rec = np.array([0.0, 0.0, -10.0])
    plan = plan_approach(np.array([-30.0, 0.0, 0.0]), rec, 0.0, GEOM)
    pose = handoff_pose(rec, 0.0, "back", 0.5, 0.5)
    acq = plan[-1]
    # The acquisition point is on the handoff ray, above the handoff height by the search margin.
    assert math.isclose(acq.p_ned_m[2], pose.p_ned_m[2] - GEOM.search_extra_altitude_m)
    assert math.isclose(acq.yaw_deg, pose.yaw_deg, abs_tol=1e-9)


@settings(max_examples=200, deadline=None)
@given(yaw, yaw, side, st.floats(0.6, 3.0))
def test_go_round_reaches_the_side_outside_the_keepout(
    start_az: float, ryaw: float, s: HandoffSide, radius: float
) -> None:
    rec = np.array([0.0, 0.0, -8.0])
    keep = KeepOut(rec, 0.45)
    p = np.array(
        [radius * math.cos(math.radians(start_az)), radius * math.sin(math.radians(start_az)), -8.5]
    )
    for _ in range(40):
        carrot, remaining = go_round_carrot(p, rec, ryaw, s, radius, 15.0, -8.5)
        assert keep.segment_clear(p, carrot)
        p = carrot
        if abs(remaining) < 1e-9:
            break
    assert abs(side_error_deg(p, rec, ryaw, s)) < 1e-6


def test_arc_chords_stay_outside() -> None:
    c = np.zeros(3)
    pts = arc_legs(c, 0.0, 179.0, 0.5, 0.0, 0.45)
    prev = np.array([0.5, 0.0, 0.0])
    k = KeepOut(c, 0.45)
    for p in pts:
        assert k.segment_clear(prev, p)
        prev = p
    assert math.isclose(k.azimuth_deg(pts[-1]), 179.0)


def test_search_points_and_backoff_keep_clear() -> None:
    rec = np.array([3.0, 4.0, -8.0])
    k = KeepOut(rec, 0.45)
    pts = search_points(rec, 180.0, 1.0, -8.5, 0.4, 0.8, 0.45)
    assert np.allclose(pts[0], [2.0, 4.0, -8.5])  # the nominal viewpoint first
    assert all(k.horizontal_distance(p) >= 0.45 - 1e-9 for p in pts)
    assert all(p[0] < rec[0] for p in pts)  # never past the receiver (side: south)
    # Only advancing toward the receiver: row by row, north coordinate never decreases.
    norths = [p[0] for p in pts[1:]]
    assert norths == sorted(norths)
    # With a long view distance nothing is dropped: every candidate within the radius is
    # looked at, 13 cells at 0.4 m within 0.8 m.
    far = search_points(rec, 180.0, 1.5, -8.5, 0.4, 0.8, 0.45)
    assert len(far) == 13
    candidates = [p + np.array([1.5, 0.0, 0.0]) for p in far]
    for q in [rec + np.array([dx, dy, 0.0]) for dx in (-0.4, 0.0, 0.4) for dy in (-0.4, 0.0, 0.4)]:
        assert min(np.hypot(*(c - q)[:2]) for c in candidates) < 1e-9
    ebs = np.array([2.5, 4.0, -8.5])
    b = backoff_point(ebs, rec, 1.0, 1.5)
    assert math.isclose(k.horizontal_distance(b), 2.0)
    assert math.isclose(b[2], -9.5)
    assert k.segment_clear(ebs, b)
