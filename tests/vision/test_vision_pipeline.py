"""The localiser on rendered frames with known poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerobridge.config.vision import TrackingConfig, VisionConfig
from aerobridge.vision.board import Board, Marker
from aerobridge.vision.calibration import CameraCalibration
from aerobridge.vision.errors import CalibrationError, ImageError
from aerobridge.vision.pipeline import BoardLocaliser
from aerobridge.vision.pose import rotation_angle_deg
from aerobridge.vision.render import BoardRenderer, Degradation, look_at_board, random_degradation
from aerobridge.vision.types import BoardPose, Frame

STATIC = VisionConfig(tracking=TrackingConfig(enabled=False))


def _errors(pose: BoardPose, R: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    return float(np.linalg.norm(pose.t_cam_board_m - t) * 1e3), rotation_angle_deg(
        pose.R_cam_board, R
    )


@pytest.mark.parametrize(
    ("distance_m", "yaw_deg", "max_mm", "max_deg"),
    [(0.5, 0.0, 0.5, 0.15), (0.6, 40.0, 0.5, 0.15), (0.7, -120.0, 0.8, 0.2), (1.2, 75.0, 6.0, 0.8)],
)
def test_pose_at_known_poses(
    board: Board,
    calib: CameraCalibration,
    distance_m: float,
    yaw_deg: float,
    max_mm: float,
    max_deg: float,
) -> None:
    R, t = look_at_board(distance_m, yaw_deg=yaw_deg, offset_board_m=(0.01, -0.015))
    rng = np.random.default_rng(int(distance_m * 100))
    img = BoardRenderer(board, calib).render(
        R, t, rng, Degradation(noise_sigma=2.0, psf_sigma_px=0.6)
    )
    pose = BoardLocaliser(board, calib, STATIC).process(Frame(img, 12.5, 42))
    assert pose is not None
    assert pose.seq == 42 and pose.t_capture_s == 12.5
    pos_mm, rot_deg = _errors(pose, R, t)
    assert pos_mm < max_mm and rot_deg < max_deg
    assert pose.reprojection_error_px < 0.5
    assert set(pose.stage_ms) >= {"grey", "detect", "refine", "pose"}
    cov = pose.covariance
    assert cov.shape == (6, 6) and np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    if distance_m <= 0.7:
        assert pose.ids == (0, 1, 2, 3, 4) and pose.mode == "fine"


def test_coarse_mode_with_the_big_marker_alone(board: Board) -> None:
    calib = CameraCalibration.default(1280, 720)
    R, t = look_at_board(2.5, yaw_deg=30)
    img = BoardRenderer(board, calib).render(
        R, t, np.random.default_rng(2), Degradation(noise_sigma=2)
    )
    pose = BoardLocaliser(board, calib, STATIC).process(Frame(img, 0.0, 1))
    assert pose is not None
    assert pose.ids == (0,) and pose.mode == "coarse"
    pos_mm, rot_deg = _errors(pose, R, t)
    assert pos_mm < 30 and rot_deg < 3.0


@pytest.mark.parametrize("yaw_deg", [0.0, 33.0, 90.0])
def test_ambiguity_resolved_on_near_fronto_parallel_views(
    board: Board, calib: CameraCalibration, yaw_deg: float
) -> None:
    """Looking almost straight down, each marker's two IPPE poses are nearly tied; the joint
    board solve must pick the right one and say how clear the choice was."""
    R, t = look_at_board(0.6, pitch_down_deg=88.0, yaw_deg=yaw_deg)
    rng = np.random.default_rng(5)
    img = BoardRenderer(board, calib).render(
        R, t, rng, Degradation(noise_sigma=3.0, psf_sigma_px=0.7)
    )
    res = BoardLocaliser(board, calib, STATIC).process_detailed(Frame(img, 0.0, 1))
    assert res.pose is not None and res.solution is not None
    _pos, rot_deg = _errors(res.pose, R, t)
    assert rot_deg < 0.5
    # Both IPPE solutions per marker were kept and scored.
    assert len(res.solution.candidates) >= 2 * len(res.pose.ids) - 1
    assert res.pose.ambiguity_ratio > 10.0


def test_single_marker_pose_is_not_flipped_at_range(board: Board, calib: CameraCalibration) -> None:
    flips = 0
    rng = np.random.default_rng(11)
    loc = BoardLocaliser(board, calib, STATIC)
    r = BoardRenderer(board, calib)
    for k in range(12):
        R, t = look_at_board(1.3, yaw_deg=float(rng.uniform(-180, 180)))
        pose = loc.process(Frame(r.render(R, t, rng, random_degradation(rng, 0.7)), k, k))
        if pose is not None:
            flips += _errors(pose, R, t)[1] > 5.0
    assert flips == 0


def test_foreign_and_inconsistent_markers_are_rejected(calib: CameraCalibration) -> None:
    """A board whose file misplaces marker 2 by 2 cm: that marker disagrees with the other four
    and must be rejected, leaving an accurate pose from the rest."""
    truth = Board.default()
    wrong = Board(
        truth.dictionary_name,
        tuple(
            Marker(m.id, m.size_m, (m.centre_m[0] + 0.02, m.centre_m[1]), m.name)
            if m.id == 2
            else m
            for m in truth.markers
        ),
        truth.plate_size_m,
    )
    R, t = look_at_board(0.6, yaw_deg=20)
    img = BoardRenderer(truth, calib).render(
        R, t, np.random.default_rng(1), Degradation(psf_sigma_px=0.6)
    )
    pose = BoardLocaliser(wrong, calib, STATIC).process(Frame(img, 0.0, 0))
    assert pose is not None
    assert 2 in pose.rejected_ids and 2 not in pose.ids
    assert _errors(pose, R, t)[0] < 1.0
    # Only ids on the board count: a board of markers 1-4 never reports marker 0.
    small_only = Board(truth.dictionary_name, truth.markers[1:], truth.plate_size_m)
    pose = BoardLocaliser(small_only, calib, STATIC).process(Frame(img, 0.0, 0))
    assert pose is not None and 0 not in pose.ids
    assert _errors(pose, R, t)[0] < 2.0


def test_no_board_gives_none_and_no_false_ids(board: Board, calib: CameraCalibration) -> None:
    rng = np.random.default_rng(0)
    loc = BoardLocaliser(board, calib, STATIC)
    noise = rng.integers(0, 256, (480, 640), dtype=np.uint8)
    res = loc.process_detailed(Frame(noise, 0.0, 0))
    assert res.pose is None and res.detected_ids == ()


def test_tracking_uses_the_prediction_and_recovers_after_a_jump(
    board: Board, calib: CameraCalibration
) -> None:
    r = BoardRenderer(board, calib)
    loc = BoardLocaliser(board, calib, VisionConfig())
    rng = np.random.default_rng(4)
    used = []
    for k in range(20):
        ts = k / 30.0
        R, t = look_at_board(0.6 + 0.05 * math.sin(ts), yaw_deg=10 * math.sin(2 * ts))
        pose = loc.process(Frame(r.render(R, t, rng, random_degradation(rng, 0.5)), ts, k))
        assert pose is not None
        assert _errors(pose, R, t)[0] < 1.0
        used.append(pose.used_roi)
    assert not used[0] and sum(used[1:]) >= 17
    # The board jumps across the image: the prediction misses, the full-frame search finds it.
    R, t = look_at_board(0.9, yaw_deg=120, offset_board_m=(0.15, 0.1))
    pose = loc.process(Frame(r.render(R, t, rng, random_degradation(rng, 0.5)), 20 / 30, 20))
    assert pose is not None and _errors(pose, R, t)[0] < 3.0
    est = loc.estimate(20 / 30)
    assert est is not None
    # After the lost timeout the track is dropped.
    assert loc.estimate(20 / 30 + 10.0) is None


def test_bgr_frames_work_and_bad_frames_are_clear_errors(
    board: Board, calib: CameraCalibration
) -> None:
    R, t = look_at_board(0.6)
    r = BoardRenderer(board, calib)
    loc = BoardLocaliser(board, calib, STATIC)
    assert loc.process(Frame(r.render(R, t, channels=3), 0.0, 0)) is not None
    with pytest.raises(CalibrationError, match="640x480"):
        loc.process(Frame(np.zeros((720, 1280), np.uint8), 0.0, 1))
    with pytest.raises(ImageError, match="empty"):
        loc.process(Frame(np.zeros((0, 0), np.uint8), 0.0, 2))
    with pytest.raises(ImageError, match="uint8"):
        loc.process(Frame(np.zeros((480, 640), np.float32), 0.0, 3))
    with pytest.raises(ImageError, match="shape"):
        loc.process(Frame(np.zeros((480, 640, 2), np.uint8), 0.0, 4))
