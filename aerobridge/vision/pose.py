"""Board pose from detected marker corners: per-marker IPPE, joint refinement, outliers, covariance.

Pure geometry, no I/O. Corners are undistorted pixels (distortion already removed), so the
camera is the pinhole ``K``. Each marker's two IPPE_SQUARE solutions are kept and turned into
board-pose candidates; every candidate is scored on all markers, which resolves the planar
ambiguity whenever more than one marker is seen (and a tracking prior breaks ties otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from aerobridge.vision.board import Board

F64 = npt.NDArray[np.float64]

# Corner noise floor for the covariance: the edge-line fit reaches about 0.02-0.05 px, and a
# covariance from a near-perfect fit would be overconfident.
MIN_CORNER_SIGMA_PX = 0.05
# Candidates whose RMS reprojection error is within this of the best are treated as tied.
TIE_RMS_PX = 0.3


@dataclass(frozen=True)
class MarkerObservation:
    id: int
    corners_px: F64  # 4x2 TL, TR, BR, BL, undistorted pixels


@dataclass(frozen=True)
class PoseCandidate:
    marker_id: int
    R_cam_board: F64
    t_cam_board_m: F64
    marker_error_px: float  # RMS reprojection error on its own marker


@dataclass(frozen=True)
class PoseSolution:
    R_cam_board: F64
    t_cam_board_m: F64
    covariance: F64  # 6x6 over (t [m], rotation vector [rad])
    reprojection_error_px: float  # RMS over inlier corners
    inlier_ids: tuple[int, ...]
    rejected_ids: tuple[int, ...]
    marker_errors_px: dict[int, float]
    # Best alternative (a pose rotated > 5 deg away) error / chosen error; large is unambiguous.
    ambiguity_ratio: float
    candidates: tuple[PoseCandidate, ...]


def rotation_angle_deg(Ra: F64, Rb: F64) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _project(obj: F64, R: F64, t: F64, K: F64) -> F64:
    p = obj @ R.T + t
    z = np.where(p[:, 2:3] > 1e-9, p[:, 2:3], 1e-9)
    uv = p[:, :2] / z
    return np.asarray(uv @ K[:2, :2].T + K[:2, 2], dtype=np.float64)


def marker_candidates(board: Board, K: F64, obs: MarkerObservation) -> list[PoseCandidate]:
    """Both IPPE_SQUARE solutions of one marker, expressed as board poses."""
    m = board.marker(obs.id)
    if m is None:
        return []
    h = m.size_m / 2.0
    local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    try:
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
            local,
            obs.corners_px.reshape(4, 1, 2),
            K,
            None,
            flags=cv2.SOLVEPNP_IPPE_SQUARE,
        )
    except cv2.error:
        return []
    out = []
    centre = np.array([m.centre_m[0], m.centre_m[1], 0.0])
    for i in range(n):
        R = np.asarray(cv2.Rodrigues(rvecs[i])[0], dtype=np.float64)
        t_m = np.asarray(tvecs[i], dtype=np.float64).reshape(3)
        if t_m[2] <= 0:
            continue
        t_b = t_m - R @ centre
        out.append(PoseCandidate(obs.id, R, t_b, float(np.asarray(errs).reshape(-1)[i])))
    return out


def _per_marker_errors(
    board: Board, K: F64, obs: list[MarkerObservation], R: F64, t: F64
) -> dict[int, float]:
    errs = _errors_batch(
        board.object_points([o.id for o in obs]), _image_points(obs), K, R[None], t[None]
    )
    return {o.id: float(errs[0, k]) for k, o in enumerate(obs)}


def _image_points(obs: list[MarkerObservation]) -> F64:
    return np.concatenate([o.corners_px for o in obs]).reshape(-1, 2)


def _errors_batch(obj: F64, img: F64, K: F64, Rs: F64, ts: F64) -> F64:
    """CxM per-marker RMS reprojection errors for C poses (obj/img: 4M corners)."""
    p = obj @ Rs.transpose(0, 2, 1) + ts[:, None, :]
    z = np.maximum(p[..., 2:3], 1e-9)
    uv = (p[..., :2] / z) @ K[:2, :2].T + K[:2, 2]
    d2 = ((uv - img[None]) ** 2).sum(axis=-1)  # C x 4M
    return np.asarray(np.sqrt(d2.reshape(d2.shape[0], -1, 4).mean(axis=-1)), dtype=np.float64)


def _refine(board: Board, K: F64, obs: list[MarkerObservation], R: F64, t: F64) -> tuple[F64, F64]:
    obj = board.object_points([o.id for o in obs])
    img = np.concatenate([o.corners_px for o in obs]).reshape(-1, 1, 2)
    rvec, _ = cv2.Rodrigues(R)
    tvec = t.reshape(3, 1).copy()
    rvec, tvec = cv2.solvePnPRefineLM(
        obj,
        img,
        K,
        None,
        rvec,
        tvec,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-10),
    )
    R2, _ = cv2.Rodrigues(rvec)
    return np.asarray(R2, dtype=np.float64), np.asarray(tvec, dtype=np.float64).reshape(3)


def pose_covariance(
    board: Board, K: F64, obs: list[MarkerObservation], R: F64, t: F64
) -> tuple[F64, float]:
    """6x6 covariance over (t, theta) and the RMS error in px.

    theta is the left rotation perturbation (R_true = exp(theta) R), the convention the tracking
    filter uses; the Jacobian is numerical because OpenCV's is with respect to the rvec itself.
    """
    obj = board.object_points([o.id for o in obs])
    img = np.concatenate([o.corners_px for o in obs])
    base = _project(obj, R, t, K)
    res = base - img
    n = res.size
    rms = float(np.sqrt((res**2).sum() / (n / 2)))
    dof = max(1, n - 6)
    sigma2 = max(float((res**2).sum()) / dof, MIN_CORNER_SIGMA_PX**2)
    eps = 1e-6
    # Six perturbed poses at once: t + eps e_i, and exp(eps e_i) R (left perturbation of R
    # alone, t fixed, as the filter's measurement model uses).
    Rs = np.empty((6, 3, 3))
    ts = np.repeat(t[None, :], 6, axis=0)
    for i in range(3):
        ts[i, i] += eps
        Rs[i] = R
        w = np.zeros(3)
        w[i] = eps
        dR, _ = cv2.Rodrigues(w)
        Rs[3 + i] = dR @ R
    p = obj @ Rs.transpose(0, 2, 1) + ts[:, None, :]
    uv = (p[..., :2] / p[..., 2:3]) @ K[:2, :2].T + K[:2, 2]
    J = ((uv - base[None]) / eps).reshape(6, -1).T
    try:
        cov = sigma2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.eye(6) * 1e3
    return np.asarray((cov + cov.T) / 2.0, dtype=np.float64), rms


_Fit = tuple[F64, F64, list[MarkerObservation], dict[int, float], F64, float]


def _fit_inliers(
    board: Board,
    K: F64,
    obs: list[MarkerObservation],
    rejected: list[int],
    R: F64,
    t: F64,
    max_reprojection_error_px: float,
) -> _Fit | None:
    """From a starting pose: drop duplicates and outlier markers, refine, covariance."""
    # Duplicate ids: keep the detection that fits the chosen pose best.
    by_id: dict[int, MarkerObservation] = {}
    for o in obs:
        prev = by_id.get(o.id)
        if prev is None:
            by_id[o.id] = o
            continue
        e_new = _per_marker_errors(board, K, [o], R, t)[o.id]
        e_old = _per_marker_errors(board, K, [prev], R, t)[prev.id]
        rejected.append(o.id)
        if e_new < e_old:
            by_id[o.id] = o
    inliers = list(by_id.values())

    errs = _per_marker_errors(board, K, inliers, R, t)
    for _ in range(3):
        keep = [o for o in inliers if errs[o.id] <= 3.0 * max_reprojection_error_px]
        if not keep:
            return None
        R, t = _refine(board, K, keep, R, t)
        errs = _per_marker_errors(board, K, keep, R, t)
        bad = [o for o in keep if errs[o.id] > max_reprojection_error_px]
        rejected.extend(o.id for o in inliers if o not in keep)
        inliers = keep
        if not bad:
            break
        worst = max(bad, key=lambda o: errs[o.id])
        rejected.append(worst.id)
        inliers = [o for o in inliers if o is not worst]
        if not inliers:
            return None
        errs = {o.id: errs[o.id] for o in inliers}
    else:
        # Three rounds each dropped a marker: refit on what is left before judging it.
        R, t = _refine(board, K, inliers, R, t)
        errs = _per_marker_errors(board, K, inliers, R, t)
    if max(errs.values()) > max_reprojection_error_px or t[2] <= 0:
        return None
    cov, rms = pose_covariance(board, K, inliers, R, t)
    return R, t, inliers, errs, cov, rms


def refine_board_pose(
    board: Board,
    K: F64,
    observations: list[MarkerObservation],
    R0_cam_board: F64,
    t0_cam_board_m: F64,
    max_reprojection_error_px: float,
    ambiguity_ratio: float = float("inf"),
) -> PoseSolution | None:
    """The tracking fast path: refine from a predicted pose, no IPPE candidates.

    The ambiguity was resolved when the track started; ``ambiguity_ratio`` is carried through.
    """
    rejected: list[int] = [o.id for o in observations if board.marker(o.id) is None]
    obs = [o for o in observations if board.marker(o.id) is not None]
    if not obs:
        return None
    fit = _fit_inliers(
        board, K, obs, rejected, R0_cam_board, t0_cam_board_m, max_reprojection_error_px
    )
    if fit is None:
        return None
    R, t, inliers, errs, cov, rms = fit
    return PoseSolution(
        R_cam_board=R,
        t_cam_board_m=t,
        covariance=cov,
        reprojection_error_px=rms,
        inlier_ids=tuple(sorted(o.id for o in inliers)),
        rejected_ids=tuple(sorted(set(rejected))),
        marker_errors_px=errs,
        ambiguity_ratio=ambiguity_ratio,
        candidates=(),
    )


def solve_board_pose(
    board: Board,
    K: F64,
    observations: list[MarkerObservation],
    max_reprojection_error_px: float,
    prior_R_cam_board: F64 | None = None,
    expected_normal_cam: F64 | None = None,
) -> PoseSolution | None:
    """Joint board pose from every observed marker, or None if no consistent pose exists.

    ``prior_R_cam_board`` (the track) and else ``expected_normal_cam`` (the board's +z expected
    in the camera frame) only break near-ties between candidate poses.

    Observations of ids not on the board are rejected outright; duplicate ids keep the one most
    consistent with the pose. Markers whose reprojection error exceeds the threshold under the
    joint pose are rejected and the pose refitted.
    """
    rejected: list[int] = [o.id for o in observations if board.marker(o.id) is None]
    obs = [o for o in observations if board.marker(o.id) is not None]
    if not obs:
        return None
    cands: list[PoseCandidate] = []
    for o in obs:
        cands.extend(marker_candidates(board, K, o))
    if not cands:
        return None

    cap2 = (4.0 * max_reprojection_error_px) ** 2
    errs_all = _errors_batch(
        board.object_points([o.id for o in obs]),
        _image_points(obs),
        K,
        np.stack([c.R_cam_board for c in cands]),
        np.stack([c.t_cam_board_m for c in cands]),
    )
    # Truncated squares: an outlier marker costs at most cap2, so it cannot drag the choice.
    scores = [float(v) for v in np.minimum(errs_all**2, cap2).sum(axis=1)]
    best_i = int(np.argmin(scores))
    # Near-ties: with one marker (at range, or fronto-parallel) both IPPE poses reproject about
    # equally well. Prefer the one closest to the track, else the one whose board normal is
    # closest to the expected one (level board seen from the camera mount).
    cand_rms = np.sqrt(np.asarray(scores) / len(obs))
    tied = [i for i in range(len(cands)) if cand_rms[i] <= cand_rms[best_i] + TIE_RMS_PX]
    if len(tied) > 1 and prior_R_cam_board is not None:
        best_i = min(
            tied, key=lambda i: rotation_angle_deg(cands[i].R_cam_board, prior_R_cam_board)
        )
    elif len(tied) > 1 and expected_normal_cam is not None:
        n_exp = np.asarray(expected_normal_cam, dtype=np.float64)
        best_i = max(tied, key=lambda i: float(cands[i].R_cam_board[:, 2] @ n_exp))
    best = cands[best_i]
    R, t = best.R_cam_board, best.t_cam_board_m

    fit = _fit_inliers(board, K, obs, rejected, R, t, max_reprojection_error_px)
    if fit is None:
        return None
    R, t, inliers, errs, cov, rms = fit
    Rc = np.stack([c.R_cam_board for c in cands])
    cos_ang = ((Rc * R).sum(axis=(1, 2)) - 1.0) / 2.0
    far = cos_ang < np.cos(np.radians(5.0))
    alt_scores = [s for s, f in zip(scores, far, strict=True) if f]
    chosen = max(float(sum(e * e for e in errs.values())), 1e-12)
    ambiguity = float(min(alt_scores) / chosen) if alt_scores else float("inf")
    return PoseSolution(
        R_cam_board=R,
        t_cam_board_m=t,
        covariance=cov,
        reprojection_error_px=rms,
        inlier_ids=tuple(sorted(o.id for o in inliers)),
        rejected_ids=tuple(sorted(set(rejected))),
        marker_errors_px=errs,
        ambiguity_ratio=ambiguity,
        candidates=tuple(cands),
    )
