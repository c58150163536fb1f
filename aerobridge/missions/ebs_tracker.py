"""The receiver as the EBS knows it: its own reports (the status stream) and, once vision has
it, the relative-state filter fed with board poses placed at their capture time.

The vision loop survives the camera: a source that stops delivering (``VisionUnavailable``) is
closed and reopened after ``ebs.vision_reconnect_s``, for as long as the service runs; the
filter then simply sees no poses (the phases' own stale-vision rules apply meanwhile).
"""

from __future__ import annotations

import contextlib
from collections import deque
from typing import Any

import numpy as np

from aerobridge.clock import Clock
from aerobridge.config import AppConfig
from aerobridge.control.dispense_gate import RelativeSample, relative_sample
from aerobridge.control.estimator import FilterParams, ReceiverEstimate, RelativeStateFilter
from aerobridge.control.relative import CameraMount, ReceiverObservation, observe_receiver
from aerobridge.flight.types import Stamped
from aerobridge.geometry import Vec3
from aerobridge.missions.ebs_state import OwnState
from aerobridge.missions.ports import PoseSource, ReceiverStatus, VisionUnavailable

# Blind on GPS: how uncertain the receiver's velocity is taken to be (the filter's first guess).
BLIND_VELOCITY_STD_M_S = 0.5
# Out of view, a GPS-holding receiver wanders (PX4 SIH: 0.2 m/s RMS); the column round where it
# was last seen grows at this pace, up to the most it is taken to have gone.
BLIND_DRIFT_M_S = 0.3
BLIND_DRIFT_MAX_M = 1.0


def camera_mount(cfg: AppConfig) -> CameraMount:
    mount = cfg.camera.mount
    return CameraMount(
        mount.pitch_down_deg,
        mount.yaw_deg,
        np.array([mount.x_forward_m, mount.y_right_m, mount.z_down_m]),
    )


def _filter(cfg: AppConfig) -> RelativeStateFilter:
    f = cfg.mission.filter
    return RelativeStateFilter(
        FilterParams(
            f.vision_position_std_m,
            f.vision_yaw_std_deg,
            f.receiver_accel_std_m_s2,
            f.receiver_yaw_rate_std_deg_s,
            f.status_velocity_std_m_s,
            f.gate_chi2,
            f.yaw_gate_deg,
            f.reset_after_rejects,
            f.confirm_poses,
        )
    )


