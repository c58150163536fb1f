"""Fakes of the link, the payload boards and the camera, behaving like the real parts where the
missions can tell: the link has latency and can drop (peers then go quiet), the payload has travel
times and injectable faults, the camera produces board poses from the true geometry of two
``FakeVehicle``s with noise, latency, a field of view and a range limit. All run on an injected
clock (``SimClock`` in tests)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from aerobridge.clock import Clock
from aerobridge.control.relative import CameraMount, OwnPose, board_in_camera
from aerobridge.control.search import CameraFootprint
from aerobridge.flight.fake import FakeVehicle
from aerobridge.log import get_logger
from aerobridge.missions.ports import Inbound, LinkDown, LinkMessage, PayloadFault, SlideState
from aerobridge.vision.types import BoardPose

# --- link ----------------------------------------------------------------------------------------


class FakeLinkNetwork:
    """A radio channel between endpoints; ``set_down(True)`` drops everything (link loss)."""

    def __init__(self, clock: Clock, latency_s: float = 0.01, peer_lost_s: float = 3.0) -> None:
        self.clock = clock
        self.latency_s = latency_s
        self.peer_lost_s = peer_lost_s
        self.down = False
        self.endpoints: dict[int, FakeLinkEndpoint] = {}

    def endpoint(self, system_id: int, signed: bool = True) -> FakeLinkEndpoint:
        ep = FakeLinkEndpoint(self, system_id, signed)
        self.endpoints[system_id] = ep
        return ep

    def set_down(self, down: bool) -> None:
        self.down = down


@dataclass(order=True)
class _InFlight:
    t_deliver_s: float
    seq: int
    inbound: Inbound = field(compare=False)


class FakeLinkEndpoint:
    def __init__(self, net: FakeLinkNetwork, system_id: int, signed: bool) -> None:
        self.net = net
        self.system_id = system_id
        self.signed = signed
        self.closed = False
        self._queue: list[_InFlight] = []
        self._seq = 0
        self._heard: dict[int, float] = {}
        self.sent: list[tuple[int, LinkMessage]] = []

    async def send(self, peer_id: int, message: LinkMessage) -> None:
        if self.closed:
            raise LinkDown("endpoint closed")
        self.sent.append((peer_id, message))
        peer = self.net.endpoints.get(peer_id)
        if self.net.down or peer is None:
            return
        t = self.net.clock.now() + self.net.latency_s
        peer._seq += 1
        peer._queue.append(
            _InFlight(t, peer._seq, Inbound(self.system_id, message, t, self.signed))
        )

    def poll(self) -> list[Inbound]:
        now = self.net.clock.now()
        if not self.net.down and not self.closed:
            # The real session's keep-alive: a live process answers its peers' pings (every
            # 0.5 s), so while it polls its link the others hear it, messages or not.
            for other in self.net.endpoints.values():
                if other is not self:
                    other._heard[self.system_id] = now
        ready = sorted(m for m in self._queue if m.t_deliver_s <= now)
        self._queue = [m for m in self._queue if m.t_deliver_s > now]
        for m in ready:
            sender = m.inbound.sender_id
            self._heard[sender] = max(self._heard.get(sender, m.t_deliver_s), m.t_deliver_s)
        return [m.inbound for m in ready]

    def resume(self, peer_id: int, request_id: int) -> None:
        """Nothing to bind: the fake network carries the missions' messages as they are."""

    def peer_alive(self, peer_id: int) -> bool:
        age = self.peer_silent_s(peer_id)
        return age is not None and age <= self.net.peer_lost_s

    def peer_silent_s(self, peer_id: int) -> float | None:
        t = self._heard.get(peer_id)
        return None if t is None else self.net.clock.now() - t


# --- payload ---------------------------------------------------------------------------------


@dataclass
class PayloadFaults:
    slide_jam: bool = False  # open never completes
    dispense_jam: bool = False


