"""The EBS's simulated camera: renders the receiver's board from true poses and serves the frames
over TCP in ``aerobridge.vision.sim_wire`` format (the ``sim://host:port`` camera source).

Geometry: the camera sits on the EBS at the configured mount (``CameraMountConfig``: optical
centre offset in body FRD, pitched down, default 45 deg) and is described by the calibration
file the EBS app loads; the board is the receiver's top plate, ``board_offset_body_m`` from its
body origin, its x to the receiver's right and its y to the receiver's front.

The true camera differs from those files (``camera_errors.py``, a ``CameraErrorSpec``): its
intrinsics and lens distortion carry what a good calibration leaves, it sits in its mount with a
fixed misalignment, its timestamps lag the true exposure (plus jitter), and optionally it has a
rolling shutter. ``CameraErrorSpec(ideal=True)`` renders through the app's own files with exact
timestamps, as before.

Degradations per frame: sensor noise, motion blur along the board's image motion during the
exposure, slowly wandering exposure (gain), occasional sun glare, optional JPEG; transport: a
frame is sent ``latency_ms`` after its capture (its ``t_capture_s`` is the camera's own stamp,
``latency_s`` late against the true exposure). Faults (scenario): marker occlusion, camera drop,
extra latency.

Poses come from a ``PoseSource``: the World's truth, or two external MAVLink vehicles'
telemetry (``MavlinkPoseSource``, e.g. two PX4 SITL instances on their GCS port 14550).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from aerobridge.config import AppConfig
from aerobridge.config.camera import CameraMountConfig
from aerobridge.geometry import R_body_cam, R_ned_body
from aerobridge.log import get_logger
from aerobridge.sim.camera_errors import CameraErrorSpec, CameraTruth, draw_camera_truth
from aerobridge.sim.camera_poses import (
    MavlinkPoseSource,
    PoseSource,
    StaticPoseSource,
    WorldPoseSource,
)
from aerobridge.sim.scenario import CameraSpec
from aerobridge.sim.world import BodyPose
from aerobridge.vision.board import Board, load_board
from aerobridge.vision.calibration import CameraCalibration, load_calibration
from aerobridge.vision.render import BoardRenderer, Degradation
from aerobridge.vision.sim_wire import Encoding, encode_frame
from aerobridge.vision.types import Frame, Image

__all__ = [
    "CameraFaults",
    "CameraGeometry",
    "CameraServerError",
    "FrameMaker",
    "MavlinkPoseSource",
    "PoseSource",
    "SimCameraServer",
    "StaticPoseSource",
    "WorldPoseSource",
    "camera_board_pose",
    "geometry_from_config",
]

F64 = npt.NDArray[np.float64]
RowPose = Callable[[float], tuple[F64, F64]]

_log = get_logger("sim.camera")

# Board axes (x right, y front, z up) in the receiver's body FRD.
R_BODY_BOARD = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
EXPOSURE_S = 0.008
# Supersample the plate only while its smallest marker's cells are under this many pixels: a
# near board's cells are large and one sample per pixel keeps corners within ~0.03 px (bench),
# at a third of the cost; 2x below it (small markers, at range, where the plate is small anyway).
SUPERSAMPLE_BELOW_CELL_PX = 4.0
MAX_QUEUED_FRAMES = 3


class CameraServerError(Exception):
    """The camera server could not start (port in use, bad address)."""


@dataclass(frozen=True)
class CameraGeometry:
    calib: CameraCalibration
    board: Board
    mount: CameraMountConfig = field(default_factory=CameraMountConfig)
    board_offset_body_m: tuple[float, float, float] = (0.0, 0.0, -0.06)


def geometry_from_config(
    cfg: AppConfig, board_offset_body_m: tuple[float, float, float] = (0.0, 0.0, -0.06)
) -> CameraGeometry:
    """The sim camera seen through the EBS's own files: its calibration, mount and board."""
    calib = (
        load_calibration(cfg.camera.calibration_file)
        if cfg.camera.calibration_file is not None
        else CameraCalibration.default()
    )
    board = (
        load_board(cfg.vision.board_file) if cfg.vision.board_file is not None else Board.default()
    )
    return CameraGeometry(calib, board, cfg.camera.mount, board_offset_body_m)


