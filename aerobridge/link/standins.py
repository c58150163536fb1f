"""Stand-ins for the vehicle and slides when the link runs on its own (CLI demo, tests).

``StaticReceiverPorts`` reports a fixed position and a slide that opens on time and a battery
that arrives ``battery_delay_s`` later; ``run_responder`` is an EBS that accepts every request
and runs the handoff conversation without flying. The missions replace both with the real thing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from aerobridge.clock import Clock
from aerobridge.link.conversation import (
    EbsConversation,
    HandoffEnded,
    HandoffOutcome,
    StatusSample,
)
from aerobridge.link.messages import SlidePosition
from aerobridge.link.session import WallClock
from aerobridge.log import get_logger


@dataclass
class StaticReceiverPorts:
    sample: StatusSample
    clock: Clock
    wall: WallClock
    battery_delay_s: float = 0.2
    ready: bool = True
    slide_ok: bool = True
    battery_arrives: bool = True
    slide_log: list[str] = field(default_factory=list)

    def status(self) -> StatusSample:
        return self.sample

    async def prepare(self) -> bool:
        return self.ready

    async def open_slide_at(self, open_at_unix_s: float) -> bool:
        await self.clock.sleep(open_at_unix_s - self.wall.unix_s())
        self.slide_log.append("open")
        get_logger("link.standin").info("link.standin.slide", position="open")
        return self.slide_ok

    async def wait_battery(self, timeout_s: float) -> bool:
        if not self.battery_arrives:
            await self.clock.sleep(timeout_s)
            return False
        await self.clock.sleep(min(self.battery_delay_s, timeout_s))
        return True

    async def close_slide(self) -> None:
        self.slide_log.append("close")
        get_logger("link.standin").info("link.standin.slide", position="closed")


async def run_responder(
    ebs: EbsConversation, clock: Clock, count: int = 1, eta_s: float = 5.0
) -> list[HandoffOutcome]:
    """Serve ``count`` requests: accept, commit the open, wait for the battery, complete."""
    log = get_logger("link.responder")
    outcomes: list[HandoffOutcome] = []
    for _ in range(count):
        req = await ebs.next_request()
        handoff = await ebs.accept(req, eta_s)
        try:
            open_at = await handoff.commit_open()
            await clock.sleep(open_at - ebs.session.wall.unix_s())
            handoff.check()  # the receiver may have refused the time meanwhile
            log.info("link.standin.slide", position="open")
            await handoff.report_slide(SlidePosition.OPEN)
            await handoff.wait_received()
            outcome: HandoffOutcome = await handoff.complete()
        except HandoffEnded as ended:
            outcome = ended.outcome
        log.info("link.standin.slide", position="closed")
        outcomes.append(outcome)
    return outcomes
