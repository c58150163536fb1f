"""Sub-pixel marker corners from a line fit to each edge of the marker's black square.

For each side, grey levels are sampled on short profiles across the edge; the mid-level crossing
on each profile is an edge point; a contrast-weighted total-least-squares line goes through the
points, and adjacent lines intersect at the corners. Unlike ``CORNER_REFINE_SUBPIX`` this has no
systematic bias (the crossing of a symmetric blur of a step is at the step), and it is robust to
blur and noise because every side uses many points. Corners are pixel-centre convention (OpenCV).
Everything is vectorised over markers, sides and profiles: one ``cv2.remap`` per iteration.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

# Fraction of each side used for profiles: corners are rounded by blur, and sampling near them
# mixes in the adjacent edge.
_SIDE_FROM = 0.12
_SIDE_TO = 0.88
# (profiles per side, samples, max half-length px, half-length in cells) per pass: the first
# must reach the detector's ~1 px corner error, the second samples finely around the first fit.
_PASSES = ((8, 15, 3.5, 0.75), (16, 13, 1.8, 0.45))
_MIN_CONTRAST = 8.0
_NEXT = np.array([1, 2, 3, 0])
_PREV = np.array([3, 0, 1, 2])


def refine_edge_lines(
    grey: npt.NDArray[np.uint8],
    corners_px: F64,
    cells: int = 6,
    iterations: int = 2,
    fine_only: bool = False,
) -> tuple[F64, F64]:
    """Refine Mx4x2 marker corners (TL, TR, BR, BL, as ArucoDetector lists them) in ``grey``.

    ``cells`` is the marker's side in cells, border included. Returns (refined Mx4x2 corners,
    per-marker RMS edge-line residual in px). A marker whose sides have too few edge points, or
    whose fit moved implausibly far, keeps its input corners and gets residual inf.
    ``fine_only`` skips the wide first pass: for corners already within about a pixel (tracking
    predictions).
    """
    corners = np.asarray(corners_px, dtype=np.float64).reshape(-1, 4, 2).copy()
    m = corners.shape[0]
    resid = np.full(m, np.inf)
    if m == 0:
        return corners, resid
    h, w = grey.shape[:2]
    # Work in the markers' bounding box: remap cost and coordinates stay small.
    pad = 8
    x0 = int(max(0, np.floor(corners[..., 0].min()) - pad))
    y0 = int(max(0, np.floor(corners[..., 1].min()) - pad))
    x1 = int(min(w, np.ceil(corners[..., 0].max()) + pad + 1))
    y1 = int(min(h, np.ceil(corners[..., 1].max()) + pad + 1))
    if x1 - x0 < 4 or y1 - y0 < 4:
        return corners, resid
    roi = grey[y0:y1, x0:x1]
    offset = np.array([x0, y0], dtype=np.float64)
    corners -= offset
    rh, rw = roi.shape[:2]
    for it in range(max(1, iterations)):
        n_prof, n_samp, max_half, half_cells = _PASSES[min(it + int(fine_only), len(_PASSES) - 1)]
        fr = np.linspace(_SIDE_FROM, _SIDE_TO, n_prof)
        mid = n_samp // 2
        unit = np.linspace(-1.0, 1.0, n_samp)
        a = corners
        d = corners[:, _NEXT] - a  # (M,4,2) side vectors
        length = np.sqrt((d**2).sum(axis=2))
        cell = length.mean(axis=1) / cells
        half = np.clip(cell * half_cells, 1.2, max_half)  # (M,)
        u = d / np.maximum(length, 1e-9)[..., None]
        n = np.stack([-u[..., 1], u[..., 0]], axis=-1)
        to_centre = corners.mean(axis=1, keepdims=True) - a
        sign = np.where((n * to_centre).sum(axis=2) > 0, -1.0, 1.0)
        n = n * sign[..., None]  # outward normals: profiles run dark (inside) to bright
        base = a[:, :, None, :] + fr[None, None, :, None] * d[:, :, None, :]  # (M,4,P,2)
        offs = (unit[None, :] * half[:, None]).astype(np.float32)  # (M,S)
        bx = base[..., 0].astype(np.float32).reshape(m, 4 * n_prof, 1)
        by = base[..., 1].astype(np.float32).reshape(m, 4 * n_prof, 1)
        nx = np.repeat(n[..., 0], n_prof, axis=1).astype(np.float32)[..., None]
        ny = np.repeat(n[..., 1], n_prof, axis=1).astype(np.float32)[..., None]
        px = (bx + nx * offs[:, None, :]).reshape(-1, n_samp)
        py = (by + ny * offs[:, None, :]).reshape(-1, n_samp)
        # Profiles reaching outside the window are dropped (BORDER_REPLICATE would fake edges).
        reach = half + 1.0
        inside_m = (
            (corners[..., 0].min(axis=1) - reach >= 0)
            & (corners[..., 1].min(axis=1) - reach >= 0)
            & (corners[..., 0].max(axis=1) + reach <= rw - 1)
            & (corners[..., 1].max(axis=1) + reach <= rh - 1)
        )
        inside = np.repeat(inside_m, 4 * n_prof)
        prof = cv2.remap(roi, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        prof = prof.astype(np.float32)  # (MP4, S)
        lo = prof[:, : mid + 1].min(axis=1)
        hi = prof[:, mid:].max(axis=1)
        thr = (lo + hi) * 0.5
        above = prof >= thr[:, None]
        trans = ~above[:, :-1] & above[:, 1:]
        # The crossing nearest the hypothesised edge (profile centre).
        dist = np.abs(np.arange(n_samp - 1) + 0.5 - mid).astype(np.float32)
        score = np.where(trans, dist, np.float32(np.inf))
        i0 = np.argmin(score, axis=1)
        rows = np.arange(prof.shape[0])
        has = np.isfinite(score[rows, i0])
        p0 = prof[rows, i0]
        p1 = prof[rows, i0 + 1]
        den = np.where(p1 != p0, p1 - p0, np.float32(1.0))
        frac = np.minimum(np.maximum((thr - p0) / den, 0.0), 1.0)
        step = (2.0 * half / (n_samp - 1)).repeat(4 * n_prof)
        o = (-half.repeat(4 * n_prof) + (i0 + frac) * step).reshape(m, 4, n_prof)
        edge = base + o[..., None] * n[:, :, None, :]  # (M,4,P,2)
        contrast = hi - lo
        valid = has & inside & (contrast >= _MIN_CONTRAST)
        wts = np.where(valid, contrast, 0.0).reshape(m, 4, n_prof).astype(np.float64)
        count = (wts > 0).sum(axis=2)  # (M,4)
        ok = (count >= 3).all(axis=1)
        wn = wts / np.maximum(wts.sum(axis=2), 1e-9)[..., None]
        mu = (wn[..., None] * edge).sum(axis=2)  # (M,4,2)
        Q = edge - mu[:, :, None, :]
        sxx = (wn * Q[..., 0] ** 2).sum(axis=2)
        syy = (wn * Q[..., 1] ** 2).sum(axis=2)
        sxy = (wn * Q[..., 0] * Q[..., 1]).sum(axis=2)
        # Line normal = eigenvector of the smallest eigenvalue of [[sxx, sxy], [sxy, syy]].
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # major axis angle
        normal = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
        dl = (normal * mu).sum(axis=2)
        r = (Q * normal[:, :, None, :]).sum(axis=3)
        rss = np.where(wts > 0, r**2, 0.0).sum(axis=(1, 2))
        n_used = np.maximum(count.sum(axis=1), 1)
        # Corner s is where side s-1 (ending at it) meets side s (starting at it).
        n1, d1 = normal[:, _PREV], dl[:, _PREV]
        n2, d2 = normal, dl
        det = n1[..., 0] * n2[..., 1] - n1[..., 1] * n2[..., 0]
        good_det = np.abs(det) > 1e-6
        ok &= good_det.all(axis=1)
        det_s = np.where(good_det, det, 1.0)
        new = np.stack(
            [
                (d1 * n2[..., 1] - d2 * n1[..., 1]) / det_s,
                (n1[..., 0] * d2 - n2[..., 0] * d1) / det_s,
            ],
            axis=-1,
        )
        moved = np.abs(new - corners).max(axis=(1, 2))
        ok &= moved <= np.maximum(3.0, 0.5 * cell)
        corners = np.where(ok[:, None, None], new, corners)
        resid = np.where(ok, np.sqrt(rss / n_used), np.inf)
    return corners + offset, resid
