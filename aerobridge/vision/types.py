"""Vision value types: a captured frame in, a timestamped board pose out."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

Image = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class Frame:
    """One camera frame: pixels (grey or BGR), capture time on the monotonic clock, sequence."""

    image: Image
    t_capture_s: float
    seq: int


@dataclass(frozen=True)
class BoardPose:
    """The receiver's board in the camera frame: p_cam = R_cam_board @ p_board + t_cam_board_m.

    ``covariance`` is 6x6 over (tx, ty, tz [m], rx, ry, rz [rad], rotation vector perturbation:
    R_true = exp(r) @ R_cam_board).

    The trailing fields (with defaults) were added by the pipeline: ``mode`` is "coarse" when
    the pose comes from one marker (the 70 mm one at range) and "fine" when from several;
    ``ambiguity_ratio`` is the reprojection cost of the best pose rotated more than 5 deg away
    over the chosen one's (large: unambiguous; near 1: a possible IPPE flip);
    ``detected_ids`` are all ids the detector reported, ``rejected_ids`` those left out as
    outliers (not on the board, duplicate, or inconsistent); ``used_roi`` tells whether the
    frame was searched in a tracked window.
    """

    t_capture_s: float
    seq: int
    ids: tuple[int, ...]
    R_cam_board: npt.NDArray[np.float64]
    t_cam_board_m: npt.NDArray[np.float64]
    covariance: npt.NDArray[np.float64]
    reprojection_error_px: float
    stage_ms: dict[str, float] = field(default_factory=dict)
    mode: str = "fine"
    ambiguity_ratio: float = float("inf")
    detected_ids: tuple[int, ...] = ()
    rejected_ids: tuple[int, ...] = ()
    used_roi: bool = False
