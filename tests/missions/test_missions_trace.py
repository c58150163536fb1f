"""Both missions against fakes on simulated time: the ordered event trace of a nominal handoff
and of every abort path, each ending in its named safe state with both slides closed."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, MutableMapping, Sequence
from typing import Any

import numpy as np
import pytest
from structlog.testing import capture_logs

from aerobridge.flight.types import FlightMode
from aerobridge.link.messages import AbortReason
from aerobridge.missions.fakes import PayloadFaults
from aerobridge.missions.outcomes import SafeState
from aerobridge.missions.ports import HandoffAbort, SlideState
from tests.missions.missions_world import World, make_world, start_receiver_flying

Logs = Sequence[MutableMapping[str, Any]]

KEY_EVENTS = {
    "phase.entered",
    "phase.exited",
    "mission.aborted",
    "mission.completed",
}


def trace(logs: Logs, component: str, aborts: bool = False) -> list[tuple[str, ...]]:
    """The ordered phase trace; the abort phases (``abort_*``) only with ``aborts``."""
    out: list[tuple[str, ...]] = []
    for e in logs:
        if e.get("component") != component or e["event"] not in KEY_EVENTS:
            continue
        if not aborts and str(e.get("phase", "")).startswith("abort_"):
            continue
        if e["event"] == "phase.entered":
            out.append(("entered", e["phase"]))
        elif e["event"] == "phase.exited":
            out.append(("exited", e["phase"], e["result"]))
        elif e["event"] == "mission.aborted":
            out.append(("aborted", e["phase"], e["safe_state"]))
        else:
            out.append(("completed", e["safe_state"]))
    return out


def events(logs: Logs, component: str) -> list[str]:
    return [e["event"] for e in logs if e.get("component") == component]


def sortie(*phases_ok: str) -> list[tuple[str, ...]]:
    out: list[tuple[str, ...]] = []
    for p in phases_ok:
        out += [("entered", p), ("exited", p, "success")]
    return out


EBS_TO_LOCK = ("wait_request", "takeoff", "transit", "acquire")


class Watch:
    """Samples the true geometry every 50 ms of simulated time; fires faults on phase entry."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.min_keepout_m = math.inf
        self.triggers: list[tuple[str, Callable[[], None]]] = []
        self.fired: list[str] = []

    def on_phase(self, name: str, action: Callable[[], None]) -> None:
        self.triggers.append((name, action))

    async def run(self) -> None:
        w = self.world
        while True:
            await w.clock.sleep(0.05)
            e = w.ebs_vehicle.truth
            for v in (w.rec_vehicle, w.rec2_vehicle):
                if v is not None and e.in_air and v.truth.in_air:
                    r = v.truth
                    self.min_keepout_m = min(
                        self.min_keepout_m, math.hypot(*(e.p_ned_m[0:2] - r.p_ned_m[0:2]))
                    )
            current = w.ebs.runner.current
            for name, action in list(self.triggers):
                if current is not None and current.name == name:
                    self.triggers.remove((name, action))
                    self.fired.append(name)
                    action()


async def fly(
    world: World, watch: Watch | None = None, stop_ebs_when_receiver_done: bool = False
) -> None:
    watch = watch or Watch(world)
    await start_receiver_flying(world)
    watcher = asyncio.create_task(watch.run())

    async def ebs() -> None:
        world.results["ebs"] = await world.ebs.run(sorties=1)

    async def rec() -> None:
        world.results["receiver"] = await world.receiver.run()
        if stop_ebs_when_receiver_done:
            world.ebs.request_stop("test over")

    async def rec2() -> None:
        if world.receiver2 is not None:
            world.results["receiver2"] = await world.receiver2.run()

    try:
        await asyncio.wait_for(asyncio.gather(ebs(), rec(), rec2()), 120.0)
    finally:
        watcher.cancel()
    assert watch.min_keepout_m > world.ebs.ctx.m.safety.keepout_radius_m


def assert_slides_closed(world: World) -> None:
    assert world.ebs_payload.slide_state() is SlideState.CLOSED
    assert world.rec_payload.slide_state() is SlideState.CLOSED


