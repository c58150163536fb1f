"""Synthetic camera frames of the board with exact geometry (ground truth for the bench and sim).

The board plate is a high-resolution texture whose marker cells fall exactly on texel boundaries;
it is warped into a supersampled canvas by the exact plane homography ``K [r1 r2 t]`` and
box-downsampled, so edges land where ``cv2.projectPoints`` puts them to a small fraction of a
pixel. A texture pyramid level is chosen per frame so minification never aliases. Lens distortion
is applied by a cached remap. Degradations (noise, motion blur, gain, glare, JPEG) are options
driven by a seeded ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import numpy.typing as npt

from aerobridge.vision.board import BORDER_BITS, Board
from aerobridge.vision.calibration import CameraCalibration
from aerobridge.vision.types import Image

F64 = npt.NDArray[np.float64]

# Grey levels of the scene before gain: the plate is kept below saturation on purpose, because
# clipped whites bias detected edges inward (vision-facts.md).
PLATE_WHITE = 200
MARKER_BLACK = 28
AIRFRAME_GREY = 40
# Dark airframe margin around the plate, and arm reach from the plate centre (metres).
AIRFRAME_MARGIN_M = 0.04
ARM_REACH_M = 0.32
ARM_WIDTH_M = 0.025


@dataclass(frozen=True)
class Degradation:
    """Image degradations; all off by default (a clean, exact render)."""

    noise_sigma: float = 0.0
    psf_sigma_px: float = 0.0
    blur_length_px: float = 0.0
    blur_angle_deg: float = 0.0
    gain: float = 1.0
    offset: float = 0.0
    glare_strength: float = 0.0
    glare_radius_px: float = 60.0
    glare_centre_px: tuple[float, float] | None = None
    jpeg_quality: int | None = None
    supersample: int = 2
    background_seed: int = 0


def random_degradation(rng: np.random.Generator, severity: float = 1.0) -> Degradation:
    """A plausible mix of degradations; ``severity`` 0 clean, 1 nominal field conditions."""
    s = float(severity)
    glare = rng.random() < 0.25 * s
    return Degradation(
        noise_sigma=float(rng.uniform(1.0, 5.0) * s),
        psf_sigma_px=float(rng.uniform(0.4, 0.9)),
        blur_length_px=float(rng.uniform(0.0, 2.5) * s) if rng.random() < 0.6 else 0.0,
        blur_angle_deg=float(rng.uniform(0, 180)),
        gain=float(np.exp(rng.uniform(-0.5, 0.15) * s)),
        offset=float(rng.uniform(-5, 10) * s),
        glare_strength=float(rng.uniform(20, 60) * s) if glare else 0.0,
        glare_radius_px=float(rng.uniform(30, 120)),
        jpeg_quality=int(rng.integers(70, 96)) if rng.random() < 0.5 * s else None,
    )


def _integral_px_per_m(values_m: list[float], lo: int = 5000, hi: int = 16000) -> tuple[int, bool]:
    """Smallest texel density putting every edge on a texel boundary (True), else ``lo`` (False)."""
    vals = np.asarray(values_m, dtype=np.float64)
    for ppm in range(lo, hi + 1):
        x = vals * ppm
        if np.all(np.abs(x - np.round(x)) < 1e-6):
            return ppm, True
    return lo, False


class BoardRenderer:
    """Renders frames of one board through one camera; caches the texture pyramid and maps."""

    def __init__(self, board: Board, calib: CameraCalibration) -> None:
        self.board = board
        self.calib = calib
        pw, ph = board.plate_size_m
        self._half_w_m = pw / 2.0 + AIRFRAME_MARGIN_M
        self._half_h_m = ph / 2.0 + AIRFRAME_MARGIN_M
        cells = board.marker_bits + 2 * BORDER_BITS
        edges: list[float] = [AIRFRAME_MARGIN_M, AIRFRAME_MARGIN_M + pw, AIRFRAME_MARGIN_M + ph]
        for m in board.markers:
            cell = m.size_m / cells
            x0 = m.centre_m[0] - m.size_m / 2 + self._half_w_m
            y0 = self._half_h_m - (m.centre_m[1] + m.size_m / 2)
            edges += [cell, x0, y0]
        self.px_per_m, self.exact_texture = _integral_px_per_m(edges)
        self._levels = self._build_pyramid(cells)
        self._backgrounds: dict[tuple[int, int, int], Image] = {}
        self._undistort_maps: dict[
            int, tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]
        ] = {}

    def _build_pyramid(self, cells: int) -> list[tuple[float, Image]]:
        ppm = self.px_per_m
        levels_wanted = 6
        align = 2**levels_wanted
        w = math.ceil(2 * self._half_w_m * ppm / align) * align
        h = math.ceil(2 * self._half_h_m * ppm / align) * align
        # The texture is centred on the plate; padding goes to the right/bottom and is accounted
        # for in the texel -> board mapping (origin at the top-left texel edge).
        tex = np.full((h, w), AIRFRAME_GREY, dtype=np.uint8)
        pw, ph = self.board.plate_size_m
        x0 = round(AIRFRAME_MARGIN_M * ppm)
        y0 = round(AIRFRAME_MARGIN_M * ppm)
        tex[y0 : y0 + round(ph * ppm), x0 : x0 + round(pw * ppm)] = PLATE_WHITE
        dictionary = self.board.dictionary()
        for m in self.board.markers:
            side = round(m.size_m * ppm)
            bits = cv2.aruco.generateImageMarker(dictionary, m.id, cells, borderBits=BORDER_BITS)
            img = cv2.resize(bits, (side, side), interpolation=cv2.INTER_NEAREST)
            img = np.where(img > 127, PLATE_WHITE, MARKER_BLACK).astype(np.uint8)
            mx = round((m.centre_m[0] - m.size_m / 2 + self._half_w_m) * ppm)
            my = round((self._half_h_m - (m.centre_m[1] + m.size_m / 2)) * ppm)
            tex[my : my + side, mx : mx + side] = img
        levels: list[tuple[float, Image]] = [(float(ppm), tex)]
        for _ in range(levels_wanted):
            prev_ppm, prev = levels[-1]
            half = cv2.resize(
                prev, (prev.shape[1] // 2, prev.shape[0] // 2), interpolation=cv2.INTER_AREA
            )
            levels.append((prev_ppm / 2.0, np.asarray(half, dtype=np.uint8)))
        return levels

    def _background(self, width: int, height: int, seed: int) -> Image:
        key = (width, height, seed)
        bg = self._backgrounds.get(key)
        if bg is None:
            rng = np.random.default_rng(seed)
            coarse = rng.uniform(60, 150, size=(max(2, height // 24), max(2, width // 24)))
            smooth = cv2.resize(
                coarse.astype(np.float32), (width, height), interpolation=cv2.INTER_CUBIC
            )
            fine = rng.normal(0.0, 8.0, size=(height, width)).astype(np.float32)
            bg = np.clip(smooth + cv2.GaussianBlur(fine, (0, 0), 1.2), 0, 255).astype(np.uint8)
            self._backgrounds[key] = bg
        return bg

    def _homography_board_to_ss(self, R: F64, t: F64, s: int) -> F64:
        """Board-plane (X, Y, 1) in metres to supersampled undistorted canvas pixels."""
        A = np.array([[s, 0.0, (s - 1) / 2.0], [0.0, s, (s - 1) / 2.0], [0.0, 0.0, 1.0]])
        M = np.column_stack([R[:, 0], R[:, 1], t])
        return np.asarray(A @ self.calib.K @ M, dtype=np.float64)

    def _distortion_maps(self, s: int) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        maps = self._undistort_maps.get(s)
        if maps is None:
            c = self.calib
            ys, xs = np.mgrid[0 : c.height * s, 0 : c.width * s].astype(np.float64)
            pts = np.stack([(xs - (s - 1) / 2) / s, (ys - (s - 1) / 2) / s], axis=-1)
            und = np.asarray(
                cv2.undistortPoints(
                    pts.reshape(-1, 1, 2),
                    c.K,
                    c.dist,
                    P=c.K,
                    criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9),
                )
            ).reshape(c.height * s, c.width * s, 2)
            und = und * s + (s - 1) / 2
            maps = (
                und[..., 0].astype(np.float32),
                und[..., 1].astype(np.float32),
            )
            self._undistort_maps[s] = maps
        return maps

    def render(
        self,
        R_cam_board: F64,
        t_cam_board_m: F64,
        rng: np.random.Generator | None = None,
        degrade: Degradation | None = None,
        channels: int = 1,
    ) -> Image:
        """One frame (HxW grey, or HxWx3 BGR with ``channels=3``) of the board at the given pose."""
        d = degrade or Degradation()
        rng = rng if rng is not None else np.random.default_rng(0)
        c = self.calib
        s = max(1, int(d.supersample))
        R = np.asarray(R_cam_board, dtype=np.float64).reshape(3, 3)
        t = np.asarray(t_cam_board_m, dtype=np.float64).reshape(3)
        W, H = c.width * s, c.height * s
        bg = self._background(c.width, c.height, d.background_seed)
        canvas = np.asarray(
            cv2.resize(bg, (W, H), interpolation=cv2.INTER_NEAREST) if s > 1 else bg.copy(),
            dtype=np.uint8,
        )
        Hb = self._homography_board_to_ss(R, t, s)

        # Plate in front of the camera only (the plane homography would mirror points behind it).
        if t[2] > 1e-3:
            self._draw_arms(canvas, R, t, Hb)
            ppm_needed = s * c.fx / t[2]
            level_ppm, tex = self._levels[0]
            for lp, lt in self._levels:
                if lp >= ppm_needed:
                    level_ppm, tex = lp, lt
            # Texel (u, v) centre -> board (X, Y): X = (u + 0.5)/ppm - half_w, Y = half_h - (v+0.5)/ppm
            T = np.array(
                [
                    [1.0 / level_ppm, 0.0, 0.5 / level_ppm - self._half_w_m],
                    [0.0, -1.0 / level_ppm, self._half_h_m - 0.5 / level_ppm],
                    [0.0, 0.0, 1.0],
                ]
            )
            Hs = Hb @ T
            cv2.warpPerspective(
                tex,
                Hs,
                (W, H),
                dst=canvas,
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_TRANSPARENT,
            )
        if c.has_distortion:
            mx, my = self._distortion_maps(s)
            canvas = np.asarray(
                cv2.remap(canvas, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
                dtype=np.uint8,
            )
        img = (
            cv2.resize(canvas, (c.width, c.height), interpolation=cv2.INTER_AREA)
            if s > 1
            else canvas
        )
        img = self._degrade(np.asarray(img, dtype=np.uint8), d, rng)
        if channels == 3:
            return np.asarray(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
        return img

    def _draw_arms(self, canvas: Image, R: F64, t: F64, Hb: F64) -> None:
        pw, ph = self.board.plate_size_m
        r0 = 0.5 * math.hypot(pw, ph)
        w = ARM_WIDTH_M / 2
        for ang in (45.0, 135.0, 225.0, 315.0):
            a = math.radians(ang)
            u = np.array([math.cos(a), math.sin(a)])
            n = np.array([-u[1], u[0]])
            quad = np.array(
                [u * r0 + n * w, u * ARM_REACH_M + n * w, u * ARM_REACH_M - n * w, u * r0 - n * w]
            )
            p_cam = (R[:, :2] @ quad.T).T + t
            if np.any(p_cam[:, 2] < 0.02):
                continue
            ph_ = (Hb @ np.column_stack([quad, np.ones(4)]).T).T
            px = ph_[:, :2] / ph_[:, 2:3]
            if np.any(np.abs(px) > 1e5):
                continue
            cv2.fillPoly(
                canvas, [np.round(px * 16).astype(np.int32)], AIRFRAME_GREY, cv2.LINE_AA, 4
            )

    @staticmethod
    def _degrade(img: Image, d: Degradation, rng: np.random.Generator) -> Image:
        if d.psf_sigma_px > 0.05:
            img = np.asarray(cv2.GaussianBlur(img, (0, 0), float(d.psf_sigma_px)), dtype=np.uint8)
        needs_float = d.gain != 1.0 or d.offset != 0.0 or d.glare_strength > 0 or d.noise_sigma > 0
        if d.blur_length_px > 0.5:
            # A streak longer than a quarter of the frame is a useless frame anyway, and an
            # unbounded one (a pose that swings past the camera) would ask for a k x k kernel of
            # many GiB.
            length = min(float(d.blur_length_px), max(img.shape[:2]) / 4.0)
            k = math.ceil(length) | 1
            kernel = np.zeros((k, k), np.float32)
            a = math.radians(d.blur_angle_deg)
            c0 = (k - 1) / 2
            for i in np.linspace(-length / 2, length / 2, max(2, int(length * 4))):
                x, y = c0 + i * math.cos(a), c0 + i * math.sin(a)
                xi, yi = round(x), round(y)
                kernel[yi, xi] += 1.0
            kernel /= kernel.sum()
            img = np.asarray(cv2.filter2D(img, -1, kernel), dtype=np.uint8)
        if needs_float:
            f = img.astype(np.float32) * np.float32(d.gain) + np.float32(d.offset)
            if d.glare_strength > 0:
                h, w = img.shape[:2]
                if d.glare_centre_px is None:
                    cx, cy = float(rng.uniform(0, w)), float(rng.uniform(0, h))
                else:
                    cx, cy = d.glare_centre_px
                ys, xs = np.ogrid[0:h, 0:w]
                r2 = ((xs - cx) ** 2 + (ys - cy) ** 2).astype(np.float32)
                f += np.float32(d.glare_strength) * np.exp(
                    -r2 / np.float32(2 * d.glare_radius_px**2)
                )
            if d.noise_sigma > 0:
                f += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(d.noise_sigma)
            img = np.clip(f + 0.5, 0, 255).astype(np.uint8)
        if d.jpeg_quality is not None:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(d.jpeg_quality)])
            if ok:
                img = np.asarray(cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE), dtype=np.uint8)
        return img


@lru_cache(maxsize=8)
def _cached_renderer(board: Board, calib_key: tuple[float, ...]) -> BoardRenderer:
    w, h = int(calib_key[0]), int(calib_key[1])
    K = np.asarray(calib_key[2:11]).reshape(3, 3)
    dist = np.asarray(calib_key[11:])
    return BoardRenderer(board, CameraCalibration(K=K, dist=dist, width=w, height=h))


def render_board_frame(
    board: Board,
    calib: CameraCalibration,
    R_cam_board: F64,
    t_cam_board_m: F64,
    rng: np.random.Generator | None = None,
    degrade: Degradation | None = None,
    channels: int = 1,
) -> Image:
    """A uint8 frame of ``board`` at pose (p_cam = R p_board + t) seen through ``calib``.

    Grey (HxW) by default, BGR with ``channels=3``. The renderer (texture pyramid, background,
    distortion maps) is cached per board and calibration; for a long-lived caller holding its own
    cache, use ``BoardRenderer`` directly.
    """
    key = (float(calib.width), float(calib.height), *calib.K.ravel().tolist(), *calib.dist.tolist())
    return _cached_renderer(board, key).render(R_cam_board, t_cam_board_m, rng, degrade, channels)


def look_at_board(
    distance_m: float,
    pitch_down_deg: float = 45.0,
    yaw_deg: float = 0.0,
    offset_board_m: tuple[float, float] = (0.0, 0.0),
    roll_deg: float = 0.0,
) -> tuple[F64, F64]:
    """A camera pose looking at a board point from ``distance_m`` along the line of sight.

    The camera sits behind (-y) and above the board, its optical axis ``pitch_down_deg`` below the
    board plane, image-up roughly toward the board's +y, then yawed about the board's z axis.
    Returns (R_cam_board, t_cam_board_m).
    """
    p = math.radians(pitch_down_deg)
    # Camera axes expressed in the board frame (before yaw): z forward/down, x right, y down-image.
    z_c = np.array([0.0, math.cos(p), -math.sin(p)])
    x_c = np.array([1.0, 0.0, 0.0])
    y_c = np.cross(z_c, x_c)
    R_board_cam = np.column_stack([x_c, y_c, z_c])
    cr, sr = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    R_roll = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    R_board_cam = R_board_cam @ R_roll
    cy, sy = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    R_yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    R_board_cam = R_yaw @ R_board_cam
    target = np.array([offset_board_m[0], offset_board_m[1], 0.0])
    cam_pos = target - R_board_cam[:, 2] * distance_m
    R_cam_board = R_board_cam.T
    t_cam_board = -R_cam_board @ cam_pos
    return np.asarray(R_cam_board, dtype=np.float64), np.asarray(t_cam_board, dtype=np.float64)
