"""The EBS sortie's phases. Each is a small unit: entry, a step per control tick, an abort."""

from __future__ import annotations

import asyncio
import math
from dataclasses import replace
from typing import Any

from aerobridge.control.approach import (
    ApproachGeometry,
    Waypoint,
    backoff_point,
    bearing_deg,
    go_round_carrot,
    plan_approach,
    point_at,
    search_route,
    side_error_deg,
)
from aerobridge.flight.types import VelocityBody
from aerobridge.geometry import SIDE_AZIMUTH_DEG, Vec3, wrap_deg
from aerobridge.missions.ebs_context import EbsContext
from aerobridge.missions.outcomes import SUCCESS, Outcome, PhaseResult, SafeState, result_from_error
from aerobridge.missions.ports import (
    HandoffAbort,
    HandoffCommit,
    HandoffDone,
    HandoffPrepare,
    HandoffReady,
    HandoffReceived,
    SlideState,
)
from aerobridge.missions.runner import Phase


def _task_result(task: asyncio.Task[Any] | None) -> PhaseResult | None:
    """None while running; SUCCESS, or the outcome its I/O error means."""
    if task is None or not task.done():
        return None
    err = task.exception()
    return SUCCESS if err is None else result_from_error(err)


class EbsPhase(Phase):
    def __init__(self, ctx: EbsContext) -> None:
        self.ctx = ctx


class WaitRequest(EbsPhase):
    name = "wait_request"

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.request_wait_s

    async def entry(self) -> PhaseResult | None:
        await self.ctx.refresh_magazine()
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        if self.ctx.queue:
            self.ctx.job = self.ctx.queue.popleft()
            return SUCCESS
        return None

    async def abort(self, result: PhaseResult) -> SafeState:
        return SafeState.LANDED


class Takeoff(EbsPhase):
    name = "takeoff"

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.takeoff_s
        self.task: asyncio.Task[Any] | None = None

    async def entry(self) -> PhaseResult | None:
        v, f = self.ctx.vehicle, self.ctx.cfg.flight
        await v.arm()
        self.task = self.ctx.spawn(v.takeoff(f.takeoff_altitude_m, self.timeout_s))
        self.ctx.deliveries_sortie = 0
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        return _task_result(self.task)

    async def abort(self, result: PhaseResult) -> SafeState:
        await self.ctx.cancel_tasks_except_vision()
        if not self.ctx.telemetry_fresh():
            return SafeState.AUTOPILOT
        if self.ctx.in_air():
            await self.ctx.vehicle.return_to_launch()
            return SafeState.RETURNING
        return SafeState.LANDED


class _Waypoints(EbsPhase):
    """Fly position-mode legs (GPS goto) one after the other."""

    def legs(self) -> list[Waypoint]:
        raise NotImplementedError

    async def entry(self) -> PhaseResult | None:
        legs = self.legs()
        self.ctx.log.info("approach.plan", phase=self.name, legs=[w.label for w in legs])
        self.task: asyncio.Task[Any] | None = self.ctx.spawn(self._fly(legs))
        return None

    tolerance_m: float | None = None  # None: the flight config's goto tolerance

    async def _fly(self, legs: list[Waypoint]) -> None:
        for w in legs:
            await self.ctx.goto_ned(w.p_ned_m, w.yaw_deg, self.tolerance_m)

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        return _task_result(self.task)

    async def abort(self, result: PhaseResult) -> SafeState:
        await self.ctx.cancel_tasks_except_vision()
        if self.ctx.job is not None:
            await self.ctx.send(
                self.ctx.job.receiver_id, HandoffAbort(self.ctx.job.handoff_id, result.reason)
            )
        if not self.ctx.telemetry_fresh():
            return SafeState.AUTOPILOT
        await self.ctx.vehicle.return_to_launch()
        return SafeState.RETURNING


def _approach_plan(ctx: EbsContext) -> list[Waypoint]:
    own = ctx.own_pose()  # GPS: the receiver's position is GPS too
    job = ctx.job
    assert own is not None and job is not None
    status = ctx.receiver_status(fresh_s=5.0)
    if status is not None:
        # Plan on the receiver's latest GPS fix and heading, not the one in its request.
        job.p_receiver_ned_m = ctx.ned(status.position)
        job.yaw_deg = status.yaw_deg
    return plan_approach(own.p_ned_m, job.p_receiver_ned_m, job.yaw_deg, _geom(ctx))


def _geom(ctx: EbsContext) -> ApproachGeometry:
    assert ctx.job is not None
    return replace(ctx.geometry, side=ctx.job.side)