class ReceiverTracker:
    def __init__(
        self, cfg: AppConfig, poses: PoseSource, own: OwnState, clock: Clock, log: Any
    ) -> None:
        self.cfg = cfg
        self.poses = poses
        self.own = own
        self.clock = clock
        self.log = log
        self.mount = camera_mount(cfg)
        self.filter = _filter(cfg)
        self.statuses: dict[int, Stamped[ReceiverStatus]] = {}
        self.vision_active = False
        self.vision_accepted = 0
        self.frames = 0
        self._t_status_fused = -float("inf")
        # The receiver relative to the EBS, pose by pose, for the dispense gate (10 s at 30 fps).
        self.relative: deque[RelativeSample] = deque(maxlen=300)
        # Where vision last put the receiver, in the GPS frame, converted as it was seen (the
        # frame shift of that moment: the dead-reckoned frame parts from GPS at our EKF's
        # velocity bias, 0.8 m in the 2 s a lost marker takes to end the lock), and when.
        self.seen: Stamped[Vec3] | None = None
        self.vision_key: object = None

    # --- reports ------------------------------------------------------------------------------

    def on_status(self, sender_id: int, status: ReceiverStatus, t_rx_s: float) -> None:
        self.statuses[sender_id] = Stamped(status, t_rx_s)

    def status_of(self, receiver_id: int, fresh_s: float = 1.0) -> ReceiverStatus | None:
        s = self.statuses.get(receiver_id)
        if s is None or self.clock.now() - s.t_rx_s > fresh_s:
            return None
        return s.value

    def fuse_status(self, receiver_id: int) -> None:
        """The receiver's own velocity into the filter, each status once (fusing the same one
        every tick would overstate its weight)."""
        status = self.statuses.get(receiver_id)
        if status is not None and status.t_rx_s > self._t_status_fused:
            self._t_status_fused = status.t_rx_s
            v = status.value.velocity_ned_m_s
            self.filter.update_receiver_velocity(np.array(v), status.t_rx_s)

    # --- vision -------------------------------------------------------------------------------

    def estimate(self) -> ReceiverEstimate | None:
        return self.filter.estimate(self.clock.now())

    def receiver_gps_ned_m(self, key: object = None) -> Vec3 | None:
        """The receiver vision was started for with ``key`` (the job's handoff id), in the GPS
        frame: the vision estimate while vision runs and sees it, else where it was last seen
        (not the estimate coasting on: out of view its velocity is our own EKF's bias as much
        as the receiver's, and a back-off planned from it went over the receiver); None if it
        never did, or for another key (another receiver)."""
        if key != self.vision_key:
            return None
        est = self.estimate()
        fresh = self.cfg.mission.safety.vision_stale_s
        if self.vision_active and est is not None and est.vision_age_s <= fresh:
            return self.own.to_gps_frame(est.p_ned_m)
        return None if self.seen is None else self.seen.value.copy()

    def blind_drift_m(self, now_s: float) -> float:
        """How far the receiver may have wandered since it was last seen (0 if never seen)."""
        if self.seen is None:
            return 0.0
        return min(BLIND_DRIFT_MAX_M, BLIND_DRIFT_M_S * max(0.0, now_s - self.seen.t_rx_s))

    def fuse_observation(self, obs: ReceiverObservation) -> bool:
        """A board pose into the filter; accepted, where it put the receiver is kept (GPS
        frame) as where it was last seen."""
        accepted = self.filter.update_vision(obs)
        if accepted:
            est = self.filter.estimate(obs.t_capture_s)
            if est is not None:
                self.seen = Stamped(self.own.to_gps_frame(est.p_ned_m), obs.t_capture_s)
        return accepted

    def start_vision(self, key: object = None) -> None:
        """From now on fuse board poses; ``key`` names the receiver (the job's handoff id). The
        own pose stays on GPS until the board is confirmed (``fly_on_vision``): the search plans
        against the receiver's GPS position and uncertainty, and a dead-reckoned frame walks
        away from it at our EKF's velocity bias (0.3-0.45 m/s: metres in a search; in
        ``camera_gone`` a 34 s blind search, flown dead-reckoned, passed 0.39 m from the
        receiver's axis, 4.6 m above it)."""
        self.seen = None
        self.vision_key = key
        self.filter.reset()
        self.relative.clear()
        self.vision_accepted = 0
        if self.own.dead_reckoning:
            self.own.stop_dead_reckoning()
        self.vision_active = True
        self.poses.set_localising(True)

    def fly_blind_on_gps(self) -> None:
        """Vision keeps looking, but the own pose goes back to GPS, and the receiver's estimate
        with it: blind, a dead-reckoned frame drifts at the velocity estimate's bias (0.3-0.45
        m/s on PX4-like estimators) with nothing to correct it, so a point fixed in it (where
        the receiver was last seen) walks away from the real one; in the fault suite a
        re-acquire flown that way took the EBS 0.3 m *under* the receiver. The GPS position
        wanders centimetres per second instead. The receiver's velocity goes too: in the
        dead-reckoned frame it carried that bias, and coasting on it the estimate walked away
        just the same (a hovering receiver: zero, as uncertain as the filter's first guess; its
        own reports correct it). It is put where it was last seen, converted as it was then:
        converted now, it would be off by the bias times the time since (0.8 m in the 2 s a
        lost marker takes to end the lock). ``fly_on_vision`` when seen again."""
        if not self.own.dead_reckoning:
            return
        if self.seen is not None:
            self.filter.hold_at(self.seen.value, BLIND_VELOCITY_STD_M_S)
        else:
            self.filter.shift_frame(self.own.frame_shift_ned_m, np.zeros(3), BLIND_VELOCITY_STD_M_S)
        self.own.stop_dead_reckoning()

    def fly_on_vision(self) -> None:
        """The board is confirmed (acquired, or re-acquired): from now on the own position is
        dead-reckoned, anchored where GPS is now (vision and control share that frame, so its
        slow walk cancels in the relative error); the two coincide at this instant, so the
        estimate needs no shift."""
        if not self.own.dead_reckoning:
            self.own.start_dead_reckoning()

    def stop_vision(self) -> None:
        """No more board poses; ``receiver_gps_ned_m`` is where the receiver was last seen."""
        self.vision_active = False
        self.poses.set_localising(False)
        self.own.stop_dead_reckoning()

    async def vision_loop(self) -> None:
        """Every board pose into the filter at its capture time; the camera reopened after a
        failure, for as long as the service runs (cancel to end)."""
        retry_s = self.cfg.mission.ebs.vision_reconnect_s
        while True:
            try:
                await self.poses.start()
                # Searched for the board only while a phase wants it (a reopened camera too).
                self.poses.set_localising(self.vision_active)
                await self._consume()
            except VisionUnavailable as err:
                self.log.error("vision.unavailable", error=str(err), retry_s=retry_s)
                with contextlib.suppress(Exception):
                    await self.poses.close()
                await self.clock.sleep(retry_s)
                self.log.info("vision.reconnecting")

    async def _consume(self) -> None:
        while True:
            pose = await self.poses.next()
            self.frames += 1
            if pose is None or not self.vision_active:
                continue
            # The exposure happened the camera's known stamp lag before its stamp.
            t_exposure_s = pose.t_capture_s - self.cfg.camera.stamp_latency_s
            own = self.own.history.at(t_exposure_s)
            if own is None:
                continue
            obs = observe_receiver(pose.R_cam_board, pose.t_cam_board_m, own, self.mount)
            accepted = self.fuse_observation(obs)
            # Every pose, accepted or not: a pose the filter doubts can only hold the gate shut.
            self.relative.append(
                relative_sample(
                    t_exposure_s,
                    pose.R_cam_board,
                    pose.t_cam_board_m,
                    own.roll_deg,
                    own.pitch_deg,
                    self.mount,
                )
            )
            if accepted:
                self.vision_accepted += 1
            # The measured relative vector, for checking against ground truth afterwards.
            self.log.debug(
                "locktrace.observation",
                t_capture_s=round(t_exposure_s, 4),
                rel_ned_m=[round(float(x), 4) for x in obs.p_ned_m - own.p_ned_m],
                yaw_deg=round(obs.yaw_deg, 3),
                accepted=accepted,
            )
