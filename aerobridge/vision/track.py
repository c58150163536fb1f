"""Tracking the board over time: a constant-velocity pose filter and ROI prediction.

The filter state is (t, v, theta, omega): board position and velocity in the camera frame, and a
rotation error vector theta (left perturbation, R = exp(theta) R_ref) with its rate. After each
update theta is folded into R_ref. Measurements failing a Mahalanobis gate are rejected (a
consistently rejected track resets). Pure: time comes in with the measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from aerobridge.vision.board import Board
from aerobridge.vision.calibration import CameraCalibration
from aerobridge.vision.detect import Roi

F64 = npt.NDArray[np.float64]

# chi-square 6 dof at 99.9 %: a measurement further than this from the prediction is an outlier.
GATE_CHI2_6DOF = 22.46
MAX_CONSECUTIVE_REJECTS = 3
# State layout: t (0:3), v (3:6), theta (6:9), omega (9:12). Position-like entries and their
# rates, paired index by index; the observed entries are t and theta.
_POS = np.array([0, 1, 2, 6, 7, 8])
_VEL = np.array([3, 4, 5, 9, 10, 11])
_OBS = _POS


def so3_exp(w: F64) -> F64:
    R, _ = cv2.Rodrigues(np.asarray(w, dtype=np.float64).reshape(3, 1))
    return np.asarray(R, dtype=np.float64)


def so3_log(R: F64) -> F64:
    w, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    return np.asarray(w, dtype=np.float64).reshape(3)


@dataclass(frozen=True)
class FilteredPose:
    t_s: float
    R_cam_board: F64
    t_cam_board_m: F64
    v_cam_board_m_s: F64
    omega_rad_s: F64
    covariance: F64  # 6x6 over (t, theta)


class PoseFilter:
    """Constant-velocity Kalman filter on the board pose in the camera frame."""

    def __init__(self, accel_noise_m_s2: float = 2.0, ang_accel_noise_rad_s2: float = 4.0) -> None:
        qa = accel_noise_m_s2**2
        qw = ang_accel_noise_rad_s2**2
        self._q = np.array([qa, qa, qa, qw, qw, qw])
        self._x = np.zeros(12)
        self._P = np.eye(12)
        self._R_ref = np.eye(3)
        self._t_s: float | None = None
        self._rejects = 0

    @property
    def initialised(self) -> bool:
        return self._t_s is not None

    @property
    def last_update_s(self) -> float | None:
        return self._t_s

    def reset(self) -> None:
        self._t_s = None
        self._rejects = 0

    def _predicted(self, t_s: float) -> tuple[F64, F64]:
        assert self._t_s is not None
        dt = max(0.0, t_s - self._t_s)
        x = self._x.copy()
        x[_POS] += dt * self._x[_VEL]
        F = np.eye(12)
        F[_POS, _VEL] = dt
        # Discrete white-acceleration noise per axis: [[dt^3/3, dt^2/2], [dt^2/2, dt]] * q.
        Q = np.zeros((12, 12))
        Q[_POS, _POS] = self._q * (dt**3 / 3.0)
        Q[_POS, _VEL] = Q[_VEL, _POS] = self._q * (dt**2 / 2.0)
        Q[_VEL, _VEL] = self._q * dt
        return x, F @ self._P @ F.T + Q

    def predict(self, t_s: float) -> FilteredPose | None:
        if self._t_s is None:
            return None
        x, P = self._predicted(t_s)
        R = so3_exp(x[6:9]) @ self._R_ref
        idx = [0, 1, 2, 6, 7, 8]
        return FilteredPose(
            t_s, R, x[0:3].copy(), x[3:6].copy(), x[9:12].copy(), P[np.ix_(idx, idx)]
        )

    def update(self, t_s: float, R_meas: F64, t_meas: F64, cov_meas: F64) -> bool:
        """Fuse one measurement; False if it was gated out as an outlier."""
        Rm = np.asarray(cov_meas, dtype=np.float64) + np.eye(6) * 1e-12
        if self._t_s is None:
            self._x = np.zeros(12)
            self._x[0:3] = t_meas
            self._R_ref = np.asarray(R_meas, dtype=np.float64).copy()
            self._P = np.zeros((12, 12))
            self._P[np.ix_(_OBS, _OBS)] = Rm
            self._P[3:6, 3:6] = np.eye(3) * 1.0
            self._P[9:12, 9:12] = np.eye(3) * 4.0
            self._t_s = t_s
            self._rejects = 0
            return True
        x, P = self._predicted(t_s)
        H = np.zeros((6, 12))
        H[0:3, 0:3] = np.eye(3)
        H[3:6, 6:9] = np.eye(3)
        R_pred = so3_exp(x[6:9]) @ self._R_ref
        z = np.concatenate([t_meas - x[0:3], so3_log(R_meas @ R_pred.T)])
        S = H @ P @ H.T + Rm
        d2 = float(z @ np.linalg.solve(S, z))
        if d2 > GATE_CHI2_6DOF:
            self._rejects += 1
            if self._rejects >= MAX_CONSECUTIVE_REJECTS:
                # The track is wrong (or the board jumped): restart from this measurement.
                self.reset()
                return self.update(t_s, R_meas, t_meas, cov_meas)
            return False
        self._rejects = 0
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ z
        # x[6:9] was the predicted rotation error, now updated; fold it all into R_ref.
        self._R_ref = so3_exp(x[6:9]) @ self._R_ref
        x[6:9] = 0.0
        I_KH = np.eye(12) - K @ H
        self._P = I_KH @ P @ I_KH.T + K @ Rm @ K.T
        self._x = x
        self._t_s = t_s
        return True


def predict_roi(
    board: Board,
    calib: CameraCalibration,
    R_cam_board: F64,
    t_cam_board_m: F64,
    margin_frac: float,
    margin_px: int,
) -> Roi | None:
    """The window the board's markers should fall in, grown by a margin; None if off-image."""
    pts = np.concatenate([m.corners_board_m() for m in board.markers])
    p_cam = pts @ R_cam_board.T + t_cam_board_m
    if np.any(p_cam[:, 2] < 0.05):
        return None
    uv = calib.project(p_cam)
    x0, y0 = uv.min(axis=0)
    x1, y1 = uv.max(axis=0)
    mw = (x1 - x0) * margin_frac + margin_px
    mh = (y1 - y0) * margin_frac + margin_px
    rx0 = int(max(0, np.floor(x0 - mw)))
    ry0 = int(max(0, np.floor(y0 - mh)))
    rx1 = int(min(calib.width, np.ceil(x1 + mw)))
    ry1 = int(min(calib.height, np.ceil(y1 + mh)))
    if rx1 - rx0 < 16 or ry1 - ry0 < 16:
        return None
    return Roi(rx0, ry0, rx1, ry1)
