"""The lock controller: body velocity and yaw rate toward a target pose, saturated and rate limited.

v_ned = v_feedforward + kp * (p_target - p_ebs) + kv * (v_feedforward - v_ebs); horizontal speed
saturated as a vector (so the direction is kept), vertical separately. The ``kv`` term is lag
compensation: the autopilot tracks a velocity setpoint with a first-order lag (~0.4 s), so a
receiver that changes its drift leaves the EBS behind by centimetres; feeding back the relative
velocity makes the EBS's velocity response about (1 + kv) times quicker without raising kp (which
would amplify vision noise). It is used only while holding the handoff pose (``v_ebs`` given),
as is an integral term (``LockIntegrator``) that removes the steady offset wind leaves.
Three optional pieces for the hold, all off by default (``docs/control.md`` "junction" has the
bench): ``JunctionTrim`` moves the target so the EBS slide's end, not its body origin, meets the
receiver's mouth when the drones lean; ``AccelFeedforward`` leads the command by the receiver's
acceleration; ``FeedforwardFilter`` low-passes the velocity feed-forward.
Yaw rate = kp_yaw * yaw error, saturated. The change per step is limited (acceleration and yaw
acceleration) so a jump in the estimate never becomes a jerk. Everything here is in the local NED
frame (``VelocityCommand``); the flight layer turns the command into MAVSDK's body velocity and
yaw rate (``aerobridge.flight.convert.body_setpoint``), as the paper drives with vel_x / vel_y /
yaw_rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerobridge.geometry import R_ned_body, Vec3, wrap_deg
from aerobridge.slides import Pose, SlideGeometry


@dataclass(frozen=True)
class VelocityCommand:
    """A setpoint in local NED: velocity (m/s) and yaw rate (deg/s, clockwise from above)."""

    north_m_s: float = 0.0
    east_m_s: float = 0.0
    down_m_s: float = 0.0
    yaw_rate_deg_s: float = 0.0

    @staticmethod
    def of(v_ned_m_s: Vec3, yaw_rate_deg_s: float) -> VelocityCommand:
        return VelocityCommand(
            float(v_ned_m_s[0]), float(v_ned_m_s[1]), float(v_ned_m_s[2]), float(yaw_rate_deg_s)
        )

    @property
    def v_ned_m_s(self) -> Vec3:
        return np.array([self.north_m_s, self.east_m_s, self.down_m_s])

    def finite(self) -> bool:
        return all(
            math.isfinite(x)
            for x in (self.north_m_s, self.east_m_s, self.down_m_s, self.yaw_rate_deg_s)
        )


@dataclass(frozen=True)
class LockGains:
    kp_position_1_s: float = 1.2
    kp_yaw_1_s: float = 1.5
    max_horizontal_speed_m_s: float = 0.5
    max_vertical_speed_m_s: float = 0.3
    max_yaw_rate_deg_s: float = 30.0
    max_accel_m_s2: float = 1.5
    max_yaw_accel_deg_s2: float = 90.0
    kv_velocity: float = 0.0  # relative-velocity feedback (lag compensation), dimensionless
    ki_position_1_s2: float = 0.0  # integral of the position error (wind, gust, biases)
    max_integral_m_s: float = 0.3  # the integral term's speed, at most
    integral_radius_m: float = 0.1  # integrate only this close to the target (no wind-up)
    junction_trim_tau_s: float = 0.0  # low-pass of the junction's tilt part -> target; 0 off
    max_junction_trim_m: float = 0.15  # the junction trim's offset, at most (3-D)
    feedforward_tau_s: float = 0.0  # low-pass of the receiver velocity feed-forward; 0 off
    accel_feedforward_s: float = 0.0  # receiver acceleration x this added to the velocity; 0 off
    accel_feedforward_tau_s: float = (
        0.2  # low-pass of that acceleration (a differentiated velocity)
    )


class LockIntegrator:
    """The lock law's integral term: a velocity trim learnt from the position error while
    holding near the target. In wind the autopilot's own velocity integrator is slow and the
    P + lag-compensation law alone sits a few centimetres downwind; this takes that out."""

    def __init__(self) -> None:
        self.trim_ned_m_s: Vec3 = np.zeros(3)

    def reset(self) -> None:
        self.trim_ned_m_s = np.zeros(3)

    def update(self, err_ned_m: Vec3, dt_s: float, gains: LockGains) -> Vec3:
        err = np.asarray(err_ned_m, dtype=np.float64)
        if gains.ki_position_1_s2 > 0 and float(np.linalg.norm(err)) <= gains.integral_radius_m:
            trim = self.trim_ned_m_s + gains.ki_position_1_s2 * err * dt_s
            self.trim_ned_m_s = np.clip(trim, -gains.max_integral_m_s, gains.max_integral_m_s)
        return self.trim_ned_m_s


class JunctionTrim:
    """A target offset that puts the EBS slide's *end* on the receiver's mouth, not the EBS's body
    origin on the nominal handoff pose.

    The slides are fixed to the bodies, 0.36 m (EBS) and 0.34 m (receiver) from their origins,
    while the handoff pose is a level-frame offset between the origins: any tilt of either drone
    (both lean into a wind; the EBS leans to accelerate) moves the junction, and a body-position
    lock does not see it. ``junction_tilt_ned`` splits the camera-measured junction into the part
    the bodies' positions make (which the lock already servoes) and the part their tilts add;
    this low-passes the latter (``junction_trim_tau_s``) and offsets the target against it.
    Low-passed, not integrated (the offset does not change the tilts it answers, an integral
    would wind up), and slow on purpose: the fast part is the EBS's own tilt while it
    accelerates, which a target that chased it would feed back into more acceleration."""

    def __init__(self) -> None:
        self.offset_ned_m: Vec3 = np.zeros(3)

    def reset(self) -> None:
        self.offset_ned_m = np.zeros(3)

    def update(self, tilt_junction_ned_m: Vec3 | None, dt_s: float, gains: LockGains) -> Vec3:
        """``tilt_junction_ned_m``: the newest measured tilt part of the junction, local NED
        (None: no fresh one, the offset is kept)."""
        if gains.junction_trim_tau_s <= 0 or tilt_junction_ned_m is None or dt_s <= 0:
            return self.offset_ned_m
        j = np.asarray(tilt_junction_ned_m, dtype=np.float64)
        if not np.all(np.isfinite(j)):
            return self.offset_ned_m
        a = dt_s / (gains.junction_trim_tau_s + dt_s)
        off = self.offset_ned_m + a * (-j - self.offset_ned_m)
        n = float(np.linalg.norm(off))
        if n > gains.max_junction_trim_m:
            off *= gains.max_junction_trim_m / n
        self.offset_ned_m = off
        return self.offset_ned_m


def _end_minus_mouth(ebs: Pose, receiver: Pose, geom: SlideGeometry) -> Vec3:
    return ebs.to_ned(geom.ebs_end_body_m()) - receiver.to_ned(
        np.asarray(geom.receiver_mouth_body_m)
    )


def junction_tilt_ned(
    ebs: Pose, receiver: Pose, geom: SlideGeometry, frame_yaw_deg: float = 0.0
) -> Vec3:
    """The part of the EBS slide's end minus the receiver's mouth that the two bodies' roll and
    pitch make (the junction minus the one both bodies would have level at the same positions
    and headings), turned by ``frame_yaw_deg`` about down. A dispense-gate ``RelativeSample``
    has the EBS at zero yaw: pass the EBS's own yaw to get it in local NED."""
    level_ebs = Pose(ebs.p_ned_m, 0.0, 0.0, ebs.yaw_deg)
    level_rx = Pose(receiver.p_ned_m, 0.0, 0.0, receiver.yaw_deg)
    d = _end_minus_mouth(ebs, receiver, geom) - _end_minus_mouth(level_ebs, level_rx, geom)
    return R_ned_body(0.0, 0.0, frame_yaw_deg) @ d


