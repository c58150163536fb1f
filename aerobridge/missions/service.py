"""Wiring the missions to the real modules: MAVSDK vehicle, signed link, payload board, camera.

``run_ebs_service`` is ``aerobridge ebs run``; ``run_receiver_request`` is the entry point for
``aerobridge receiver request``. Both install SIGINT/SIGTERM handlers that make the current phase
abort into its safe state (in the air: slides closed, peer told, back off, return or hold).
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections.abc import Callable, Iterator

from aerobridge.clock import Clock, MonotonicClock
from aerobridge.config import AppConfig
from aerobridge.flight.mavsdk_vehicle import MavsdkVehicle
from aerobridge.hw.client import PayloadClient
from aerobridge.link.factory import build_session
from aerobridge.log import get_logger
from aerobridge.missions.adapters import LocalisedCamera, PayloadBoard, SessionLink
from aerobridge.missions.ebs import EbsMission, camera_footprint
from aerobridge.missions.ebs_journal import SortieJournal, journal_path
from aerobridge.missions.outcomes import MissionResult
from aerobridge.missions.receiver import ReceiverMission
from aerobridge.vision.board import Board, load_board
from aerobridge.vision.calibration import CameraCalibration, load_calibration
from aerobridge.vision.errors import VisionError
from aerobridge.vision.pipeline import BoardLocaliser
from aerobridge.vision.sources import open_source

EXIT_DELIVERED = 0
EXIT_FAILED = 1
EXIT_REJECTED = 3


def _board_and_calibration(cfg: AppConfig) -> tuple[Board, CameraCalibration]:
    board = load_board(cfg.vision.board_file) if cfg.vision.board_file else Board.default()
    calib = (
        load_calibration(cfg.camera.calibration_file)
        if cfg.camera.calibration_file
        else CameraCalibration.default()
    )
    return board, calib


async def check_vision_inputs(cfg: AppConfig, frame_timeout_s: float = 5.0) -> str | None:
    """Before anything connects or arms: the board and calibration files load (``BoardError``,
    ``CalibrationError``), and the camera's first frame has the calibrated size (a calibration
    of another camera or mode is ``CalibrationError``). A camera that gives no frame in time is
    not refused here (the mission's vision watches it, and a service may start before its
    camera): the warning is returned."""
    _board, calib = _board_and_calibration(cfg)
    src = open_source(cfg.camera.source, fps=cfg.camera.fps)
    try:
        await asyncio.wait_for(src.start(), frame_timeout_s)
        frame = await asyncio.wait_for(src.read(), frame_timeout_s)
    except (TimeoutError, OSError, VisionError) as err:
        return f"camera {cfg.camera.source}: no frame to check the calibration against ({err})"
    finally:
        with contextlib.suppress(Exception):
            await src.close()
    calib.check_image(frame.image)
    return None


def build_localiser(cfg: AppConfig) -> BoardLocaliser:
    board, calib = _board_and_calibration(cfg)
    return BoardLocaliser(board, calib, cfg.vision)


@contextlib.contextmanager
def _stop_on_signals(stop: Callable[[str], None]) -> Iterator[None]:
    """SIGINT/SIGTERM -> ``stop(name)`` while the mission runs; ignored while we tidy up after."""
    loop = asyncio.get_running_loop()
    sigs = (signal.SIGINT, signal.SIGTERM)
    for sig in sigs:
        loop.add_signal_handler(sig, stop, sig.name)
    try:
        yield
    finally:
        for sig in sigs:
            loop.add_signal_handler(sig, lambda: None)


async def run_ebs_service(
    cfg: AppConfig, sorties: int | None = None, clock: Clock | None = None
) -> MissionResult:
    clock = clock or MonotonicClock()
    log = get_logger("ebs")
    async with contextlib.AsyncExitStack() as stack:
        vehicle = MavsdkVehicle(cfg.flight, clock, name="ebs")
        stack.push_async_callback(vehicle.close)
        await vehicle.connect(cfg.flight.connection_url, cfg.flight.connect_timeout_s)
        await vehicle.wait_until_ready(cfg.flight.ready_timeout_s)
        payload = PayloadClient(cfg.payload, clock=clock)
        await payload.connect()
        stack.push_async_callback(payload.close)
        session = build_session(cfg.link, cfg.mission.system_id, clock)
        await session.start()
        stack.push_async_callback(session.close)
        link = SessionLink(
            session, clock, cfg.link.peer_lost_s, cfg.mission.handoff.side, link_cfg=cfg.link
        )
        await link.start()
        stack.push_async_callback(link.close)
        camera = LocalisedCamera(
            open_source(cfg.camera.source, clock, cfg.camera.fps), build_localiser(cfg)
        )
        board, calib = _board_and_calibration(cfg)
        mission = EbsMission(
            cfg,
            vehicle,
            camera,
            link,
            PayloadBoard(payload),
            clock,
            status=vehicle,
            footprint=camera_footprint(cfg, calib, board),
            journal=SortieJournal(journal_path(cfg.link.state_file)),
        )
        log.info("ebs.service.started", system_id=cfg.mission.system_id)
        with _stop_on_signals(mission.request_stop):
            return await mission.run(sorties)
    raise AssertionError("unreachable")


async def run_receiver_request(
    cfg: AppConfig, wind_m_s: float = 0.0, clock: Clock | None = None
) -> int:
    """The receiver's side of one handoff. Exit code 0 delivered, 3 rejected, 1 otherwise."""
    clock = clock or MonotonicClock()
    async with contextlib.AsyncExitStack() as stack:
        vehicle = MavsdkVehicle(cfg.flight, clock, name="receiver")
        stack.push_async_callback(vehicle.close)
        await vehicle.connect(cfg.flight.connection_url, cfg.flight.connect_timeout_s)
        payload = PayloadClient(cfg.payload, clock=clock)
        await payload.connect()
        stack.push_async_callback(payload.close)
        session = build_session(cfg.link, cfg.mission.system_id, clock)
        await session.start()
        stack.push_async_callback(session.close)
        link = SessionLink(
            session, clock, cfg.link.peer_lost_s, cfg.mission.handoff.side, link_cfg=cfg.link
        )
        await link.start()
        stack.push_async_callback(link.close)
        link.watch(cfg.link.peer_system_id)
        mission = ReceiverMission(
            cfg, vehicle, link, PayloadBoard(payload), clock, status=vehicle, wind_m_s=wind_m_s
        )
        with _stop_on_signals(mission.request_stop):
            result = await mission.run()
    if result.completed:
        return EXIT_DELIVERED
    if result.phases and result.phases[-1][0] == "request" and "rejected" in result.reason:
        return EXIT_REJECTED
    return EXIT_FAILED
