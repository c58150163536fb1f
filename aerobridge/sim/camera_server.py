"""The EBS's simulated camera: renders the receiver's board from true poses and serves the frames
over TCP in ``aerobridge.vision.sim_wire`` format (the ``sim://host:port`` camera source).

Geometry: the camera sits on the EBS at the configured mount (``CameraMountConfig``: optical
centre offset in body FRD, pitched down, default 45 deg) and sees through the same calibration a
real camera uses; the board is the receiver's top plate, ``board_offset_body_m`` from its body
origin, its x to the receiver's right and its y to the receiver's front.

Degradations per frame: sensor noise, motion blur along the board's image motion during the
exposure, slowly wandering exposure (gain), occasional sun glare, optional JPEG; latency: a frame
is sent ``latency_ms`` after its capture time (``t_capture_s`` carries the capture time, so the
receiver side can compensate). Faults (scenario): marker occlusion, camera drop, extra latency.

Poses come from a ``PoseSource``: the World's truth, or two external MAVLink vehicles'
telemetry (``MavlinkPoseSource``, e.g. two PX4 SITL instances on their GCS port 14550).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import cv2
import numpy as np
import numpy.typing as npt

from aerobridge.config import AppConfig
from aerobridge.config.camera import CameraMountConfig
from aerobridge.geometry import GeoPoint, R_body_cam, R_ned_body, ned_from_geodetic
from aerobridge.log import get_logger
from aerobridge.sim.scenario import CameraSpec
from aerobridge.sim.world import BodyPose, World
from aerobridge.vision.board import Board, load_board
from aerobridge.vision.calibration import CameraCalibration, load_calibration
from aerobridge.vision.render import BoardRenderer, Degradation
from aerobridge.vision.sim_wire import Encoding, encode_frame
from aerobridge.vision.types import Frame, Image

F64 = npt.NDArray[np.float64]

_log = get_logger("sim.camera")

# Board axes (x right, y front, z up) in the receiver's body FRD.
R_BODY_BOARD = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
EXPOSURE_S = 0.008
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


def camera_board_pose(ebs: BodyPose, receiver: BodyPose, geom: CameraGeometry) -> tuple[F64, F64]:
    """(R_cam_board, t_cam_board_m) from the two true body poses: p_cam = R p_board + t."""
    m = geom.mount
    r_cam_body = R_body_cam(m.pitch_down_deg, m.yaw_deg).T
    r_ned_e = R_ned_body(ebs.roll_deg, ebs.pitch_deg, ebs.yaw_deg)
    r_ned_r = R_ned_body(receiver.roll_deg, receiver.pitch_deg, receiver.yaw_deg)
    cam_off = np.array([m.x_forward_m, m.y_right_m, m.z_down_m])
    board_origin_ned = receiver.p_ned_m + r_ned_r @ np.asarray(geom.board_offset_body_m)
    R = r_cam_body @ r_ned_e.T @ r_ned_r @ R_BODY_BOARD
    t = r_cam_body @ (r_ned_e.T @ (board_origin_ned - ebs.p_ned_m) - cam_off)
    return np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)


class PoseSource(Protocol):
    def poses(self) -> tuple[BodyPose, BodyPose] | None:
        """(EBS, receiver) true poses now, or None while unknown."""
        ...


class WorldPoseSource:
    def __init__(self, world: World, ebs: str = "ebs", receiver: str = "receiver") -> None:
        self.world, self.ebs, self.receiver = world, ebs, receiver

    def poses(self) -> tuple[BodyPose, BodyPose] | None:
        p = self.world.poses()
        return p[self.ebs], p[self.receiver]


class StaticPoseSource:
    """Fixed poses: for a bench or a calibration check of the camera itself."""

    def __init__(self, ebs: BodyPose, receiver: BodyPose) -> None:
        self._poses = (ebs, receiver)

    def poses(self) -> tuple[BodyPose, BodyPose] | None:
        e, r = self._poses
        now = time.monotonic()
        return (
            BodyPose(e.p_ned_m, e.v_ned_m_s, e.roll_deg, e.pitch_deg, e.yaw_deg, now),
            BodyPose(r.p_ned_m, r.v_ned_m_s, r.roll_deg, r.pitch_deg, r.yaw_deg, now),
        )


class MavlinkPoseSource:
    """Poses from two external MAVLink vehicles' telemetry (GLOBAL_POSITION_INT + ATTITUDE).

    PX4 SITL instance i sends as system i+1 to the GCS port 14550, so the default listens there
    for systems 1 (EBS) and 2 (receiver). Positions are GPS-derived, i.e. the vehicles' own
    estimate: with SITL that is close to truth. A reader thread owns the socket.
    """

    def __init__(
        self,
        url: str = "udpin:0.0.0.0:14550",
        ebs_sysid: int = 1,
        receiver_sysid: int = 2,
        origin: GeoPoint | None = None,
    ) -> None:
        self.url = url
        self.sysids = {ebs_sysid: "ebs", receiver_sysid: "receiver"}
        self.origin = origin
        self._lock = threading.Lock()
        self._geo: dict[str, tuple[GeoPoint, F64]] = {}
        self._att: dict[str, tuple[float, float, float]] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._conn: Any = None

    def start(self) -> None:
        from pymavlink import mavutil

        self._conn = mavutil.mavlink_connection(self.url, source_system=250)
        self._thread = threading.Thread(target=self._read, name="camera-mavlink", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._conn is not None:
            self._conn.close()

    def _read(self) -> None:
        while not self._stop.is_set():
            msg = self._conn.recv_match(
                type=["GLOBAL_POSITION_INT", "ATTITUDE"], blocking=True, timeout=0.2
            )
            if msg is None:
                continue
            role = self.sysids.get(msg.get_srcSystem())
            if role is None:
                continue
            with self._lock:
                if msg.get_type() == "GLOBAL_POSITION_INT":
                    geo = GeoPoint(msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0)
                    v = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64) / 100.0
                    self._geo[role] = (geo, v)
                    if self.origin is None and role == "ebs":
                        self.origin = geo
                else:
                    self._att[role] = tuple(math.degrees(a) for a in (msg.roll, msg.pitch, msg.yaw))  # type: ignore[assignment]

    def poses(self) -> tuple[BodyPose, BodyPose] | None:
        now = time.monotonic()
        with self._lock:
            if self.origin is None or len(self._geo) < 2 or len(self._att) < 2:
                return None
            out = []
            for role in ("ebs", "receiver"):
                geo, v = self._geo[role]
                roll, pitch, yaw = self._att[role]
                out.append(BodyPose(ned_from_geodetic(geo, self.origin), v, roll, pitch, yaw, now))
        return out[0], out[1]


@dataclass
class CameraFaults:
    """Live fault switches the orchestrator flips from the scenario schedule."""

    dropped: bool = False
    extra_latency_s: float = 0.0
    occlusion_fraction: float = 0.0


class FrameMaker:
    """Pure-ish frame production: pose -> degraded image (seeded), no sockets."""

    def __init__(self, geometry: CameraGeometry, spec: CameraSpec, seed: int = 0) -> None:
        self.geometry = geometry
        self.spec = spec
        self.renderer = BoardRenderer(geometry.board, geometry.calib)
        self.rng = np.random.default_rng(seed)
        self._log_gain = 0.0
        self._last_centre_px: F64 | None = None

    def _board_centre_px(self, R: F64, t: F64) -> F64 | None:
        if t[2] <= 0.05:
            return None
        p = self.geometry.calib.K @ t
        uv = np.asarray(p[:2] / p[2], dtype=np.float64)
        calib = self.geometry.calib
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
        return Degradation(
            noise_sigma=s.noise_sigma,
            blur_length_px=blur_len,
            blur_angle_deg=blur_angle,
            gain=math.exp(self._log_gain),
            glare_strength=float(self.rng.uniform(30, 80)) if glare else 0.0,
            glare_radius_px=float(self.rng.uniform(30, 120)),
            jpeg_quality=s.jpeg_quality,
        )

    def make(self, ebs: BodyPose, receiver: BodyPose, dt_s: float, occlusion: float = 0.0) -> Image:
        R, t = camera_board_pose(ebs, receiver, self.geometry)
        image = self.renderer.render(R, t, self.rng, self.degradation(R, t, dt_s))
        if occlusion > 0.0:
            self._occlude(image, R, t, occlusion)
        return image

    def _occlude(self, image: Image, R: F64, t: F64, fraction: float) -> None:
        """Cover the left ``fraction`` of the board's image footprint (a slide, a cable, a hand)."""
        w, h = self.geometry.board.plate_size_m
        corners = np.array(
            [[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0], [-w / 2, h / 2, 0]]
        )
        calib = self.geometry.calib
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
    ) -> None:
        self.source = source
        self.spec = spec or CameraSpec()
        self.maker = FrameMaker(geometry, self.spec, seed)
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

    async def start(self) -> int:
        try:
            self._server = await asyncio.start_server(self._on_client, self.host, self._port)
        except OSError as err:
            raise CameraServerError(f"cannot listen on {self.host}:{self._port}: {err}") from err
        self._task = asyncio.create_task(self._render_loop(), name="sim-camera")
        _log.info("sim.camera.started", url=self.url, fps=self.spec.fps)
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
                t_capture = time.monotonic()
                dt = period if last_capture is None else t_capture - last_capture
                last_capture = t_capture
                # Rendering is numpy/OpenCV work that releases the GIL: keep it off the loop.
                image = await asyncio.to_thread(
                    self.maker.make, ebs, rec, dt, self.faults.occlusion_fraction
                )
                self._seq += 1
                self.frames_rendered += 1
                data = encode_frame(Frame(image, t_capture, self._seq), Encoding.RAW)
                latency = self.spec.latency_ms / 1000.0 + self.faults.extra_latency_s
                delay = max(0.0, t_capture + latency - time.monotonic())
                loop.call_later(delay, self._broadcast, data)
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))
            if time.monotonic() - next_t > 1.0:
                next_t = time.monotonic()  # far behind (busy host): skip, do not burst
