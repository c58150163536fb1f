"""The setpoint path: every offboard setpoint of the EBS goes through ``SetpointPath``.

One control step (``control.safety.control_step``: the lock law and the safety envelope, both in
local NED), then the one body conversion (``flight.convert.velocity_body_from_ned``), then the
vehicle. The keep-out the envelope applies is the column round the vision estimate once there is
one, before that the column round the receiver's GPS position inflated by the job's uncertainty,
or what the caller passes (the search: the nearest place the receiver may still be).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from aerobridge.clock import Clock
from aerobridge.config import AppConfig
from aerobridge.control.accel_loop import AccelLoop, AccelLoopGains
from aerobridge.control.approach import (
    ApproachGeometry,
    bearing_deg,
    glide_carrot,
    handoff_target,
    point_at,
)
from aerobridge.control.drift import DriftHold
from aerobridge.control.estimator import ReceiverEstimate
from aerobridge.control.lock import (
    AccelFeedforward,
    FeedforwardFilter,
    JunctionTrim,
    LockGains,
    LockIntegrator,
    VelocityCommand,
    junction_tilt_ned,
)
from aerobridge.control.safety import (
    SafetyDecision,
    SafetyLimits,
    SafetyMonitor,
    StepInputs,
    control_step,
)
from aerobridge.control.wander import RadialWander, WanderParams
from aerobridge.flight.api import Vehicle
from aerobridge.flight.convert import velocity_body_from_ned
from aerobridge.flight.types import AccelerationNed
from aerobridge.geometry import Vec3, wrap_deg
from aerobridge.missions.ebs_desk import RequestDesk
from aerobridge.missions.ebs_dispense import slide_geometry
from aerobridge.missions.ebs_state import OwnState
from aerobridge.missions.ebs_tracker import ReceiverTracker
from aerobridge.slides import SlideGeometry

# Receiver velocity feed-forward only when this well known: an initialising track starts at
# 0.5 m/s; a tracked one (filter.receiver_accel_std_m_s2 1.0, status at 20 Hz) is near 0.08.
FEEDFORWARD_MAX_STD_M_S = 0.2
# The feed-forward is the receiver's velocity in our dead-reckoned frame: its true drift (0.2 m/s
# median, 0.41 p95 holding on PX4 SIH) *plus* our own EKF's velocity error (0.36 m/s RMS on SIH,
# above 0.3 for seconds): a cap at the receiver's drift alone (0.5, before) left the EBS closing
# on a receiver that came at it while our estimate erred the other way (fault suite,
# ebs_ir_stuck: 0.35 m/s true, 0.97 m/s in our frame, capped at 0.5: into the column).
FEEDFORWARD_MAX_M_S = 1.2


# Held out by less than this counts as at the handoff pose (the lock may be declared).
WANDER_AT_POSE_M = 0.005
# Not at the handoff pose for this long: the next hold there is a new approach (control/wander.py).
WANDER_GAP_S = 0.5
# The horizontal leg in to the handoff pose: its carrot at most this inside our radius.
APPROACH_STEP_M = 0.06


@dataclass(frozen=True)
class KeepoutOverride:
    """A column to keep out of other than the one round the vision estimate: the search's
    nearest place the receiver may be, with its own speed cap."""

    centre_ned_m: Vec3
    radius_m: float
    near_speed_m_s: float | None = None


@dataclass(frozen=True)
class LockState:
    error_m: float
    yaw_error_deg: float
    within: bool
    held_s: float


@dataclass(frozen=True)
class Tracked:
    """One step toward a target: the remaining distance and yaw error, and what was sent."""

    error_m: float
    yaw_error_deg: float
    decision: SafetyDecision


def lock_gains(cfg: Any) -> LockGains:
    return LockGains(
        kp_position_1_s=cfg.kp_position_1_s,
        kp_yaw_1_s=cfg.kp_yaw_1_s,
        max_horizontal_speed_m_s=cfg.max_horizontal_speed_m_s,
        max_vertical_speed_m_s=cfg.max_vertical_speed_m_s,
        max_yaw_rate_deg_s=cfg.max_yaw_rate_deg_s,
        max_accel_m_s2=cfg.max_accel_m_s2,
        max_yaw_accel_deg_s2=cfg.max_yaw_accel_deg_s2,
        kv_velocity=getattr(cfg, "kv_velocity", 0.0),
        ki_position_1_s2=getattr(cfg, "ki_position_1_s2", 0.0),
        max_integral_m_s=getattr(cfg, "max_integral_m_s", 0.3),
        integral_radius_m=getattr(cfg, "integral_radius_m", 0.1),
        junction_trim_tau_s=getattr(cfg, "junction_trim_tau_s", 0.0),
        max_junction_trim_m=getattr(cfg, "max_junction_trim_m", 0.15),
        feedforward_tau_s=getattr(cfg, "feedforward_tau_s", 0.0),
        accel_feedforward_s=getattr(cfg, "accel_feedforward_s", 0.0),
        accel_feedforward_tau_s=getattr(cfg, "accel_feedforward_tau_s", 0.2),
    )


def accel_loop_gains(cfg: Any) -> AccelLoopGains:
    """``mission.hold_accel``'s loop gains (its fields of the same names)."""
    return AccelLoopGains(**{f: getattr(cfg, f) for f in AccelLoopGains.__dataclass_fields__})


