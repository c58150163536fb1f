"""The handoff and the back-off after it.

``Handoff``: the two-phase commit with the receiver while holding the lock (PREPARE -> READY ->
COMMIT with an open time), both slides open, dispense only with both slides open, the lock held
and the dispense gate open (the slide ends steady inside the mouth's limits, as the camera sees
them: ``ebs_dispense``), stop the push if the gate breaks before the battery has left its slot,
wait for the receiver's IR confirmation, close. Its stages are ``HandoffStage``.
``BackOff``: up and radially away from the receiver, then out of offboard into HOLD.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import math
from typing import Any

from aerobridge.control.approach import backoff_point
from aerobridge.link.messages import AbortReason
from aerobridge.missions.ebs_aborts import AbortReturn, abort_near_receiver
from aerobridge.missions.ebs_base import (
    OFFBOARD_MODES,
    EbsPhase,
    receiver_gps_ned_m,
    task_result,
)
from aerobridge.missions.ebs_context import EbsContext
from aerobridge.missions.ebs_dispense import DispenseGate
from aerobridge.missions.outcomes import SUCCESS, Outcome, PhaseResult, SafeState
from aerobridge.missions.ports import (
    HandoffAbort,
    HandoffCommit,
    HandoffDone,
    HandoffPrepare,
    HandoffReady,
    HandoffReceived,
    Reason,
    SlideState,
)
from aerobridge.missions.runner import Phase


class HandoffStage(str, enum.Enum):
    PREPARE = "prepare"  # PREPARE sent, waiting for READY
    COMMITTED = "committed"  # COMMIT sent, waiting for the open time
    OPENING = "opening"  # our slide opening; waiting for both open and the lock held
    DISPENSING = "dispensing"
    DISPENSED = "dispensed"  # waiting for the receiver's IR confirmation
    CLOSING = "closing"


class Handoff(EbsPhase):
    name = "handoff"
    serves_receiver = True
    requires_offboard = True
    expected_modes = OFFBOARD_MODES

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.handoff_s
        self.stage = HandoffStage.PREPARE
        self.t_stage = 0.0
        self.t_open = math.inf
        self.task: asyncio.Task[Any] | None = None
        self.opening: asyncio.Task[Any] | None = None  # the slide's; stays done after a stop
        self.slot = -1
        self.gate: DispenseGate | None = None
        self.gate_reason = ""
        self.gate_stops = 0
        self.prepares = 0
        self.t_prepare_again = math.inf  # after a "not ready": when to ask again

    def _to(self, stage: HandoffStage) -> None:
        self.stage = stage
        self.t_stage = self.ctx.clock.now()

    async def entry(self) -> PhaseResult | None:
        ctx, job = self.ctx, self.ctx.job
        assert job is not None
        await ctx.desk.refresh_magazine(ctx.payload)
        self.slot = next((i for i, full in enumerate(ctx.desk.magazine) if full), -1)
        if self.slot < 0:
            return PhaseResult(
                Outcome.REJECTED, Reason("payload fault: magazine empty", AbortReason.PAYLOAD_FAULT)
            )
        if ctx.payload.slide_state() is not SlideState.CLOSED:
            return PhaseResult(
                Outcome.REJECTED,
                Reason("payload fault: EBS slide not closed", AbortReason.SLIDE_FAULT),
            )
        self.gate = DispenseGate(ctx.cfg, ctx.tracker, job.side)
        ctx.desk.take_inbox()
        await self._prepare()
        return None

    async def _prepare(self) -> None:
        ctx, job = self.ctx, self.ctx.job
        assert job is not None
        self.prepares += 1
        self.t_prepare_again = math.inf
        await ctx.desk.send(job.receiver_id, HandoffPrepare(job.handoff_id))
        ctx.log.info(
            "handoff.prepare",
            receiver=job.receiver_id,
            handoff_id=job.handoff_id,
            attempt=self.prepares,
        )
        self._to(HandoffStage.PREPARE)

    async def _messages(self, now_s: float) -> PhaseResult | None:
        ctx, job = self.ctx, self.ctx.job
        assert job is not None
        for inbound in ctx.desk.take_inbox():
            msg = inbound.message
            if isinstance(msg, HandoffAbort) and msg.handoff_id == job.handoff_id:
                # The receiver's own code goes back with our abort (it knows why it stopped).
                return PhaseResult(
                    Outcome.INTERRUPTED, Reason(f"receiver aborted: {msg.reason}", msg.code)
                )
            if (
                isinstance(msg, HandoffReady)
                and msg.handoff_id == job.handoff_id
                and self.stage is HandoffStage.PREPARE
            ):
                if not msg.ready:
                    if self.prepares >= ctx.m.ebs.prepare_attempts:
                        return PhaseResult(
                            Outcome.REJECTED,
                            Reason(f"receiver not ready: {msg.reason}", AbortReason.NOT_READY),
                        )
                    # A hovering receiver on PX4 SIH is "not steady" 40 % of the time (its
                    # EKF's velocity 0.3 m/s median): ask again while the lock holds.
                    ctx.log.info("handoff.not_ready", reason=msg.reason, attempt=self.prepares)
                    self.t_prepare_again = now_s + ctx.m.ebs.prepare_retry_s
                    continue
                ctx.log.info("handoff.ready", receiver=job.receiver_id)
                open_in = ctx.m.ebs.open_delay_s
                await ctx.desk.send(job.receiver_id, HandoffCommit(job.handoff_id, open_in))
                ctx.log.info("handoff.commit", open_in_s=open_in)
                self.t_open = now_s + open_in
                self._to(HandoffStage.COMMITTED)
            if isinstance(msg, HandoffReceived) and msg.handoff_id == job.handoff_id:
                if self.stage is not HandoffStage.DISPENSED:
                    return PhaseResult(
                        Outcome.REJECTED, "receiver reported a battery before dispense"
                    )
                ctx.log.info("handoff.received", receiver=job.receiver_id)
                ctx.desk.deliveries_sortie += 1
                ctx.desk.deliveries_total += 1
                self.task = ctx.spawn(ctx.payload.close_slide(ctx.cfg.payload.slide_timeout_s))
                self._to(HandoffStage.CLOSING)
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx, job, t = self.ctx, self.ctx.job, self.ctx.m.timeouts
        assert job is not None
        lock, decision = await ctx.setpoints.hold_lock(now_s, dt_s)
        if decision.abort_reason is not None:
            return PhaseResult(Outcome.TIMEOUT, decision.abort_reason)
        if not ctx.link.peer_alive(job.receiver_id):
            return PhaseResult(
                Outcome.INTERRUPTED,
                Reason("link lost: receiver not heard", AbortReason.PEER_LOST),
            )
        said = await self._messages(now_s)
        if said is not None:
            return said
        stage = self.stage
        if stage is HandoffStage.PREPARE:
            if now_s >= self.t_prepare_again:
                await self._prepare()
            elif self.t_prepare_again == math.inf and now_s - self.t_stage > t.prepare_s:
                return PhaseResult(Outcome.TIMEOUT, "receiver did not answer PREPARE")
        if stage is HandoffStage.COMMITTED and now_s >= self.t_open:
            ctx.log.info("payload.slide.opening")
            self.opening = ctx.spawn(ctx.payload.open_slide(ctx.cfg.payload.slide_timeout_s))
            self._to(HandoffStage.OPENING)
        elif stage is HandoffStage.OPENING:
            done = task_result(self.opening)
            if done is not None and not done.ok:
                return done
            status = ctx.tracker.status_of(job.receiver_id)
            if (
                done is not None
                and status is not None
                and status.slide is SlideState.OPEN
                and lock.held_s >= ctx.m.lock_hold_s
                and self._gate_open(now_s)
            ):
                ctx.log.info(
                    "payload.dispense.start", slot=self.slot, error_m=round(lock.error_m, 4)
                )
                self.task = ctx.spawn(
                    ctx.payload.dispense(self.slot, ctx.cfg.payload.dispense_timeout_s)
                )
                self._to(HandoffStage.DISPENSING)
        elif stage is HandoffStage.DISPENSING:
            done = task_result(self.task)
            if done is None:
                return await self._watch_push(now_s)
            if not done.ok:
                return done
            ctx.log.info("payload.dispense.done", slot=self.slot)
            self._to(HandoffStage.DISPENSED)
        elif stage is HandoffStage.DISPENSED and now_s - self.t_stage > t.received_s:
            return PhaseResult(
                Outcome.TIMEOUT,
                Reason("no IR confirmation from the receiver", AbortReason.BATTERY_NOT_RECEIVED),
            )
        elif stage is HandoffStage.CLOSING:
            done = task_result(self.task)
            if done is not None:
                if not done.ok:
                    return done
                ctx.log.info("payload.slide.closed")
                return SUCCESS
        return None

    def _gate_open(self, now_s: float) -> bool:
        assert self.gate is not None
        verdict = self.gate.start(now_s)
        if verdict.ok:
            self.ctx.log.info(
                "handoff.gate.open",
                reason=verdict.reason,
                junction=None if verdict.junction is None else verdict.junction.as_dict(),
                speed_m_s=None if verdict.speed_m_s is None else round(verdict.speed_m_s, 4),
            )
            self.gate_reason = ""
        elif verdict.reason.split(" ")[0] != self.gate_reason.split(" ")[0]:
            # Once per kind of reason, not every tick.
            self.ctx.log.info("handoff.gate.waiting", reason=verdict.reason)
            self.gate_reason = verdict.reason
        return verdict.ok

    async def _watch_push(self, now_s: float) -> PhaseResult | None:
        """The pusher is running: stop it (the battery stays in its slot) if the gate breaks."""
        assert self.gate is not None and self.task is not None
        breach = self.gate.breach(now_s)
        if breach is None:
            return None
        self.task.cancel()  # the payload client sends ABORT_DISPENSE
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await self.task
        self.gate_stops += 1
        self.ctx.log.warning(
            "payload.dispense.stopped", slot=self.slot, reason=breach, stops=self.gate_stops
        )
        if self.gate_stops > self.ctx.m.dispense_gate.max_stops:
            return PhaseResult(Outcome.TIMEOUT, f"dispense gate broke {self.gate_stops} times")
        await self.ctx.desk.refresh_magazine(self.ctx.payload)
        if not self.ctx.desk.magazine[self.slot]:
            # Too late: the battery had left. Wait for the receiver's word as after a dispense.
            self._to(HandoffStage.DISPENSED)
            return None
        self._to(HandoffStage.OPENING)
        return None

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        return await abort_near_receiver(self.ctx, result)


class BackOff(EbsPhase):
    """Up and radially away from the receiver, then out of offboard into HOLD."""

    name = "back_off"
    requires_offboard = True
    expected_modes = OFFBOARD_MODES

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.backoff_s

    async def entry(self) -> PhaseResult | None:
        ctx = self.ctx
        own, est, job = ctx.own.pose(), ctx.tracker.estimate(), ctx.job
        assert own is not None and job is not None
        p_rec = est.p_ned_m if est is not None else job.p_receiver_ned_m
        self.target = backoff_point(
            own.p_ned_m, p_rec, ctx.m.ebs.backoff_up_m, ctx.m.ebs.backoff_out_m
        )
        self.yaw = own.yaw_deg
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx = self.ctx
        step = await ctx.setpoints.track(self.target, self.yaw, dt_s, False, False)
        if step.error_m > 3 * ctx.m.approach_gains.waypoint_tolerance_m:
            return None
        await ctx.stop_offboard()
        job = ctx.job
        assert job is not None
        await ctx.desk.send(job.receiver_id, HandoffDone(job.handoff_id))
        ctx.log.info(
            "handoff.done", receiver=job.receiver_id, deliveries=ctx.desk.deliveries_sortie
        )
        ctx.tracker.stop_vision()
        p_rec = receiver_gps_ned_m(ctx)  # the way home is flown on GPS
        assert p_rec is not None
        ctx.desk.finish_job(p_rec)
        return SUCCESS

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        ctx = self.ctx
        await ctx.cancel_tasks(keep_vision=True)
        if not ctx.own.telemetry_fresh() or ctx.own.offboard_lost() is not None:
            return SafeState.AUTOPILOT
        await ctx.stop_offboard()
        return AbortReturn(ctx)
