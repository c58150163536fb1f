"""The relative-state filter: where the receiver is (local NED), how it moves, which way it faces.

State: receiver position and velocity (constant-velocity Kalman filter) and yaw (scalar filter
with wrapping). Vision poses carry their capture time; the EBS's own pose at that instant comes
from ``PoseHistory`` (interpolated), which is what compensates camera latency: the measurement is
placed where the EBS was when the frame was taken, not where it is when the pose arrives. The
filter lives at the time of its latest measurement and is predicted forward on demand.
The receiver's streamed status contributes its own velocity (its GPS position is metres off, so
it is not fused). Poses outside a Mahalanobis gate are rejected; after several consecutive
rejections the filter re-initialises on the new evidence (the receiver really moved, or the EBS's
local frame jumped).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from aerobridge.control.relative import OwnPose, ReceiverObservation
from aerobridge.geometry import Vec3, wrap_deg


@dataclass(frozen=True)
class FilterParams:
    vision_position_std_m: float = 0.01
    vision_yaw_std_deg: float = 1.0
    receiver_accel_std_m_s2: float = 0.3
    receiver_yaw_rate_std_deg_s: float = 3.0
    status_velocity_std_m_s: float = 0.03
    gate_chi2: float = 16.0
    yaw_gate_deg: float = 15.0
    reset_after_rejects: int = 8
    confirm_poses: int = 5


@dataclass(frozen=True)
class ReceiverEstimate:
    t_s: float
    p_ned_m: Vec3
    v_ned_m_s: Vec3
    yaw_deg: float
    position_std_m: float
    velocity_std_m_s: float
    vision_age_s: float  # since the last accepted vision pose
    confirmed: bool


class PoseHistory:
    """A short history of the EBS's own pose for looking up where it was at a capture time."""

    def __init__(self, horizon_s: float = 1.0) -> None:
        self.horizon_s = horizon_s
        self._samples: deque[OwnPose] = deque()

    def add(self, pose: OwnPose) -> None:
        if self._samples and pose.t_s <= self._samples[-1].t_s:
            return
        self._samples.append(pose)
        while self._samples and self._samples[0].t_s < pose.t_s - self.horizon_s:
            self._samples.popleft()

    def latest(self) -> OwnPose | None:
        return self._samples[-1] if self._samples else None

    def at(self, t_s: float) -> OwnPose | None:
        """The pose at ``t_s``: interpolated inside the history, extrapolated by velocity just
        past either end (up to 0.2 s), None further out."""
        if not self._samples:
            return None
        samples = self._samples
        times = [s.t_s for s in samples]
        i = bisect.bisect_left(times, t_s)
        if i == 0:
            return _extrapolate(samples[0], t_s) if samples[0].t_s - t_s <= 0.2 else None
        if i >= len(samples):
            return _extrapolate(samples[-1], t_s) if t_s - samples[-1].t_s <= 0.2 else None
        a, b = samples[i - 1], samples[i]
        w = (t_s - a.t_s) / (b.t_s - a.t_s)
        return OwnPose(
            t_s,
            a.p_ned_m + w * (b.p_ned_m - a.p_ned_m),
            a.v_ned_m_s + w * (b.v_ned_m_s - a.v_ned_m_s),
            a.roll_deg + w * (b.roll_deg - a.roll_deg),
            a.pitch_deg + w * (b.pitch_deg - a.pitch_deg),
            wrap_deg(a.yaw_deg + w * wrap_deg(b.yaw_deg - a.yaw_deg)),
        )


def _extrapolate(p: OwnPose, t_s: float) -> OwnPose:
    return OwnPose(
        t_s,
        p.p_ned_m + p.v_ned_m_s * (t_s - p.t_s),
        p.v_ned_m_s,
        p.roll_deg,
        p.pitch_deg,
        p.yaw_deg,
    )


@dataclass
class _State:
    t_s: float
    x: np.ndarray  # [pn, pe, pd, vn, ve, vd]
    P: np.ndarray
    yaw_deg: float
    yaw_var: float
    t_vision_s: float
    accepted: int = 0
    rejects: int = 0