def hold_law_gains(gains: LockGains, hold_accel: Any) -> LockGains:
    """The lock gains the hold's outer law uses when it flies acceleration setpoints: its own
    position gain, and neither the lag compensation nor the position integral (the inner loop
    has no PX4 velocity lag to make up for, and its own integral takes the drag)."""
    if not hold_accel.enabled:
        return gains
    return replace(
        gains,
        kp_position_1_s=hold_accel.kp_position_1_s,
        kv_velocity=0.0,
        ki_position_1_s2=0.0,
        accel_feedforward_s=0.0,
    )


def envelope_caps(
    safety: Any, holding: bool, keepout: KeepoutOverride | None, column_cap: float | None
) -> tuple[float | None, float | None]:
    """The safety envelope's speed caps near the receiver (horizontal, vertical; None: the
    configured ``near_*`` ones) for one step. Holding the handoff pose round the receiver's own
    column: ``safety.hold_*``, because the hold answers a gust through PX4's velocity loop by
    asking, for a moment, for more than the gust's speed relative to the receiver, and the
    approach's 0.5 m/s lost it by metres in 4 m/s wind (bench_lock). The keep-out still applies."""
    if holding and keepout is None:
        return safety.hold_speed_m_s, safety.hold_vertical_speed_m_s
    return column_cap, None


def safety_limits(cfg: AppConfig) -> SafetyLimits:
    s = cfg.mission.safety
    return SafetyLimits(
        s.keepout_radius_m,
        s.keepout_lookahead_s,
        s.near_radius_m,
        s.near_speed_m_s,
        s.near_vertical_speed_m_s,
        s.vision_stale_s,
        s.lock_lost_abort_s,
        -s.altitude_floor_m,
        guard_radius_m=s.guard_radius_m,
        min_above_m=s.min_above_receiver_m,
        retreat_m_s=s.stale_retreat_m_s,
    )


