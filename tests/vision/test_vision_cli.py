"""`aerobridge vision locate`, `board`, `calibrate` through the real typer app."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from aerobridge.cli import app
from aerobridge.vision.board import Board
from aerobridge.vision.calibrate import CharucoTarget, calibrate_charuco
from aerobridge.vision.calibration import CameraCalibration, load_calibration, save_calibration
from aerobridge.vision.errors import CalibrationError
from aerobridge.vision.render import Degradation, look_at_board, render_board_frame

runner = CliRunner()


@pytest.fixture
def scene(tmp_path: Path, board: Board, calib: CameraCalibration) -> dict[str, Path]:
    R, t = look_at_board(0.6, yaw_deg=15)
    img = render_board_frame(
        board, calib, R, t, np.random.default_rng(0), Degradation(noise_sigma=2, psf_sigma_px=0.6)
    )
    paths = {
        "img": tmp_path / "board.png",
        "blank": tmp_path / "blank.png",
        "bad": tmp_path / "bad.png",
    }
    cv2.imwrite(str(paths["img"]), img)
    cv2.imwrite(str(paths["blank"]), np.full((480, 640), 128, np.uint8))
    paths["bad"].write_bytes(b"\x89PNG garbage")
    paths["cal"] = tmp_path / "cal.yaml"
    save_calibration(calib, paths["cal"])
    paths["cal720"] = tmp_path / "cal720.yaml"
    save_calibration(CameraCalibration.default(1280, 720), paths["cal720"])
    np.save(tmp_path / "truth.npy", np.concatenate([R.ravel(), t]))
    return paths


def test_locate_json_shape(scene: dict[str, Path], tmp_path: Path) -> None:
    res = runner.invoke(
        app,
        [
            "vision",
            "locate",
            str(scene["img"]),
            str(scene["blank"]),
            "--camera",
            str(scene["cal"]),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    lines = [json.loads(x) for x in res.stdout.strip().splitlines()]
    assert len(lines) == 2
    keys = {"image", "ids", "t_cam_board_m", "R_cam_board", "reprojection_error_px", "time_ms"}
    assert all(set(d) == keys for d in lines)
    found, blank = lines
    truth = np.load(tmp_path / "truth.npy")
    assert found["image"] == str(scene["img"]) and found["ids"] == [0, 1, 2, 3, 4]
    assert np.allclose(found["t_cam_board_m"], truth[9:], atol=1e-3)
    assert np.allclose(found["R_cam_board"], truth[:9].reshape(3, 3), atol=5e-3)
    assert found["reprojection_error_px"] < 0.5 and found["time_ms"] > 0
    assert blank["t_cam_board_m"] is None and blank["R_cam_board"] is None and blank["ids"] == []


def test_locate_text_output(scene: dict[str, Path]) -> None:
    res = runner.invoke(app, ["vision", "locate", str(scene["img"]), "--camera", str(scene["cal"])])
    assert res.exit_code == 0 and "ids [0, 1, 2, 3, 4]" in res.stdout


@pytest.mark.parametrize(
    ("which", "match"),
    [("bad", "not a readable image"), ("missing", "no such image")],
)
def test_locate_bad_images_exit_2(
    scene: dict[str, Path], tmp_path: Path, which: str, match: str
) -> None:
    path = scene["bad"] if which == "bad" else tmp_path / "missing.png"
    res = runner.invoke(
        app, ["vision", "locate", str(path), "--camera", str(scene["cal"]), "--json"]
    )
    assert res.exit_code == 2
    assert match in res.stderr
    d = json.loads(res.stdout.strip())
    assert d["t_cam_board_m"] is None and match in d["error"]


def test_locate_wrong_size_calibration_and_bad_files_exit_2(
    scene: dict[str, Path], tmp_path: Path
) -> None:
    res = runner.invoke(
        app, ["vision", "locate", str(scene["img"]), "--camera", str(scene["cal720"])]
    )
    assert res.exit_code == 2 and "1280x720" in res.stderr
    bad = tmp_path / "bad_cal.yaml"
    bad.write_text("camera_matrix: nope\n")
    res = runner.invoke(app, ["vision", "locate", str(scene["img"]), "--camera", str(bad)])
    assert res.exit_code == 2 and "bad_cal.yaml" in res.stderr
    bad_board = tmp_path / "bad_board.yaml"
    bad_board.write_text("dictionary: DICT_X\nmarkers: []\n")
    res = runner.invoke(app, ["vision", "locate", str(scene["img"]), "--board", str(bad_board)])
    assert res.exit_code == 2 and "bad_board.yaml" in res.stderr


@pytest.mark.parametrize("suffix", [".png", ".svg", ".pdf", ".yaml"])
def test_board_command_writes_a_print(tmp_path: Path, suffix: str) -> None:
    out = tmp_path / f"board{suffix}"
    res = runner.invoke(app, ["board", "--out", str(out), "--dpi", "100"])
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 200
    if suffix == ".png":
        img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
        assert img is not None
        # 260 mm plate + 2x15 mm margins at 100 dpi: the page width is exact.
        assert abs(img.shape[1] - (260 + 30) / 25.4 * 100) <= 1.0
        det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
        _c, ids, _r = det.detectMarkers(img)
        assert sorted(ids.ravel().tolist()) == [0, 1, 2, 3, 4]


def test_board_command_rejects_unknown_format(tmp_path: Path) -> None:
    res = runner.invoke(app, ["board", "--out", str(tmp_path / "b.gif")])
    assert res.exit_code == 2 and ".pdf" in res.stderr


def _charuco_views(n: int, seed: int) -> list[np.ndarray]:
    tgt = CharucoTarget()
    tex = tgt.image(100, 40)
    c = CameraCalibration.default(640, 480)
    rng = np.random.default_rng(seed)
    s = tgt.square_m / 100
    # Texture pixel centres -> target plane metres (the image's y runs down the target).
    T = np.array([[s, 0, -40 * s + 0.5 * s], [0, -s, 40 * s - 0.5 * s], [0, 0, 1]])
    views = []
    for _ in range(n):
        R, t = look_at_board(
            0.45,
            pitch_down_deg=60 + rng.uniform(-15, 15),
            yaw_deg=rng.uniform(-20, 20),
            offset_board_m=(0.105, -0.075),
        )
        H = c.K @ np.column_stack([R[:, 0], R[:, 1], t]) @ T
        v = cv2.warpPerspective(tex, H, (640, 480), flags=cv2.INTER_LINEAR, borderValue=128)
        views.append(cv2.GaussianBlur(v, (0, 0), 0.7))
    return views


def test_charuco_calibration_recovers_the_focal_length() -> None:
    res = calibrate_charuco(_charuco_views(8, 0), CharucoTarget())
    assert res.views_used == 8 and res.rms_px < 0.5
    assert res.calibration.fx == pytest.approx(465.6, rel=0.02)
    assert (res.calibration.width, res.calibration.height) == (640, 480)
    with pytest.raises(CalibrationError, match="usable views"):
        calibrate_charuco([np.full((480, 640), 200, np.uint8)] * 5, CharucoTarget())
    with pytest.raises(CalibrationError, match="differ in size"):
        calibrate_charuco(
            [np.zeros((480, 640), np.uint8), np.zeros((10, 10), np.uint8)], CharucoTarget()
        )


def test_calibrate_command_writes_or_refuses(tmp_path: Path) -> None:
    folder = tmp_path / "views"
    folder.mkdir()
    for i, v in enumerate(_charuco_views(8, 0)):
        cv2.imwrite(str(folder / f"v{i}.png"), v)
    out = tmp_path / "cal.yaml"
    res = runner.invoke(
        app, ["calibrate", "--images", str(folder), "--out", str(out), "--max-rms-px", "1e-6"]
    )
    assert res.exit_code == 2 and "not writing" in res.stderr and not out.exists()
    res = runner.invoke(app, ["calibrate", "--images", str(folder), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "RMS reprojection error" in res.stdout
    assert load_calibration(out).fx == pytest.approx(465.6, rel=0.02)
    res = runner.invoke(app, ["calibrate", "--out", str(out)])
    assert res.exit_code == 2


def test_vision_run_on_a_recording_prints_json_poses(
    scene: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("AEROBRIDGE__LOG__FLIGHT_LOG_DIR", str(tmp_path / "logs"))
    folder = tmp_path / "frames"
    folder.mkdir()
    img = cv2.imread(str(scene["img"]), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    for i in range(3):
        cv2.imwrite(str(folder / f"f{i}.png"), img)
    rec = tmp_path / "rec"
    res = runner.invoke(
        app,
        [
            "vision",
            "run",
            "--source",
            str(folder),
            "--camera",
            str(scene["cal"]),
            "--json",
            "--record",
            str(rec),
        ],
    )
    assert res.exit_code == 0, res.output
    lines = [json.loads(x) for x in res.stdout.strip().splitlines()]
    assert [d["seq"] for d in lines] == [1, 2, 3]
    assert all(d["ids"] == [0, 1, 2, 3, 4] and d["t_cam_board_m"] is not None for d in lines)
    assert (rec / "frames.csv").read_text().count("\n") == 4
    res = runner.invoke(app, ["vision", "run", "--source", "/no/such/source"])
    assert res.exit_code == 2 and "not a device" in res.stderr
