"""The renderer's geometry is exact: detected + edge-refined corners match cv2.projectPoints."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from aerobridge.vision.board import Board
from aerobridge.vision.calibration import CameraCalibration
from aerobridge.vision.corners import refine_edge_lines
from aerobridge.vision.render import (
    BoardRenderer,
    Degradation,
    look_at_board,
    random_degradation,
    render_board_frame,
)


def _measured_vs_true(
    board: Board, calib: CameraCalibration, img: np.ndarray, R: np.ndarray, t: np.ndarray
) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    det = cv2.aruco.ArucoDetector(board.dictionary())
    corners, ids, _ = det.detectMarkers(img)
    assert ids is not None
    raw = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    refined, _ = refine_edge_lines(img, raw)
    out = {}
    for k, i in enumerate(ids.ravel()):
        m = board.marker(int(i))
        assert m is not None
        truth, _ = cv2.projectPoints(
            m.corners_board_m(), cv2.Rodrigues(R)[0], t, calib.K, calib.dist
        )
        out[int(i)] = (raw[k], refined[k], truth.reshape(4, 2))
    return out


@pytest.mark.parametrize("yaw_deg", [13.0, 37.0, 161.0])
def test_clean_render_corners_match_project_points(
    board: Board, calib: CameraCalibration, yaw_deg: float
) -> None:
    R, t = look_at_board(0.6, yaw_deg=yaw_deg, offset_board_m=(0.01, -0.02))
    img = render_board_frame(
        board, calib, R, t, np.random.default_rng(0), Degradation(psf_sigma_px=0.5)
    )
    res = _measured_vs_true(board, calib, img, R, t)
    assert set(res) == {0, 1, 2, 3, 4}
    for raw, refined, truth in res.values():
        # The detector alone is ~0.5-1 px off; the edge fit recovers the rendered geometry.
        assert np.abs(refined - truth).max() < 0.08
        assert np.abs(refined - truth).max() < np.abs(raw - truth).max()


def test_render_with_distortion_matches_project_points(board: Board) -> None:
    base = CameraCalibration.default(640, 480)
    calib = CameraCalibration(
        K=base.K, dist=np.array([-0.12, 0.03, 0.0005, -0.0003, 0.0]), width=640, height=480
    )
    R, t = look_at_board(0.55, yaw_deg=25, offset_board_m=(0.05, 0.04))
    img = BoardRenderer(board, calib).render(R, t, degrade=Degradation(psf_sigma_px=0.5))
    res = _measured_vs_true(board, calib, img, R, t)
    assert 0 in res
    for _raw, refined, truth in res.values():
        # Edges are slightly curved under distortion; corners still land within a tenth of a pixel.
        assert np.abs(refined - truth).max() < 0.15


def test_render_is_deterministic_for_a_seed(board: Board, calib: CameraCalibration) -> None:
    R, t = look_at_board(0.8, yaw_deg=5)
    d = random_degradation(np.random.default_rng(3))
    a = render_board_frame(board, calib, R, t, np.random.default_rng(7), d)
    b = render_board_frame(board, calib, R, t, np.random.default_rng(7), d)
    c = render_board_frame(board, calib, R, t, np.random.default_rng(8), d)
    assert a.dtype == np.uint8 and a.shape == (480, 640)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c) or d.noise_sigma == 0


def test_degradations_change_the_image_as_asked(board: Board, calib: CameraCalibration) -> None:
    R, t = look_at_board(0.6)
    r = BoardRenderer(board, calib)
    clean = r.render(R, t).astype(float)
    dark = r.render(R, t, degrade=Degradation(gain=0.5)).astype(float)
    assert dark.mean() == pytest.approx(clean.mean() * 0.5, rel=0.02)
    glare = r.render(R, t, degrade=Degradation(glare_strength=80, glare_centre_px=(320, 240)))
    assert glare[240, 320] > clean[240, 320] + 40
    noisy = r.render(R, t, np.random.default_rng(0), Degradation(noise_sigma=4)).astype(float)
    assert 3.0 < (noisy - clean).std() < 5.0
    blurred = r.render(R, t, degrade=Degradation(blur_length_px=6, blur_angle_deg=0))
    assert (
        np.abs(np.diff(blurred.astype(float), axis=1)).mean()
        < np.abs(np.diff(clean, axis=1)).mean()
    )
    bgr = r.render(R, t, channels=3)
    assert bgr.shape == (480, 640, 3)


def test_board_behind_the_camera_renders_background_only(
    board: Board, calib: CameraCalibration
) -> None:
    R, t = look_at_board(0.6)
    img = render_board_frame(board, calib, R, -t)
    det = cv2.aruco.ArucoDetector(board.dictionary())
    _c, ids, _r = det.detectMarkers(img)
    assert ids is None or len(ids) == 0


def test_an_absurd_blur_length_is_bounded_by_the_frame(
    board: Board, calib: CameraCalibration
) -> None:
    # A pose swinging past the camera once asked for a 96155 x 96155 blur kernel (34 GiB).
    R, t = look_at_board(0.6)
    r = BoardRenderer(board, calib)
    huge = r.render(R, t, degrade=Degradation(blur_length_px=96155.0, blur_angle_deg=30.0))
    capped = r.render(R, t, degrade=Degradation(blur_length_px=160.0, blur_angle_deg=30.0))
    assert huge.shape == (480, 640)
    assert np.array_equal(huge, capped)  # 640 / 4 = 160 px: the cap
