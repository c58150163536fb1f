"""What every EBS phase is handed: the parts of the service, each owning one responsibility.

- ``own`` (``OwnState``): our vehicle, its pose and its autopilot state;
- ``tracker`` (``ReceiverTracker``): the receiver, by its reports and by vision;
- ``desk`` (``RequestDesk``): the conversation, the request queue and the current job;
- ``setpoints`` (``SetpointPath``): every offboard setpoint, through the safety envelope.

This object only holds them together, with the helpers phases share (background tasks, goto in
local NED, the slide). It holds no mission state of its own beyond the stop request.
"""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from typing import Any

from aerobridge.clock import Clock
from aerobridge.config import AppConfig
from aerobridge.control.approach import ApproachGeometry, Waypoint
from aerobridge.control.relative import CameraMount
from aerobridge.control.search import CameraFootprint
from aerobridge.flight.api import Vehicle
from aerobridge.flight.types import VelocityBody
from aerobridge.geometry import Vec3
from aerobridge.log import get_logger
from aerobridge.missions.ebs_desk import RequestDesk, ServiceJob
from aerobridge.missions.ebs_setpoints import SetpointPath
from aerobridge.missions.ebs_state import OwnState
from aerobridge.missions.ebs_tracker import ReceiverTracker, camera_mount
from aerobridge.missions.ports import MissionLink, PayloadFault, PayloadPort, PoseSource, SlideState
from aerobridge.tasks import cancel_and_wait

VISION_TASK = "vision"


class EbsContext:
    def __init__(
        self,
        cfg: AppConfig,
        vehicle: Vehicle,
        poses: PoseSource,
        link: MissionLink,
        payload: PayloadPort,
        clock: Clock,
        footprint: CameraFootprint,
    ) -> None:
        m = cfg.mission
        self.cfg = cfg
        self.m = m
        self.vehicle = vehicle
        self.poses = poses
        self.payload = payload
        self.clock = clock
        self.footprint = footprint
        self.log: Any = get_logger("ebs")
        self.period_s = 1.0 / m.ebs.control_rate_hz
        self.own = OwnState(cfg, vehicle, clock, self.log)
        self.tracker = ReceiverTracker(cfg, poses, self.own, clock, self.log)
        self.desk = RequestDesk(cfg, link, self.own, self.tracker, clock, self.log)
        h, s = m.handoff, m.safety
        # The standoff and the column it avoids are widened per job by the GPS uncertainty.
        self.geometry = ApproachGeometry(
            h.side,
            h.vertical_separation_m,
            h.horizontal_separation_m,
            h.standoff_distance_m,
            m.search.look_height_m,
            s.column_m,
        )
        self.setpoints = SetpointPath(
            cfg, vehicle, self.own, self.tracker, self.desk, self.geometry, clock, self.log
        )
        self.link = link
        self.plan: list[Waypoint] = []
        self.stop_reason: str | None = None
        self._tasks: set[asyncio.Task[Any]] = set()

    @staticmethod
    def mount_from(cfg: AppConfig) -> CameraMount:
        return camera_mount(cfg)

    @property
    def job(self) -> ServiceJob | None:
        return self.desk.job

    def search_clearance_m(self) -> float:
        """How far (horizontally) the EBS keeps from every place the receiver may be."""
        s = self.m.safety
        return s.column_m + self.m.search.drift_margin_m

    def standoff_distance_m(self, job: ServiceJob) -> float:
        """Outside the keep-out inflated by the whole GPS uncertainty, with room to spare."""
        inflated = job.uncertainty.radius_m + self.search_clearance_m()
        return max(self.m.handoff.standoff_distance_m, inflated + self.m.search.ring_step_m)

    # --- background tasks ---------------------------------------------------------------------

    def spawn(self, coro: Coroutine[Any, Any, Any], name: str = "op") -> asyncio.Task[Any]:
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def cancel_tasks(self, keep_vision: bool = False) -> None:
        tasks = [t for t in self._tasks if not (keep_vision and t.get_name() == VISION_TASK)]
        stuck = await cancel_and_wait(tasks)
        if stuck:
            self.log.error("mission.tasks_not_ending", tasks=[t.get_name() for t in stuck])

    # --- shared actions -----------------------------------------------------------------------

    async def start_offboard(self) -> None:
        await self.vehicle.start_offboard(VelocityBody())
        self.setpoints.reset()
        self.own.note_offboard_started()

    async def stop_offboard(self) -> None:
        await self.vehicle.stop_offboard()
        self.own.note_mode_command()

    async def close_slide(self) -> None:
        try:
            if self.payload.slide_state() is not SlideState.CLOSED:
                await self.payload.close_slide(self.cfg.payload.slide_timeout_s)
            self.log.info("payload.slide.closed")
        except PayloadFault as err:
            self.log.error("payload.slide.close_failed", error=str(err))

    async def goto_ned(
        self, p_ned_m: Vec3, yaw_deg: float, tolerance_m: float | None = None
    ) -> None:
        g = self.own.geo(p_ned_m)
        self.own.note_mode_command()
        await self.vehicle.goto(
            g.lat_deg,
            g.lon_deg,
            g.alt_amsl_m,
            yaw_deg,
            self.cfg.flight.goto_tolerance_m if tolerance_m is None else tolerance_m,
            self.cfg.flight.goto_timeout_s,
        )
