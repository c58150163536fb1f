"""The EBS sortie's flying phases: wait, take off, transit, return.

Each phase is a small unit: entry, a step per control tick, an abort (``ebs_base``). The close
range phases live in ``ebs_search`` (acquire), ``ebs_lock`` and ``ebs_handoff``; the aborts that
fly in ``ebs_aborts``.
"""

from __future__ import annotations

import asyncio
from dataclasses import replace
from typing import Any

from aerobridge.control.approach import ApproachGeometry, Waypoint, plan_approach
from aerobridge.flight.types import FlightMode
from aerobridge.missions.ebs_aborts import AbortReturn
from aerobridge.missions.ebs_base import POSITION_MODES, EbsPhase, departure_legs, task_result
from aerobridge.missions.ebs_context import EbsContext
from aerobridge.missions.outcomes import SUCCESS, Outcome, PhaseResult, SafeState
from aerobridge.missions.ports import HandoffAbort
from aerobridge.missions.runner import Phase


class WaitRequest(EbsPhase):
    name = "wait_request"
    airborne = False

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.request_wait_s
        # Between sorties in the air (a queued receiver) the vehicle flies; on the ground not.
        self.airborne = ctx.own.in_air()

    async def entry(self) -> PhaseResult | None:
        if not self.airborne:
            self.ctx.desk.journal.end()  # on the ground: no receiver to leave safely any more
        await self.ctx.desk.refresh_magazine(self.ctx.payload)
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        return SUCCESS if self.ctx.desk.next_job() else None

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        return SafeState.LANDED


class Takeoff(EbsPhase):
    name = "takeoff"
    serves_receiver = True
    needs_receiver = True
    airborne = False  # not yet: checked once the takeoff has completed

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.takeoff_s
        self.task: asyncio.Task[Any] | None = None

    async def entry(self) -> PhaseResult | None:
        v, f = self.ctx.vehicle, self.ctx.cfg.flight
        await v.arm()
        self.ctx.own.note_mode_command()
        self.task = self.ctx.spawn(v.takeoff(f.takeoff_altitude_m, self.timeout_s))
        self.ctx.desk.deliveries_sortie = 0
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        return task_result(self.task)

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        await self.ctx.cancel_tasks(keep_vision=True)
        if not self.ctx.own.telemetry_fresh():
            return SafeState.AUTOPILOT
        if self.ctx.own.in_air():
            return AbortReturn(self.ctx)
        return SafeState.LANDED


class _Waypoints(EbsPhase):
    """Fly position-mode legs (GPS goto) one after the other."""

    expected_modes = POSITION_MODES
    tolerance_m: float | None = None  # None: the flight config's goto tolerance

    def legs(self) -> list[Waypoint]:
        raise NotImplementedError

    async def entry(self) -> PhaseResult | None:
        legs = self.legs()
        self.ctx.log.info("approach.plan", phase=self.name, legs=[w.label for w in legs])
        self.task: asyncio.Task[Any] | None = self.ctx.spawn(self._fly(legs))
        return None

    async def _fly(self, legs: list[Waypoint]) -> None:
        for w in legs:
            await self.ctx.goto_ned(w.p_ned_m, w.yaw_deg, self.tolerance_m)

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        done = task_result(self.task)
        mode = self.ctx.own.mode()
        if done is not None and not done.ok and mode not in POSITION_MODES:
            # The goto ended because the autopilot changed mode (failsafe, pilot): say that.
            return PhaseResult(Outcome.DEACTIVATED, f"unexpected flight mode {mode.value}")
        return done

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        ctx = self.ctx
        await ctx.cancel_tasks(keep_vision=True)
        job = ctx.job
        if job is not None:
            await ctx.desk.send(job.receiver_id, HandoffAbort(job.handoff_id, result.reason))
        if not ctx.own.telemetry_fresh() or result.outcome is Outcome.DEACTIVATED:
            return SafeState.AUTOPILOT  # a failsafe or the pilot has it: do not fight them
        if ctx.own.airborne_fault() is not None:
            return SafeState.LANDED
        return AbortReturn(ctx)


def geometry_for_job(ctx: EbsContext) -> ApproachGeometry:
    """The approach for this job: the column inflated by the GPS uncertainty, the standoff
    outside it."""
    job = ctx.job
    assert job is not None
    inflated = job.uncertainty.radius_m + ctx.search_clearance_m()
    geom = replace(ctx.geometry, side=job.side)
    return geom.with_standoff(ctx.standoff_distance_m(job), inflated)


class Transit(_Waypoints):
    """To the standoff point on the handoff side at the look height, round the column inflated
    by both drones' GPS uncertainty (height changes on vertical legs only)."""

    name = "transit"
    serves_receiver = True
    needs_receiver = True

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.transit_s

    def legs(self) -> list[Waypoint]:
        ctx, job = self.ctx, self.ctx.job
        own = ctx.own.gps_pose()  # GPS: the receiver's position is GPS too
        assert own is not None and job is not None
        status = ctx.tracker.status_of(job.receiver_id, fresh_s=5.0)
        if status is not None:
            # Plan on the receiver's latest GPS fix and heading, not the one in its request.
            job.p_receiver_ned_m = ctx.own.ned(status.position)
            job.yaw_deg = status.yaw_deg
        ctx.plan = plan_approach(
            own.p_ned_m, job.p_receiver_ned_m, job.yaw_deg, geometry_for_job(ctx)
        )
        return ctx.plan


class Return(_Waypoints):
    """Round the last receiver's column if the way home crosses it, then return to launch and
    wait until landed."""

    name = "return"
    airborne = False  # it ends on the ground
    expected_modes = frozenset(
        {FlightMode.RETURN_TO_LAUNCH, FlightMode.LAND, FlightMode.HOLD, FlightMode.READY}
    )

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.return_s
        self.rtl_sent = False

    def legs(self) -> list[Waypoint]:
        return departure_legs(self.ctx)

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        if not self.rtl_sent:
            done = await super().step(now_s, dt_s)
            if done is None or not done.ok:
                return done
            await self.ctx.vehicle.return_to_launch()
            self.ctx.own.note_mode_command()
            self.rtl_sent = True
            return None
        return None if self.ctx.own.in_air() else SUCCESS

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        own = self.ctx.own
        if not own.telemetry_fresh():
            return SafeState.AUTOPILOT
        if not own.in_air():
            return SafeState.LANDED
        return (
            SafeState.RETURNING
            if own.mode() is FlightMode.RETURN_TO_LAUNCH
            else SafeState.AUTOPILOT
        )