class FakePayload:
    """One payload board: a slide with a travel time, a magazine (EBS) or an IR beam (receiver)."""

    def __init__(
        self,
        clock: Clock,
        role: str,
        slots: tuple[bool, ...] = (),
        travel_s: float = 0.8,
        dispense_s: float = 0.5,
        faults: PayloadFaults | None = None,
    ) -> None:
        self.clock = clock
        self.role = role
        self._slots = list(slots)
        self.travel_s = travel_s
        self.dispense_s = dispense_s
        self.faults = faults or PayloadFaults()
        self._slide = SlideState.CLOSED
        self._arrival_at: float | None = None
        self._ir = False
        self.on_dispensed: Callable[[], None] | None = None
        self.log = get_logger("fake_payload")

    async def open_slide(self, timeout_s: float) -> None:
        if self._slide is SlideState.OPEN:
            return
        self._slide = SlideState.OPENING
        if self.faults.slide_jam:
            await self.clock.sleep(timeout_s)
            self._slide = SlideState.FAULT
            raise PayloadFault(f"{self.role} slide did not open within {timeout_s:g} s (jam)")
        await self.clock.sleep(self.travel_s)
        self._slide = SlideState.OPEN

    async def close_slide(self, timeout_s: float) -> None:
        if self._slide is SlideState.CLOSED:
            return
        self._slide = SlideState.CLOSING
        await self.clock.sleep(self.travel_s)
        self._slide = SlideState.CLOSED

    async def dispense(self, slot: int, timeout_s: float) -> None:
        if self._slide is not SlideState.OPEN:
            raise PayloadFault("dispense refused: slide not open")
        if not (0 <= slot < len(self._slots)) or not self._slots[slot]:
            raise PayloadFault(f"dispense refused: slot {slot} empty")
        if self.faults.dispense_jam:
            await self.clock.sleep(timeout_s)
            raise PayloadFault(f"slot {slot} did not release within {timeout_s:g} s")
        await self.clock.sleep(self.dispense_s)
        self._slots[slot] = False
        if self.on_dispensed is not None:
            self.on_dispensed()

    async def slots(self) -> tuple[bool, ...]:
        return tuple(self._slots)

    def slide_state(self) -> SlideState:
        return self._slide

    def battery_arrives_in(self, delay_s: float) -> None:
        self._arrival_at = self.clock.now() + delay_s

    def ir_blocked(self) -> bool:
        if self._arrival_at is not None and self.clock.now() >= self._arrival_at:
            self._arrival_at = None
            self._ir = self._slide is SlideState.OPEN
        return self._ir


def connect_handoff(
    ebs_payload: FakePayload,
    ebs: FakeVehicle,
    receivers: list[tuple[FakePayload, FakeVehicle]],
    slide_time_s: float = 0.8,
    vertical_m: float = 0.5,
    horizontal_m: float = 0.5,
    tolerance_m: float = 0.1,
) -> None:
    """Mechanics between the boards: a dispensed battery slides into the receiver whose slide is
    open and which is where the slides meet; otherwise it is dropped."""
    log = get_logger("fake_world")

    def dispensed() -> None:
        for payload, vehicle in receivers:
            rel = ebs.truth.p_ned_m - vehicle.truth.p_ned_m
            dh = math.hypot(rel[0], rel[1]) - horizontal_m
            dv = -rel[2] - vertical_m
            if payload.slide_state() is SlideState.OPEN and math.hypot(dh, dv) <= tolerance_m:
                payload.battery_arrives_in(slide_time_s)
                return
        log.warning("fake.battery_dropped")

    ebs_payload.on_dispensed = dispensed


# --- camera --------------------------------------------------------------------------------------


