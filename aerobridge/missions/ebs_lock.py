"""The fine CMP lock: in along the line of sight, round to the handoff side if needed, then
hold the handoff pose until it has been within tolerance for the configured time."""

from __future__ import annotations

import math

from aerobridge.control.approach import (
    bearing_deg,
    glide_carrot,
    go_round_carrot,
    lookout_point,
    side_error_deg,
)
from aerobridge.missions.ebs_aborts import abort_near_receiver
from aerobridge.missions.ebs_base import OFFBOARD_MODES, EbsPhase
from aerobridge.missions.ebs_context import EbsContext
from aerobridge.missions.ebs_setpoints import KeepoutOverride
from aerobridge.missions.ebs_tracker import BLIND_DRIFT_MAX_M
from aerobridge.missions.outcomes import SUCCESS, Outcome, PhaseResult, SafeState
from aerobridge.missions.runner import Phase

# Inside this of the receiver's axis the glide in stops for stale vision.
GLIDE_BLIND_RADIUS_M = 1.5
# The re-acquire's lookout: outside the blind column at its widest by this much (the EBS at
# 1 m/s stops in about 0.5 m through PX4's velocity lag and its own EKF's).
LOOKOUT_STOP_MARGIN_M = 0.5


class Lock(EbsPhase):
    """Fine CMP lock: go round at a safe radius if off-side, then hold the handoff pose until it
    has been within tolerance for the configured time."""

    name = "lock"
    serves_receiver = True
    needs_receiver = True
    requires_offboard = True
    expected_modes = OFFBOARD_MODES

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.lock_s
        self.going_round = False

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx = self.ctx
        est = ctx.tracker.estimate()
        own = ctx.own.pose()
        job = ctx.job
        assert job is not None
        if est is None or own is None:
            return PhaseResult(Outcome.LOST, "marker lost before lock")
        if est.vision_age_s > ctx.m.safety.lock_lost_abort_s:
            # Out of view (the receiver drifted, a go-round lost it, an occlusion): the runner
            # re-acquires from further out, within the service's retry budget.
            return PhaseResult(Outcome.LOST, f"marker lost for {est.vision_age_s:.1f} s")
        off = side_error_deg(own.p_ned_m, est.p_ned_m, est.yaw_deg, job.side)
        threshold = ctx.m.ebs.go_round_threshold_deg
        h = ctx.m.handoff
        r_now = math.hypot(*(own.p_ned_m[0:2] - est.p_ned_m[0:2]))
        handoff_down = float(est.p_ned_m[2]) - h.vertical_separation_m
        glide_r = max(h.glide_end_distance_m, ctx.m.ebs.go_round_radius_m)
        # Along the camera's line of sight (mount pitch), so the board stays in view.
        slope = math.tan(math.radians(ctx.cfg.camera.mount.pitch_down_deg))
        glide_down = min(handoff_down, float(est.p_ned_m[2]) - glide_r * slope)
        if r_now > glide_r + 0.15:
            # Seen from afar: in along the camera's line of sight (the board stays mid-image).
            target = glide_carrot(
                own.p_ned_m,
                est.p_ned_m,
                glide_r,
                ctx.cfg.camera.mount.pitch_down_deg,
                handoff_down,
            )
            # A second-old estimate is good to centimetres (hovering receiver, dead-reckoned
            # own position), so from afar this leg does not stop for stale vision: it is what
            # brings the receiver back into view. Close in it does (the envelope's retreat): a
            # glide that went on blind at 0.4 m/s from 0.7 m out crossed 3 cm from the
            # receiver's axis, 1.7 m above it (fault suite, link_blip_lock). Lost for longer:
            # re-acquire (above).
            vision_required = r_now <= GLIDE_BLIND_RADIUS_M
            decision = (
                await ctx.setpoints.track(
                    target, bearing_deg(own.p_ned_m, est.p_ned_m), dt_s, vision_required, True
                )
            ).decision
        elif abs(off) > threshold or (self.going_round and abs(off) > threshold / 3):
            if not self.going_round:
                ctx.log.info("lock.go_round", off_side_deg=round(off, 1))
                self.going_round = True
            # Round at the present height, kept between the handoff and glide-end heights (the
            # receiver stays in view from the go-round radius anywhere in that band).
            down = min(handoff_down, max(glide_down, float(own.p_ned_m[2])))
            carrot, _ = go_round_carrot(
                own.p_ned_m,
                est.p_ned_m,
                est.yaw_deg,
                job.side,
                ctx.m.ebs.go_round_radius_m,
                ctx.m.ebs.go_round_step_deg,
                down,
            )
            # Round the arc no faster than the yaw can keep the camera on the board (half the
            # lock's yaw-rate limit, at the arc's radius).
            tangential = 0.5 * r_now * math.radians(ctx.m.lock_gains.max_yaw_rate_deg_s)
            if r_now < ctx.m.ebs.go_round_radius_m - 0.1:
                # Still inside the arc: out to it at the glide's pace first. At the tangential
                # cap alone (0.13 m/s at 0.5 m) a receiver wandering at 0.2 m/s came in under
                # the EBS as it turned (fault suite, link_loss_transit: 0.02 m from its axis).
                tangential = max(tangential, ctx.m.ebs.glide_speed_m_s)
            decision = (
                await ctx.setpoints.track(
                    carrot,
                    bearing_deg(own.p_ned_m, est.p_ned_m),
                    dt_s,
                    True,
                    True,
                    max_speed_m_s=max(0.1, tangential),
                )
            ).decision
        else:
            self.going_round = False
            state, decision = await ctx.setpoints.hold_lock(now_s, dt_s)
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

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        return await abort_near_receiver(self.ctx, result)