def camera_board_pose(
    ebs: BodyPose,
    receiver: BodyPose,
    geom: CameraGeometry,
    R_nominal_true: F64 | None = None,
) -> tuple[F64, F64]:
    """(R_cam_board, t_cam_board_m) from the two true body poses: p_cam = R p_board + t.

    ``R_nominal_true`` (a mount misalignment, ``camera_errors.mount_error_rotation``) turns the
    camera in its mount about its optical centre; None: the configured mount exactly.
    """
    m = geom.mount
    r_cam_body = R_body_cam(m.pitch_down_deg, m.yaw_deg).T
    # An identity misalignment is skipped, not multiplied: through it the board's position came
    # out 1.6e-17 m off on numpy 2.4.6, and the ideal camera must be the app's exactly.
    if R_nominal_true is not None and not np.array_equal(R_nominal_true, np.eye(3)):
        r_cam_body = np.asarray(R_nominal_true).T @ r_cam_body
    r_ned_e = R_ned_body(ebs.roll_deg, ebs.pitch_deg, ebs.yaw_deg)
    r_ned_r = R_ned_body(receiver.roll_deg, receiver.pitch_deg, receiver.yaw_deg)
    cam_off = np.array([m.x_forward_m, m.y_right_m, m.z_down_m])
    board_origin_ned = receiver.p_ned_m + r_ned_r @ np.asarray(geom.board_offset_body_m)
    R = r_cam_body @ r_ned_e.T @ r_ned_r @ R_BODY_BOARD
    t = r_cam_body @ (r_ned_e.T @ (board_origin_ned - ebs.p_ned_m) - cam_off)
    return np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)


@dataclass
class CameraFaults:
    """Live fault switches the orchestrator flips from the scenario schedule."""

    dropped: bool = False
    extra_latency_s: float = 0.0
    occlusion_fraction: float = 0.0


