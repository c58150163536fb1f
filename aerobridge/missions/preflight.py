"""``aerobridge ebs check``: a go/no-go pre-flight check, one line per item.

Items: config, vehicle (connect, health), battery, calibration, board, camera (one frame, size
matches the calibration), payload board and magazine (role, slots, slide closed), link key, link
transport and peer. Each check has its own deadline; one failing never hides the others. A peer
not heard is a warning (receivers call in later), every other failure is a no-go.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from aerobridge.config import AppConfig
from aerobridge.flight.errors import FlightError
from aerobridge.flight.mavsdk_vehicle import MavsdkVehicle
from aerobridge.hw.client import PayloadClient
from aerobridge.hw.errors import PayloadError
from aerobridge.hw.protocol import SlidePosition
from aerobridge.link.errors import LinkError
from aerobridge.link.factory import build_session
from aerobridge.link.keys import load_key_file
from aerobridge.vision.board import Board, load_board
from aerobridge.vision.calibration import CameraCalibration, load_calibration
from aerobridge.vision.errors import VisionError
from aerobridge.vision.sources import open_source

CHECK_ERRORS = (FlightError, PayloadError, LinkError, VisionError, OSError, ValueError)


class Verdict(str, enum.Enum):
    GO = "GO"
    WARN = "WARN"
    NO_GO = "NO-GO"


@dataclass(frozen=True)
class CheckItem:
    name: str
    verdict: Verdict
    detail: str


Check = Callable[[], Awaitable[tuple[Verdict, str]]]


async def run_checks(checks: list[tuple[str, Check]], timeout_s: float) -> list[CheckItem]:
    out: list[CheckItem] = []
    for name, check in checks:
        try:
            verdict, detail = await asyncio.wait_for(check(), timeout_s)
        except asyncio.TimeoutError:
            verdict, detail = Verdict.NO_GO, f"no answer within {timeout_s:g} s"
        except CHECK_ERRORS as err:
            verdict, detail = Verdict.NO_GO, f"{type(err).__name__}: {err}"
        out.append(CheckItem(name, verdict, detail))
    return out


class EbsPreflight:
    def __init__(self, cfg: AppConfig) -> None:
        self.cfg = cfg
        self.vehicle: MavsdkVehicle | None = None
        self.calib: CameraCalibration | None = None

    def checks(self) -> list[tuple[str, Check]]:
        return [
            ("config", self.config),
            ("vehicle", self.vehicle_ready),
            ("battery", self.battery),
            ("calibration", self.calibration),
            ("board", self.board),
            ("camera", self.camera),
            ("payload", self.payload),
            ("link key", self.link_key),
            ("link peer", self.link_peer),
        ]

    async def run(self, timeout_s: float) -> list[CheckItem]:
        try:
            return await run_checks(self.checks(), timeout_s)
        finally:
            if self.vehicle is not None:
                with contextlib.suppress(*CHECK_ERRORS):
                    await self.vehicle.close()

    async def config(self) -> tuple[Verdict, str]:
        m = self.cfg.mission
        if self.cfg.role != "ebs":
            return Verdict.NO_GO, f"role is {self.cfg.role!r}, not 'ebs'"
        return Verdict.GO, (
            f"system {m.system_id}, handoff {m.handoff.side} {m.handoff.vertical_separation_m} m up "
            f"{m.handoff.horizontal_separation_m} m across, keep-out {m.safety.keepout_radius_m} m"
        )

    async def vehicle_ready(self) -> tuple[Verdict, str]:
        f = self.cfg.flight
        self.vehicle = MavsdkVehicle(f, name="ebs")
        await self.vehicle.connect(f.connection_url, f.connect_timeout_s)
        await self.vehicle.wait_until_ready(f.ready_timeout_s)
        return Verdict.GO, f"{f.connection_url}: connected, health ok"

    async def battery(self) -> tuple[Verdict, str]:
        b = self.vehicle.battery() if self.vehicle is not None else None
        if b is None:
            return Verdict.NO_GO, "no battery telemetry"
        v = self.cfg.mission.verification
        need = v.reserve_percent + v.handoff_budget_min * v.consumption_percent_per_min
        pct = b.value.remaining_percent
        verdict = Verdict.GO if pct >= need else Verdict.NO_GO
        return verdict, f"{pct:.0f} % ({b.value.voltage_v:.1f} V), need >= {need:.0f} %"

    async def calibration(self) -> tuple[Verdict, str]:
        path = self.cfg.camera.calibration_file
        if path is None:
            self.calib = CameraCalibration.default()
            return Verdict.WARN, "no calibration file: built-in default (no distortion)"
        self.calib = load_calibration(path)
        return Verdict.GO, f"{path}: {self.calib.width}x{self.calib.height}, fx {self.calib.fx:.1f}"

    async def board(self) -> tuple[Verdict, str]:
        path = self.cfg.vision.board_file
        board = load_board(path) if path else Board.default()
        return Verdict.GO, f"{path or 'CMP default'}: ids {list(board.ids)}"

    async def camera(self) -> tuple[Verdict, str]:
        src = open_source(self.cfg.camera.source, fps=self.cfg.camera.fps)
        try:
            await src.start()
            frame = await src.read()
        finally:
            with contextlib.suppress(*CHECK_ERRORS):
                await src.close()
        h, w = frame.image.shape[:2]
        if self.calib is not None and (w, h) != (self.calib.width, self.calib.height):
            return (
                Verdict.NO_GO,
                f"frame {w}x{h} does not match calibration {self.calib.width}x{self.calib.height}",
            )
        return Verdict.GO, f"{self.cfg.camera.source}: frame {w}x{h}"

    async def payload(self) -> tuple[Verdict, str]:
        client = PayloadClient(self.cfg.payload)
        try:
            info = await client.connect()
            slots = client.slots()
            slide = client.slide
        finally:
            with contextlib.suppress(*CHECK_ERRORS):
                await client.close()
        full = sum(slots)
        detail = (
            f"{info.role.name} fw {info.firmware}, magazine {full}/{len(slots)}, slide {slide.name}"
        )
        if info.role.name.lower() != "ebs" or full == 0 or slide is not SlidePosition.CLOSED:
            return Verdict.NO_GO, detail
        return Verdict.GO, detail

    async def link_key(self) -> tuple[Verdict, str]:
        key = load_key_file(self.cfg.link.key_file, self.cfg.link.key_permissions)
        return Verdict.GO, f"{self.cfg.link.key_file}: {len(key)} bytes"

    async def link_peer(self) -> tuple[Verdict, str]:
        session = build_session(self.cfg.link, self.cfg.mission.system_id)
        await session.start()
        try:
            event: Any = await session.next_event(timeout_s=min(3.0, self.cfg.link.peer_lost_s))
        finally:
            await session.close()
        if event is None:
            return Verdict.WARN, f"{self.cfg.link.url}: open, no peer heard yet"
        return Verdict.GO, f"{self.cfg.link.url}: heard system {getattr(event, 'src_sysid', '?')}"