async def test_nominal_handoff_trace() -> None:
    world = make_world(seed=1)
    with capture_logs() as logs:
        await fly(world)
    assert trace(logs, "ebs") == [
        *sortie(*EBS_TO_LOCK, "lock", "handoff", "back_off", "return"),
        ("completed", "landed"),
    ]
    assert trace(logs, "receiver") == [
        *sortie("request", "hold_for_service", "resume"),
        ("completed", "holding"),
    ]
    # (A go-round may come first when the GPS errors put the EBS off-side: tested below.)
    ebs_events = [
        e
        for e in events(logs, "ebs")
        if e.startswith(("handoff.", "payload.", "request.", "vision.", "lock."))
        and e != "lock.go_round"
        and e != "handoff.gate.waiting"  # as often as the fake world's noise says
        and e not in ("lock.held_out", "lock.at_pose")  # so is a hold wandering for a while
    ]
    held = [e for e in events(logs, "ebs") if e in ("lock.held_out", "lock.at_pose")]
    assert not held or held[-1] == "lock.at_pose"  # at the pose when it locked
    # A push the gate stops (the fake world's wander moved the slide ends) is tried again with
    # the same battery: drop each stopped try, the rest is one delivery as before.
    stopped = ["handoff.gate.open", "payload.dispense.start", "payload.dispense.stopped"]
    while any(ebs_events[i : i + 3] == stopped for i in range(len(ebs_events))):
        i = next(i for i in range(len(ebs_events)) if ebs_events[i : i + 3] == stopped)
        del ebs_events[i : i + 3]
    assert ebs_events == [
        "request.received",
        "request.accepted",
        "vision.acquired",
        "lock.acquired",
        "handoff.prepare",
        "handoff.ready",
        "handoff.commit",
        "payload.slide.opening",
        "handoff.gate.open",
        "payload.dispense.start",
        "payload.dispense.done",
        "handoff.received",
        "payload.slide.closed",
        "handoff.done",
    ]
    rec_events = [e for e in events(logs, "receiver") if e.startswith(("handoff.", "payload."))]
    assert rec_events == [
        "handoff.prepare",
        "handoff.ready",
        "handoff.commit",
        "payload.slide.opening",
        "payload.slide.open",
        "handoff.received",
        "payload.slide.closed",
        "handoff.done",
    ]
    assert_slides_closed(world)
    assert await world.ebs_payload.slots() == (False, True, True)
    assert world.rec_payload.ir_blocked()  # the battery is aboard
    assert world.results["ebs"].safe_state is SafeState.LANDED
    assert not world.ebs_vehicle.truth.in_air
    # The dispense happened at the handoff pose within the paper's tolerance.
    start = next(e for e in logs if e["event"] == "payload.dispense.start")
    assert start["error_m"] <= 0.02
    # Each phase change reached the ground station as a STATUSTEXT.
    texts = [t for _, t in world.ebs_vehicle.status_texts]
    assert "EBS: lock" in texts and "EBS: handoff" in texts


def _land_and_disarm(world: World) -> None:
    truth = world.ebs_vehicle.truth
    truth.in_air = False
    truth.armed = False


async def _run_abort(world: World, phase: str, action: Callable[[World], None]) -> Logs:
    watch = Watch(world)
    watch.on_phase(phase, lambda: action(world))
    with capture_logs() as logs:
        await fly(world, watch)
    assert watch.fired == [phase]
    assert_slides_closed(world)
    return logs


# The abort code the EBS gives the receiver for each of the abort paths below.
ABORT_CODES = {
    "link lost": AbortReason.PEER_LOST,
    "offboard deactivated": AbortReason.AUTOPILOT,
    "vehicle connection lost": AbortReason.VEHICLE,
    "battery low": AbortReason.VEHICLE,
    "stop requested": AbortReason.OPERATOR,
    "vehicle disarmed": AbortReason.VEHICLE,
    "unexpected flight mode posctl": AbortReason.AUTOPILOT,
}