class FrameMaker:
    """Pure-ish frame production: pose -> degraded image (seeded), no sockets.

    ``geometry`` is what the app believes (its calibration and mount); ``errors`` how the true
    camera differs, drawn once here from ``seed`` (``self.truth``); frames are rendered through
    the truth (``self.true_geometry``).
    """

    def __init__(
        self,
        geometry: CameraGeometry,
        spec: CameraSpec,
        seed: int = 0,
        errors: CameraErrorSpec | None = None,
    ) -> None:
        self.geometry = geometry
        self.spec = spec
        self.errors = errors if errors is not None else CameraErrorSpec()
        self.truth: CameraTruth = draw_camera_truth(geometry.calib, self.errors, seed)
        self.true_geometry = replace(geometry, calib=self.truth.calib)
        self.renderer = BoardRenderer(geometry.board, self.truth.calib)
        self.rng = np.random.default_rng(seed)
        self._clock_rng = np.random.default_rng([seed & 0xFFFFFFFF, 0x57A3])
        self._log_gain = 0.0
        self._last_centre_px: F64 | None = None
        self._prev: tuple[BodyPose, BodyPose] | None = None

    def board_pose(self, ebs: BodyPose, receiver: BodyPose) -> tuple[F64, F64]:
        """The board in the TRUE camera frame (what the picture shows)."""
        return camera_board_pose(ebs, receiver, self.true_geometry, self.truth.R_nominal_true)

    def stamp(self, t_exposure_s: float) -> float:
        """The capture timestamp the camera reports for a frame truly exposed at ``t_exposure_s``
        (its centre row): late by the fixed latency, plus jitter."""
        t = self.truth
        jitter = float(self._clock_rng.normal(0.0, t.jitter_s)) if t.jitter_s > 0 else 0.0
        return t_exposure_s + t.latency_s + jitter

    def exposure_time(self, ebs: BodyPose) -> float:
        """True exposure time of the centre row of a frame whose last row sees ``ebs``'s time."""
        return ebs.t_mono_s - self.truth.rolling_shutter_s / 2.0

    def _board_centre_px(self, R: F64, t: F64) -> F64 | None:
        if t[2] <= 0.05:
            return None
        calib = self.truth.calib
        p = calib.K @ t
        uv = np.asarray(p[:2] / p[2], dtype=np.float64)
        # Off-frame, the board's image motion is not what smears the picture.
        if not (0.0 <= uv[0] < calib.width and 0.0 <= uv[1] < calib.height):
            return None
        return uv

    def degradation(self, R: F64, t: F64, dt_s: float) -> Degradation:
        s = self.spec
        a = math.exp(-dt_s / 1.0)
        self._log_gain = self._log_gain * a + s.exposure_jitter * math.sqrt(1 - a * a) * float(
            self.rng.standard_normal()
        )
        blur_len, blur_angle = 0.0, 0.0
        centre = self._board_centre_px(R, t)
        if s.motion_blur and centre is not None and self._last_centre_px is not None and dt_s > 0:
            motion = (centre - self._last_centre_px) * (EXPOSURE_S / dt_s)
            blur_len = float(np.hypot(*motion))
            blur_angle = math.degrees(math.atan2(motion[1], motion[0]))
        self._last_centre_px = centre
        glare = self.rng.random() < s.glare_probability
        board = self.geometry.board
        cell_m = min(m.size_m for m in board.markers) / (board.marker_bits + 2)
        cell_px = self.truth.calib.fx * cell_m / max(float(t[2]), 1e-3)
        return Degradation(
            supersample=1 if cell_px >= SUPERSAMPLE_BELOW_CELL_PX else 2,
            noise_sigma=s.noise_sigma,
            blur_length_px=blur_len,
            blur_angle_deg=blur_angle,
            gain=math.exp(self._log_gain),
            glare_strength=float(self.rng.uniform(30, 80)) if glare else 0.0,
            glare_radius_px=float(self.rng.uniform(30, 120)),
            jpeg_quality=s.jpeg_quality,
        )

    def make(self, ebs: BodyPose, receiver: BodyPose, dt_s: float, occlusion: float = 0.0) -> Image:
        """The frame whose last row is exposed at the poses' time (all rows, global shutter)."""
        R, t = self.board_pose(ebs, receiver)
        row_pose = self._row_pose(ebs, receiver, R, t)
        self._prev = (ebs, receiver)
        image = self.renderer.render(
            R, t, self.rng, self.degradation(R, t, dt_s), row_pose=row_pose
        )
        if occlusion > 0.0:
            self._occlude(image, R, t, occlusion)
        return image

    def _row_pose(self, ebs: BodyPose, receiver: BodyPose, R: F64, t: F64) -> RowPose | None:
        """Rolling shutter: row fraction f is exposed ``(1 - f) * readout`` before the last row,
        interpolated between the previous frame's poses and these (linear in position, along
        the geodesic in rotation); None for a global shutter or before two frames."""
        rs = self.truth.rolling_shutter_s
        if rs <= 0.0 or self._prev is None:
            return None
        e0, r0 = self._prev
        span = ebs.t_mono_s - e0.t_mono_s
        if span <= 1e-6:
            return None
        R0, t0 = self.board_pose(e0, r0)
        drot = Rotation.from_matrix(R @ R0.T).as_rotvec()

        def pose_at(f: float) -> tuple[F64, F64]:
            # a = 1 at the last row (now), lower for earlier rows; below 0 extrapolates back.
            a = 1.0 - (1.0 - f) * rs / span
            Ra = Rotation.from_rotvec(drot * a).as_matrix() @ R0
            return np.asarray(Ra, dtype=np.float64), np.asarray(t0 + (t - t0) * a)

        return pose_at

    def _occlude(self, image: Image, R: F64, t: F64, fraction: float) -> None:
        """Cover the left ``fraction`` of the board's image footprint (a slide, a cable, a hand)."""
        w, h = self.geometry.board.plate_size_m
        corners = np.array(
            [[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0], [-w / 2, h / 2, 0]]
        )
        calib = self.truth.calib
        px, _ = cv2.projectPoints(corners, cv2.Rodrigues(R)[0], t, calib.K, calib.dist)
        px = px.reshape(-1, 2)
        x0, y0 = np.floor(px.min(axis=0)).astype(int) - 4
        x1, y1 = np.ceil(px.max(axis=0)).astype(int) + 4
        x_cut = int(x0 + (x1 - x0) * fraction)
        hh, ww = image.shape[:2]
        image[max(0, y0) : min(hh, y1), max(0, x0) : min(ww, x_cut)] = 70


