"""The dispense gate in the mission (fake world, simulated clock): the camera sees the slide ends
move while the pusher runs -> the push stops and the battery stays aboard; slide ends that never
keep still -> no push at all and a named safe end."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from structlog.testing import capture_logs

from aerobridge.missions.outcomes import SafeState
from tests.missions.missions_world import World, make_world
from tests.missions.test_missions_trace import (
    EBS_TO_LOCK,
    Watch,
    assert_slides_closed,
    events,
    fly,
    sortie,
    trace,
)


def jolt_pushes(world: World, pushes: int, shift_m: float = 0.02, for_s: float = 0.3) -> list[int]:
    """The board seems to drop ``shift_m`` for ``for_s`` right after each of the first
    ``pushes`` dispense commands (as a gust under the receiver would look). Returns the calls."""
    original = world.ebs_payload.dispense
    calls: list[int] = []

    async def restore() -> None:
        await world.clock.sleep(for_s)
        world.camera.shift_ned_m = np.zeros(3)

    async def dispense(slot: int, timeout_s: float) -> None:
        calls.append(slot)
        if len(calls) <= pushes:
            world.camera.shift_ned_m = np.array([0.0, 0.0, shift_m])
            restorer = asyncio.get_running_loop().create_task(restore())
            restorers.add(restorer)
            restorer.add_done_callback(restorers.discard)
        await original(slot, timeout_s)

    restorers: set[asyncio.Task[None]] = set()
    world.ebs_payload.dispense = dispense  # type: ignore[method-assign]
    return calls


# A seed whose handoff, unjolted, pushes once and delivers: the jolt is then what stops the push
# (at seed 1 the hold's own wander stopped it, lateral 1.4 cm, once the search flew on GPS).
JOLT_SEED = 9


async def test_unjolted_the_seed_pushes_once() -> None:
    world = make_world(seed=JOLT_SEED)
    with capture_logs() as logs:
        await fly(world)
    ebs = [e for e in events(logs, "ebs") if e.startswith("payload.dispense")]
    assert ebs == ["payload.dispense.start", "payload.dispense.done"]


async def test_a_push_the_camera_sees_go_wrong_is_stopped_and_the_battery_delivered_later() -> None:
    world = make_world(seed=JOLT_SEED)
    calls = jolt_pushes(world, pushes=1)
    with capture_logs() as logs:
        await fly(world)
    assert trace(logs, "ebs")[-1] == ("completed", "landed")
    ebs = [e for e in events(logs, "ebs") if e.startswith("payload.dispense")]
    assert ebs == [
        "payload.dispense.start",
        "payload.dispense.stopped",
        "payload.dispense.start",
        "payload.dispense.done",
    ]
    stopped = next(e for e in logs if e["event"] == "payload.dispense.stopped")
    # The board 2 cm lower, then back: the mouth moves along the 45 deg slide and off its floor
    # (the law chases the jump, so the end can read above or below); never across it.
    assert stopped["reason"].split(" ")[0] in ("above", "below", "overlap", "gap"), stopped
    assert calls == [0, 0]  # the same battery, still in its slot after the stop
    assert await world.ebs_payload.slots() == (False, True, True)
    assert world.rec_payload.ir_blocked()
    assert_slides_closed(world)


async def test_every_push_jolted_gives_up_with_the_batteries_aboard() -> None:
    world = make_world(seed=1)
    max_stops = world.ebs_ctx.m.dispense_gate.max_stops
    calls = jolt_pushes(world, pushes=100)
    with capture_logs() as logs:
        await fly(world)
    t = trace(logs, "ebs")
    assert t[: len(sortie(*EBS_TO_LOCK, "lock"))] == sortie(*EBS_TO_LOCK, "lock")
    assert ("exited", "handoff", "timeout") in t
    aborted = next(e for e in logs if e["event"] == "mission.aborted" and e["component"] == "ebs")
    assert aborted["phase"] == "handoff"
    assert aborted["reason"] == f"dispense gate broke {max_stops + 1} times"
    assert world.results["ebs"].safe_state is SafeState.RETURNING
    assert len(calls) == max_stops + 1
    assert await world.ebs_payload.slots() == (True, True, True)
    assert not world.rec_payload.ir_blocked()
    assert_slides_closed(world)


@pytest.mark.parametrize("gate", [True, False])
async def test_slide_ends_that_never_keep_still_get_no_push_and_a_safe_end(gate: bool) -> None:
    """The board seems to wobble 6 mm either way every 0.3 s through the handoff: the lock holds
    on the filtered estimate, the gate never opens, the handoff times out with every battery
    aboard. (Without the gate, the paper's rule, the same world gets a push.)"""
    world = make_world(
        seed=2,
        mission_overrides={"timeouts": {"handoff_s": 20.0}, "dispense_gate": {"enabled": gate}},
    )
    watch = Watch(world)

    async def wobble() -> None:
        sign = 1.0
        while True:
            world.camera.shift_ned_m = np.array([0.0, 0.006 * sign, 0.0])
            sign = -sign
            await world.clock.sleep(0.3)

    tasks: list[asyncio.Task[None]] = []
    watch.on_phase("handoff", lambda: tasks.append(asyncio.create_task(wobble())))
    try:
        with capture_logs() as logs:
            await fly(world, watch)
    finally:
        for task in tasks:
            task.cancel()
    assert watch.fired == ["handoff"]
    ebs = events(logs, "ebs")
    if not gate:
        assert "payload.dispense.start" in ebs
        return
    assert "payload.dispense.start" not in ebs
    assert "handoff.gate.waiting" in ebs
    aborted = next(e for e in logs if e["event"] == "mission.aborted" and e["component"] == "ebs")
    assert aborted["phase"] == "handoff" and "took over" in aborted["reason"]
    assert world.results["ebs"].safe_state is SafeState.RETURNING
    assert await world.ebs_payload.slots() == (True, True, True)
    assert_slides_closed(world)