class Transit(_Waypoints):
    """To the standoff point on the handoff side, above the handoff height (around the column)."""

    name = "transit"

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.transit_s

    def legs(self) -> list[Waypoint]:
        plan = _approach_plan(self.ctx)
        cut = next(i for i, w in enumerate(plan) if w.label == "standoff_high")
        self.ctx.plan = plan
        return plan[: cut + 1]


class Descend(_Waypoints):
    """Down to the handoff height, still at the standoff distance (the V of V-H)."""

    name = "descend"

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.descend_s
        # Arrive at the handoff height before closing in: vertical, then horizontal.
        self.tolerance_m = ctx.m.handoff.standoff_tolerance_m

    def legs(self) -> list[Waypoint]:
        return [w for w in self.ctx.plan if w.label == "standoff_low"]


class _Offboard(EbsPhase):
    requires_offboard = True

    async def abort(self, result: PhaseResult) -> SafeState:
        return await self.ctx.abort_handoff(result)


class Acquire(_Offboard):
    """In horizontally to the acquisition point, then search until the marker track is confirmed:
    a yaw sweep there, then an expanding pattern at a safe offset; a bounded number of rounds."""

    name = "acquire"

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.acquire_s

    async def entry(self) -> PhaseResult | None:
        await self.ctx.start_offboard()
        self.ctx.start_vision()
        self.attempt = 0
        self.targets = self._pattern(first=True)
        self.index = 0
        self.arrived_at: float | None = None
        return None

    def _pattern(self, first: bool) -> list[tuple[Vec3, float, float]]:
        """(point, yaw, dwell) list: the acquisition point, a yaw sweep there, then the grid."""
        ctx, job, s = self.ctx, self.ctx.job, self.ctx.m.search
        assert job is not None
        acquire = next(w for w in ctx.plan if w.label == "acquire")
        p_rec = job.p_receiver_ned_m
        side_az = wrap_deg(job.yaw_deg + SIDE_AZIMUTH_DEG[job.side])
        facing = wrap_deg(side_az + 180.0)
        out: list[tuple[Vec3, float, float]] = [(acquire.p_ned_m, facing, s.dwell_s)]
        for k in range(1, s.yaw_sweep_steps + 1):
            d = s.yaw_sweep_deg * k / max(1, s.yaw_sweep_steps)
            out += [
                (acquire.p_ned_m, facing + d, s.dwell_s),
                (acquire.p_ned_m, facing - d, s.dwell_s),
            ]
        clear = ctx.m.safety.keepout_radius_m + ctx.m.safety.keepout_margin_m
        route = search_route(
            p_rec,
            side_az,
            ctx.m.handoff.acquire_distance_m,
            float(acquire.p_ned_m[2]),
            s.pattern_step_m,
            s.pattern_radius_m,
            clear,
            s.sides,
        )
        # route[0] is the acquisition point itself, already looked at (with the sweep).
        out += [(q.p_ned_m, q.yaw_deg, s.dwell_s if q.look else 0.0) for q in route[1:]]
        if first:
            self.ctx.log.info("search.pattern", attempt=1, points=len(out))
        return out

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx = self.ctx
        est = ctx.estimate()
        if est is not None and est.confirmed and est.vision_age_s < ctx.m.safety.vision_stale_s:
            ctx.log.info("vision.acquired", poses=ctx.vision_accepted, attempt=self.attempt + 1)
            return SUCCESS
        if est is not None and est.vision_age_s < ctx.m.safety.vision_stale_s:
            # The marker is in view but the track is not confirmed yet: stop here rather than
            # coast past it (it may be at the edge of the image).
            await ctx.command(VelocityBody(), False)
            return None
        p, yaw, dwell = self.targets[self.index]
        err, yaw_err, _ = await ctx.track(p, yaw, dt_s, False, False)
        if err < ctx.m.approach_gains.waypoint_tolerance_m and abs(yaw_err) < 5.0:
            if self.arrived_at is None:
                self.arrived_at = now_s
            elif now_s - self.arrived_at >= dwell:
                self.index += 1
                self.arrived_at = None
                if self.index >= len(self.targets):
                    self.attempt += 1
                    if self.attempt >= ctx.m.search.max_attempts:
                        return PhaseResult(
                            Outcome.TIMEOUT,
                            f"marker lost: not found in {self.attempt} search rounds",
                        )
                    ctx.log.info(
                        "search.pattern", attempt=self.attempt + 1, points=len(self.targets)
                    )
                    self.index = 0
        return None