class Reacquire(EbsPhase):
    """The marker went out of view in the lock: back out from the receiver's last seen position
    along the line to the EBS (never in: blind, nothing but the column keeps us off it) to the
    lookout radius on the camera's slope, facing it, until the track is confirmed again; the
    lock then glides in afresh. The column round the last seen position is kept, widened by how
    far a hovering receiver may have drifted meanwhile."""

    name = "reacquire"
    serves_receiver = True
    needs_receiver = True
    requires_offboard = True
    expected_modes = OFFBOARD_MODES

    def __init__(self, ctx: EbsContext) -> None:
        super().__init__(ctx)
        self.timeout_s = ctx.m.timeouts.reacquire_s

    async def entry(self) -> PhaseResult | None:
        ctx = self.ctx
        # Blind: fly on GPS, the receiver put where it was last seen (``fly_blind_on_gps``).
        ctx.tracker.fly_blind_on_gps()
        seen = ctx.tracker.seen
        own = ctx.own.pose()
        if seen is None or own is None:
            return PhaseResult(Outcome.TIMEOUT, "no last position of the receiver to look from")
        self.last_seen = seen.value
        self.t_lost = seen.t_rx_s
        self.accepted_at_entry = ctx.tracker.vision_accepted
        self.lookout = lookout_point(
            own.p_ned_m,
            own.yaw_deg,
            self.last_seen,
            self._lookout_radius_m(),
            ctx.cfg.camera.mount.pitch_down_deg,
        )
        ctx.log.info(
            "lock.reacquire",
            lost_s=round(ctx.clock.now() - self.t_lost, 2),
            lookout_ned_m=[round(float(x), 2) for x in self.lookout],
            last_seen_ned_m=[round(float(x), 2) for x in self.last_seen],
            own_ned_m=[round(float(x), 2) for x in own.p_ned_m],
        )
        return None

    def _lookout_radius_m(self) -> float:
        """Twice the glide end (the view then spans about three metres round the receiver),
        and outside the column at its widest by a stopping distance: at twice the glide end
        alone (1.6 m) the lookout was 0.15 m outside the grown column, and the EBS, coming in
        at 1 m/s on an EKF that lags the truth, ran 1.6 m past it and over the receiver
        (occlusion_10s_lock: 0.09 m from its axis, 3.7 m above)."""
        m = self.ctx.m
        s = m.safety
        widest = s.column_m + BLIND_DRIFT_MAX_M
        glide = 2.0 * max(m.handoff.glide_end_distance_m, m.ebs.go_round_radius_m)
        return max(glide, widest + LOOKOUT_STOP_MARGIN_M)

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx = self.ctx
        est = ctx.tracker.estimate()
        seen = ctx.tracker.vision_accepted - self.accepted_at_entry
        if (
            est is not None
            and est.confirmed
            and est.vision_age_s < 0.3
            and seen >= ctx.m.filter.confirm_poses
        ):
            ctx.log.info("lock.reacquired", after_s=round(now_s - self.t_lost, 2))
            ctx.tracker.fly_on_vision()
            return SUCCESS
        s = ctx.m.safety
        drift = ctx.tracker.blind_drift_m(now_s)
        column = KeepoutOverride(self.last_seen, s.column_m + drift)
        own = ctx.own.pose()
        yaw = 0.0 if own is None else bearing_deg(own.p_ned_m, self.last_seen)
        tracked = await ctx.setpoints.track(self.lookout, yaw, dt_s, False, False, keepout=column)
        if tracked.decision.abort_reason is not None:
            return PhaseResult(Outcome.TIMEOUT, tracked.decision.abort_reason)
        return None

    async def abort(self, result: PhaseResult) -> SafeState | Phase:
        return await abort_near_receiver(self.ctx, result)
