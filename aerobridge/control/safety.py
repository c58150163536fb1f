"""The safety monitor: every offboard setpoint passes through ``SafetyMonitor.filter``.

Rules, in order:
0. Fail closed: any non-finite or malformed input (the command, our position, the receiver's
   estimated position, the vision age, the column's radius) or a non-finite result gives zero
   velocity and hold, with an abort reason (a NaN estimate compares false against every limit,
   so without this rule it would pass any command unchanged).
1. Vision required and older than ``vision_stale_s``: the law's command is dropped. Near the
   receiver (within ``near_radius_m`` of its last estimate) the EBS retreats: out and up, slowly,
   less the drift last measured (on PX4 a zero setpoint is not standing still: SIH's EKF carries
   the vehicle at its velocity bias, measured 0.3-0.45 m/s vertically, ``docs/safety.md``);
   farther out, zero velocity. Older than ``lock_lost_abort_s``: the decision carries an abort
   reason; the phase must abort. The rules below still apply to the retreat.
2. Near the receiver (horizontal distance < ``near_radius_m``): speed caps.
3. Keep-out: the column over the receiver. A setpoint whose straight-line motion over the look-ahead
   would bring the EBS inside has its inward radial component removed (sliding along the boundary
   stays allowed). Already inside (a disturbance pushed us in): only outward horizontal motion and
   no descent (counting the drift) are allowed.
4. Height over the receiver: within ``guard_radius_m`` of it the EBS stays at least
   ``min_above_m`` above it: no descent (counting the drift) that would cross that height within
   the look-ahead; below it, a climb of ``guard_climb_m_s`` beyond the drift. The keep-out alone
   allowed a descent beside the receiver to its own height (a 0.19 m separation on PX4).
5. Altitude floor (``floor_down_m``, local NED down, home at 0, in the autopilot's frame; the
   caller gives how far the frame it flies on has parted from it): no descent that would cross it
   within the look-ahead; below it, a climb.

The drift (``v_drift_ned_m_s``) is clipped to ``max_drift_m_s`` before it is compensated: a
larger one is a bad estimate, not a vehicle.

All in local NED (``VelocityCommand``); the law and this envelope are one step (``control_step``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from aerobridge.control.keepout import KeepOut
from aerobridge.control.lock import (
    LockGains,
    VelocityCommand,
    lock_command,
    saturate_ned,
)
from aerobridge.geometry import Vec3

Action = Literal["pass", "limited", "keepout", "hold", "escape", "floor", "retreat", "vertical"]
FLOOR_CLIMB_M_S = 0.3  # below the floor: climb back at this


@dataclass(frozen=True)
class SafetyLimits:
    keepout_radius_m: float = 0.40
    keepout_lookahead_s: float = 0.5
    near_radius_m: float = 3.0
    near_speed_m_s: float = 0.5
    near_vertical_speed_m_s: float = 0.3
    vision_stale_s: float = 0.3
    lock_lost_abort_s: float = 2.0
    floor_down_m: float | None = -2.0  # 2 m above home; None: no floor
    guard_radius_m: float = 1.0
    min_above_m: float = 0.3  # the handoff pose is 0.5 m above
    guard_climb_m_s: float = 0.3
    retreat_m_s: float = 0.15  # out, vision stale near the receiver
    retreat_climb_m_s: float = 0.1
    max_drift_m_s: float = 0.6


@dataclass(frozen=True)
class SafetyDecision:
    command: VelocityCommand
    action: Action
    abort_reason: str | None = None


def _finite(value: object, shape: tuple[int, ...] = ()) -> bool:
    """``value`` is a finite float scalar (``shape`` ()) or array of ``shape``."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return a.shape == shape and bool(np.all(np.isfinite(a)))


def _hold(reason: str) -> SafetyDecision:
    return SafetyDecision(VelocityCommand(), "hold", reason)


