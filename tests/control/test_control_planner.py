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
    lookout_point,
    plan_approach,
    side_error_deg,
)
from aerobridge.control.keepout import KeepOut
from aerobridge.geometry import SIDE_AZIMUTH_DEG, HandoffSide, handoff_pose, wrap_deg

# The keep-out inflated by a GPS uncertainty of 2 m, the standoff just outside it.
GEOM = ApproachGeometry(
    side="back",
    vertical_separation_m=0.5,
    horizontal_separation_m=0.5,
    standoff_distance_m=2.9,
    standoff_height_m=3.0,
    keepout_radius_m=2.45,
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
    # Ends at the standoff on the handoff side at the standoff height, reached by a vertical leg
    # (or level) from the cruise height: never a descent while closing in.
    labels = [w.label for w in plan]
    assert labels[-1] == "standoff"
    end = plan[-1].p_ned_m
    assert math.isclose(end[2], rec[2] - geom.standoff_height_m)
    assert math.isclose(keep.horizontal_distance(end), geom.standoff_distance_m)
    if len(pts) >= 2 and not np.allclose(pts[-2][2], end[2]):
        assert np.allclose(pts[-2][:2], end[:2])  # the height change is vertical
    for a, b in zip(pts[first:-1], pts[first + 1 :], strict=True):
        if b[2] > a[2] + 1e-9:  # descending
            assert np.allclose(a[:2], b[:2]), "descents happen on vertical legs only"
    az = keep.azimuth_deg(end)
    # 1e-4 deg: float rounding of azimuths far from the origin (hypothesis found 1e-5).
    assert abs(wrap_deg(az - (ryaw + SIDE_AZIMUTH_DEG[s]))) < 1e-4
    # Every waypoint faces the receiver.
    for w in plan:
        if keep.horizontal_distance(w.p_ned_m) > 1e-3:
            bearing = math.degrees(math.atan2(rec[1] - w.p_ned_m[1], rec[0] - w.p_ned_m[0]))
            assert abs(wrap_deg(w.yaw_deg - bearing)) < 1e-4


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
    assert labels[-1] == "standoff"
    assert plan[-1].p_ned_m[0] < rec[0]  # ends south of the receiver


def test_standoff_is_on_the_handoff_ray_facing_the_receiver() -> None:
    rec = np.array([0.0, 0.0, -10.0])
    plan = plan_approach(np.array([-30.0, 0.0, 0.0]), rec, 0.0, GEOM)
    pose = handoff_pose(rec, 0.0, "back", 0.5, 0.5)
    end = plan[-1]
    assert math.isclose(end.p_ned_m[2], rec[2] - GEOM.standoff_height_m)
    assert math.isclose(end.yaw_deg, pose.yaw_deg, abs_tol=1e-9)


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


def test_backoff_keeps_clear() -> None:
    rec = np.array([3.0, 4.0, -8.0])
    k = KeepOut(rec, 0.45)
    ebs = np.array([2.5, 4.0, -8.5])
    b = backoff_point(ebs, rec, 1.0, 1.5)
    assert math.isclose(k.horizontal_distance(b), 2.0)
    assert math.isclose(b[2], -9.5)
    assert k.segment_clear(ebs, b)


@settings(max_examples=300, deadline=None)
@given(
    coord,
    coord,
    st.floats(-30.0, 0.0),
    small,
    small,
    st.floats(-15.0, 0.0),
    yaw,
    st.floats(0.5, 4.0),
    st.floats(20.0, 70.0),
)
def test_the_lookout_is_never_nearer_the_receiver_than_the_ebs(
    rn: float,
    re: float,
    rd: float,
    dn: float,
    de: float,
    dd: float,
    yaw_deg: float,
    radius: float,
    pitch: float,
) -> None:
    """Blind, the EBS flies to the lookout with only the column to keep it off the receiver:
    the lookout is on the EBS's side, at the radius or where the EBS already is if further,
    on the camera's slope, and the straight line there never comes nearer the axis."""
    rec = np.array([rn, re, rd])
    ebs = rec + np.array([dn, de, dd])
    p = lookout_point(ebs, yaw_deg, rec, radius, pitch)
    k = KeepOut(rec, 0.1)
    r_ebs, r_p = k.horizontal_distance(ebs), k.horizontal_distance(p)
    assert r_p >= radius - 1e-9
    assert r_p >= r_ebs - 1e-9
    assert math.isclose(float(rec[2] - p[2]), r_p * math.tan(math.radians(pitch)), abs_tol=1e-9)
    # Radially out (or straight out the back when over it): no point of the leg is nearer.
    for f in np.linspace(0.0, 1.0, 11):
        assert k.horizontal_distance(ebs + f * (p - ebs)) >= min(r_ebs, r_p) - 1e-9


def test_from_afar_the_lookout_only_changes_height() -> None:
    # occlusion_10s_lock: lost 3.4 m out, 4.2 m up; the lookout at 1.6 m sent it in, blind.
    rec = np.array([19.5, -0.9, -3.3])
    ebs = np.array([16.3, 0.3, -7.6])
    p = lookout_point(ebs, 0.0, rec, 1.95, 45.0)
    assert np.allclose(p[0:2], ebs[0:2])
    assert math.isclose(float(rec[2] - p[2]), math.hypot(3.2, 1.2))