@pytest.mark.parametrize(
    ("phase", "fault", "failed_phase", "result", "safe_state", "reason"),
    [
        # Link lost during the handoff: the receiver goes quiet.
        (
            "handoff",
            lambda w: w.net.set_down(True),
            "handoff",
            "interrupted",
            "returning",
            "link lost",
        ),
        # ... and before it: an EBS does not fly on to, or lock onto, a receiver it cannot hear
        # (the fault suite's link_loss_transit locked and went over the receiver).
        (
            "lock",
            lambda w: w.net.set_down(True),
            "lock",
            "interrupted",
            "returning",
            "link lost",
        ),
        # PX4 left offboard by itself (failsafe or pilot): stop commanding.
        (
            "lock",
            lambda w: w.ebs_vehicle.inject_mode(FlightMode.HOLD),
            "lock",
            "deactivated",
            "autopilot",
            "offboard deactivated",
        ),
        # The vehicle stops talking to the companion computer.
        (
            "handoff",
            lambda w: w.ebs_vehicle.set_link_up(False),
            "handoff",
            "interrupted",
            "autopilot",
            "vehicle connection lost",
        ),
        # Battery below the abort threshold in the air.
        (
            "acquire",
            lambda w: w.ebs_vehicle.set_battery_percent(20.0),
            "acquire",
            "interrupted",
            "returning",
            "battery low",
        ),
        # SIGTERM / Ctrl-C in the air.
        (
            "handoff",
            lambda w: w.ebs.request_stop("SIGTERM"),
            "handoff",
            "interrupted",
            "returning",
            "stop requested",
        ),
        # PX4's land detector disarmed it (it stays in OFFBOARD, as PX4 does): seen at once,
        # no setpoints go on to a disarmed vehicle.
        ("lock", _land_and_disarm, "lock", "interrupted", "landed", "vehicle disarmed"),
        # The pilot switched to position mode on the way: the mission lets go.
        (
            "transit",
            lambda w: w.ebs_vehicle.inject_mode(FlightMode.POSCTL),
            "transit",
            "deactivated",
            "autopilot",
            "unexpected flight mode posctl",
        ),
    ],
    ids=[
        "lost_link",
        "lost_link_in_lock",
        "offboard_deactivated",
        "vehicle_lost",
        "battery_low",
        "sigterm",
        "disarmed_by_land_detector",
        "pilot_takeover_in_transit",
    ],
)
async def test_ebs_abort_paths(
    phase: str,
    fault: Callable[[World], None],
    failed_phase: str,
    result: str,
    safe_state: str,
    reason: str,
) -> None:
    world = make_world(seed=3)
    logs = await _run_abort(world, phase, fault)
    before = (
        EBS_TO_LOCK[: EBS_TO_LOCK.index(failed_phase)]
        if failed_phase in EBS_TO_LOCK
        else EBS_TO_LOCK
    )
    if failed_phase == "handoff":
        before = (*EBS_TO_LOCK, "lock")
    assert trace(logs, "ebs") == [
        *sortie(*before),
        ("entered", failed_phase),
        ("exited", failed_phase, result),
        ("aborted", failed_phase, safe_state),
    ]
    aborted = next(e for e in logs if e["event"] == "mission.aborted" and e["component"] == "ebs")
    assert reason in aborted["reason"]
    assert world.results["ebs"].safe_state.value == safe_state
    # The receiver ends holding with its slide closed, whatever broke on the EBS side (told by
    # the EBS's abort; with the link down before the handoff it gives the silent EBS up after
    # receiver.ebs_silence_s: it used to wait out its 900 s service timeout).
    assert trace(logs, "receiver") == [
        *sortie("request"),
        ("entered", "hold_for_service"),
        ("exited", "hold_for_service", "interrupted"),
        ("aborted", "hold_for_service", "holding"),
    ]
    if reason == "link lost" and failed_phase != "handoff":
        rx = next(
            e for e in logs if e["event"] == "mission.aborted" and e["component"] == "receiver"
        )
        assert "EBS not heard" in rx["reason"], rx
    assert world.rec_vehicle.truth.mode is FlightMode.HOLD
    if safe_state == "returning":
        assert world.ebs_vehicle.truth.mode is FlightMode.RETURN_TO_LAUNCH
    # What the receiver was told, typed: never OTHER for a cause the EBS knows.
    told = [m for _, m in world.net.endpoints[1].sent if isinstance(m, HandoffAbort)]
    if told:
        assert told[-1].code is ABORT_CODES[reason], (told[-1].reason, told[-1].code)


