from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from aerobridge.vision.board import Board, load_board, marker_image, save_board
from aerobridge.vision.calibration import CameraCalibration, load_calibration, save_calibration
from aerobridge.vision.errors import BoardError, CalibrationError


def test_default_board_is_the_papers_cmp_board(board: Board) -> None:
    assert board.dictionary_name == "DICT_4X4_50"
    got = {m.id: (m.size_m, m.centre_m) for m in board.markers}
    assert got == {
        0: (0.070, (0.0, 0.0)),
        1: (0.030, (0.0, 0.100)),
        2: (0.030, (0.100, 0.0)),
        3: (0.030, (0.0, -0.100)),
        4: (0.030, (-0.100, 0.0)),
    }
    # Corners TL, TR, BR, BL with the marker's top toward +y.
    c = board.marker(1).corners_board_m()  # type: ignore[union-attr]
    assert np.allclose(
        c, [[-0.015, 0.115, 0], [0.015, 0.115, 0], [0.015, 0.085, 0], [-0.015, 0.085, 0]]
    )
    assert board.largest.id == 0
    img = marker_image(board, 0, 2)
    assert img.shape == (12, 12) and img[0].max() == 0  # black border row


def test_board_yaml_roundtrip(board: Board, tmp_path: Path) -> None:
    save_board(board, tmp_path / "b.yaml")
    assert load_board(tmp_path / "b.yaml") == board


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("dictionary: DICT_4X4_50\nmarkers: []\n", "at least one"),
        (
            "dictionary: DICT_NOPE\nmarkers: [{id: 0, size_m: 0.07, centre_m: [0, 0]}]\n",
            "unknown ArUco",
        ),
        (
            "dictionary: DICT_4X4_50\nmarkers: [{id: 0, size_m: 0.07, centre_m: [0, 0]}, {id: 0, size_m: 0.03, centre_m: [0, 0.1]}]\n",
            "duplicate",
        ),
        (
            "dictionary: DICT_4X4_50\nmarkers: [{id: 77, size_m: 0.07, centre_m: [0, 0]}]\n",
            "outside",
        ),
        (
            "dictionary: DICT_4X4_50\nmarkers: [{id: 0, size_mm: 70, centre_m: [0, 0]}]\n",
            "unknown marker keys",
        ),
        ("dictionary: DICT_4X4_50\nmarkers: [{id: 0, centre_m: [0, 0]}]\n", "malformed"),
        ("just a string\n", "mapping"),
        ("a: [unclosed\n", "YAML"),
    ],
)
def test_bad_board_files_are_clear_errors(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "b.yaml"
    p.write_text(text)
    with pytest.raises(BoardError, match=match):
        load_board(p)


def test_missing_board_file(tmp_path: Path) -> None:
    with pytest.raises(BoardError, match="cannot read"):
        load_board(tmp_path / "nope.yaml")


def test_default_calibration_has_the_expected_focal_length() -> None:
    c = CameraCalibration.default(640, 480, hfov_deg=69.0)
    assert c.fx == pytest.approx(465.6, abs=0.1)
    assert c.K[0, 2] == 319.5 and not c.has_distortion
    assert CameraCalibration.default(1280, 720).fx == pytest.approx(931.2, abs=0.1)


def test_opencv_yaml_roundtrip(tmp_path: Path) -> None:
    c = CameraCalibration(
        K=np.array([[500.0, 0, 321.0], [0, 502.0, 238.0], [0, 0, 1]]),
        dist=np.array([-0.1, 0.01, 0.001, 0.0, 0.002]),
        width=640,
        height=480,
        rms_px=0.21,
    )
    save_calibration(c, tmp_path / "c.yaml")
    assert (tmp_path / "c.yaml").read_text().startswith("%YAML")
    back = load_calibration(tmp_path / "c.yaml")
    assert np.allclose(back.K, c.K) and np.allclose(back.dist, c.dist)
    assert (back.width, back.height) == (640, 480)
    assert back.rms_px == pytest.approx(0.21)


def test_ros_camera_info_yaml(tmp_path: Path) -> None:
    p = tmp_path / "ros.yaml"
    p.write_text(
        "image_width: 1280\nimage_height: 720\ncamera_name: cam\n"
        "camera_matrix: {rows: 3, cols: 3, data: [931.2, 0, 639.5, 0, 931.2, 359.5, 0, 0, 1]}\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients: {rows: 1, cols: 5, data: [0.01, 0, 0, 0, 0]}\n"
    )
    c = load_calibration(p)
    assert (c.width, c.height) == (1280, 720) and c.fx == pytest.approx(931.2) and c.has_distortion


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "not a calibration mapping"),
        ("foo: 1\n", "neither"),
        (
            "image_width: 640\nimage_height: 480\ncamera_matrix: {data: [1, 2, 3]}\ndistortion_coefficients: {data: []}\n",
            "malformed",
        ),
        (
            "image_width: 640\nimage_height: 480\ncamera_matrix: {data: [0, 0, 1, 0, 500, 1, 0, 0, 1]}\ndistortion_coefficients: {data: [0, 0, 0, 0, 0]}\n",
            "fx,fy > 0",
        ),
        (
            "image_width: 640\nimage_height: 480\ncamera_matrix: {data: [500, 0, 1, 0, 500, 1, 0, 0, 1]}\ndistortion_coefficients: {data: [0, 0, 0]}\n",
            "distortion",
        ),
        (
            "image_width: 0\nimage_height: 480\ncamera_matrix: {data: [500, 0, 1, 0, 500, 1, 0, 0, 1]}\ndistortion_coefficients: {data: [0, 0, 0, 0, 0]}\n",
            "size",
        ),
        ("%YAML:1.0\n---\nimage_width: 640\n", "camera_matrix"),
        ("a: [unclosed\n", "YAML"),
    ],
)
def test_bad_calibration_files_are_clear_errors(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "c.yaml"
    p.write_text(text)
    with pytest.raises(CalibrationError, match=match):
        load_calibration(p)


def test_missing_and_binary_calibration_files(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "none.yaml")
    p = tmp_path / "bin.yaml"
    p.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(CalibrationError):
        load_calibration(p)


def test_size_mismatch_is_an_error(calib: CameraCalibration) -> None:
    calib.check_image(np.zeros((480, 640), np.uint8))
    with pytest.raises(CalibrationError, match="1280x720"):
        calib.check_image(np.zeros((720, 1280, 3), np.uint8))
