"""A receiver that is not steady yet when asked: the EBS asks again (bounded) while it holds the
lock, instead of ending the handoff (fake world, simulated clock).

On PX4 SIH a hovering receiver's EKF velocity is 0.3 m/s median, 0.77 m/s p95, over the 0.35 m/s
steadiness limit 40 % of the time (2026-12-15): the first PX4 lock in 21 s ended on one
"not holding steadily"."""

from __future__ import annotations

from typing import Any

from structlog.testing import capture_logs

from aerobridge.flight.types import Stamped, VelocityNedMeas
from aerobridge.missions.ports import HandoffReady
from tests.missions.missions_world import World, make_world
from tests.missions.test_missions_trace import assert_slides_closed, fly, trace


def unsteady_for(world: World, answers: int) -> list[bool]:
    """The receiver's telemetry shows 0.5 m/s until it has answered ``answers`` PREPAREs not
    ready. Returns its answers (ready or not) in order."""
    said: list[bool] = []
    link = world.receiver.ctx.link
    send, velocity = link.send, world.rec_vehicle.velocity_ned

    async def spy(peer_id: int, message: Any) -> None:
        if isinstance(message, HandoffReady):
            said.append(message.ready)
        await send(peer_id, message)

    def jittery() -> Stamped[VelocityNedMeas] | None:
        v = velocity()
        if v is None or said.count(False) >= answers:
            return v
        return Stamped(VelocityNedMeas(v.value.north_m_s + 0.5, v.value.east_m_s, 0.0), v.t_rx_s)

    link.send = spy  # type: ignore[method-assign]
    world.rec_vehicle.velocity_ned = jittery  # type: ignore[method-assign]
    return said


async def test_a_receiver_not_steady_at_first_is_asked_again_and_served() -> None:
    world = make_world(seed=1)
    said = unsteady_for(world, answers=2)
    with capture_logs() as logs:
        await fly(world)
    assert said == [False, False, True]
    assert trace(logs, "ebs")[-1] == ("completed", "landed")
    attempts = [e["attempt"] for e in logs if e["event"] == "handoff.prepare" and "attempt" in e]
    assert attempts == [1, 2, 3]
    assert world.rec_payload.ir_blocked()
    assert_slides_closed(world)


async def test_a_receiver_never_steady_ends_the_handoff_after_the_attempts() -> None:
    world = make_world(seed=1)
    attempts = world.ebs_ctx.m.ebs.prepare_attempts
    said = unsteady_for(world, answers=100)
    with capture_logs() as logs:
        await fly(world)
    assert said == [False] * attempts
    t = trace(logs, "ebs")
    assert ("exited", "handoff", "rejected") in t, t
    assert t[-1][0] == "aborted", t
    assert not world.rec_payload.ir_blocked()
    assert_slides_closed(world)