async def test_marker_lost_for_good_backs_out_once_then_returns() -> None:
    """Lens covered in the lock: the lock ends ``lost``, the EBS backs out to look again
    (bounded in time), sees nothing and returns; the receiver is never left with an open
    slide."""
    world = make_world(seed=3)
    logs = await _run_abort(world, "lock", lambda w: setattr(w.camera, "blind", True))
    assert trace(logs, "ebs") == [
        *sortie(*EBS_TO_LOCK),
        ("entered", "lock"),
        ("exited", "lock", "lost"),
        ("entered", "reacquire"),
        ("exited", "reacquire", "timeout"),
        ("aborted", "reacquire", "returning"),
    ]
    assert "reacquire took over" in world.results["ebs"].reason
    assert world.ebs_vehicle.truth.mode is FlightMode.RETURN_TO_LAUNCH
    assert world.rec_vehicle.truth.mode is FlightMode.HOLD


async def test_marker_occluded_in_the_lock_is_reacquired_and_the_battery_delivered() -> None:
    """Covered for a few seconds in the lock (a go-round that lost it, a bird): the EBS backs
    out, sees the board again, locks afresh and hands over."""
    world = make_world(seed=3)
    watch = Watch(world)

    def cover() -> None:
        world.camera.blind = True

    async def uncover_later() -> None:
        await world.clock.sleep(1.5)
        world.camera.blind = False

    tasks: list[asyncio.Task[None]] = []
    watch.on_phase("lock", cover)
    watch.on_phase("reacquire", lambda: tasks.append(asyncio.create_task(uncover_later())))
    with capture_logs() as logs:
        await fly(world, watch)
    assert watch.fired == ["lock", "reacquire"]
    t = trace(logs, "ebs")
    expected = [
        *sortie(*EBS_TO_LOCK),
        ("entered", "lock"),
        ("exited", "lock", "lost"),
        *sortie("reacquire", "lock", "handoff"),
    ]
    assert t[: len(expected)] == expected
    assert t[-1] == ("completed", "landed")
    assert world.rec_payload.ir_blocked()  # the battery is aboard
    assert_slides_closed(world)
    start = next(e for e in logs if e["event"] == "payload.dispense.start")
    assert start["error_m"] <= 0.02


async def test_payload_fault_aborts_and_closes_both_slides() -> None:
    world = make_world(seed=4, ebs_faults=PayloadFaults(slide_jam=True))
    with capture_logs() as logs:
        await fly(world)
    assert trace(logs, "ebs")[-3:] == [
        ("entered", "handoff"),
        ("exited", "handoff", "rejected"),
        ("aborted", "handoff", "returning"),
    ]
    aborted = next(e for e in logs if e["event"] == "mission.aborted" and e["component"] == "ebs")
    assert "payload fault" in aborted["reason"]
    rec_events = [e for e in events(logs, "receiver") if e.startswith(("handoff.", "payload."))]
    # The receiver had opened on the commit; the EBS abort made it close again.
    assert rec_events[-3:] == [
        "payload.slide.opening",
        "payload.slide.open",
        "payload.slide.closed",
    ]
    assert trace(logs, "receiver")[-1] == ("aborted", "hold_for_service", "holding")
    assert_slides_closed(world)
    assert await world.ebs_payload.slots() == (True, True, True)


async def test_blind_camera_rules_nothing_out_and_the_search_is_bounded() -> None:
    """A covered lens delivers frames that show nothing: no look may shrink the keep-out, and
    the search ends after its look budget in a named outcome."""
    world = make_world(seed=5, mission_overrides={"search": {"max_looks": 4}})
    world.camera.blind = True
    with capture_logs() as logs:
        await fly(world)
    assert trace(logs, "ebs") == [
        *sortie(*EBS_TO_LOCK[:-1]),
        ("entered", "acquire"),
        ("exited", "acquire", "timeout"),
        ("aborted", "acquire", "returning"),
    ]
    ebs = [e for e in logs if e.get("component") == "ebs"]
    assert [e["look"] for e in ebs if e["event"] == "search.look_blind"] == [1, 2, 3, 4]
    assert not [e for e in ebs if e["event"] == "search.look"]
    assert "search exhausted" in world.results["ebs"].reason
    assert "0 % of its GPS uncertainty ruled out in 4 looks" in world.results["ebs"].reason
    assert_slides_closed(world)