class FeedforwardFilter:
    """First-order low-pass of the receiver velocity feed-forward (``feedforward_tau_s``).

    The filter's receiver velocity carries vision noise and the EBS's own EKF velocity steps; the
    law passes it on (1 + kv) times, and every step of the command is a tilt of the EBS, which
    moves its slide's end 0.36 m out (1 deg: 6 mm)."""

    def __init__(self) -> None:
        self.v_ned_m_s: Vec3 | None = None

    def reset(self) -> None:
        self.v_ned_m_s = None

    def update(self, v_ff_ned_m_s: Vec3, dt_s: float, gains: LockGains) -> Vec3:
        v = np.asarray(v_ff_ned_m_s, dtype=np.float64)
        if gains.feedforward_tau_s <= 0 or self.v_ned_m_s is None or dt_s <= 0:
            self.v_ned_m_s = v.copy()
            return v
        a = dt_s / (gains.feedforward_tau_s + dt_s)
        self.v_ned_m_s = self.v_ned_m_s + a * (v - self.v_ned_m_s)
        return self.v_ned_m_s


class AccelFeedforward:
    """The receiver's acceleration, differentiated from the velocity feed-forward and low-passed
    (``accel_feedforward_tau_s``), times ``accel_feedforward_s``: a velocity lead for PX4's
    velocity lag, so the EBS starts to follow a receiver that speeds up before the position error
    has built up. Returns the velocity to add (zero when off)."""

    def __init__(self) -> None:
        self._v_prev: Vec3 | None = None
        self.a_ned_m_s2: Vec3 = np.zeros(3)

    def reset(self) -> None:
        self._v_prev = None
        self.a_ned_m_s2 = np.zeros(3)

    def update(self, v_ff_ned_m_s: Vec3, dt_s: float, gains: LockGains) -> Vec3:
        v = np.asarray(v_ff_ned_m_s, dtype=np.float64)
        if gains.accel_feedforward_s <= 0 or dt_s <= 0 or not np.all(np.isfinite(v)):
            return np.zeros(3)
        if self._v_prev is not None:
            raw = (v - self._v_prev) / dt_s
            a = dt_s / (gains.accel_feedforward_tau_s + dt_s)
            self.a_ned_m_s2 = self.a_ned_m_s2 + a * (raw - self.a_ned_m_s2)
        self._v_prev = v.copy()
        return gains.accel_feedforward_s * self.a_ned_m_s2


