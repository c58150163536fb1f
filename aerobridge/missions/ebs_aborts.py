"""The aborts that fly, as phases the runner steps (so the vehicle is commanded every tick).

Near the receiver (``AbortBackOff``): the slide closes while the EBS keeps flying its setpoints
up and radially away to a point clear of the keep-out, the receiver is told; then offboard ends
into HOLD. Then ``AbortReturn`` (or hold clear, by config) asks for RTL and waits until the
vehicle is really airborne in RTL before it reports ``returning`` (PX4 accepts RTL on the
ground). A vehicle that the autopilot took over (offboard lost, failsafe, stale telemetry) is
left to the autopilot: ``autopilot``. An application started with the vehicle already flying
(a crash and restart mid-sortie: ``RestartedInAir``) takes it home the same way, round the
receiver its journal names.
"""

from __future__ import annotations

import asyncio

from aerobridge.control.approach import Waypoint, backoff_point
from aerobridge.flight.types import FlightMode
from aerobridge.geometry import Vec3
from aerobridge.link.messages import AbortReason
from aerobridge.missions.ebs_base import (
    OFFBOARD_MODES,
    EbsPhase,
    departure_legs,
    receiver_gps_ned_m,
)
from aerobridge.missions.ebs_context import EbsContext
from aerobridge.missions.ebs_journal import JournalError
from aerobridge.missions.outcomes import SUCCESS, Outcome, PhaseResult, SafeState
from aerobridge.missions.ports import HandoffAbort, Reason, ReceiverStatus
from aerobridge.missions.runner import Phase

ABORT_RETURN_TIMEOUT_S = 10.0  # RTL engaged and seen in telemetry within this
RESTARTED_REASON = Reason("application restarted in flight", AbortReason.VEHICLE)
RESTART_STATUS_WAIT_S = 1.0  # for the receiver's status (streamed while it waits for service)


class AbortBackOff(EbsPhase):
    name = "abort_back_off"
    is_abort = True
    requires_offboard = True
    expected_modes = OFFBOARD_MODES

    def __init__(self, ctx: EbsContext, cause: PhaseResult) -> None:
        super().__init__(ctx)
        self.cause = cause
        self.timeout_s = ctx.m.timeouts.backoff_s

    async def entry(self) -> PhaseResult | None:
        ctx = self.ctx
        await ctx.cancel_tasks(keep_vision=True)
        job = ctx.job
        # The back-off flies on GPS (vision stops here): the receiver goes into that frame.
        ctx.tracker.stop_vision()
        p_rec = self.p_receiver_ned_m = receiver_gps_ned_m(ctx)
        own = ctx.own.gps_pose()
        if own is None or p_rec is None:
            self.target = None
        else:
            e = ctx.m.ebs
            self.target = backoff_point(own.p_ned_m, p_rec, e.backoff_up_m, e.backoff_out_m)
            self.yaw = own.yaw_deg
        # The slide closes while we fly: a task, the setpoints go on every tick.
        self.slide = ctx.spawn(ctx.close_slide(), name="abort.slide")
        if job is not None:
            await ctx.desk.send(job.receiver_id, HandoffAbort(job.handoff_id, self.cause.reason))
            ctx.log.info("handoff.aborted", receiver=job.receiver_id, reason=self.cause.reason)
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx = self.ctx
        if self.target is None:
            await ctx.setpoints.stop(False)
            return SUCCESS if self.slide.done() else None
        step = await ctx.setpoints.track(self.target, self.yaw, dt_s, False, False)
        clear = step.error_m <= 3 * ctx.m.approach_gains.waypoint_tolerance_m
        return SUCCESS if clear and self.slide.done() else None

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        return SafeState.AUTOPILOT  # not used: an abort phase ends in ``finish``

    async def finish(self, result: PhaseResult) -> SafeState | Phase:
        ctx = self.ctx
        if result.outcome is Outcome.DEACTIVATED or not ctx.own.telemetry_fresh():
            return SafeState.AUTOPILOT
        if ctx.own.airborne_fault() is not None:
            return SafeState.LANDED
        # Backed off (or out of time for it, still commanding): on to the return.
        ctx.log.info("abort.backed_off", result=result.outcome.value)
        await ctx.stop_offboard()
        return AbortReturn(ctx, self.p_receiver_ned_m)