async def test_search_finds_a_receiver_far_off_its_gps_position() -> None:
    """The receiver's GPS is 2 m off toward the far side: the first look misses it, empty
    looks rule out the near ground and the EBS finds it without entering its keep-out."""
    world = make_world(seed=8, gps_sigma_m=0.0)
    # The report is 2 m short of the truth, toward the EBS's side (south-west): the receiver
    # really is 2 m further out than it says.
    world.rec_vehicle.gps_offset_ned_m = np.array([-1.7, -1.0, 0.0])
    with capture_logs() as logs:
        await fly(world)
    ebs = [e for e in logs if e.get("component") == "ebs"]
    looks = [e for e in ebs if e["event"] == "search.look"]
    acquired = [e for e in ebs if e["event"] == "vision.acquired"]
    assert looks and acquired
    assert acquired[0]["looks"] >= 2
    assert trace(logs, "ebs")[-1] == ("completed", "landed")


async def test_unsigned_request_is_rejected_with_reason() -> None:
    world = make_world(seed=6, signed=False)
    with capture_logs() as logs:
        await fly(world, stop_ebs_when_receiver_done=True)
    rejected = [e for e in logs if e["event"] == "request.rejected" and e["component"] == "ebs"]
    assert rejected and rejected[0]["reason"] == "not signed with the fleet key"
    assert trace(logs, "receiver") == [
        ("entered", "request"),
        ("exited", "request", "rejected"),
        ("aborted", "request", "holding"),
    ]
    assert trace(logs, "ebs") == [
        ("entered", "wait_request"),
        ("exited", "wait_request", "interrupted"),
        ("aborted", "wait_request", "landed"),
    ]
    assert not world.ebs_vehicle.truth.armed


async def test_go_round_when_receiver_turned_never_crosses_keepout() -> None:
    world = make_world(seed=7)

    def turn() -> None:
        # The receiver yaws 100 deg while the EBS is on its way down: it arrives off-side.
        r = world.rec_vehicle.truth
        r.yaw_deg = (r.yaw_deg + 100.0 + 180.0) % 360.0 - 180.0

    watch = Watch(world)
    watch.on_phase("transit", turn)
    with capture_logs() as logs:
        await fly(world, watch)
    lock_events = [e["event"] for e in logs if e["event"].startswith("lock.")]
    assert [e for e in lock_events if e not in ("lock.held_out", "lock.at_pose")] == [
        "lock.go_round",
        "lock.acquired",
    ]
    assert trace(logs, "ebs")[-1] == ("completed", "landed")
    assert world.rec_payload.ir_blocked()


async def test_two_receivers_served_in_one_sortie() -> None:
    world = make_world(seed=2, second_receiver_ned_m=(10.0, 30.0))
    with capture_logs() as logs:
        await fly(world)
    near = ("transit", "acquire", "lock", "handoff", "back_off")
    assert trace(logs, "ebs") == [
        *sortie("wait_request", "takeoff", *near, *near, "return"),
        ("completed", "landed"),
    ]
    ebs_logs = [e for e in logs if e.get("component") == "ebs"]
    accepted = [e["receiver"] for e in ebs_logs if e["event"] == "request.accepted"]
    done = [e["receiver"] for e in ebs_logs if e["event"] == "handoff.done"]
    assert sorted(accepted) == [2, 3] and done == accepted  # served in the order accepted
    assert await world.ebs_payload.slots() == (False, False, True)
    assert world.rec2_payload is not None
    assert world.rec_payload.ir_blocked() and world.rec2_payload.ir_blocked()
    assert world.results["receiver"].completed and world.results["receiver2"].completed
    assert_slides_closed(world)
    assert world.rec2_payload.slide_state() is SlideState.CLOSED


async def test_the_way_home_goes_round_the_receiver() -> None:
    """Served from the side away from home, the straight line home crosses the receiver's
    column: the return first goes round it at its height (``fly`` asserts the EBS never came
    within the keep-out of the receiver, the return included)."""
    world = make_world(seed=9, receiver_yaw_deg=-150.0)  # its back faces away from home
    with capture_logs() as logs:
        await fly(world)
    plans = [e for e in logs if e["event"] == "approach.plan" and e["phase"] == "return"]
    assert plans and "depart" in plans[0]["legs"]
    assert trace(logs, "ebs")[-1] == ("completed", "landed")


