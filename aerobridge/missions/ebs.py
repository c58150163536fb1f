"""The EBS mission: a long-running service that serves battery requests, one sortie at a time.

Per sortie: wait_request -> takeoff -> transit -> acquire -> lock -> handoff ->
back_off -> (transit ... for the next queued receiver while the magazine and the per-sortie limit
allow) -> return. Requests arriving at any time are verified at once and accepted into the queue
or rejected with a reason. ``request_stop`` (SIGINT/SIGTERM) makes the current phase abort: in the
air that closes the slide, tells the receiver, backs off and returns.
"""

from __future__ import annotations

import asyncio
import contextlib

from aerobridge.clock import Clock
from aerobridge.config import AppConfig
from aerobridge.control.search import CameraFootprint
from aerobridge.flight.api import Vehicle
from aerobridge.geometry import GeoPoint
from aerobridge.link.messages import AbortReason
from aerobridge.missions.ebs_aborts import RESTARTED_REASON, RestartedInAir
from aerobridge.missions.ebs_base import EbsPhase
from aerobridge.missions.ebs_context import VISION_TASK, EbsContext
from aerobridge.missions.ebs_handoff import BackOff, Handoff
from aerobridge.missions.ebs_journal import SortieJournal
from aerobridge.missions.ebs_lock import Lock, Reacquire
from aerobridge.missions.ebs_phases import Return, Takeoff, Transit, WaitRequest
from aerobridge.missions.ebs_search import Acquire
from aerobridge.missions.outcomes import MissionResult, Outcome, PhaseResult, SafeState
from aerobridge.missions.ports import (
    MissionLink,
    PayloadPort,
    PoseSource,
    Reason,
    StatusTextSink,
)
from aerobridge.missions.runner import Phase, Runner
from aerobridge.vision.board import Board
from aerobridge.vision.calibration import CameraCalibration


def camera_footprint(
    cfg: AppConfig, calib: CameraCalibration, board: Board | None = None
) -> CameraFootprint:
    """The search's camera model: the calibration's field of view, the configured mount, and
    the range at which the board's largest marker is found."""
    marker_m = max(m.size_m for m in (board or Board.default()).markers)
    mount = cfg.camera.mount
    return CameraFootprint.from_intrinsics(
        calib.fx,
        float(calib.K[1, 1]),
        calib.width,
        calib.height,
        mount.pitch_down_deg,
        mount.yaw_deg,
        marker_m,
        cfg.mission.search.min_marker_px,
    )


