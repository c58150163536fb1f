"""Reviewer's sketches: pure pose-solver tests on exact projections (no rendering, no randomness)."""

from __future__ import annotations

import cv2
import numpy as np

from aerobridge.vision.board import Board
from aerobridge.vision.calibration import CameraCalibration
from aerobridge.vision.pose import (
    MarkerObservation,
    marker_candidates,
    rotation_angle_deg,
    solve_board_pose,
)
from aerobridge.vision.render import look_at_board


def _project(
    board: Board, K: np.ndarray, R: np.ndarray, t: np.ndarray, ids: list[int]
) -> list[MarkerObservation]:
    pts, _ = cv2.projectPoints(board.object_points(ids), cv2.Rodrigues(R)[0], t, K, None)
    pts = pts.reshape(-1, 4, 2)
    return [MarkerObservation(i, pts[k].astype(np.float64)) for k, i in enumerate(ids)]


def test_track_prior_breaks_a_single_marker_tie_over_the_expected_normal(
    board: Board, calib: CameraCalibration
) -> None:
    R, t = look_at_board(1.3, pitch_down_deg=85.0, yaw_deg=20.0)
    small = next(m.id for m in board.markers if m.id != board.largest.id)
    obs = _project(board, calib.K, R, t, [small])
    cands = marker_candidates(board, calib.K, obs[0])
    assert len(cands) == 2
    a, b = cands
    assert rotation_angle_deg(a.R_cam_board, b.R_cam_board) > 5.0
    # expected normal points at candidate a, the track at candidate b: the track must win.
    sol = solve_board_pose(
        board,
        calib.K,
        obs,
        2.0,
        prior_R_cam_board=b.R_cam_board,
        expected_normal_cam=a.R_cam_board[:, 2],
    )
    assert sol is not None
    assert rotation_angle_deg(sol.R_cam_board, b.R_cam_board) < 2.0
    sol = solve_board_pose(
        board,
        calib.K,
        obs,
        2.0,
        prior_R_cam_board=a.R_cam_board,
        expected_normal_cam=b.R_cam_board[:, 2],
    )
    assert sol is not None
    assert rotation_angle_deg(sol.R_cam_board, a.R_cam_board) < 2.0


def test_marker_between_one_and_three_thresholds_is_rejected_not_the_pose(
    board: Board, calib: CameraCalibration
) -> None:
    R, t = look_at_board(0.6, yaw_deg=20.0)
    ids = [m.id for m in board.markers]
    obs = _project(board, calib.K, R, t, ids)
    bad = ids[2]

    def warp(c: np.ndarray) -> np.ndarray:  # a 2-px shape error no board pose can absorb
        centre = c.mean(axis=0)
        d = c - centre
        return centre + d + 2.0 * d / np.linalg.norm(d, axis=1, keepdims=True)

    obs = [MarkerObservation(o.id, warp(o.corners_px)) if o.id == bad else o for o in obs]
    sol = solve_board_pose(board, calib.K, obs, max_reprojection_error_px=1.0)
    assert sol is not None, "one 2-px outlier must be dropped, not lose the whole pose"
    assert bad in sol.rejected_ids and bad not in sol.inlier_ids
    assert np.linalg.norm(sol.t_cam_board_m - t) < 1e-3