class AbortReturn(EbsPhase):
    """RTL (or hold, by ``ebs.abort_safe_state``) and wait until telemetry confirms it."""

    name = "abort_return"
    is_abort = True
    airborne = False  # a landing meanwhile ends it as landed, not as a fault

    def __init__(self, ctx: EbsContext, p_receiver_ned_m: Vec3 | None = None) -> None:
        """``p_receiver_ned_m``: the receiver in the GPS frame, when the caller knows it."""
        super().__init__(ctx)
        self.p_receiver_ned_m = p_receiver_ned_m
        self.timeout_s = ABORT_RETURN_TIMEOUT_S
        self.hold = ctx.m.ebs.abort_safe_state == "holding_clear"
        want = FlightMode.HOLD if self.hold else FlightMode.RETURN_TO_LAUNCH
        self.want = want
        self.expected_modes = frozenset({want, FlightMode.HOLD, FlightMode.LAND})
        self.depart: asyncio.Task[None] | None = None
        self.commanded = False

    async def entry(self) -> PhaseResult | None:
        ctx = self.ctx
        legs: list[Waypoint] = []
        if not self.hold:
            p_rec = self.p_receiver_ned_m
            legs = departure_legs(ctx, p_rec if p_rec is not None else receiver_gps_ned_m(ctx))
        if legs:
            # Round the receiver's column first: RTL flies straight home over it otherwise.
            self.timeout_s += ctx.cfg.flight.goto_timeout_s * len(legs)
            self.depart = ctx.spawn(self._fly(legs), name="abort.depart")
        else:
            await self._command()
        return None

    async def _fly(self, legs: list[Waypoint]) -> None:
        for w in legs:
            await self.ctx.goto_ned(w.p_ned_m, w.yaw_deg)

    async def _command(self) -> None:
        if self.hold:
            await self.ctx.vehicle.hold()
        else:
            await self.ctx.vehicle.return_to_launch()
        self.ctx.own.note_mode_command()
        self.commanded = True

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        own = self.ctx.own
        if not self.commanded:
            if self.depart is not None and not self.depart.done():
                return None
            await self._command()  # after the departure legs (or their failure)
            return None
        if not own.in_air() or own.mode() is self.want:
            return SUCCESS
        return None

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        return SafeState.AUTOPILOT

    async def finish(self, result: PhaseResult) -> SafeState | Phase:
        own = self.ctx.own
        if not own.telemetry_fresh():
            return SafeState.AUTOPILOT
        if not own.in_air():
            return SafeState.LANDED
        if result.ok and own.mode() is self.want:
            return SafeState.HOLDING_CLEAR if self.hold else SafeState.RETURNING
        self.ctx.log.error("abort.return_not_confirmed", mode=own.mode().value)
        return SafeState.AUTOPILOT


async def abort_near_receiver(ctx: EbsContext, result: PhaseResult) -> SafeState | Phase:
    """The abort of every offboard phase near the receiver: fly the back-off if we still
    command the vehicle; otherwise close the slide, tell the receiver, and name who has it."""
    own = ctx.own
    flying_it = (
        own.telemetry_fresh()
        and result.outcome is not Outcome.DEACTIVATED
        and own.offboard_lost() is None
        and own.airborne_fault() is None
    )
    if flying_it:
        return AbortBackOff(ctx, result)  # it closes the slide and tells the receiver
    await ctx.cancel_tasks(keep_vision=True)
    job = ctx.job
    if job is not None:
        await ctx.desk.send(job.receiver_id, HandoffAbort(job.handoff_id, result.reason))
        ctx.log.info("handoff.aborted", receiver=job.receiver_id, reason=result.reason)
    await ctx.close_slide()
    if own.telemetry_fresh() and own.airborne_fault() is not None:
        return SafeState.LANDED
    # The autopilot took over (failsafe, pilot) or is out of reach: stop commanding.
    return SafeState.AUTOPILOT


class RestartedInAir(EbsPhase):
    """The application started with the vehicle already flying: it crashed or was restarted
    mid-sortie, and the autopilot flew meanwhile (PX4's offboard-loss failsafe lands it where
    it is, beside the receiver). Nothing of the sortie is known but the journal: close the
    slide, tell the journal's receiver the handoff is off, then go home round it
    (``AbortReturn``: departure legs, RTL confirmed airborne). The runner enters it through
    ``Runner.abort``: it is the abort of a sortie this process never flew."""

    name = "restarted_in_air"
    is_abort = True
    airborne = False

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        ctx = self.ctx
        own = ctx.own
        try:
            record = ctx.desk.journal.read()
        except JournalError as err:
            ctx.log.error("mission.journal.invalid", error=str(err))
            record = None
        ctx.log.warning(
            "mission.restarted_in_air",
            mode=own.mode().value,
            receiver=None if record is None else record.receiver_id,
            handoff_id=None if record is None else record.handoff_id,
        )
        await ctx.close_slide()
        if not own.telemetry_fresh():
            return SafeState.AUTOPILOT
        if not own.in_air():
            return SafeState.LANDED
        if record is None:
            return AbortReturn(ctx)
        ctx.link.resume(record.receiver_id, record.request_id)
        # Where the receiver is now (its status stream) beats where it asked from.
        status = await self._status_of(record.receiver_id)
        where = record.receiver_position if status is None else status.position
        await ctx.desk.send(record.receiver_id, HandoffAbort(record.handoff_id, result.reason))
        ctx.log.info(
            "handoff.aborted",
            receiver=record.receiver_id,
            reason=result.reason,
            receiver_from="status" if status is not None else "journal",
        )
        return AbortReturn(ctx, own.ned(where))

    async def _status_of(self, receiver_id: int) -> ReceiverStatus | None:
        ctx = self.ctx
        t0 = ctx.clock.now()
        while ctx.clock.now() - t0 < RESTART_STATUS_WAIT_S:
            await ctx.desk.poll(ctx.clock.now(), self.name)
            status = ctx.tracker.status_of(receiver_id)
            if status is not None:
                return status
            await ctx.clock.sleep(ctx.period_s)
        return None
