from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from aerobridge.vision.board import Board
from aerobridge.vision.calibration import CameraCalibration
from aerobridge.vision.render import look_at_board
from aerobridge.vision.track import PoseFilter, predict_roi, so3_exp, so3_log

ROOT = Path(__file__).resolve().parents[2]


def test_filter_tracks_constant_velocity_and_predicts() -> None:
    f = PoseFilter()
    rng = np.random.default_rng(0)
    R0, _ = look_at_board(0.6)
    v = np.array([0.1, -0.05, 0.2])
    w = np.array([0.0, 0.0, 0.3])  # rad/s about the camera z axis
    cov = np.diag([4e-8] * 3 + [1e-6] * 3)
    for k in range(60):
        ts = k / 30
        t = np.array([0.0, 0.0, 0.6]) + v * ts + rng.normal(0, 2e-4, 3)
        R = so3_exp(w * ts) @ R0
        assert f.update(ts, R, t, cov)
    est = f.predict(2.0 + 1 / 30)
    assert est is not None
    assert np.allclose(est.v_cam_board_m_s, v, atol=0.03)
    assert np.allclose(est.omega_rad_s, w, atol=0.05)
    truth_t = np.array([0.0, 0.0, 0.6]) + v * (2.0 + 1 / 30)
    assert np.linalg.norm(est.t_cam_board_m - truth_t) < 3e-3
    assert np.linalg.norm(so3_log(est.R_cam_board @ (so3_exp(w * (2.0 + 1 / 30)) @ R0).T)) < 0.01
    assert np.all(np.linalg.eigvalsh(est.covariance) > 0)


def test_filter_gates_an_outlier_then_resets_on_a_persistent_jump() -> None:
    f = PoseFilter()
    R, _ = look_at_board(0.6)
    cov = np.diag([1e-6] * 3 + [1e-5] * 3)
    for k in range(10):
        assert f.update(k / 30, R, np.array([0, 0, 0.6]), cov)
    jump = np.array([0.3, 0.0, 0.6])
    assert not f.update(10 / 30, R, jump, cov)  # one wild measurement: rejected
    assert f.update(11 / 30, R, np.array([0, 0, 0.6]), cov)
    assert not f.update(12 / 30, R, jump, cov)
    assert not f.update(13 / 30, R, jump, cov)
    assert f.update(14 / 30, R, jump, cov)  # third in a row: the track restarts there
    est = f.predict(14 / 30)
    assert est is not None and np.allclose(est.t_cam_board_m, jump)


def test_roi_covers_the_board_and_is_none_off_image(board: Board, calib: CameraCalibration) -> None:
    R, t = look_at_board(0.6)
    roi = predict_roi(board, calib, R, t, 0.2, 8)
    assert roi is not None
    uv = calib.project(board.object_points(board.ids) @ R.T + t)
    assert roi.x0 <= uv[:, 0].min() and uv[:, 0].max() <= roi.x1
    assert roi.y0 <= uv[:, 1].min() and uv[:, 1].max() <= roi.y1
    assert roi.width < calib.width
    assert predict_roi(board, calib, R, -t, 0.2, 8) is None


def test_bench_quick_smoke_run() -> None:
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "bench_vision.py"),
            "--quick",
            "--no-write",
            "--frames",
            "3",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert "| floor | result | measured |" in out.stdout
    assert "opencv 640x480" in out.stdout
