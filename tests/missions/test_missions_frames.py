"""The dead-reckoned frame and the GPS frame: a point kept across the switch lands where meant.

Near the receiver the EBS flies on its position integrated from the velocity telemetry (vision
and control share that frame). On PX4 SIH the velocity estimate carries a bias of 0.2-0.45 m/s,
so after a minute the two frames part by metres; CI's PX4 run backed off 2 m toward the
receiver's line home when the back-off point, computed in one frame, was flown in the other.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from aerobridge.config import AppConfig
from aerobridge.control.relative import ReceiverObservation
from aerobridge.flight.types import Attitude, Position, Stamped, VelocityNedMeas
from aerobridge.geometry import GeoPoint, geodetic_from_ned
from aerobridge.missions.ebs_state import OwnState
from aerobridge.missions.ebs_tracker import ReceiverTracker
from aerobridge.missions.ports import ReceiverStatus, SlideState

ORIGIN = GeoPoint(47.0, 8.0, 500.0)


class ManualClock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    async def sleep(self, duration_s: float) -> None:
        self.t += duration_s


@dataclass
class BiasedVehicle:
    """Reports its true position (GPS) and its true velocity plus a bias (the EKF's)."""

    clock: ManualClock
    p_ned_m: np.ndarray
    v_ned_m_s: np.ndarray
    bias_ned_m_s: np.ndarray

    def step(self, dt_s: float) -> None:
        self.clock.t += dt_s
        self.p_ned_m = self.p_ned_m + self.v_ned_m_s * dt_s

    def position(self) -> Stamped[Position]:
        g = geodetic_from_ned(self.p_ned_m, ORIGIN)
        return Stamped(
            Position(g.lat_deg, g.lon_deg, g.alt_amsl_m, -float(self.p_ned_m[2])), self.clock.t
        )

    def velocity_ned(self) -> Stamped[VelocityNedMeas]:
        v = self.v_ned_m_s + self.bias_ned_m_s
        return Stamped(VelocityNedMeas(*map(float, v)), self.clock.t)

    def attitude(self) -> Stamped[Attitude]:
        return Stamped(Attitude(0.0, 0.0, 0.0), self.clock.t)


def test_a_point_of_the_dead_reckoned_frame_converts_to_the_gps_frame() -> None:
    clock = ManualClock()
    vehicle = BiasedVehicle(
        clock, np.array([0.0, 0.0, -5.0]), np.zeros(3), np.array([0.3, 0.0, -0.4])
    )
    own = OwnState(AppConfig(), vehicle, clock, logging.getLogger("test"))  # type: ignore[arg-type]
    own.origin = ORIGIN
    own.update()
    own.start_dead_reckoning()
    for _ in range(200):  # 10 s hovering, the velocity estimate biased
        vehicle.step(0.05)
        own.update()
    dr = own.pose()
    assert dr is not None
    # The dead-reckoned frame believes it moved 3 m north and 4 m up; it did not.
    assert np.allclose(dr.p_ned_m, [3.0, 0.0, -9.0], atol=0.05)
    # A receiver seen 0.5 m north of us in that frame is 0.5 m north of our GPS position.
    seen = dr.p_ned_m + np.array([0.5, 0.0, 0.5])
    assert np.allclose(
        own.to_gps_frame(seen), vehicle.p_ned_m + np.array([0.5, 0.0, 0.5]), atol=1e-6
    )
    own.stop_dead_reckoning()
    now = own.pose()  # at once, before the next tick
    assert now is not None and np.allclose(now.p_ned_m, vehicle.p_ned_m, atol=1e-6)
    vehicle.step(0.05)
    own.update()
    gps = own.pose()
    assert gps is not None and np.allclose(gps.p_ned_m, vehicle.p_ned_m, atol=1e-6)
    # Out of dead reckoning the frames are one.
    assert np.allclose(own.to_gps_frame(gps.p_ned_m), gps.p_ned_m)


class IdlePoses:
    """A camera that is never read (the test feeds the filter itself)."""

    def set_localising(self, on: bool) -> None:
        self.on = on


def _tracked_hover(
    bias_ned_m_s: list[float], key: int
) -> tuple[ManualClock, BiasedVehicle, OwnState, ReceiverTracker, np.ndarray]:
    """5 s hovering on a biased velocity estimate with vision on, the receiver seen 0.5 m north
    and below us in the frame we fly on; returns the receiver's true position too."""
    clock = ManualClock()
    vehicle = BiasedVehicle(clock, np.array([0.0, 0.0, -5.0]), np.zeros(3), np.array(bias_ned_m_s))
    log = logging.getLogger("test")
    own = OwnState(AppConfig(), vehicle, clock, log)  # type: ignore[arg-type]
    own.origin = ORIGIN
    own.update()
    tracker = ReceiverTracker(AppConfig(), IdlePoses(), own, clock, log)  # type: ignore[arg-type]
    tracker.start_vision(key=key)
    tracker.fly_on_vision()
    for _ in range(100):
        vehicle.step(0.05)
        own.update()
        dr = own.pose()
        assert dr is not None
        tracker.fuse_observation(
            ReceiverObservation(clock.t, dr.p_ned_m + np.array([0.5, 0.0, 0.5]), 0.0)
        )
    return clock, vehicle, own, tracker, vehicle.p_ned_m + np.array([0.5, 0.0, 0.5])


def test_the_search_flies_on_gps_and_the_lock_on_the_dead_reckoned_frame() -> None:
    """Until the board is confirmed the EBS plans against the receiver's GPS position and
    uncertainty: its own pose must be in that frame, not in one walking away at the EKF's
    velocity bias (camera_gone: a blind 34 s search, dead-reckoned, passed 0.39 m from the
    receiver's axis)."""
    clock = ManualClock()
    vehicle = BiasedVehicle(
        clock, np.array([0.0, 0.0, -5.0]), np.zeros(3), np.array([0.4, 0.0, 0.0])
    )
    log = logging.getLogger("test")
    own = OwnState(AppConfig(), vehicle, clock, log)  # type: ignore[arg-type]
    own.origin = ORIGIN
    own.update()
    tracker = ReceiverTracker(AppConfig(), IdlePoses(), own, clock, log)  # type: ignore[arg-type]
    tracker.start_vision(key=3)
    for _ in range(600):  # a 30 s search
        vehicle.step(0.05)
        own.update()
    pose = own.pose()
    assert not own.dead_reckoning
    assert pose is not None and np.allclose(pose.p_ned_m, vehicle.p_ned_m, atol=1e-6)
    tracker.fly_on_vision()  # the board confirmed
    for _ in range(20):
        vehicle.step(0.05)
        own.update()
    pose = own.pose()
    assert own.dead_reckoning
    # From the GPS position at the switch, on the biased velocity: 0.4 m/s for 1 s.
    walked = vehicle.p_ned_m + np.array([0.4, 0.0, 0.0])
    assert pose is not None and np.allclose(pose.p_ned_m, walked, atol=0.03)


def test_the_receiver_leaves_vision_in_the_gps_frame_and_only_for_its_own_job() -> None:
    # 5 s: the dead-reckoned frame drifts 1.5 m east.
    _, _, _, tracker, truth = _tracked_hover([0.0, 0.3, 0.0], key=41)
    live = tracker.receiver_gps_ned_m(41)
    assert live is not None and np.allclose(live, truth, atol=0.05)
    tracker.stop_vision()
    kept = tracker.receiver_gps_ned_m(41)
    assert kept is not None and np.allclose(kept, truth, atol=0.05)
    # The estimate itself stays in the dead-reckoned frame, 1.5 m east of the truth.
    est = tracker.estimate()
    assert est is not None and abs(est.p_ned_m[1] - truth[1] - 1.5) < 0.1
    # Another job's receiver is not this one.
    assert tracker.receiver_gps_ned_m(42) is None
    tracker.start_vision(key=42)
    assert tracker.receiver_gps_ned_m(41) is None


def test_lost_from_view_the_receiver_is_where_it_was_last_seen_converted_as_then() -> None:
    """The marker out of view for 2 s before the lock gives up: the dead-reckoned frame walks
    on at the velocity bias meanwhile (0.6 m), and the filter's velocity (the receiver's own
    plus that bias) coasts the estimate with it. The back-off and the re-acquire plan from
    where the receiver was last seen, converted with the frame shift of that moment: converted
    with today's shift, or predicted on, it is 0.6 m off, toward the EBS here."""
    clock, vehicle, own, tracker, truth = _tracked_hover([-0.3, 0.0, 0.0], key=5)
    hovering = ReceiverStatus(ORIGIN, (0.0, 0.0, 0.0), 0.0, True, SlideState.CLOSED, False, 80.0)
    for _ in range(40):  # 2 s: no pose accepted; the receiver says it hovers (it does)
        vehicle.step(0.05)
        own.update()
        tracker.on_status(2, hovering, clock.t)
        tracker.fuse_status(2)
    est = tracker.estimate()
    assert est is not None and est.vision_age_s > 1.9
    # Its own (GPS-frame) velocity, fused into the dead-reckoned frame, stopped the estimate
    # there while that frame walked on: converted now, it is 0.3 m off (the frame: 0.6 m).
    assert abs(own.to_gps_frame(est.p_ned_m)[0] - truth[0]) > 0.2
    kept = tracker.receiver_gps_ned_m(5)
    assert kept is not None
    assert np.allclose(kept, truth, atol=0.05), kept - truth
    assert 0.55 <= tracker.blind_drift_m(clock.t) <= 0.65  # 0.3 m/s for 2 s
    tracker.fly_blind_on_gps()
    est = tracker.estimate()
    assert est is not None
    assert np.allclose(est.p_ned_m, truth, atol=0.05), est.p_ned_m - truth
    assert np.allclose(est.v_ned_m_s, 0.0)
    tracker.stop_vision()
    after = tracker.receiver_gps_ned_m(5)
    assert after is not None and np.allclose(after, truth, atol=0.05)


def test_blind_the_ebs_flies_on_gps_with_the_receiver_converted_and_resumes_after() -> None:
    """A re-acquire (the board out of view): the dead-reckoned frame would walk at the
    velocity bias with nothing to correct it, so the tracker goes back to GPS and takes the
    receiver's estimate with it; a point kept across stays where the receiver really is."""
    # 5 s: the dead-reckoned frame climbs 2 m that the EBS never flew.
    _, vehicle, own, tracker, truth = _tracked_hover([0.0, 0.0, -0.4], key=7)
    est = tracker.estimate()
    assert est is not None and abs(est.p_ned_m[2] - truth[2] + 2.0) < 0.1  # 2 m off, in DR
    tracker.fly_blind_on_gps()
    assert not own.dead_reckoning
    est = tracker.estimate()
    assert est is not None and np.allclose(est.p_ned_m, truth, atol=0.05)
    # 10 s more blind: on GPS our pose does not walk away from that point, nor does the
    # receiver's estimate (it coasted 4 m up on the dead-reckoned frame's 0.4 m/s before).
    for _ in range(200):
        vehicle.step(0.05)
        own.update()
    pose = own.pose()
    assert pose is not None and np.allclose(pose.p_ned_m, vehicle.p_ned_m, atol=1e-6)
    est = tracker.estimate()
    assert est is not None
    assert np.allclose(est.p_ned_m, truth, atol=0.1), est.p_ned_m - truth
    assert est.velocity_std_m_s >= 0.2  # not trusted for the feed-forward while blind
    tracker.fly_blind_on_gps()  # a second call changes nothing
    assert tracker.estimate() is not None
    tracker.fly_on_vision()
    assert own.dead_reckoning
    own.update()
    again = own.pose()
    assert again is not None and np.allclose(again.p_ned_m, vehicle.p_ned_m, atol=1e-6)
    assert tracker.receiver_gps_ned_m(7) is not None