class Lock(_Offboard):
    """Fine CMP lock: go round at a safe radius if off-side, then hold the handoff pose until it
    has been within tolerance for the configured time."""

    name = "lock"

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.lock_s
        self.going_round = False

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx = self.ctx
        est = ctx.estimate()
        own = ctx.history.latest()
        job = ctx.job
        assert job is not None
        if est is None or own is None:
            return PhaseResult(Outcome.TIMEOUT, "marker lost before lock")
        off = side_error_deg(own.p_ned_m, est.p_ned_m, est.yaw_deg, job.side)
        threshold = ctx.m.ebs.go_round_threshold_deg
        h = ctx.m.handoff
        r_now = math.hypot(*(own.p_ned_m[0:2] - est.p_ned_m[0:2]))
        handoff_down = float(est.p_ned_m[2]) - h.vertical_separation_m
        search_down = handoff_down - h.search_extra_altitude_m
        if r_now > max(h.acquire_distance_m, ctx.m.ebs.go_round_radius_m) + 0.15:
            # Seen from afar (at the edge of the image): first straight in, at the search
            # height, to where the 45 deg camera has the receiver well in view.
            target = point_at(
                est.p_ned_m,
                bearing_deg(est.p_ned_m, own.p_ned_m),
                h.acquire_distance_m,
                search_down,
            )
            # A second-old estimate is good to centimetres (hovering receiver, dead-reckoned
            # own position), so this leg does not stop for stale vision: it is what brings the
            # receiver back into view. Lost for longer still aborts.
            if est.vision_age_s > ctx.m.safety.lock_lost_abort_s:
                return PhaseResult(Outcome.TIMEOUT, f"marker lost for {est.vision_age_s:.1f} s")
            _, _, decision = await ctx.track(
                target, bearing_deg(own.p_ned_m, est.p_ned_m), dt_s, False, True
            )
        elif abs(off) > threshold or (self.going_round and abs(off) > threshold / 3):
            if not self.going_round:
                ctx.log.info("lock.go_round", off_side_deg=round(off, 1))
                self.going_round = True
            # Round at the present height, kept between the handoff and search heights (the
            # receiver stays in view from the go-round radius anywhere in that band).
            down = min(handoff_down, max(search_down, float(own.p_ned_m[2])))
            carrot, _ = go_round_carrot(
                own.p_ned_m,
                est.p_ned_m,
                est.yaw_deg,
                job.side,
                ctx.m.ebs.go_round_radius_m,
                ctx.m.ebs.go_round_step_deg,
                down,
            )
            _, _, decision = await ctx.track(
                carrot, bearing_deg(own.p_ned_m, est.p_ned_m), dt_s, True, True
            )
        else:
            self.going_round = False
            state, decision = await ctx.hold_lock(now_s, dt_s)
            if state.held_s >= ctx.m.lock_hold_s:
                ctx.log.info(
                    "lock.acquired",
                    error_m=round(state.error_m, 4),
                    yaw_error_deg=round(state.yaw_error_deg, 2),
                )
                return SUCCESS
        if decision.abort_reason is not None:
            return PhaseResult(Outcome.TIMEOUT, decision.abort_reason)
        return None