def saturate_ned(v_ned_m_s: Vec3, max_h_m_s: float, max_v_m_s: float) -> Vec3:
    v = np.asarray(v_ned_m_s, dtype=np.float64).copy()
    h = math.hypot(v[0], v[1])
    if h > max_h_m_s:
        v[0:2] *= max_h_m_s / h
    v[2] = max(-max_v_m_s, min(max_v_m_s, v[2]))
    return v


def _clamp(x: float, lim: float) -> float:
    return max(-lim, min(lim, x))


def rate_limit(
    cmd: VelocityCommand,
    prev: VelocityCommand | None,
    dt_s: float,
    max_accel_m_s2: float,
    max_yaw_accel_deg_s2: float,
) -> VelocityCommand:
    if prev is None or dt_s <= 0:
        return cmd
    dv = cmd.v_ned_m_s - prev.v_ned_m_s
    n = float(np.linalg.norm(dv))
    lim = max_accel_m_s2 * dt_s
    if n > lim:
        dv *= lim / n
    dyaw = _clamp(cmd.yaw_rate_deg_s - prev.yaw_rate_deg_s, max_yaw_accel_deg_s2 * dt_s)
    return VelocityCommand.of(prev.v_ned_m_s + dv, prev.yaw_rate_deg_s + dyaw)


def lock_command(
    p_target_ned_m: Vec3,
    yaw_target_deg: float,
    p_ebs_ned_m: Vec3,
    yaw_ebs_deg: float,
    v_feedforward_ned_m_s: Vec3,
    gains: LockGains,
    prev: VelocityCommand | None,
    dt_s: float,
    v_ebs_ned_m_s: Vec3 | None = None,
    v_trim_ned_m_s: Vec3 | None = None,
) -> VelocityCommand:
    """One step of the law. ``prev`` is the last command sent (None on the first step);
    ``v_ebs_ned_m_s`` (the EBS's own velocity) enables the ``kv`` lag compensation;
    ``v_trim_ned_m_s`` is added as is (``LockIntegrator``)."""
    err = np.asarray(p_target_ned_m, dtype=np.float64) - np.asarray(p_ebs_ned_m, dtype=np.float64)
    v_ff = np.asarray(v_feedforward_ned_m_s, dtype=np.float64)
    rel = gains.kp_position_1_s * err
    if v_ebs_ned_m_s is not None and gains.kv_velocity > 0:
        rel = rel + gains.kv_velocity * (v_ff - np.asarray(v_ebs_ned_m_s, dtype=np.float64))
    if v_trim_ned_m_s is not None:
        rel = rel + np.asarray(v_trim_ned_m_s, dtype=np.float64)
    # The limits are on the motion relative to the receiver, the feed-forward outside them: in
    # our velocity estimate's frame a hovering receiver moves at our EKF's bias (0.3-0.45 m/s
    # vertically on PX4 SIH), and a cap on the sum left the EBS sinking beside it
    # (docs/safety.md, the height guard).
    v = v_ff + saturate_ned(rel, gains.max_horizontal_speed_m_s, gains.max_vertical_speed_m_s)
    yaw_rate = _clamp(
        gains.kp_yaw_1_s * wrap_deg(yaw_target_deg - yaw_ebs_deg), gains.max_yaw_rate_deg_s
    )
    cmd = VelocityCommand.of(v, yaw_rate)
    return rate_limit(cmd, prev, dt_s, gains.max_accel_m_s2, gains.max_yaw_accel_deg_s2)
