"""Drawing for humans (annotated frames); kept apart from the computing stages."""

from __future__ import annotations

import cv2
import numpy as np

from aerobridge.vision.calibration import CameraCalibration
from aerobridge.vision.pipeline import LocaliseResult, to_grey
from aerobridge.vision.types import Image


def annotate(image: Image, result: LocaliseResult, calib: CameraCalibration) -> Image:
    """A BGR copy of the frame with markers, ids, the board axes and the pose text."""
    grey = to_grey(image)
    out = np.asarray(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
    for k, marker_id in enumerate(result.detected_ids):
        if k >= result.corners_px.shape[0]:
            break
        q = np.round(result.corners_px[k] * 16).astype(np.int32)
        cv2.polylines(out, [q], True, (0, 255, 0), 1, cv2.LINE_AA, 4)
        c = result.corners_px[k].mean(axis=0)
        cv2.putText(
            out,
            str(marker_id),
            (int(c[0]) - 4, int(c[1]) + 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (0, 0, 255),
            1,
            cv2.LINE_AA,
        )
    if result.roi is not None:
        r = result.roi
        cv2.rectangle(out, (r.x0, r.y0), (r.x1 - 1, r.y1 - 1), (255, 128, 0), 1)
    pose = result.pose
    if pose is not None:
        rvec, _ = cv2.Rodrigues(pose.R_cam_board)
        cv2.drawFrameAxes(out, calib.K, calib.dist, rvec, pose.t_cam_board_m.reshape(3, 1), 0.05, 2)
        x, y, z = (pose.t_cam_board_m * 1e3).tolist()
        text = f"{pose.mode} t=({x:.0f},{y:.0f},{z:.0f}) mm err {pose.reprojection_error_px:.2f}px"
        cv2.putText(
            out, text, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 255, 255), 1, cv2.LINE_AA
        )
    else:
        cv2.putText(
            out, "no board", (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1, cv2.LINE_AA
        )
    return out