class Handoff(_Offboard):
    """Two-phase commit with the receiver while holding the lock; dispense only with both slides
    open and the lock held; wait for the receiver's IR confirmation; close."""

    name = "handoff"

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.handoff_s
        self.state = "prepare"
        self.t_state = 0.0
        self.t_open = math.inf
        self.task: asyncio.Task[Any] | None = None
        self.slot = -1

    def _to(self, state: str) -> None:
        self.state = state
        self.t_state = self.ctx.clock.now()

    async def entry(self) -> PhaseResult | None:
        ctx = self.ctx
        assert ctx.job is not None
        await ctx.refresh_magazine()
        self.slot = next((i for i, full in enumerate(ctx.magazine) if full), -1)
        if self.slot < 0:
            return PhaseResult(Outcome.REJECTED, "payload fault: magazine empty")
        if ctx.payload.slide_state() is not SlideState.CLOSED:
            return PhaseResult(Outcome.REJECTED, "payload fault: EBS slide not closed")
        ctx.take_inbox()
        await ctx.send(ctx.job.receiver_id, HandoffPrepare(ctx.job.handoff_id))
        ctx.log.info("handoff.prepare", receiver=ctx.job.receiver_id, handoff_id=ctx.job.handoff_id)
        self._to("prepare")
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx, job, t = self.ctx, self.ctx.job, self.ctx.m.timeouts
        assert job is not None
        lock, decision = await ctx.hold_lock(now_s, dt_s)
        if decision.abort_reason is not None:
            return PhaseResult(Outcome.TIMEOUT, decision.abort_reason)
        if not ctx.link.peer_alive(job.receiver_id):
            return PhaseResult(Outcome.INTERRUPTED, "link lost: receiver not heard")
        for inbound in ctx.take_inbox():
            msg = inbound.message
            if isinstance(msg, HandoffAbort) and msg.handoff_id == job.handoff_id:
                return PhaseResult(Outcome.INTERRUPTED, f"receiver aborted: {msg.reason}")
            if (
                isinstance(msg, HandoffReady)
                and msg.handoff_id == job.handoff_id
                and self.state == "prepare"
            ):
                if not msg.ready:
                    return PhaseResult(Outcome.REJECTED, f"receiver not ready: {msg.reason}")
                ctx.log.info("handoff.ready", receiver=job.receiver_id)
                await ctx.send(
                    job.receiver_id, HandoffCommit(job.handoff_id, ctx.m.ebs.open_delay_s)
                )
                ctx.log.info("handoff.commit", open_in_s=ctx.m.ebs.open_delay_s)
                self.t_open = now_s + ctx.m.ebs.open_delay_s
                self._to("committed")
            if isinstance(msg, HandoffReceived) and msg.handoff_id == job.handoff_id:
                if self.state != "dispensed":
                    return PhaseResult(
                        Outcome.REJECTED, "receiver reported a battery before dispense"
                    )
                ctx.log.info("handoff.received", receiver=job.receiver_id)
                ctx.deliveries_sortie += 1
                ctx.deliveries_total += 1
                self.task = ctx.spawn(ctx.payload.close_slide(ctx.cfg.payload.slide_timeout_s))
                self._to("closing")
        if self.state == "prepare" and now_s - self.t_state > t.prepare_s:
            return PhaseResult(Outcome.TIMEOUT, "receiver did not answer PREPARE")
        if self.state == "committed" and now_s >= self.t_open:
            ctx.log.info("payload.slide.opening")
            self.task = ctx.spawn(ctx.payload.open_slide(ctx.cfg.payload.slide_timeout_s))
            self._to("opening")
        elif self.state == "opening":
            done = _task_result(self.task)
            if done is not None and not done.ok:
                return done
            status = ctx.receiver_status()
            if (
                done is not None
                and status is not None
                and status.slide is SlideState.OPEN
                and lock.held_s >= ctx.m.lock_hold_s
            ):
                ctx.log.info(
                    "payload.dispense.start", slot=self.slot, error_m=round(lock.error_m, 4)
                )
                self.task = ctx.spawn(
                    ctx.payload.dispense(self.slot, ctx.cfg.payload.dispense_timeout_s)
                )
                self._to("dispensing")
        elif self.state == "dispensing":
            done = _task_result(self.task)
            if done is not None:
                if not done.ok:
                    return done
                ctx.log.info("payload.dispense.done", slot=self.slot)
                self._to("dispensed")
        elif self.state == "dispensed" and now_s - self.t_state > t.received_s:
            return PhaseResult(Outcome.TIMEOUT, "no IR confirmation from the receiver")
        elif self.state == "closing":
            done = _task_result(self.task)
            if done is not None:
                if not done.ok:
                    return done
                ctx.log.info("payload.slide.closed")
                return SUCCESS
        return None


class BackOff(_Offboard):
    """Up and radially away from the receiver, then out of offboard into HOLD."""

    name = "back_off"

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.backoff_s

    async def entry(self) -> PhaseResult | None:
        ctx = self.ctx
        own, est, job = ctx.history.latest(), ctx.estimate(), ctx.job
        assert own is not None and job is not None
        p_rec = est.p_ned_m if est is not None else job.p_receiver_ned_m
        self.target = backoff_point(
            own.p_ned_m, p_rec, ctx.m.ebs.backoff_up_m, ctx.m.ebs.backoff_out_m
        )
        self.yaw = own.yaw_deg
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx = self.ctx
        err, _, _ = await ctx.track(self.target, self.yaw, dt_s, False, False)
        if err > 3 * ctx.m.approach_gains.waypoint_tolerance_m:
            return None
        await ctx.vehicle.stop_offboard()
        job = ctx.job
        assert job is not None
        await ctx.send(job.receiver_id, HandoffDone(job.handoff_id))
        ctx.log.info("handoff.done", receiver=job.receiver_id, deliveries=ctx.deliveries_sortie)
        ctx.stop_vision()
        ctx.job = None
        return SUCCESS

    async def abort(self, result: PhaseResult) -> SafeState:
        await self.ctx.cancel_tasks_except_vision()
        if not self.ctx.telemetry_fresh() or self.ctx.offboard_lost() is not None:
            return SafeState.AUTOPILOT
        await self.ctx.vehicle.stop_offboard()
        return await self.ctx.after_abort()


class Return(EbsPhase):
    """Return to launch and wait until landed."""

    name = "return"

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.return_s

    async def entry(self) -> PhaseResult | None:
        await self.ctx.vehicle.return_to_launch()
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        return None if self.ctx.in_air() else SUCCESS

    async def abort(self, result: PhaseResult) -> SafeState:
        return SafeState.AUTOPILOT if not self.ctx.telemetry_fresh() else SafeState.RETURNING
