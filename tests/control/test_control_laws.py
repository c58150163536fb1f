"""Relative geometry, the filter, the lock law and the safety monitor as pure functions."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerobridge.control.estimator import FilterParams, PoseHistory, RelativeStateFilter
from aerobridge.control.keepout import KeepOut
from aerobridge.control.lock import LockGains, VelocityCommand, lock_command
from aerobridge.control.relative import (
    CameraMount,
    OwnPose,
    ReceiverObservation,
    board_in_camera,
    observe_receiver,
)
from aerobridge.control.safety import SafetyDecision, SafetyLimits, SafetyMonitor
from aerobridge.geometry import handoff_pose, wrap_deg

MOUNT = CameraMount(45.0, 0.0, np.array([0.12, 0.0, 0.05]))
angle = st.floats(-15.0, 15.0)
yaw = st.floats(-180.0, 180.0)


@settings(max_examples=200, deadline=None)
@given(angle, angle, yaw, yaw, st.floats(-2, 2), st.floats(-2, 2), st.floats(-1, 1))
def test_observe_inverts_board_in_camera(
    roll: float, pitch: float, ebs_yaw: float, rec_yaw: float, dn: float, de: float, dd: float
) -> None:
    own = OwnPose(1.0, np.array([10.0, -3.0, -9.0]), np.zeros(3), roll, pitch, ebs_yaw)
    p_rec = own.p_ned_m + np.array([dn, de, dd])
    R, t = board_in_camera(p_rec, rec_yaw, own, MOUNT)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9)
    obs = observe_receiver(R, t, own, MOUNT)
    assert np.allclose(obs.p_ned_m, p_rec, atol=1e-9)
    assert abs(wrap_deg(obs.yaw_deg - rec_yaw)) < 1e-6


def test_handoff_pose_puts_receiver_on_the_optical_axis() -> None:
    # At the handoff pose, facing the receiver, the 45 deg camera looks straight at it.
    p_rec = np.array([0.0, 0.0, -8.0])
    pose = handoff_pose(p_rec, 30.0, "back", 0.5, 0.5)
    own = OwnPose(0.0, pose.p_ned_m, np.zeros(3), 0.0, 0.0, pose.yaw_deg)
    mount = CameraMount(45.0, 0.0, np.zeros(3))
    _, t = board_in_camera(p_rec, 30.0, own, mount)
    assert (
        abs(t[0]) < 1e-9 and abs(t[1]) < 1e-9 and math.isclose(t[2], math.sqrt(0.5), rel_tol=1e-9)
    )


def test_history_interpolates_and_bounds_extrapolation() -> None:
    h = PoseHistory(1.0)
    for i in range(11):
        t = i * 0.1
        h.add(
            OwnPose(
                t, np.array([t * 2.0, 0.0, 0.0]), np.array([2.0, 0, 0]), 0.0, 0.0, 170.0 + 20 * t
            )
        )
    mid = h.at(0.55)
    assert mid is not None and math.isclose(mid.p_ned_m[0], 1.1)
    assert math.isclose(wrap_deg(mid.yaw_deg - (170.0 + 11.0)), 0.0, abs_tol=1e-9)  # across +-180
    late = h.at(1.1)
    assert late is not None and math.isclose(late.p_ned_m[0], 2.2)
    assert h.at(2.0) is None
    assert h.at(-5.0) is None


def _moving_ebs_run(compensate: bool) -> float:
    """EBS flies at 0.5 m/s north past a still receiver; frames arrive 100 ms after capture."""
    rng = np.random.default_rng(0)
    f = RelativeStateFilter(FilterParams(vision_position_std_m=0.003))
    h = PoseHistory(1.0)
    p_rec = np.array([5.0, 0.0, -8.0])
    latency, errs = 0.1, []
    for k in range(300):
        t = k / 30.0
        own_now = OwnPose(t, np.array([0.5 * t, -0.5, -8.5]), np.array([0.5, 0, 0]), 0.0, 0.0, 0.0)
        h.add(own_now)
        t_cap = t - latency
        if t_cap < 0:
            continue
        own_then = OwnPose(
            t_cap, np.array([0.5 * t_cap, -0.5, -8.5]), np.array([0.5, 0, 0]), 0.0, 0.0, 0.0
        )
        R, tv = board_in_camera(p_rec, 0.0, own_then, MOUNT)
        tv = tv + rng.normal(0, 0.002, 3)
        own_used = h.at(t_cap) if compensate else h.latest()
        assert own_used is not None
        obs = observe_receiver(R, tv, own_used, MOUNT)
        f.update_vision(ReceiverObservation(t_cap, obs.p_ned_m, obs.yaw_deg))
        est = f.estimate(t)
        assert est is not None
        if k > 100:
            errs.append(float(np.linalg.norm(est.p_ned_m - p_rec)))
    return float(np.mean(errs))


def test_latency_compensation_removes_motion_bias() -> None:
    with_comp, without = _moving_ebs_run(True), _moving_ebs_run(False)
    assert with_comp < 0.005
    assert without > 0.04  # 0.5 m/s x 100 ms


def test_filter_rejects_outliers_and_tracks_a_slow_receiver() -> None:
    rng = np.random.default_rng(1)
    f = RelativeStateFilter(FilterParams(vision_position_std_m=0.005, reset_after_rejects=8))
    v_rec = np.array([0.1, -0.05, 0.0])
    rejected_outliers = 0
    for k in range(600):
        t = k / 30.0
        p = np.array([1.0, 2.0, -8.0]) + v_rec * t
        z = p + rng.normal(0, 0.005, 3)
        outlier = k % 37 == 20
        if outlier:
            z = z + np.array([0.4, 0.0, 0.0])
        ok = f.update_vision(ReceiverObservation(t, z, 10.0 + rng.normal(0, 0.5)))
        if outlier and not ok:
            rejected_outliers += 1
    assert rejected_outliers == len([k for k in range(600) if k % 37 == 20])
    est = f.estimate(20.0)
    assert est is not None and est.confirmed
    assert np.linalg.norm(est.p_ned_m - (np.array([1.0, 2.0, -8.0]) + v_rec * 20.0)) < 0.01
    assert np.linalg.norm(est.v_ned_m_s - v_rec) < 0.03
    assert abs(est.yaw_deg - 10.0) < 0.5


def test_filter_reinitialises_after_a_real_jump() -> None:
    f = RelativeStateFilter(FilterParams(reset_after_rejects=5))
    for k in range(30):
        f.update_vision(ReceiverObservation(k / 30, np.array([0.0, 0.0, -8.0]), 0.0))
    results = [
        f.update_vision(ReceiverObservation(1 + k / 30, np.array([1.0, 0.0, -8.0]), 0.0))
        for k in range(6)
    ]
    assert results[:4] == [False] * 4 and results[4]
    est = f.estimate(1.2)
    assert est is not None and abs(est.p_ned_m[0] - 1.0) < 0.05


def test_filter_fuses_receiver_velocity() -> None:
    f = RelativeStateFilter()
    f.update_vision(ReceiverObservation(0.0, np.zeros(3), 0.0))
    for k in range(1, 20):
        f.update_receiver_velocity(np.array([0.3, 0.0, 0.0]), k * 0.05)
    est = f.estimate(1.0)
    assert est is not None and est.v_ned_m_s[0] > 0.2


def test_out_of_order_pose_is_dropped() -> None:
    f = RelativeStateFilter()
    f.update_vision(ReceiverObservation(1.0, np.zeros(3), 0.0))
    assert not f.update_vision(ReceiverObservation(0.5, np.zeros(3), 0.0))


GAINS = LockGains()


@settings(max_examples=200, deadline=None)
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5), yaw, yaw)
def test_lock_command_saturates(
    dn: float, de: float, dd: float, target_yaw: float, ebs_yaw: float
) -> None:
    cmd = lock_command(
        np.array([dn, de, dd]), target_yaw, np.zeros(3), ebs_yaw, np.zeros(3), GAINS, None, 0.05
    )
    assert math.hypot(cmd.north_m_s, cmd.east_m_s) <= GAINS.max_horizontal_speed_m_s + 1e-9
    assert abs(cmd.down_m_s) <= GAINS.max_vertical_speed_m_s + 1e-9
    assert abs(cmd.yaw_rate_deg_s) <= GAINS.max_yaw_rate_deg_s + 1e-9
    v = cmd.v_ned_m_s
    err = np.array([dn, de, dd])
    if np.linalg.norm(err[:2]) > 1e-6:
        assert float(v[:2] @ err[:2]) > 0  # toward the target


def test_lock_command_is_rate_limited() -> None:
    prev = VelocityCommand()
    cmd = lock_command(np.array([5.0, 0, 0]), 0.0, np.zeros(3), 0.0, np.zeros(3), GAINS, prev, 0.05)
    assert math.isclose(cmd.north_m_s, GAINS.max_accel_m_s2 * 0.05)


def test_lock_law_converges_within_paper_tolerance() -> None:
    """Closed loop against a first-order velocity response with a 0.25 s lag."""
    p, v, yaw_deg = np.array([1.0, -0.6, -0.3]), np.zeros(3), 40.0
    target, target_yaw = np.zeros(3), 0.0
    prev: VelocityCommand | None = None
    dt = 0.05
    for _ in range(400):
        cmd = lock_command(target, target_yaw, p, yaw_deg, np.zeros(3), GAINS, prev, dt)
        prev = cmd
        v += (cmd.v_ned_m_s - v) * dt / 0.25
        p = p + v * dt
        yaw_deg += cmd.yaw_rate_deg_s * dt
    assert np.linalg.norm(p - target) < 0.005
    assert abs(yaw_deg - target_yaw) < 0.5


LIMITS = SafetyLimits()
MON = SafetyMonitor(LIMITS)


@settings(max_examples=500, deadline=None)
@given(
    st.floats(0.0, 360.0),
    st.floats(LIMITS.keepout_radius_m, LIMITS.near_radius_m - 0.01),
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-2, 2),
    yaw,
)
def test_no_setpoint_drives_into_the_keepout(
    az: float, r: float, north: float, east: float, down: float, ebs_yaw: float
) -> None:
    rec = np.array([2.0, 1.0, -8.0])
    p = rec + np.array([r * math.cos(math.radians(az)), r * math.sin(math.radians(az)), -0.5])
    d = MON.filter(VelocityCommand(north, east, down, 5.0), p, rec, 0.0, True)
    v = d.command.v_ned_m_s
    ahead = p + v * LIMITS.keepout_lookahead_s
    assert (
        KeepOut(rec, LIMITS.keepout_radius_m).segment_distance(p, ahead)
        >= min(r, LIMITS.keepout_radius_m) - 1e-9
    )
    assert math.hypot(v[0], v[1]) <= LIMITS.near_speed_m_s + 1e-9


def test_inside_the_keepout_only_escape_is_allowed() -> None:
    rec = np.array([0.0, 0.0, -8.0])
    p = np.array([0.2, 0.0, -8.6])
    d = MON.filter(VelocityCommand(-0.5, 0.0, 0.3, 0.0), p, rec, 0.0, True)
    v = d.command.v_ned_m_s
    assert d.action == "escape" and v[0] > 0 and abs(v[1]) < 1e-9 and v[2] <= 0


def test_stale_vision_retreats_then_aborts() -> None:
    rec = np.array([0.0, 0.0, -8.0])
    p = np.array([-0.5, 0.0, -8.5])
    cmd = VelocityCommand(0.2, 0.1, 0.0, 3.0)
    fresh = MON.filter(cmd, p, rec, 0.05, True)
    assert fresh.command == cmd and fresh.abort_reason is None
    # Near the receiver: out (south, away from it) and up, no yaw rate; the law's command is gone.
    stale = MON.filter(cmd, p, rec, LIMITS.vision_stale_s + 0.01, True)
    assert stale.action == "retreat" and stale.abort_reason is None
    assert stale.command == VelocityCommand(
        -LIMITS.retreat_m_s, 0.0, -LIMITS.retreat_climb_m_s, 0.0
    )
    # The drift last measured is cancelled: what the vehicle really does is the retreat.
    drift = np.array([0.1, -0.05, 0.4])
    held = MON.filter(cmd, p, rec, LIMITS.vision_stale_s + 0.01, True, v_drift_ned_m_s=drift)
    assert held.action == "retreat"
    assert held.command.v_ned_m_s + drift == pytest.approx(stale.command.v_ned_m_s)
    lost = MON.filter(cmd, p, rec, LIMITS.lock_lost_abort_s + 0.01, True)
    assert lost.command == stale.command and lost.abort_reason is not None
    # Far from the receiver: zero velocity.
    far = np.array([-5.0, 0.0, -9.0])
    assert MON.filter(cmd, far, rec, LIMITS.vision_stale_s + 0.01, True) == SafetyDecision(
        VelocityCommand(), "hold"
    )
    # Vision not required (GPS approach): the age does not matter.
    assert MON.filter(cmd, p, rec, None, False).command == cmd


@settings(max_examples=500, deadline=None)
@given(
    st.floats(0.0, 360.0),
    st.floats(LIMITS.keepout_radius_m, LIMITS.guard_radius_m - 0.01),
    st.floats(0.0, 1.2),
    st.floats(-1, 1),
    st.floats(-0.3, 0.6),
    st.booleans(),
)
def test_near_the_receiver_no_setpoint_sinks_below_the_height_guard(
    az: float, r: float, above: float, down: float, sink: float, stale: bool
) -> None:
    """Counting the measured drift (a sink of up to 0.6 m/s: PX4 SIH's EKF bias reached 0.45),
    the look-ahead ends no lower than the guard height (or than where we are, if below it); below
    it, a climb; and a drift upward is never counted on."""
    rec = np.array([2.0, 1.0, -8.0])
    off = np.array([r * math.cos(math.radians(az)), r * math.sin(math.radians(az)), -above])
    p = rec + off
    drift = np.array([0.0, 0.0, sink])
    age = LIMITS.vision_stale_s + 0.1 if stale else 0.0
    d = MON.filter(VelocityCommand(0.0, 0.0, down, 0.0), p, rec, age, True, v_drift_ned_m_s=drift)
    true_down = d.command.down_m_s + max(0.0, sink)
    end_above = above - true_down * LIMITS.keepout_lookahead_s
    if above < LIMITS.min_above_m:
        assert d.action == "vertical" and true_down <= -LIMITS.guard_climb_m_s + 1e-9
    else:
        assert end_above >= LIMITS.min_above_m - 1e-9


def _fly_beside(
    monitor: SafetyMonitor, stale_after_s: float | None, hold_drift: bool = True
) -> tuple[float, float]:
    """The PX4 SITL run of 2026-12-15 (CI, seed 1), replayed: beside the receiver, 0.5 m out and
    0.45 m above; the law asks to climb (capped at 0.3 m/s) but the vehicle's velocity estimate
    carries a 0.4 m/s bias down (PX4 believed it climbed; it sank), 0.5 s lag. Vision measures
    the drift while fresh; after ``stale_after_s`` it is gone. Returns the lowest height above
    the receiver and the least 3-D separation."""
    rec = np.array([0.0, 0.0, -8.0])
    p = np.array([0.5, 0.0, -8.45])
    v, last = np.zeros(3), np.zeros(3)
    bias = np.array([0.0, 0.0, 0.4])
    dt, lag_s = 0.05, 0.5
    low, sep = math.inf, math.inf
    held: np.ndarray | None = None
    for k in range(80):
        t = k * dt
        fresh = stale_after_s is None or t < stale_after_s
        held = v - last if fresh else (held if hold_drift else None)
        d = monitor.filter(
            VelocityCommand(0.0, 0.0, -0.3, 0.0),
            p,
            rec,
            0.0 if fresh else t - stale_after_s,  # type: ignore[operator]
            True,
            v_drift_ned_m_s=held,
        )
        last = d.command.v_ned_m_s
        v += (last + bias - v) * dt / lag_s
        p = p + v * dt
        low = min(low, float(rec[2] - p[2]))
        sep = min(sep, float(np.linalg.norm(p - rec)))
    return low, sep


@pytest.mark.parametrize("stale_after_s", [None, 0.5])
def test_a_sinking_vehicle_beside_the_receiver_keeps_its_height(
    stale_after_s: float | None,
) -> None:
    low, sep = _fly_beside(MON, stale_after_s)
    assert low > LIMITS.min_above_m - 0.1 and sep > 0.55, (low, sep)
    # Without the guard (its radius too small to matter) and with a zero setpoint on stale
    # vision (as before), the same flight sinks to the receiver's height.
    blind = SafetyMonitor(
        replace(LIMITS, guard_radius_m=1e-3, retreat_m_s=1e-9, retreat_climb_m_s=1e-9)
    )
    low_blind, _ = _fly_beside(blind, stale_after_s, hold_drift=False)
    assert low_blind < 0.1, low_blind


NAN = float("nan")


@pytest.mark.parametrize(
    ("cmd", "p_ebs", "p_rec", "age"),
    [
        (VelocityCommand(NAN, 0.0, 0.0, 0.0), [-0.5, 0.0, -8.5], [0.0, 0.0, -8.0], 0.0),
        (VelocityCommand(0.3, 0.0, 0.0, math.inf), [-0.5, 0.0, -8.5], [0.0, 0.0, -8.0], 0.0),
        (VelocityCommand(5.0, 0.0, 0.0, 0.0), [NAN, 0.0, -8.5], [0.0, 0.0, -8.0], 0.0),
        (VelocityCommand(5.0, 0.0, 0.0, 0.0), [-0.5, 0.0, -8.5], [NAN, 0.0, -8.0], 0.0),
        (VelocityCommand(5.0, 0.0, 0.0, 0.0), [-0.5, 0.0, -8.5], [0.0, 0.0, -8.0], NAN),
    ],
)
def test_non_finite_input_fails_closed(
    cmd: VelocityCommand, p_ebs: list[float], p_rec: list[float], age: float
) -> None:
    """A NaN receiver estimate (a NaN in the camera mount of the config does that) must never
    pass a command toward the receiver: zero velocity, and a reason to abort."""
    d = MON.filter(cmd, np.array(p_ebs), np.array(p_rec), age, False)
    assert d.command == VelocityCommand() and d.action == "hold"
    assert d.abort_reason is not None and "non-finite" in d.abort_reason


def test_altitude_floor_stops_the_descent_and_climbs_back() -> None:
    floor = LIMITS.floor_down_m
    assert floor is not None
    above = np.array([0.0, 0.0, floor - 0.1])  # 10 cm above the floor
    d = MON.filter(VelocityCommand(0.0, 0.0, 1.0, 0.0), above, None, None, False)
    assert d.action == "floor"
    assert above[2] + d.command.down_m_s * LIMITS.keepout_lookahead_s <= floor + 1e-9
    below = np.array([0.0, 0.0, floor + 0.5])
    d = MON.filter(VelocityCommand(0.0, 0.0, 0.5, 0.0), below, None, None, False)
    assert d.action == "floor" and d.command.down_m_s < 0  # climbing
    high = np.array([0.0, 0.0, floor - 5.0])
    assert MON.filter(VelocityCommand(0.0, 0.0, 0.5, 0.0), high, None, None, False).action == "pass"


def test_drift_toward_the_column_is_countered() -> None:
    """A zero setpoint, but the vehicle drifts toward the receiver at 0.3 m/s beyond it (PX4's
    EKF velocity bias): the look-ahead on what it really does pushes back by the drift; the
    commanded look-ahead alone sees nothing."""
    rec = np.array([0.0, 0.0, -8.0])
    p = np.array([0.5, 0.0, -8.5])  # north of the receiver, 0.1 m outside the column
    blind = MON.filter(VelocityCommand(), p, rec, 0.0, True)
    assert blind.action == "pass" and blind.command == VelocityCommand()
    d = MON.filter(VelocityCommand(), p, rec, 0.0, True, v_drift_ned_m_s=np.array([-0.3, 0, 0]))
    assert d.action == "keepout"
    assert d.command.north_m_s == pytest.approx(0.3) and abs(d.command.east_m_s) < 1e-12
    # Slow enough to stay out over the look-ahead (0.5 - 0.1 * 0.5 > 0.4), away or across: as
    # commanded.
    for drift in ([-0.1, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.3, 0.0]):
        cmd = VelocityCommand(0.0, 0.1, 0.0, 2.0)
        d = MON.filter(cmd, p, rec, 0.0, True, v_drift_ned_m_s=np.array(drift))
        assert d.action == "pass" and d.command == cmd, drift
    # Inside the column: out at 0.2 m/s beyond the drift.
    inside = np.array([0.3, 0.0, -8.5])
    d = MON.filter(
        VelocityCommand(), inside, rec, 0.0, True, v_drift_ned_m_s=np.array([-0.25, 0, 0])
    )
    assert d.action == "escape" and d.command.north_m_s == pytest.approx(0.45)
    bad = MON.filter(VelocityCommand(), p, rec, 0.0, True, v_drift_ned_m_s=np.array([NAN, 0, 0]))
    assert bad.action == "hold" and bad.command == VelocityCommand()


@pytest.mark.parametrize(("measured", "stays_out"), [(True, True), (False, False)])
def test_a_biased_vehicle_holding_outside_the_column_stays_out_only_when_drift_is_measured(
    measured: bool, stays_out: bool
) -> None:
    """Holding 0.5 m from the receiver, the vehicle's response carries a 0.25 m/s bias toward it
    (the world adds it to the setpoint), 0.3-0.5 s lag; the drift is what vision measures minus
    the last setpoint, as ``SetpointPath`` gives it."""
    for lag_s in (0.3, 0.5):
        rec = np.array([0.0, 0.0, -8.0])
        p = np.array([0.5, 0.0, -8.5])
        v, last = np.zeros(3), np.zeros(3)
        bias = np.array([-0.25, 0.0, 0.0])
        dt, min_r = 0.05, math.inf
        for _ in range(300):
            drift = v - last if measured else None
            d = MON.filter(VelocityCommand(), p, rec, 0.0, True, v_drift_ned_m_s=drift)
            last = d.command.v_ned_m_s
            v += (last + bias - v) * dt / lag_s
            p = p + v * dt
            min_r = min(min_r, math.hypot(*(p[:2] - rec[:2])))
        assert (min_r > LIMITS.keepout_radius_m) is stays_out, (lag_s, min_r)


def test_the_near_caps_are_relative_to_the_receivers_motion() -> None:
    rec = np.array([0.0, 0.0, -8.0])
    p = np.array([-1.5, 0.0, -9.0])
    ref = np.array([0.0, 0.0, -0.45])  # the receiver climbing, as our frame sees it
    cmd = VelocityCommand(0.0, 0.0, -0.45 - 0.2, 0.0)
    d = MON.filter(cmd, p, rec, 0.0, True, v_reference_ned_m_s=ref)
    assert d.action == "pass" and d.command == cmd
    assert MON.filter(cmd, p, rec, 0.0, True).command.down_m_s == -LIMITS.near_vertical_speed_m_s
    fast = VelocityCommand(0.0, 0.0, -0.45 - 1.0, 0.0)
    d = MON.filter(fast, p, rec, 0.0, True, v_reference_ned_m_s=ref)
    assert d.action == "limited"
    assert d.command.down_m_s == pytest.approx(-0.45 - LIMITS.near_vertical_speed_m_s)


def test_the_floor_is_judged_in_the_autopilots_frame_not_the_dead_reckoned_one() -> None:
    """Near the receiver the EBS flies on a dead-reckoned frame that parts from the autopilot's
    by metres (PX4's velocity bias integrated): 3.5 m below it here. Truly 5 m above home, the
    EBS reads 1.5 m in that frame: judged there, the floor pushed it up (in 11 of 30 fault
    suite runs, 1102 control steps over 90 s in one); judged with the shift, a descent passes."""
    floor = LIMITS.floor_down_m
    assert floor is not None
    p_dr = np.array([0.0, 0.0, -1.5])  # 1.5 m above home by the dead-reckoned frame
    shift_down = 3.5  # that frame 3.5 m below the autopilot's: truly 5 m above home
    down = VelocityCommand(0.0, 0.0, 0.2, 0.0)
    blind = MON.filter(down, p_dr, None, None, False)
    assert blind.action == "floor" and blind.command.down_m_s < 0  # a climb, wrongly
    ok = MON.filter(down, p_dr, None, None, False, floor_shift_down_m=shift_down)
    assert ok.action == "pass" and ok.command == down
    # Truly below the floor (the frame 0.5 m *above* the autopilot's): still a climb.
    low = MON.filter(down, np.array([0.0, 0.0, floor + 0.2]), None, None, False)
    assert low.action == "floor"
    low2 = MON.filter(
        down, np.array([0.0, 0.0, floor - 0.3]), None, None, False, floor_shift_down_m=-0.5
    )
    assert low2.action == "floor" and low2.command.down_m_s < 0
    bad = MON.filter(down, p_dr, None, None, False, floor_shift_down_m=math.nan)
    assert bad.action == "hold"


def test_a_vertical_cap_given_replaces_the_configured_one_and_the_keepout_still_applies() -> None:
    rec = np.array([0.0, 0.0, -8.0])
    p = np.array([-1.5, 0.0, -9.0])
    fast = VelocityCommand(0.0, 0.0, -1.0, 0.0)
    d = MON.filter(fast, p, rec, 0.0, True, near_vertical_speed_m_s=0.6)
    assert d.action == "limited" and d.command.down_m_s == pytest.approx(-0.6)
    assert MON.filter(fast, p, rec, 0.0, True).command.down_m_s == pytest.approx(
        -LIMITS.near_vertical_speed_m_s
    )
    # A generous cap does not open the column: 2 m/s straight at the receiver from 0.45 m.
    inside = np.array([-0.45, 0.0, -8.5])
    at_it = VelocityCommand(2.0, 0.0, 0.0, 0.0)
    d = MON.filter(at_it, inside, rec, 0.0, True, near_speed_m_s=2.0, near_vertical_speed_m_s=0.6)
    assert d.action == "keepout" and d.command.north_m_s <= 1e-9
    for bad in (0.0, -1.0, math.nan, math.inf):
        assert MON.filter(fast, p, rec, 0.0, True, near_vertical_speed_m_s=bad).action == "hold"


def test_only_the_hold_round_the_receivers_column_gets_the_hold_caps() -> None:
    from aerobridge.config.mission import SafetyConfig
    from aerobridge.missions.ebs_setpoints import KeepoutOverride, envelope_caps

    s = SafetyConfig(hold_speed_m_s=2.0, hold_vertical_speed_m_s=0.6)
    assert envelope_caps(s, True, None, None) == (2.0, 0.6)
    assert envelope_caps(s, False, None, None) == (None, None)
    search = KeepoutOverride(np.zeros(3), 2.0, 0.3)
    assert envelope_caps(s, True, search, 0.3) == (0.3, None)


def _hold_in_a_gust(near_speed: float | None, near_vertical: float | None) -> float:
    """The hold's law through the envelope on a PX4-like velocity loop (PX4's P 1.8 on SIH's
    drag of 1 /s), a 1 m/s gust step along the line to the receiver: the worst error."""
    rec = np.array([0.0, 0.0, -8.0])
    target = rec + np.array([-0.5, 0.0, -0.5])
    gains = LockGains(
        kp_position_1_s=8.0,
        max_horizontal_speed_m_s=2.0,
        max_vertical_speed_m_s=0.6,
        max_accel_m_s2=6.0,
        kv_velocity=3.0,
    )
    p, v, wind = target.copy(), np.zeros(3), np.array([1.0, 0.0, 0.0])
    prev: VelocityCommand | None = None
    dt, worst = 0.01, 0.0
    for _ in range(500):
        cmd = lock_command(target, 0.0, p, 0.0, np.zeros(3), gains, prev, dt, v)
        d = MON.filter(
            cmd, p, rec, 0.0, True, near_speed_m_s=near_speed, near_vertical_speed_m_s=near_vertical
        )
        prev = d.command
        a = 1.8 * (d.command.v_ned_m_s - v) - 1.0 * (v - wind)
        v = v + a * dt
        p = p + v * dt
        worst = max(worst, float(np.linalg.norm(p - target)))
    return worst


def test_a_wider_hold_cap_keeps_it_within_centimetres_of_the_pose_in_a_gust() -> None:
    held = _hold_in_a_gust(2.0, 0.6)
    capped = _hold_in_a_gust(None, None)  # the approach's 0.5 m/s
    assert held < 0.1, held
    assert capped > 2 * held, (capped, held)


def test_a_frame_shift_may_replace_the_receivers_velocity() -> None:
    f = RelativeStateFilter(FilterParams())
    for k in range(30):  # seen moving east at 0.4 m/s (a dead-reckoned frame's bias)
        t = k / 30.0
        f.update_vision(ReceiverObservation(t, np.array([1.0, 0.4 * t, -5.0]), 0.0))
    before = f.estimate(1.0)
    assert before is not None and before.v_ned_m_s[1] == pytest.approx(0.4, abs=0.05)
    f.shift_frame(np.array([0.0, -2.0, 0.0]))  # velocity kept
    kept = f.estimate(1.0)
    assert kept is not None and kept.v_ned_m_s[1] == pytest.approx(0.4, abs=0.05)
    assert kept.p_ned_m[1] == pytest.approx(before.p_ned_m[1] - 2.0, abs=1e-9)
    f.shift_frame(np.zeros(3), np.zeros(3), 0.5)
    later = f.estimate(6.0)
    assert later is not None and np.allclose(later.v_ned_m_s, 0.0)
    assert later.p_ned_m[1] == pytest.approx(kept.p_ned_m[1], abs=0.02)  # no coasting
    assert later.velocity_std_m_s >= 0.5
