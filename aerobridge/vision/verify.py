"""Checking that a quad in the image really is a given marker, by sampling its cells.

Used when tracking places markers from the predicted pose without running the detector: a
predicted-and-refined quad is accepted only if its border ring is dark, the plate around it is
bright, and its data bits match the expected id's pattern (at most ``max_bit_errors`` wrong).
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

MIN_CONTRAST = 20.0


def _homographies(corners: F64) -> F64:
    """Mx3x3 maps from the unit square (TL, TR, BR, BL = (0,0),(1,0),(1,1),(0,1)) to each quad."""
    src = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], dtype=np.float32)
    return np.stack(
        [cv2.getPerspectiveTransform(src, c.astype(np.float32)) for c in corners]
    ).astype(np.float64)


def verify_markers(
    grey: npt.NDArray[np.uint8],
    corners_px: F64,
    expected_cells: npt.NDArray[np.bool_],
    max_bit_errors: int = 1,
) -> npt.NDArray[np.bool_]:
    """For M quads (Mx4x2) and their expected MxCxC cell patterns (True = white, border
    included), whether each quad shows that marker."""
    m = corners_px.shape[0]
    if m == 0:
        return np.zeros(0, dtype=bool)
    cells = expected_cells.shape[1]
    H = _homographies(corners_px)
    g = (np.arange(cells) + 0.5) / cells
    gx, gy = np.meshgrid(g, g)
    inner = np.stack([gx.ravel(), gy.ravel(), np.ones(cells * cells)])  # 3 x C^2
    # Half a cell outside each side: the white plate around the marker.
    o = -0.5 / cells
    ring = np.linspace(0.2, 0.8, 4)
    outer_uv = np.concatenate(
        [
            np.stack([ring, np.full(4, o)], axis=1),
            np.stack([np.full(4, 1 - o), ring], axis=1),
            np.stack([ring, np.full(4, 1 - o)], axis=1),
            np.stack([np.full(4, o), ring], axis=1),
        ]
    )
    outer = np.vstack([outer_uv.T, np.ones(16)])
    pts = np.concatenate([inner, outer], axis=1)  # 3 x (C^2 + 16)
    p = H @ pts
    uv = p[:, :2, :] / p[:, 2:3, :]
    h, w = grey.shape[:2]
    inside = (
        (uv[:, 0] >= 0).all(axis=1)
        & (uv[:, 1] >= 0).all(axis=1)
        & (uv[:, 0] <= w - 1).all(axis=1)
        & (uv[:, 1] <= h - 1).all(axis=1)
    )
    vals = cv2.remap(
        grey,
        uv[:, 0].astype(np.float32),
        uv[:, 1].astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(np.float64)
    n_in = cells * cells
    cell_vals = vals[:, :n_in]
    plate = vals[:, n_in:]
    exp = expected_cells.reshape(m, n_in)
    border = np.zeros((cells, cells), dtype=bool)
    border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
    b = border.ravel()
    dark = np.where(b[None, :], cell_vals, np.nan)
    lo = np.nanmedian(dark, axis=1)
    hi = np.median(plate, axis=1)
    thr = (lo + hi) / 2.0
    white = cell_vals > thr[:, None]
    errors = (white != exp).sum(axis=1)
    return np.asarray(inside & (hi - lo >= MIN_CONTRAST) & (errors <= max_bit_errors), dtype=bool)