class SimCameraServer:
    """Serves rendered frames at ``spec.fps`` to every TCP client (``sim://host:port``)."""

    def __init__(
        self,
        source: PoseSource,
        geometry: CameraGeometry,
        spec: CameraSpec | None = None,
        seed: int = 0,
        host: str = "127.0.0.1",
        port: int = 0,
        errors: CameraErrorSpec | None = None,
    ) -> None:
        self.source = source
        self.spec = spec or CameraSpec()
        self.maker = FrameMaker(geometry, self.spec, seed, errors)
        # (seq, true exposure time, stamp sent): the clock error, for checks and diagnostics.
        self.capture_log: deque[tuple[int, float, float]] = deque(maxlen=512)
        self.faults = CameraFaults()
        self.host, self._port = host, port
        self.frames_rendered = 0
        self.frames_sent = 0
        self._server: asyncio.Server | None = None
        self._clients: set[asyncio.StreamWriter] = set()
        self._handlers: set[asyncio.Task[Any]] = set()
        self._task: asyncio.Task[None] | None = None
        self._seq = 0

    @property
    def port(self) -> int:
        if self._server is not None and self._server.sockets:
            return int(self._server.sockets[0].getsockname()[1])
        return self._port

    @property
    def url(self) -> str:
        return f"sim://{self.host}:{self.port}"

    @property
    def truth(self) -> CameraTruth:
        """This run's true camera (intrinsics, distortion, mount error, clock error)."""
        return self.maker.truth

    async def start(self) -> int:
        try:
            self._server = await asyncio.start_server(self._on_client, self.host, self._port)
        except OSError as err:
            raise CameraServerError(f"cannot listen on {self.host}:{self._port}: {err}") from err
        self._task = asyncio.create_task(self._render_loop(), name="sim-camera")
        t = self.maker.truth
        _log.info(
            "sim.camera.started",
            url=self.url,
            fps=self.spec.fps,
            ideal=self.maker.errors.ideal,
            mount_error_deg=[round(a, 3) for a in t.mount_error_deg],
            fx_true=round(t.calib.fx, 2),
            latency_s=t.latency_s,
            rolling_shutter_s=t.rolling_shutter_s,
        )
        return self.port

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for w in list(self._clients):
            w.close()
        self._clients.clear()
        handlers = [t for t in self._handlers if not t.done()]
        for t in handlers:
            t.cancel()
        if handlers:
            await asyncio.wait(handlers, timeout=2.0)
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
            self._server = None
        _log.info("sim.camera.stopped", rendered=self.frames_rendered, sent=self.frames_sent)

    async def _on_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._clients.add(writer)
        task = asyncio.current_task()
        if task is not None:
            self._handlers.add(task)
            task.add_done_callback(self._handlers.discard)
        _log.info("sim.camera.client", peer=str(writer.get_extra_info("peername")))
        try:
            # Clients only read; EOF (or any byte stream end) means they left.
            while await reader.read(1024):
                pass
        except (ConnectionError, OSError):
            pass
        except asyncio.CancelledError:
            # Server shutdown: end the handler quietly (asyncio logs a cancelled handler).
            pass
        finally:
            self._clients.discard(writer)
            writer.close()

    def _broadcast(self, data: bytes) -> None:
        for w in list(self._clients):
            if w.is_closing():
                self._clients.discard(w)
                continue
            # A slow client loses frames, as a real camera driver drops them, never the server.
            if w.transport.get_write_buffer_size() > MAX_QUEUED_FRAMES * len(data):
                continue
            w.write(data)
            self.frames_sent += 1

    async def _render_loop(self) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.spec.fps
        next_t = time.monotonic()
        last_capture: float | None = None
        while True:
            next_t += period
            poses = self.source.poses()
            if poses is not None and self._clients and not self.faults.dropped:
                ebs, rec = poses
                t_now = time.monotonic()
                dt = period if last_capture is None else t_now - last_capture
                last_capture = t_now
                # Rendering is numpy/OpenCV work that releases the GIL: keep it off the loop.
                image = await asyncio.to_thread(
                    self.maker.make, ebs, rec, dt, self.faults.occlusion_fraction
                )
                self._seq += 1
                self.frames_rendered += 1
                t_true = self.maker.exposure_time(ebs)
                t_stamp = self.maker.stamp(t_true)
                self.capture_log.append((self._seq, t_true, t_stamp))
                data = encode_frame(Frame(image, t_stamp, self._seq), Encoding.RAW)
                latency = self.spec.latency_ms / 1000.0 + self.faults.extra_latency_s
                # Never delivered before its own stamp (a stamp from the future would be odd).
                delay = max(0.0, max(t_now + latency, t_stamp) - time.monotonic())
                loop.call_later(delay, self._broadcast, data)
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))
            if time.monotonic() - next_t > 1.0:
                next_t = time.monotonic()  # far behind (busy host): skip, do not burst