class EbsMission:
    def __init__(
        self,
        cfg: AppConfig,
        vehicle: Vehicle,
        poses: PoseSource,
        link: MissionLink,
        payload: PayloadPort,
        clock: Clock,
        status: StatusTextSink | None = None,
        footprint: CameraFootprint | None = None,
        journal: SortieJournal | None = None,
    ) -> None:
        """``footprint``: what the camera sees, for the search (default: from the built-in
        calibration and the configured mount). ``journal``: where the current job is kept for
        a restart in flight (default: nowhere)."""
        fp = footprint or camera_footprint(cfg, CameraCalibration.default())
        self.ctx = EbsContext(cfg, vehicle, poses, link, payload, clock, fp)
        if journal is not None:
            self.ctx.desk.journal = journal
        self.runner = Runner(
            clock, self.ctx.period_s, self._monitor, self._tick, status, component="ebs"
        )
        self._sorties_left: int | None = None
        self._reacquires = 0  # re-acquires spent on the present service

    @property
    def deliveries(self) -> int:
        return self.ctx.desk.deliveries_total

    def request_stop(self, reason: str) -> None:
        """Abort the current phase into its safe state (signal handlers call this)."""
        if self.ctx.stop_reason is None:
            self.ctx.stop_reason = reason
            self.ctx.log.warning("mission.stop_requested", reason=reason)

    async def _tick(self, now: float) -> None:
        ctx = self.ctx
        ctx.own.update()
        phase = self.runner.current
        await ctx.desk.poll(now, "" if phase is None else phase.name)

    async def _monitor(self, phase: Phase) -> PhaseResult | None:
        """Every tick of every phase: what ends it from outside (a stop, the vehicle)."""
        ctx = self.ctx
        own = ctx.own
        if ctx.stop_reason is not None and not phase.is_abort:
            return PhaseResult(
                Outcome.INTERRUPTED,
                Reason(f"stop requested: {ctx.stop_reason}", AbortReason.OPERATOR),
            )
        # The EBS's own vehicle is the cause of these: the receiver is told VEHICLE, not OTHER.
        if not own.telemetry_fresh():
            return PhaseResult(
                Outcome.INTERRUPTED,
                Reason("vehicle connection lost: telemetry stale", AbortReason.VEHICLE),
            )
        if phase.requires_offboard:
            lost = own.offboard_lost()
            if lost is not None:
                return PhaseResult(Outcome.DEACTIVATED, lost)
        if isinstance(phase, EbsPhase):
            if phase.airborne:
                fault = own.airborne_fault()
                if fault is not None:
                    return PhaseResult(Outcome.INTERRUPTED, Reason(fault, AbortReason.VEHICLE))
            if phase.expected_modes is not None and not phase.requires_offboard:
                fault = own.mode_fault(phase.expected_modes)
                if fault is not None:
                    return PhaseResult(Outcome.DEACTIVATED, fault)
            job = ctx.job
            if (
                phase.needs_receiver
                and job is not None
                and not ctx.link.peer_alive(job.receiver_id)
            ):
                return PhaseResult(
                    Outcome.INTERRUPTED,
                    Reason("link lost: receiver not heard", AbortReason.PEER_LOST),
                )
        if isinstance(phase, EbsPhase) and phase.serves_receiver and ctx.job is not None:
            ended = self._receiver_gone(ctx.job.receiver_id)
            if ended is not None:
                return ended
        limit = ctx.m.safety.battery_abort_percent
        if not phase.is_abort and own.in_air() and own.battery_percent() < limit:
            return PhaseResult(
                Outcome.INTERRUPTED,
                Reason(
                    f"battery low: {own.battery_percent():.0f} % < {limit:.0f} %",
                    AbortReason.VEHICLE,
                ),
            )
        return None

    def _receiver_gone(self, receiver_id: int) -> PhaseResult | None:
        """The receiver gave the service up (its abort; its own code goes back with ours), or
        its status says it is no longer in the air."""
        ctx = self.ctx
        gave_up = ctx.desk.receiver_abort
        if gave_up is not None:
            return PhaseResult(
                Outcome.INTERRUPTED, Reason(f"receiver aborted: {gave_up.reason}", gave_up.code)
            )
        status = ctx.tracker.status_of(receiver_id)
        if status is not None and not status.airborne:
            return PhaseResult(
                Outcome.INTERRUPTED, Reason("receiver no longer in the air", AbortReason.POSITION)
            )
        return None

    def _successor(self, phase: Phase, result: PhaseResult) -> Phase | None:
        ctx = self.ctx
        if isinstance(phase, WaitRequest):
            return Transit(ctx) if ctx.own.in_air() else Takeoff(ctx)
        if isinstance(phase, Takeoff):
            return Transit(ctx)
        if isinstance(phase, Transit):
            self._reacquires = 0  # a budget per service
            return Acquire(ctx)
        if isinstance(phase, Reacquire):
            return Lock(ctx)
        if isinstance(phase, Acquire):
            return Lock(ctx)
        if isinstance(phase, Lock):
            return Handoff(ctx)
        if isinstance(phase, Handoff):
            return BackOff(ctx)
        if isinstance(phase, BackOff):
            desk = ctx.desk
            batteries = sum(desk.magazine) - 1  # the one just handed over
            if (
                desk.queue
                and batteries > 0
                and desk.deliveries_sortie < ctx.m.ebs.max_deliveries_per_sortie
            ):
                desk.next_job()
                return Transit(ctx)
            return Return(ctx)
        if isinstance(phase, Return):
            ctx.desk.journal.end()  # landed home: nobody to leave safely on a restart
            if self._sorties_left is not None:
                self._sorties_left -= 1
                if self._sorties_left <= 0:
                    return None
            return WaitRequest(ctx)
        raise AssertionError(f"no successor for {phase.name}")

    def _recover(self, phase: Phase, result: PhaseResult) -> Phase | None:
        """A marker lost in the lock: back out and re-acquire, a bounded number of times."""
        if not (isinstance(phase, Lock) and result.outcome is Outcome.LOST):
            return None
        if self._reacquires >= self.ctx.m.ebs.max_reacquires:
            return None
        self._reacquires += 1
        return Reacquire(self.ctx)

    async def _wait_origin(self) -> None:
        """Local NED is anchored at the vehicle's home; wait (on the clock) until it is known,
        and whether the vehicle is in the air (a restart in flight starts differently)."""
        own, v = self.ctx.own, self.ctx.vehicle
        for _ in range(int(self.ctx.cfg.flight.ready_timeout_s / 0.1)):
            home = v.home()
            if home is not None and v.in_air() is not None:
                h = home.value
                own.origin = GeoPoint(h.lat_deg, h.lon_deg, h.alt_amsl_m)
                return
            await self.ctx.clock.sleep(0.1)

    async def run(self, sorties: int | None = None) -> MissionResult:
        """Serve requests; with ``sorties`` set, stop after that many sorties (tests, demos)."""
        self._sorties_left = sorties
        ctx = self.ctx
        await self._wait_origin()
        if ctx.own.origin is None:
            ctx.log.error(
                "mission.aborted", phase="start", reason="no home position", safe_state="landed"
            )
            return MissionResult(False, SafeState.LANDED, "no home position")
        ctx.spawn(ctx.tracker.vision_loop(), name=VISION_TASK)
        try:
            self._reacquires = 0
            if ctx.own.in_air():
                # Started with the vehicle flying (a crash, a restart): not ours to serve
                # with; take it home round the receiver the journal names (docs/safety.md).
                cause = PhaseResult(Outcome.INTERRUPTED, RESTARTED_REASON)
                state = await self.runner.abort(RestartedInAir(ctx), cause)
                await ctx.desk.release_queue(cause.reason)  # asked meanwhile: not served
                return MissionResult(False, state, cause.reason)
            result = await self.runner.run(
                WaitRequest(ctx), self._successor, lambda: SafeState.LANDED, self._recover
            )
            if not result.completed:
                await ctx.desk.release_queue(result.reason)
            return result
        finally:
            await ctx.cancel_tasks()  # the vision loop among them
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await ctx.poses.close()