@dataclass
class RelativeStateFilter:
    params: FilterParams = field(default_factory=FilterParams)
    _s: _State | None = None
    rejected_total: int = 0
    accepted_total: int = 0

    def reset(self) -> None:
        self._s = None

    def shift_frame(
        self,
        delta_ned_m: Vec3,
        v_ned_m_s: Vec3 | None = None,
        velocity_std_m_s: float = 0.5,
    ) -> None:
        """The own pose's frame moved by ``delta_ned_m`` (dead reckoning given up for GPS): the
        receiver's position state moves with it. ``v_ned_m_s``: its velocity in the new frame,
        uncertain by ``velocity_std_m_s`` (None: kept). The velocity a dead-reckoned frame sees
        is the receiver's own plus our velocity estimate's bias, which the GPS frame does not
        have: kept, the estimate would coast away at that bias while the board is out of view."""
        s = self._s
        if s is None:
            return
        s.x[0:3] = s.x[0:3] + np.asarray(delta_ned_m, dtype=np.float64)
        if v_ned_m_s is not None:
            s.x[3:6] = np.asarray(v_ned_m_s, dtype=np.float64)
            s.P[3:6, :] = 0.0
            s.P[:, 3:6] = 0.0
            s.P[3:6, 3:6] = np.eye(3) * velocity_std_m_s**2

    def hold_at(self, p_ned_m: Vec3, velocity_std_m_s: float) -> None:
        """Out of view: the receiver taken to hover where it was last seen (``p_ned_m``, in the
        frame the filter is in from now on), its velocity zero and uncertain by
        ``velocity_std_m_s``; the position's uncertainty is kept."""
        s = self._s
        if s is None:
            return
        s.x[0:3] = np.asarray(p_ned_m, dtype=np.float64)
        s.x[3:6] = 0.0
        s.P[3:6, :] = 0.0
        s.P[:, 3:6] = 0.0
        s.P[3:6, 3:6] = np.eye(3) * velocity_std_m_s**2

    @property
    def initialised(self) -> bool:
        return self._s is not None

    def _F_Q(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        F = np.eye(6)
        F[0:3, 3:6] = np.eye(3) * dt
        q = self.params.receiver_accel_std_m_s2**2
        Q = np.zeros((6, 6))
        Q[0:3, 0:3] = np.eye(3) * q * dt**4 / 4.0
        Q[0:3, 3:6] = np.eye(3) * q * dt**3 / 2.0
        Q[3:6, 0:3] = np.eye(3) * q * dt**3 / 2.0
        Q[3:6, 3:6] = np.eye(3) * q * dt**2
        return F, Q

    def _init(self, obs: ReceiverObservation) -> None:
        P = np.diag([self.params.vision_position_std_m**2] * 3 + [0.5**2] * 3)
        self._s = _State(
            obs.t_capture_s,
            np.concatenate([obs.p_ned_m, np.zeros(3)]),
            P,
            obs.yaw_deg,
            self.params.vision_yaw_std_deg**2,
            obs.t_capture_s,
            accepted=1,
        )

    def _predict(self, t_s: float) -> None:
        s = self._s
        assert s is not None
        dt = t_s - s.t_s
        if dt <= 0:
            return
        F, Q = self._F_Q(dt)
        s.x = F @ s.x
        s.P = F @ s.P @ F.T + Q
        s.yaw_var += (self.params.receiver_yaw_rate_std_deg_s * dt) ** 2
        s.t_s = t_s

    def update_vision(self, obs: ReceiverObservation) -> bool:
        """Fuse one pose; False if it was rejected (gate) or arrived out of order."""
        if self._s is None:
            self._init(obs)
            self.accepted_total += 1
            return True
        s = self._s
        if obs.t_capture_s < s.t_s - 1e-9:
            return False
        self._predict(obs.t_capture_s)
        H = np.zeros((3, 6))
        H[:, 0:3] = np.eye(3)
        R = np.eye(3) * self.params.vision_position_std_m**2
        innov = obs.p_ned_m - s.x[0:3]
        S = H @ s.P @ H.T + R
        d2 = float(innov @ np.linalg.solve(S, innov))
        yaw_innov = wrap_deg(obs.yaw_deg - s.yaw_deg)
        if d2 > self.params.gate_chi2 or abs(yaw_innov) > self.params.yaw_gate_deg:
            s.rejects += 1
            self.rejected_total += 1
            if s.rejects >= self.params.reset_after_rejects:
                self._init(obs)
                self.accepted_total += 1
                return True
            return False
        K = s.P @ H.T @ np.linalg.inv(S)
        s.x = s.x + K @ innov
        s.P = (np.eye(6) - K @ H) @ s.P
        r_yaw = self.params.vision_yaw_std_deg**2
        k_yaw = s.yaw_var / (s.yaw_var + r_yaw)
        s.yaw_deg = wrap_deg(s.yaw_deg + k_yaw * yaw_innov)
        s.yaw_var = (1.0 - k_yaw) * s.yaw_var
        s.t_vision_s = obs.t_capture_s
        s.accepted += 1
        s.rejects = 0
        self.accepted_total += 1
        return True

    def update_receiver_velocity(self, v_ned_m_s: Vec3, t_s: float) -> None:
        """Fuse the receiver's own reported velocity (its streamed status)."""
        s = self._s
        if s is None:
            return
        # Applied at the filter's own time (the latest vision capture, a frame latency back)
        # rather than advancing it to the status's arrival: advanced, every frame captured
        # before that arrival would be refused as out of order, and with the status streamed
        # at 20 Hz that is most frames. A hovering receiver's velocity barely changes in 50 ms.
        if t_s < s.t_s - 0.5:
            return
        H = np.zeros((3, 6))
        H[:, 3:6] = np.eye(3)
        R = np.eye(3) * self.params.status_velocity_std_m_s**2
        innov = np.asarray(v_ned_m_s, dtype=np.float64) - s.x[3:6]
        S = H @ s.P @ H.T + R
        K = s.P @ H.T @ np.linalg.inv(S)
        s.x = s.x + K @ innov
        s.P = (np.eye(6) - K @ H) @ s.P

    def estimate(self, t_now_s: float) -> ReceiverEstimate | None:
        """The state predicted to ``t_now_s`` (the filter itself is not advanced)."""
        s = self._s
        if s is None:
            return None
        dt = max(0.0, t_now_s - s.t_s)
        F, Q = self._F_Q(dt)
        x = F @ s.x
        P = F @ s.P @ F.T + Q
        return ReceiverEstimate(
            t_s=t_now_s,
            p_ned_m=x[0:3].copy(),
            v_ned_m_s=x[3:6].copy(),
            yaw_deg=s.yaw_deg,
            position_std_m=float(math.sqrt(max(0.0, np.trace(P[0:3, 0:3]) / 3.0))),
            velocity_std_m_s=float(math.sqrt(max(0.0, np.trace(P[3:6, 3:6]) / 3.0))),
            vision_age_s=t_now_s - s.t_vision_s,
            confirmed=s.accepted >= self.params.confirm_poses,
        )