@pytest.mark.parametrize("phase", ["lock", "handoff"])
async def test_receiver_taken_over_by_its_autopilot_is_left_to_it_and_the_ebs_backs_off(
    phase: str,
) -> None:
    """The receiver's PX4 lands it (a battery failsafe) while it is served: its app tells the
    EBS and leaves the vehicle to the autopilot (a HOLD now would fight the failsafe); the EBS
    backs off and returns instead of following it down."""
    world = make_world(seed=3)
    logs = await _run_abort(world, phase, lambda w: w.rec_vehicle.inject_mode(FlightMode.LAND))
    rx = next(e for e in logs if e["event"] == "mission.aborted" and e["component"] == "receiver")
    assert rx["phase"] == "hold_for_service"
    assert "autopilot took over: land" in rx["reason"]
    assert rx["safe_state"] == "autopilot"
    assert world.rec_vehicle.truth.mode is FlightMode.LAND
    ebs = next(e for e in logs if e["event"] == "mission.aborted" and e["component"] == "ebs")
    assert ebs["phase"] == phase
    assert "receiver aborted: autopilot took over" in ebs["reason"]
    assert world.results["ebs"].safe_state is SafeState.RETURNING
    assert world.ebs_vehicle.truth.mode is FlightMode.RETURN_TO_LAUNCH


async def test_ebs_gives_up_a_receiver_whose_status_says_it_has_landed() -> None:
    """Even without the receiver's word (an app that does not watch its autopilot), a status
    saying it is no longer in the air ends the service."""
    world = make_world(seed=3)

    def landed(w: World) -> None:
        w.receiver.ctx.takeover = lambda _now: None  # type: ignore[method-assign,assignment]
        w.receiver.ctx.airborne = lambda: False  # type: ignore[method-assign]

    logs = await _run_abort(world, "lock", landed)
    ebs = next(e for e in logs if e["event"] == "mission.aborted" and e["component"] == "ebs")
    assert ebs["phase"] == "lock"
    assert "receiver no longer in the air" in ebs["reason"]
    assert world.results["ebs"].safe_state is SafeState.RETURNING


async def test_a_battery_that_never_leaves_its_slot_ends_the_handoff_with_nothing_lost() -> None:
    """The pusher runs, the battery stays (``battery_stuck`` on the sim board, which the honest
    world's lock does not yet reach): whether the push times out or the gate stops it first, the
    EBS closes both slides and returns with its magazine as it was; the receiver holds."""
    world = make_world(seed=4, ebs_faults=PayloadFaults(dispense_jam=True))
    with capture_logs() as logs:
        await fly(world)
    ebs = trace(logs, "ebs")
    assert ebs[-3][:2] == ("entered", "handoff") and ebs[-2][:2] == ("exited", "handoff")
    assert ebs[-2][2] != "success"
    assert ebs[-1] == ("aborted", "handoff", "returning")
    assert "payload.dispense.start" in events(logs, "ebs")
    assert trace(logs, "receiver")[-1] == ("aborted", "hold_for_service", "holding")
    assert_slides_closed(world)
    assert await world.ebs_payload.slots() == (True, True, True)
    assert world.results["receiver"].safe_state is SafeState.HOLDING


async def test_a_receiver_asking_anew_mid_service_ends_the_handoff() -> None:
    """A new request id from the receiver being served is its app restarted (retries keep
    their id): what it knew of the handoff is gone, so the EBS ends the service (backs off and
    returns) and refuses the new request as busy meanwhile, instead of answering "already
    accepted" and going on with a receiver that does not know it."""
    from aerobridge.missions.ports import BatteryRequest

    world = make_world(seed=3)
    sent: list[asyncio.Task[None]] = []

    def ask_anew(w: World) -> None:
        ctx = w.receiver.ctx
        status = ctx.status()
        assert status is not None
        again = BatteryRequest(123456, status.position, status.yaw_deg, 80.0, 0.0)
        sent.append(asyncio.get_running_loop().create_task(ctx.link.send(ctx.ebs_id, again)))

    logs = await _run_abort(world, "lock", ask_anew)
    assert sent and sent[0].done()
    renewed = next(e for e in logs if e["event"] == "request.renewed_in_service")
    assert renewed["request_id"] == 123456
    ebs = next(e for e in logs if e["event"] == "mission.aborted" and e["component"] == "ebs")
    assert ebs["phase"] == "lock" and "receiver asked anew" in ebs["reason"]
    assert world.results["ebs"].safe_state is SafeState.RETURNING
    assert world.results["receiver"].safe_state is SafeState.HOLDING