class SafetyMonitor:
    def __init__(self, limits: SafetyLimits) -> None:
        positive = [getattr(limits, f) for f in limits.__dataclass_fields__ if f != "floor_down_m"]
        if not all(_finite(v) and v > 0 for v in positive):
            raise ValueError(f"safety limits must be finite and positive: {limits}")
        if limits.floor_down_m is not None and not _finite(limits.floor_down_m):
            raise ValueError(f"safety limits must be finite: {limits}")
        self.limits = limits

    def filter(
        self,
        cmd: VelocityCommand,
        p_ebs_ned_m: Vec3,
        p_receiver_ned_m: Vec3 | None,
        vision_age_s: float | None,
        vision_required: bool,
        keepout_radius_m: float | None = None,
        near_speed_m_s: float | None = None,
        v_drift_ned_m_s: Vec3 | None = None,
        v_reference_ned_m_s: Vec3 | None = None,
        floor_shift_down_m: float = 0.0,
        near_vertical_speed_m_s: float | None = None,
    ) -> SafetyDecision:
        """``keepout_radius_m``: the column's radius when it is not the configured one (the
        keep-out inflated by the GPS uncertainty before vision has the receiver);
        ``near_speed_m_s``: the speed cap near it when not the configured one (the search, whose
        column already holds every place the receiver may be; the hold of the handoff pose,
        whose law needs the authority to answer gusts), ``near_vertical_speed_m_s`` likewise
        vertically; ``v_drift_ned_m_s``: the
        relative motion the setpoints do not explain (vision's relative velocity minus the last
        setpoint: the autopilot's velocity bias, the receiver's own drift), when known: the
        look-ahead and the escape then answer what the vehicle really does;
        ``v_reference_ned_m_s``: the receiver's velocity in our frame (the law's feed-forward):
        the speed caps near it are on the motion relative to it; ``floor_shift_down_m``: how
        far ``p_ebs_ned_m``'s frame is below the autopilot's (GPS/home) frame, in which the
        floor is defined (near the receiver we fly on a dead-reckoned frame that parts from it
        by metres: the floor judged there pushed a truly 3-6 m high EBS up for 90 s)."""
        """The setpoint to send for ``cmd``; never raises (a bad input is a hold)."""
        checks = {
            "command": cmd.finite(),
            "own position": _finite(p_ebs_ned_m, (3,)),
            "receiver estimate": p_receiver_ned_m is None or _finite(p_receiver_ned_m, (3,)),
            # +inf is a legal age (never seen); NaN and negative ones are not.
            "vision age": vision_age_s is None
            or (not math.isnan(vision_age_s) and vision_age_s >= 0.0),
            "keep-out radius": keepout_radius_m is None
            or (_finite(keepout_radius_m) and keepout_radius_m > 0),
            "speed cap": near_speed_m_s is None or (_finite(near_speed_m_s) and near_speed_m_s > 0),
            "vertical speed cap": near_vertical_speed_m_s is None
            or (_finite(near_vertical_speed_m_s) and near_vertical_speed_m_s > 0),
            "drift velocity": v_drift_ned_m_s is None or _finite(v_drift_ned_m_s, (3,)),
            "reference velocity": v_reference_ned_m_s is None or _finite(v_reference_ned_m_s, (3,)),
            "frame shift": _finite(floor_shift_down_m),
        }
        for what, ok in checks.items():
            if not ok:
                return _hold(f"safety: non-finite {what}")
        try:
            decision = self._filter(
                cmd,
                p_ebs_ned_m,
                p_receiver_ned_m,
                vision_age_s,
                vision_required,
                keepout_radius_m,
                near_speed_m_s,
                v_drift_ned_m_s,
                v_reference_ned_m_s,
                floor_shift_down_m,
                near_vertical_speed_m_s,
            )
        except (ValueError, IndexError, FloatingPointError) as err:
            return _hold(f"safety: bad input ({err})")
        if not decision.command.finite():
            return _hold("safety: non-finite setpoint")
        return decision

    def _filter(
        self,
        cmd: VelocityCommand,
        p_ebs_ned_m: Vec3,
        p_receiver_ned_m: Vec3 | None,
        vision_age_s: float | None,
        vision_required: bool,
        keepout_radius_m: float | None,
        near_speed_m_s: float | None,
        v_drift_ned_m_s: Vec3 | None,
        v_reference_ned_m_s: Vec3 | None,
        floor_shift_down_m: float = 0.0,
        near_vertical_speed_m_s: float | None = None,
    ) -> SafetyDecision:
        lim = self.limits
        drift = np.zeros(3) if v_drift_ned_m_s is None else np.asarray(v_drift_ned_m_s)
        drift_norm = float(np.linalg.norm(drift))
        if drift_norm > lim.max_drift_m_s:
            drift = drift * (lim.max_drift_m_s / drift_norm)
        p_ebs = np.asarray(p_ebs_ned_m, dtype=np.float64)
        p_rec = None if p_receiver_ned_m is None else np.asarray(p_receiver_ned_m, np.float64)
        r = math.inf if p_rec is None else float(np.hypot(*(p_ebs[:2] - p_rec[:2])))
        out = np.array([1.0, 0.0])
        if p_rec is not None and r > 1e-6:
            out = (p_ebs[:2] - p_rec[:2]) / r
        v = cmd.v_ned_m_s
        action: Action = "pass"
        abort_reason: str | None = None
        stale = False
        if vision_required:
            age_s = math.inf if vision_age_s is None else vision_age_s
            if age_s > lim.lock_lost_abort_s:
                abort_reason = f"marker lost for {age_s:.1f} s"
            if age_s > lim.vision_stale_s:
                if r >= lim.near_radius_m:
                    return SafetyDecision(VelocityCommand(), "hold", abort_reason)
                # What we really do is the command plus the drift: cancel the drift.
                v = np.array(
                    [
                        out[0] * lim.retreat_m_s - drift[0],
                        out[1] * lim.retreat_m_s - drift[1],
                        -lim.retreat_climb_m_s - drift[2],
                    ]
                )
                action, stale = "retreat", True
        if p_rec is not None:
            radius = lim.keepout_radius_m if keepout_radius_m is None else keepout_radius_m
            near_speed = lim.near_speed_m_s if near_speed_m_s is None else near_speed_m_s
            near_vertical = (
                lim.near_vertical_speed_m_s
                if near_vertical_speed_m_s is None
                else near_vertical_speed_m_s
            )
            keepout = KeepOut(p_rec, radius)
            if r < lim.near_radius_m and not stale:
                ref = (
                    np.zeros(3) if v_reference_ned_m_s is None else np.asarray(v_reference_ned_m_s)
                )
                capped = ref + saturate_ned(v - ref, near_speed, near_vertical)
                if not np.allclose(capped, v):
                    action = "limited"
                v = capped
            # What moves us beyond our setpoints (on PX4 the EKF's velocity bias moves the
            # vehicle at 0.2-0.3 m/s under a zero setpoint): counted in what we really do.
            drift_out = float(drift[0:2] @ out)
            if r < radius:
                v_out = max(0.0, float(v[0:2] @ out))
                speed_out = max(v_out, 0.2 - min(0.0, drift_out))
                down = min(0.0, float(v[2])) - max(0.0, float(drift[2]))
                v = np.array([out[0] * speed_out, out[1] * speed_out, down])
                action = "escape"
            else:
                ahead = p_ebs + (v + drift) * lim.keepout_lookahead_s
                if not keepout.segment_clear(p_ebs, ahead):
                    # With no inward component the distance to the axis only grows along the
                    # leg (|rel + v t|^2 = r^2 + 2 t rel.v + t^2 |v|^2): the look-ahead is clear.
                    inward = float(v[0:2] @ out) + drift_out
                    if inward < 0:
                        v[0:2] = v[0:2] - inward * out
                    action = "keepout"
            if r < max(lim.guard_radius_m, radius):
                above_m = float(p_rec[2] - p_ebs[2])
                sink = max(0.0, float(drift[2]))  # a drift up is not counted on
                if above_m < lim.min_above_m:
                    v[2] = min(float(v[2]), -lim.guard_climb_m_s - sink)
                    action = "vertical"
                elif above_m - (float(v[2]) + sink) * lim.keepout_lookahead_s < lim.min_above_m:
                    room = (above_m - lim.min_above_m) / lim.keepout_lookahead_s - sink
                    v[2] = min(float(v[2]), room)
                    action = "vertical"
        if lim.floor_down_m is not None:
            floor = lim.floor_down_m + floor_shift_down_m
            if p_ebs[2] > floor:
                v[2] = min(float(v[2]), -FLOOR_CLIMB_M_S)
                action = "floor"
            elif p_ebs[2] + max(0.0, float(v[2])) * lim.keepout_lookahead_s > floor:
                v[2] = min(float(v[2]), (floor - p_ebs[2]) / lim.keepout_lookahead_s)
                action = "floor"
        # Stale vision: the yaw rate too is the law's, on a pose we no longer see.
        yaw_rate = 0.0 if stale else cmd.yaw_rate_deg_s
        return SafetyDecision(VelocityCommand.of(v, yaw_rate), action, abort_reason)