class SetpointPath:
    def __init__(
        self,
        cfg: AppConfig,
        vehicle: Vehicle,
        own: OwnState,
        tracker: ReceiverTracker,
        desk: RequestDesk,
        geometry: ApproachGeometry,
        clock: Clock,
        log: Any,
    ) -> None:
        self.cfg = cfg
        self.m = cfg.mission
        self.vehicle = vehicle
        self.own = own
        self.tracker = tracker
        self.desk = desk
        self.geometry = geometry
        self.clock = clock
        self.log = log
        self.monitor = SafetyMonitor(safety_limits(cfg))
        self.lock_gains = lock_gains(self.m.lock_gains)
        self.approach_gains = lock_gains(self.m.approach_gains)
        self.integrator = LockIntegrator()
        # The hold's extra terms (docs/control.md): a lead for PX4's velocity lag, a low-pass on
        # the feed-forward, the slide end (not the body) on the mouth.
        self.accel_ff = AccelFeedforward()
        self.ff_filter = FeedforwardFilter()
        self.junction_trim = JunctionTrim()
        # The hold on acceleration setpoints (mission.hold_accel, control/accel_loop.py).
        self.accel_loop = AccelLoop()
        self.accel_gains = accel_loop_gains(self.m.hold_accel)
        self._actuation = "velocity"
        # Held further out than the handoff pose while the hold wanders (control/wander.py).
        w = cfg.mission.safety
        self.wander = RadialWander(
            WanderParams(sigmas=w.wander_sigmas, max_extra_m=w.max_wander_extra_m)
        )
        self._held_out_logged = False
        self._wander_t_s = -math.inf
        self._trim_t_s = -math.inf  # the newest board pose the trim has used
        self._trim_geometry: SlideGeometry | None = None
        self._trim_side: Any = None
        self.last: VelocityCommand | None = None
        self._lock_since: float | None = None
        self.drift_hold = DriftHold(max_age_s=cfg.mission.safety.lock_lost_abort_s + 0.5)

    def reset(self) -> None:
        """A new offboard session: no previous command to rate-limit from, no integral."""
        self.last = VelocityCommand()
        self.wander.reset()
        self._reset_hold_terms()
        self._lock_since = None
        self.drift_hold.reset()

    def _reset_hold_terms(self) -> None:
        self.integrator.reset()
        self.accel_ff.reset()
        self.ff_filter.reset()
        self.junction_trim.reset()
        self.accel_loop.reset()

    def _column(
        self, keepout: KeepoutOverride | None
    ) -> tuple[Vec3 | None, float | None, float | None]:
        """The column the envelope keeps out of: (centre, radius or None, speed cap or None)."""
        if keepout is not None:
            return keepout.centre_ned_m, keepout.radius_m, keepout.near_speed_m_s
        s = self.m.safety
        est = self.tracker.estimate()
        if est is not None and self.tracker.vision_active:
            # With the margin: the envelope's answer reaches the vehicle through PX4's 0.4 s
            # velocity lag, and a hold wandering 5-20 cm (the honest world) carried the EBS
            # 1-10 mm inside the bare 0.40 m column after the envelope had turned it back at
            # the edge (fault suite: grazes in 6 of the first 20 scenarios).
            return est.p_ned_m, s.column_m, None
        job = self.desk.job
        if job is None:
            return None, None, None
        # Vision stopped for this job (an abort's back-off): we fly on GPS, so does the column,
        # round where the receiver was last seen and grown by how far it may have gone since.
        seen = self.tracker.receiver_gps_ned_m(job.handoff_id)
        if seen is not None:
            grown = s.column_m
            return seen, grown + self.tracker.blind_drift_m(self.clock.now()), None
        clearance = s.column_m + self.m.search.drift_margin_m
        return job.p_receiver_ned_m, job.uncertainty.radius_m + clearance, None

    def _drift_velocity(
        self, keepout: KeepoutOverride | None, v_own_ned_m_s: Vec3, est: ReceiverEstimate | None
    ) -> Vec3 | None:
        """What moves us relative to the receiver beyond our last setpoint, for the envelope:
        our velocity estimate minus the track's receiver velocity (both in the dead-reckoned
        frame, so the EKF's velocity bias cancels: vision's relative velocity) minus the last
        setpoint. On a stale track, the drift last measured (``DriftHold``); None without one,
        before the track has settled, or when the column is not the receiver's (the search's)."""
        if keepout is not None or est is None:
            return None
        now = self.clock.now()
        if est.vision_age_s > self.m.safety.vision_stale_s:
            return self.drift_hold.held(now)
        if est.velocity_std_m_s >= FEEDFORWARD_MAX_STD_M_S:
            return None
        last = self.last.v_ned_m_s if self.last is not None else np.zeros(3)
        drift = np.asarray(v_own_ned_m_s, dtype=np.float64) - est.v_ned_m_s - last
        self.drift_hold.update(drift, now)
        return drift

    def _frame_shift_down_m(self) -> float:
        """How far the frame we fly on (dead-reckoned near the receiver) is below the
        autopilot's own (GPS and home), where the altitude floor is defined."""
        return -float(self.own.frame_shift_ned_m[2])

    async def _send(
        self, decision: SafetyDecision, yaw_deg: float, drift: Vec3 | None = None
    ) -> SafetyDecision:
        c = decision.command
        body = velocity_body_from_ned(
            c.north_m_s, c.east_m_s, c.down_m_s, c.yaw_rate_deg_s, yaw_deg
        )
        await self.vehicle.set_velocity_body(body)
        self.last = c
        self._log_actuation("velocity")
        self._log_envelope(decision, drift)
        return decision

    def _log_envelope(self, decision: SafetyDecision, drift: Vec3 | None) -> None:
        if decision.action in ("escape", "keepout", "floor", "retreat", "vertical"):
            # With what it answered: the setpoint and the drift it counted (None: not known).
            self.log.debug(
                "safety.envelope",
                action=decision.action,
                v_ned_m_s=[round(float(x), 3) for x in decision.command.v_ned_m_s],
                drift_ned_m_s=None if drift is None else [round(float(x), 3) for x in drift],
            )

    def _accel_allowed(self, decision: SafetyDecision, est: ReceiverEstimate | None) -> bool:
        """Acceleration setpoints only while the board is fresh and the envelope has not failed
        closed: a stale board (its answer is the retreat), a hold, an abort and every blind
        moment fly a velocity setpoint, whose zero stops the EBS (a repeated acceleration would
        keep accelerating). The envelope's other answers (keep-out, escape, height guard,
        floor) are velocities the inner loop flies like any other: handing them to PX4's
        velocity loop instead dropped the inner loop's integral and the EBS lurched 0.15 m
        toward the receiver within 0.5 s, into the column (simulated handoff, seed 1)."""
        return (
            self.m.hold_accel.enabled
            and decision.action not in ("hold", "retreat")
            and decision.abort_reason is None
            and est is not None
            and self.tracker.vision_active
            and est.vision_age_s <= self.m.safety.vision_stale_s
        )

    def _log_actuation(self, actuation: str) -> None:
        if actuation != self._actuation:
            self._actuation = actuation
            self.log.info("lock.actuation", actuation=actuation)

    async def _send_accel(
        self,
        decision: SafetyDecision,
        yaw_deg: float,
        v_own_ned_m_s: Vec3,
        dt_s: float,
        drift: Vec3 | None,
    ) -> SafetyDecision:
        c = decision.command
        a = self.accel_loop.update(c.v_ned_m_s, v_own_ned_m_s, dt_s, self.accel_gains)
        # The law's yaw rate as the heading it would reach in 1/kp_yaw (its own time constant):
        # the target heading itself when the rate is not saturated.
        yaw_sp = yaw_deg + c.yaw_rate_deg_s / self.lock_gains.kp_yaw_1_s
        await self.vehicle.set_acceleration_ned(
            AccelerationNed(float(a[0]), float(a[1]), float(a[2]), wrap_deg(yaw_sp))
        )
        self.last = c
        self._log_actuation("acceleration")
        self._log_envelope(decision, drift)
        return decision

    async def stop(
        self, vision_required: bool, keepout: KeepoutOverride | None = None
    ) -> SafetyDecision:
        """Zero velocity (still through the envelope: it may have to push us out)."""
        own = self.own.pose()
        if own is None:
            return await self._send(SafetyDecision(VelocityCommand(), "hold"), 0.0)
        centre, radius, cap = self._column(keepout)
        est = self.tracker.estimate()
        decision = self.monitor.filter(
            VelocityCommand(),
            own.p_ned_m,
            centre,
            est.vision_age_s if est is not None else None,
            vision_required,
            radius,
            cap,
            drift := self._drift_velocity(keepout, own.v_ned_m_s, est),
            floor_shift_down_m=self._frame_shift_down_m(),
        )
        return await self._send(decision, own.yaw_deg, drift)

    async def track(
        self,
        p_target_ned_m: Vec3,
        yaw_target_deg: float,
        dt_s: float,
        vision_required: bool,
        locking: bool,
        holding: bool = False,
        keepout: KeepoutOverride | None = None,
        max_speed_m_s: float | None = None,
    ) -> Tracked:
        """One step toward a target. ``locking``: the lock gains (else the approach gains);
        ``holding``: the final hold of the handoff pose (lag compensation and integral on)."""
        own = self.own.pose()
        if own is None:
            return Tracked(math.inf, 180.0, await self.stop(vision_required, keepout))
        if holding:
            # The estimate is predicted to now; so is our own position (telemetry is up to a
            # stream period old), or the two differ by our speed times that age.
            own = self.own.pose_now() or own
        est = self.tracker.estimate()
        v_ff = np.zeros(3)
        if locking and est is not None and est.velocity_std_m_s < FEEDFORWARD_MAX_STD_M_S:
            # Follow the receiver's drift only once its velocity is known, and never fast.
            v_ff = est.v_ned_m_s
            speed = float(np.linalg.norm(v_ff))
            if speed > FEEDFORWARD_MAX_M_S:
                v_ff = v_ff * (FEEDFORWARD_MAX_M_S / speed)
        gains = self.lock_gains if locking else self.approach_gains
        if locking and not holding:
            # Gliding in and going round: the board must stay in view, so no faster than the
            # camera's line of sight can follow (the hold's authority is for PX4's biases).
            e = self.m.ebs
            h = min(gains.max_horizontal_speed_m_s, e.glide_speed_m_s)
            if max_speed_m_s is not None:
                h = min(h, max_speed_m_s)
            gains = replace(
                gains,
                # The hold's stiff gain overshoots through PX4's velocity lag: glide and go
                # round on the approach gain.
                kp_position_1_s=min(gains.kp_position_1_s, self.approach_gains.kp_position_1_s),
                max_horizontal_speed_m_s=h,
                max_vertical_speed_m_s=min(
                    gains.max_vertical_speed_m_s, e.glide_vertical_speed_m_s
                ),
            )
        if holding and locking:
            gains = hold_law_gains(gains, self.m.hold_accel)
            lead = self.accel_ff.update(v_ff, dt_s, gains)
            v_ff = self.ff_filter.update(v_ff, dt_s, gains)
            trim = (
                self.integrator.update(np.asarray(p_target_ned_m) - own.p_ned_m, dt_s, gains) + lead
            )
        else:
            self.integrator.reset()
            self.accel_ff.reset()
            self.ff_filter.reset()
            self.accel_loop.reset()
            trim = None
        centre, radius, cap = self._column(keepout)
        cap, cap_vertical = envelope_caps(self.m.safety, holding and locking, keepout, cap)
        decision = control_step(
            StepInputs(
                p_target_ned_m,
                yaw_target_deg,
                own.p_ned_m,
                own.yaw_deg,
                v_ff,
                own.v_ned_m_s if holding and locking else None,
                trim,
            ),
            gains,
            self.last,
            dt_s,
            self.monitor,
            centre,
            est.vision_age_s if est is not None else None,
            vision_required,
            radius,
            cap,
            drift := self._drift_velocity(keepout, own.v_ned_m_s, est),
            self._frame_shift_down_m(),
            cap_vertical,
        )
        if holding and locking and self._accel_allowed(decision, est):
            await self._send_accel(decision, own.yaw_deg, own.v_ned_m_s, dt_s, drift)
        else:
            await self._send(decision, own.yaw_deg, drift)
        err = float(np.linalg.norm(np.asarray(p_target_ned_m) - own.p_ned_m))
        yaw_err = (yaw_target_deg - own.yaw_deg + 180.0) % 360.0 - 180.0
        return Tracked(err, yaw_err, decision)

    def staged_target(
        self, p_own: Vec3, p_rec: Vec3, final: Vec3, final_yaw_deg: float
    ) -> tuple[Vec3, float]:
        """The next stage toward the handoff pose: from further than the glide end, in along the
        camera's line of sight (the board stays in view); then vertical then horizontal: down
        (or up) to the handoff height at the present radius, then in to the handoff pose. Never
        above the receiver: the radius only shrinks to the handoff separation, outside the
        keep-out."""
        h = self.m.handoff
        tol = self.m.ebs.vertical_first_tolerance_m
        r_now = math.hypot(*(p_own[0:2] - p_rec[0:2]))
        az = bearing_deg(p_rec, final)
        facing = bearing_deg(p_own, p_rec)
        if r_now > h.glide_end_distance_m + tol:
            pitch = self.cfg.camera.mount.pitch_down_deg
            carrot = glide_carrot(p_own, p_rec, h.glide_end_distance_m, pitch, float(final[2]))
            return carrot, facing
        if abs(float(p_own[2]) - float(final[2])) > tol:
            r_hold = max(r_now, h.horizontal_separation_m)
            return point_at(p_rec, az, r_hold, float(final[2])), facing
        return final, final_yaw_deg

    def _held_out(self, target: Vec3, p_own: Vec3, p_rec: Vec3, dt_s: float) -> Vec3:
        """The handoff pose moved out from the receiver's axis by what the measured wander of
        our distance to it asks for (``control/wander.py``), logged when that changes."""
        r_now = math.hypot(*(p_own[0:2] - p_rec[0:2]))
        r_pose = math.hypot(*(target[0:2] - p_rec[0:2]))
        margin = self.m.handoff.horizontal_separation_m - self.m.safety.keepout_radius_m
        now = self.clock.now()
        if now - self._wander_t_s > WANDER_GAP_S:  # a go-round, a glide: approaching afresh
            self.wander.unsettle()
        self._wander_t_s = now
        extra = self.wander.update(r_now, dt_s, margin, r_pose + self.wander.extra_m)
        # Coming in (the last, horizontal leg): a carrot at most APPROACH_STEP_M inside our own
        # radius, so the law never sees the whole leg as one step (at kp 8 a 0.3 m step asked
        # for 1 m/s, and PX4's 0.4 s lag carried the EBS 10 cm past the pose, into the column).
        extra = max(extra, r_now - APPROACH_STEP_M - r_pose)
        out = self.wander.extra_m > WANDER_AT_POSE_M
        if out != self._held_out_logged:
            self._held_out_logged = out
            self.log.info(
                "lock.held_out" if out else "lock.at_pose",
                extra_m=round(self.wander.extra_m, 3),
                wander_sigma_m=round(self.wander.sigma_m, 4),
            )
        radial = target[0:2] - p_rec[0:2]
        n = math.hypot(float(radial[0]), float(radial[1]))
        if extra <= 0.0 or n < 1e-6:
            return target
        shifted = np.array(target, dtype=np.float64)
        shifted[0:2] += radial / n * extra
        return shifted

    def _junction_offset(self, side: Any, own_yaw_deg: float, dt_s: float) -> Vec3:
        """The junction trim at the handoff pose, on the newest board pose not yet used (none
        new: the offset is kept)."""
        newest = self.tracker.relative[-1] if self.tracker.relative else None
        tilt = None
        if newest is not None and newest.t_s > self._trim_t_s:
            self._trim_t_s = newest.t_s
            if self._trim_geometry is None or self._trim_side != side:
                self._trim_geometry, self._trim_side = slide_geometry(self.cfg, side), side
            tilt = junction_tilt_ned(newest.ebs, newest.receiver, self._trim_geometry, own_yaw_deg)
        return self.junction_trim.update(tilt, dt_s, self.lock_gains)

    async def hold_lock(self, now: float, dt_s: float) -> tuple[LockState, SafetyDecision]:
        """Drive to the handoff pose on the current estimate and keep the lock timer."""
        est = self.tracker.estimate()
        job = self.desk.job
        if est is None or job is None:
            decision = await self.stop(True)
            self._lock_since = None
            return LockState(math.inf, 180.0, False, 0.0), decision
        target, yaw = handoff_target(
            est.p_ned_m, est.yaw_deg, replace(self.geometry, side=job.side)
        )
        own = self.own.pose()
        held_out = False
        if own is not None:
            final = target
            target, yaw = self.staged_target(own.p_ned_m, est.p_ned_m, target, yaw)
            if target is final:
                target = self._held_out(target, own.p_ned_m, est.p_ned_m, dt_s)
                held_out = self.wander.extra_m > WANDER_AT_POSE_M
                target = target + self._junction_offset(job.side, own.yaw_deg, dt_s)
            else:
                self.junction_trim.reset()
        step = await self.track(target, yaw, dt_s, True, True, True)
        within = (
            not held_out  # a lock further out than the handoff pose hands nothing over
            and step.error_m <= self.m.lock_tolerance_m
            and abs(step.yaw_error_deg) <= self.m.lock_yaw_tolerance_deg
            and step.decision.action in ("pass", "limited")
        )
        if within and self._lock_since is None:
            self._lock_since = now
        if not within:
            self._lock_since = None
        held = 0.0 if self._lock_since is None else now - self._lock_since
        own = self.own.pose_now()
        if own is not None:
            # Every tick (the flight log keeps debug): what the EBS believes, to hold against
            # the simulator's ground truth (the report's lock figures).
            self.log.debug(
                "locktrace.sample",
                t_own_s=round(own.t_s, 4),
                err_ned_m=[round(float(x), 4) for x in target - own.p_ned_m],
                rel_ned_m=[round(float(x), 4) for x in est.p_ned_m - own.p_ned_m],
                v_receiver_ned_m_s=[round(float(x), 4) for x in est.v_ned_m_s],
                yaw_error_deg=round(step.yaw_error_deg, 3),
                # The exposure of the newest board pose behind this setpoint (latency bench).
                vision_t_s=round(self.tracker.relative[-1].t_s, 4)
                if self.tracker.relative
                else None,
                within=within,
                action=step.decision.action,
                actuation=self._actuation,
            )
        return LockState(step.error_m, step.yaw_error_deg, within, held), step.decision
