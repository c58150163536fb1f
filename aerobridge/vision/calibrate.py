"""Intrinsic calibration from views of a ChArUco target (OpenCV 4.7+ CharucoDetector API)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from aerobridge.vision.calibration import CameraCalibration
from aerobridge.vision.errors import CalibrationError
from aerobridge.vision.pipeline import to_grey
from aerobridge.vision.types import Image

MIN_VIEWS = 4
MIN_CORNERS_PER_VIEW = 6


@dataclass(frozen=True)
class CharucoTarget:
    squares_x: int = 7
    squares_y: int = 5
    square_m: float = 0.030
    marker_m: float = 0.022
    dictionary: str = "DICT_5X5_100"

    def board(self) -> cv2.aruco.CharucoBoard:
        if not hasattr(cv2.aruco, self.dictionary):
            raise CalibrationError(f"unknown dictionary {self.dictionary!r}")
        if self.marker_m >= self.square_m:
            raise CalibrationError("ChArUco marker must be smaller than its square")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_m, self.marker_m, d
        )

    def image(self, px_per_square: int = 100, margin_px: int = 40) -> Image:
        """The target as an image to print (or to warp in tests)."""
        size = (
            self.squares_x * px_per_square + 2 * margin_px,
            self.squares_y * px_per_square + 2 * margin_px,
        )
        return np.asarray(self.board().generateImage(size, marginSize=margin_px), dtype=np.uint8)


@dataclass(frozen=True)
class CalibrationResult:
    calibration: CameraCalibration
    rms_px: float
    views_used: int
    views_rejected: int


def calibrate_charuco(images: Iterable[Image], target: CharucoTarget) -> CalibrationResult:
    """Calibrate from views of ``target``; ``CalibrationError`` if too few usable views."""
    board = target.board()
    detector = cv2.aruco.CharucoDetector(board)
    obj_pts: list[npt.NDArray[np.float32]] = []
    img_pts: list[npt.NDArray[np.float32]] = []
    size: tuple[int, int] | None = None
    rejected = 0
    for image in images:
        grey = to_grey(image)
        h, w = grey.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise CalibrationError(f"views differ in size: {size[0]}x{size[1]} and {w}x{h}")
        ch_corners, ch_ids, _mc, _mi = detector.detectBoard(grey)
        if ch_ids is None or len(ch_ids) < MIN_CORNERS_PER_VIEW:
            rejected += 1
            continue
        obj, imgp = board.matchImagePoints(list(ch_corners), ch_ids)
        if obj is None or len(obj) < MIN_CORNERS_PER_VIEW:
            rejected += 1
            continue
        obj_pts.append(obj.astype(np.float32))
        img_pts.append(imgp.astype(np.float32))
    if size is None:
        raise CalibrationError("no images")
    if len(obj_pts) < MIN_VIEWS:
        raise CalibrationError(
            f"only {len(obj_pts)} usable views of the ChArUco target (need {MIN_VIEWS}); "
            f"{rejected} rejected"
        )
    try:
        rms, K, dist, _r, _t = cv2.calibrateCamera(obj_pts, img_pts, size, None, None)
    except cv2.error as err:
        raise CalibrationError(f"calibration failed: {err}") from err
    calib = CameraCalibration(
        K=np.asarray(K, dtype=np.float64),
        dist=np.asarray(dist, dtype=np.float64).reshape(-1),
        width=size[0],
        height=size[1],
        rms_px=float(rms),
    )
    return CalibrationResult(calib, float(rms), len(obj_pts), rejected)