@dataclass(frozen=True)
class StepInputs:
    """What one control step needs: where to go, where we are, what to follow."""

    p_target_ned_m: Vec3
    yaw_target_deg: float
    p_ebs_ned_m: Vec3
    yaw_ebs_deg: float
    v_feedforward_ned_m_s: Vec3
    v_ebs_ned_m_s: Vec3 | None = None  # enables the lag compensation
    v_trim_ned_m_s: Vec3 | None = None  # the integral term


def control_step(
    inputs: StepInputs,
    gains: LockGains,
    prev: VelocityCommand | None,
    dt_s: float,
    monitor: SafetyMonitor,
    p_receiver_ned_m: Vec3 | None,
    vision_age_s: float | None,
    vision_required: bool,
    keepout_radius_m: float | None = None,
    near_speed_m_s: float | None = None,
    v_drift_ned_m_s: Vec3 | None = None,
    floor_shift_down_m: float = 0.0,
    near_vertical_speed_m_s: float | None = None,
) -> SafetyDecision:
    """The law, then the envelope, in one frame: the setpoint that goes to the vehicle."""
    cmd = lock_command(
        inputs.p_target_ned_m,
        inputs.yaw_target_deg,
        inputs.p_ebs_ned_m,
        inputs.yaw_ebs_deg,
        inputs.v_feedforward_ned_m_s,
        gains,
        prev,
        dt_s,
        inputs.v_ebs_ned_m_s,
        inputs.v_trim_ned_m_s,
    )
    return monitor.filter(
        cmd,
        inputs.p_ebs_ned_m,
        p_receiver_ned_m,
        vision_age_s,
        vision_required,
        keepout_radius_m,
        near_speed_m_s,
        v_drift_ned_m_s,
        inputs.v_feedforward_ned_m_s,
        floor_shift_down_m,
        near_vertical_speed_m_s,
    )
