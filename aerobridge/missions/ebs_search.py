"""The coarse search: from the standoff, look; while the board is not in view rule out what
the look saw and fly to the next look (``aerobridge.control.search``)."""

from __future__ import annotations

import asyncio

import numpy as np

from aerobridge.control.approach import bearing_deg
from aerobridge.control.search import Candidates, Look, SearchSpec, next_look
from aerobridge.geometry import Vec3
from aerobridge.missions.ebs_aborts import abort_near_receiver
from aerobridge.missions.ebs_base import OFFBOARD_MODES, EbsPhase
from aerobridge.missions.ebs_context import EbsContext
from aerobridge.missions.ebs_setpoints import KeepoutOverride
from aerobridge.missions.outcomes import SUCCESS, Outcome, PhaseResult, SafeState
from aerobridge.missions.runner import Phase
from aerobridge.missions.simclock import compute_off_loop


class Acquire(EbsPhase):
    """The coarse search (``aerobridge.control.search``), from the standoff: look, and while the
    board is not in view rule out what the look saw and fly to the next look, never nearer than
    the keep-out clearance to any place the receiver may still be. Ends when the marker track
    is confirmed, or in ``search exhausted`` (a timeout: back off and return)."""

    name = "acquire"
    serves_receiver = True
    needs_receiver = True
    requires_offboard = True
    expected_modes = OFFBOARD_MODES

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.acquire_s

    async def entry(self) -> PhaseResult | None:
        ctx, s, job = self.ctx, self.ctx.m.search, self.ctx.job
        assert job is not None
        await ctx.start_offboard()
        ctx.tracker.start_vision(job.handoff_id)
        self.candidates = Candidates(job.uncertainty, s.grid_step_m)
        g = ctx.m.approach_gains
        self.spec = SearchSpec(
            clearance_m=ctx.search_clearance_m(),
            heights_above_m=(s.look_height_m,),
            ring_step_m=s.ring_step_m,
            azimuth_step_deg=s.azimuth_step_deg,
            yaw_offsets_deg=tuple(s.yaw_offsets_deg),
            speed_m_s=min(g.max_horizontal_speed_m_s, s.speed_m_s),
            yaw_rate_deg_s=g.max_yaw_rate_deg_s,
            dwell_s=s.dwell_s,
            grid_step_m=s.grid_step_m,
        )
        own = ctx.own.gps_pose()
        assert own is not None
        # The first look is from where the transit left us (the standoff), facing the receiver.
        self.look: Look | None = Look(
            own.p_ned_m, bearing_deg(own.p_ned_m, job.p_receiver_ned_m), 0.0, 0.0
        )
        self.planning: asyncio.Task[Look | None] | None = None
        self.dwell_from: float | None = None
        self.frames_at_dwell = 0
        self.looks = 0
        self.t_start = ctx.clock.now()
        ctx.log.info(
            "search.started",
            radius_m=round(job.uncertainty.radius_m, 2),
            clearance_m=round(self.spec.clearance_m, 2),
            standoff_m=round(ctx.standoff_distance_m(job), 2),
            range_m=round(ctx.footprint.range_m, 2),
        )
        return None

    def _keepout(self, p_ned_m: Vec3) -> KeepoutOverride | None:
        """For the safety monitor: the column round the nearest place the receiver may be."""
        job = self.ctx.job
        assert job is not None
        nearest = self.candidates.nearest(job.p_receiver_ned_m, p_ned_m)
        if nearest is None:
            return None
        centre, _ = nearest
        radius = self.spec.clearance_m + self.candidates.half_diagonal_m
        return KeepoutOverride(centre, radius, self.spec.speed_m_s)

    def _exhausted(self) -> PhaseResult:
        ruled = 100.0 * (1.0 - self.candidates.remaining)
        return PhaseResult(
            Outcome.TIMEOUT,
            f"search exhausted: receiver not found ({ruled:.0f} % of its GPS uncertainty "
            f"ruled out in {self.looks} looks)",
        )

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx, s, job = self.ctx, self.ctx.m.search, self.ctx.job
        assert job is not None
        est = ctx.tracker.estimate()
        own = ctx.own.pose()
        assert own is not None
        fresh = est is not None and est.vision_age_s < ctx.m.safety.vision_stale_s
        if est is not None and est.confirmed and fresh:
            ctx.log.info(
                "vision.acquired",
                poses=ctx.tracker.vision_accepted,
                looks=self.looks + 1,
                range_m=round(float(np.linalg.norm(est.p_ned_m - own.p_ned_m)), 2),
                t_s=round(now_s - self.t_start, 2),
            )
            ctx.tracker.fly_on_vision()
            return SUCCESS
        keepout = self._keepout(own.p_ned_m)
        if fresh or self.planning is not None:
            # The board is in view but not confirmed (it may be at the image's edge), or the
            # next look is being planned: stop here.
            await ctx.setpoints.stop(False, keepout)
            if self.planning is None or not self.planning.done():
                return None
            self.look, self.planning = self.planning.result(), None
            if self.look is None:
                return self._exhausted()
        look = self.look
        assert look is not None
        step = await ctx.setpoints.track(
            look.p_ned_m, look.yaw_deg, dt_s, False, False, keepout=keepout
        )
        if (
            step.error_m >= ctx.m.approach_gains.waypoint_tolerance_m
            or abs(step.yaw_error_deg) >= 5.0
        ):
            self.dwell_from = None
            return None
        if self.dwell_from is None:
            self.dwell_from, self.frames_at_dwell = now_s, ctx.poses.usable_frames()
            return None
        if now_s - self.dwell_from < s.dwell_s:
            return None
        frames = ctx.poses.usable_frames() - self.frames_at_dwell
        self.looks += 1
        if frames >= s.min_frames_per_look:
            removed = self.candidates.rule_out(
                ctx.footprint, job.p_receiver_ned_m, own.p_ned_m, own.yaw_deg
            )
            ctx.log.info(
                "search.look",
                look=self.looks,
                ruled_out=round(removed, 3),
                remaining=round(self.candidates.remaining, 3),
            )
        else:
            # A blind camera proves nothing: keep every candidate (and the keep-out) as it was.
            ctx.log.warning("search.look_blind", look=self.looks, frames=frames)
        if self.looks >= s.max_looks or now_s - self.t_start > s.budget_s:
            return self._exhausted()
        self.dwell_from = None
        self.planning = ctx.spawn(
            compute_off_loop(
                ctx.clock,
                next_look,
                self.candidates,
                ctx.footprint,
                self.spec,
                job.p_receiver_ned_m.copy(),
                own.p_ned_m.copy(),
                own.yaw_deg,
            ),
            name="search.plan",
        )
        return None

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        return await abort_near_receiver(self.ctx, result)
