"""The hold on acceleration setpoints (``mission.hold_accel``) in the missions' fake world: what
is sent when, and that the service still ends as it should."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

import pytest
from structlog.testing import capture_logs

from aerobridge.flight.types import AccelerationNed, VelocityBody
from tests.missions.missions_world import World, make_world
from tests.missions.test_missions_trace import EBS_TO_LOCK, Watch, fly, sortie, trace

ACCEL = {"hold_accel": {"enabled": True}}


def record_setpoints(
    world: World, on_accel: Callable[[int], None] | None = None
) -> list[tuple[float, str, Any]]:
    """Every offboard setpoint the EBS sends, with the phase it was sent in; ``on_accel`` is
    called with the count after each acceleration."""
    sent: list[tuple[float, str, Any]] = []
    accels = [0]
    v = world.ebs_vehicle
    accel, body = v.set_acceleration_ned, v.set_velocity_body

    def phase() -> str:
        cur = world.ebs.runner.current
        return cur.name if cur is not None else ""

    async def spy_accel(sp: AccelerationNed) -> None:
        sent.append((world.clock.now(), phase(), sp))
        await accel(sp)
        accels[0] += 1
        if on_accel is not None:
            on_accel(accels[0])

    async def spy_body(sp: VelocityBody) -> None:
        sent.append((world.clock.now(), phase(), sp))
        await body(sp)

    v.set_acceleration_ned = spy_accel  # type: ignore[method-assign, assignment]
    v.set_velocity_body = spy_body  # type: ignore[method-assign, assignment]
    return sent


async def test_the_hold_flies_accelerations_and_delivers() -> None:
    world = make_world(seed=1, mission_overrides=ACCEL)
    sent = record_setpoints(world)
    with capture_logs() as logs:
        await fly(world)
    assert trace(logs, "ebs")[-1] == ("completed", "landed")
    assert ("exited", "handoff", "success") in trace(logs, "ebs")
    accels = [(t, ph) for t, ph, sp in sent if isinstance(sp, AccelerationNed)]
    assert accels, "the hold never flew an acceleration setpoint"
    # Only in the lock and the handoff's hold, never in the approach, the search or the return.
    assert {ph for _, ph in accels} <= {"lock", "handoff"}, {ph for _, ph in accels}
    assert all(isinstance(sp, VelocityBody) for _, ph, sp in sent if ph in EBS_TO_LOCK)
    # Whatever the hold sent stays inside the configured output.
    m = world.ebs.ctx.m.hold_accel
    for _, _, sp in sent:
        if isinstance(sp, AccelerationNed):
            assert (sp.north_m_s2**2 + sp.east_m_s2**2) ** 0.5 <= m.max_horizontal_m_s2 + 1e-9
            assert abs(sp.down_m_s2) <= m.max_vertical_m_s2 + 1e-9


async def test_a_blind_moment_in_the_hold_goes_back_to_velocity_setpoints() -> None:
    """Covered in the lock: from the first step the board is stale on, no acceleration is
    repeated (it would keep accelerating); the EBS backs out on velocity setpoints, re-acquires
    and hands over."""
    world = make_world(seed=3, mission_overrides=ACCEL)
    covered: list[float] = []

    def cover_after_a_second_of_hold(n: int) -> None:
        if n == 20 and not covered:  # 1 s of the hold at 20 Hz
            covered.append(world.clock.now())
            world.camera.blind = True

    sent = record_setpoints(world, cover_after_a_second_of_hold)
    watch = Watch(world)

    async def uncover_later() -> None:
        await world.clock.sleep(1.5)
        world.camera.blind = False

    tasks: list[asyncio.Task[None]] = []
    watch.on_phase("reacquire", lambda: tasks.append(asyncio.create_task(uncover_later())))
    with capture_logs() as logs:
        await fly(world, watch)
    if not covered:
        pytest.fail("the lock ended before the hold flew an acceleration setpoint")
    t = trace(logs, "ebs")
    assert ("exited", "lock", "lost") in t
    assert t[-1] == ("completed", "landed")
    assert sortie("reacquire")[0] in t
    stale_s = world.ebs.ctx.m.safety.vision_stale_s
    # The camera's last frame before the cover may still be in flight: allow one frame period,
    # then the board's age passes vision_stale_s and velocity setpoints take over.
    blind_from = covered[0] + stale_s + 0.1
    blind_until = covered[0] + 1.5
    during = [sp for ts, _, sp in sent if blind_from <= ts <= blind_until]
    assert during and all(isinstance(sp, VelocityBody) for sp in during), during[:5]
    switches = [e["actuation"] for e in logs if e["event"] == "lock.actuation"]
    assert switches[:2] == ["acceleration", "velocity"], switches