@dataclass
class FakeCameraParams:
    fps: float = 30.0
    latency_s: float = 0.06  # capture to delivery
    stamp_latency_s: float = 0.015  # the stamp is this much after the exposure (as configured)
    position_noise_m: float = 0.002
    yaw_noise_deg: float = 0.3
    outlier_probability: float = 0.0
    # The board is found wherever this model says it is in view: the search's own footprint
    # with a smaller edge margin (a real detector finds it a little beyond the planner's
    # conservative figure). Default: a 1920x1080 camera, 69 deg wide, 45 deg down.
    footprint: CameraFootprint = field(
        default_factory=lambda: replace(
            CameraFootprint.from_intrinsics(1396.8, 1396.8, 1920, 1080, 45.0, 0.0, 0.07, 18.6),
            edge_margin_deg=1.0,
        )
    )


class FakeBoardCamera:
    """Board poses as the EBS camera would see them (the nearest receiver in view): the true
    relative pose at capture, noise, occasional outliers, field-of-view and range limits, then
    the pipeline's latency before the pose is delivered. ``blind = True`` covers the lens."""

    def __init__(
        self,
        clock: Clock,
        ebs: FakeVehicle,
        receivers: list[FakeVehicle],
        mount: CameraMount,
        params: FakeCameraParams | None = None,
        seed: int = 0,
    ) -> None:
        self.clock = clock
        self.ebs = ebs
        self.receivers = receivers
        self.mount = mount
        self.params = params or FakeCameraParams()
        self.rng = np.random.default_rng(seed)
        self.blind = False
        self.localising = True
        # Where the camera believes the board is, off the truth (NED metres): a test's lever for
        # a junction the vision sees move.
        self.shift_ned_m = np.zeros(3)
        self.seq = 0
        self._t_next = 0.0
        self.frames_seen = 0
        self._usable = 0

    def usable_frames(self) -> int:
        return self._usable

    def set_localising(self, on: bool) -> None:
        self.localising = on

    async def start(self) -> None:
        self._t_next = self.clock.now()

    async def close(self) -> None:
        return None

    def _visible(self, own: OwnPose, p_board_ned_m: np.ndarray) -> bool:
        p_cam = own.p_ned_m  # the lens offset (centimetres) does not matter here
        return bool(self.params.footprint.sees(p_cam, own.yaw_deg, p_board_ned_m[None, :])[0])

    async def next(self) -> BoardPose | None:
        p = self.params
        self._t_next = max(self._t_next + 1.0 / p.fps, self.clock.now())
        await self.clock.sleep(self._t_next - self.clock.now())
        t_capture = self.clock.now()
        self.ebs.attitude()  # every vehicle integrates up to the capture time
        e = self.ebs.truth
        own = OwnPose(
            t_capture, e.p_ned_m.copy(), e.v_ned_m_s.copy(), e.roll_deg, e.pitch_deg, e.yaw_deg
        )
        views = []
        for receiver in self.receivers:
            receiver.attitude()
            r = receiver.truth
            R, t = board_in_camera(r.p_ned_m + self.shift_ned_m, r.yaw_deg, own, self.mount)
            views.append((R, t, self._visible(own, r.p_ned_m)))
        self.seq += 1
        await self.clock.sleep(p.latency_s)
        visible = [(float(np.linalg.norm(t)), R, t) for R, t, seen in views if seen]
        if not self.blind:
            self._usable += 1
        if self.blind or not visible:
            return None
        _, R, t = min(visible, key=lambda v: v[0])
        self.frames_seen += 1
        t = t + self.rng.normal(0.0, p.position_noise_m, 3)
        if self.rng.random() < p.outlier_probability:
            t = t + self.rng.normal(0.0, 0.3, 3)
        a = math.radians(float(self.rng.normal(0.0, p.yaw_noise_deg)))
        rz = np.array(
            [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]]
        )
        cov = np.diag([p.position_noise_m**2] * 3 + [math.radians(p.yaw_noise_deg) ** 2] * 3)
        stamp = t_capture + p.stamp_latency_s
        if not self.localising:
            return None  # (after the draws, so a run's noise does not depend on it)
        return BoardPose(stamp, self.seq, (0, 1, 2, 3, 4), R @ rz, t, cov, 0.3)
