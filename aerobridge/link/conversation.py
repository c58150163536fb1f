"""The handoff conversation: both sides' protocol state machines over a ``LinkSession``.

Receiver: request -> await accept/reject -> status stream (5-10 Hz) -> prepare -> ready ->
open_at -> slide open -> battery received -> complete.
EBS: request -> accept/reject -> prepare -> (receiver ready) -> open_at -> battery received ->
complete.

Each handoff ends in exactly one ``HandoffOutcome``: ``Completed``, ``Rejected``,
``Aborted(reason, by_peer)`` or ``LinkLost(phase)``. The slide-open time is UNIX time on the EBS's
clock; the receiver converts it with the clock offset measured by ping and refuses (aborts with
CLOCK_SKEW) when ``|offset| + RTT/2`` exceeds ``max_clock_skew_s``. Whatever the ending, the
receiver closes its slide if it opened it; the EBS mission does the same on ``HandoffEnded``.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Protocol, TypeVar

from aerobridge.config.link import LinkConfig
from aerobridge.link.errors import CommandTimeout, LinkClosed
from aerobridge.link.messages import (
    Abort,
    AbortReason,
    BatteryReceived,
    BatteryRequest,
    Complete,
    LinkMessage,
    ReceiverMode,
    ReceiverStatus,
    RejectReason,
    RequestAccept,
    RequestReject,
    SlidePosition,
    SlideSide,
    SlideState,
    SyncOpenAt,
    SyncPrepare,
    SyncReady,
)
from aerobridge.link.session import (
    Incoming,
    LinkSession,
    PeerLost,
    PeerRegained,
    SessionEvent,
)
from aerobridge.log import get_logger

T = TypeVar("T")


# -- outcomes ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Completed:
    request_id: int


@dataclass(frozen=True)
class Rejected:
    request_id: int
    reason: RejectReason


@dataclass(frozen=True)
class Aborted:
    request_id: int
    reason: AbortReason
    by_peer: bool


@dataclass(frozen=True)
class LinkLost:
    request_id: int
    phase: str


HandoffOutcome = Completed | Rejected | Aborted | LinkLost


class HandoffEnded(Exception):
    """Raised by an EBS handoff step when the handoff is over (abort, peer lost)."""

    def __init__(self, outcome: HandoffOutcome) -> None:
        super().__init__(repr(outcome))
        self.outcome = outcome


@dataclass(frozen=True)
class StatusSample:
    """What the receiver streams: its current state (the request id is added here)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vn_m_s: float = 0.0
    ve_m_s: float = 0.0
    vd_m_s: float = 0.0
    heading_deg: float = 0.0
    mode: ReceiverMode = ReceiverMode.HOVER


class ReceiverPorts(Protocol):
    """The receiver's vehicle and slide, as the conversation needs them."""

    def status(self) -> StatusSample: ...

    async def prepare(self) -> bool:
        """Ready to open (position locked, slide free)? False aborts with POSITION."""
        ...

    async def open_slide_at(self, open_at_unix_s: float) -> bool:
        """Open at this UNIX time (our clock); False on a slide fault."""
        ...

    async def wait_battery(self, timeout_s: float) -> bool:
        """True when the IR sensor sees the battery."""
        ...

    async def close_slide(self) -> None: ...


# -- receiver ---------------------------------------------------------------------------------


class ReceiverConversation:
    """Runs one handoff from the receiver's side: ``outcome = await conv.run(request)``."""

    def __init__(
        self,
        session: LinkSession,
        cfg: LinkConfig,
        ports: ReceiverPorts,
        ebs_sysid: int,
        progress: Callable[[str], None] | None = None,
    ) -> None:
        self.session = session
        self._progress = progress
        self.cfg = cfg
        self.ports = ports
        self.ebs_sysid = ebs_sysid
        self._log = get_logger("link.receiver")
        self._backlog: deque[SessionEvent] = deque()
        self._slide_open = False
        self.phase = "idle"

    def _enter(self, phase: str, **kw: object) -> None:
        self.phase = phase
        self._log.info("link.receiver.phase", phase=phase, **kw)
        if self._progress is not None:
            self._progress(phase)

    async def run(self, request: BatteryRequest) -> HandoffOutcome:
        rid = request.request_id
        try:
            outcome = await self._run(request)
        except LinkClosed:
            outcome = LinkLost(rid, self.phase)
        finally:
            self.session.watch_peer(None)
            if self._slide_open:
                await self.ports.close_slide()
                self._slide_open = False
                await self._best_effort(
                    SlideState(
                        request_id=rid, side=SlideSide.RECEIVER, position=SlidePosition.CLOSED
                    )
                )
        self._log.info("link.receiver.outcome", outcome=type(outcome).__name__, **_fields(outcome))
        return outcome

    async def _run(self, request: BatteryRequest) -> HandoffOutcome:
        rid = request.request_id
        self._enter("request", request_id=rid)
        try:
            await self.session.command(request, self.ebs_sysid)
        except CommandTimeout:
            return LinkLost(rid, "request")
        self._enter("await_verdict")
        verdict = await self._await_verdict(rid)
        if verdict is not None:
            return verdict
        self.session.watch_peer(self.ebs_sysid)
        streamer = asyncio.create_task(self._stream_status(rid), name="link.status")
        try:
            return await self._handoff(rid)
        finally:
            streamer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await streamer

    async def _await_verdict(self, rid: int) -> HandoffOutcome | None:
        deadline = self.session.clock.now() + self.cfg.verify_timeout_s
        while True:
            remaining = deadline - self.session.clock.now()
            event = await self._next(remaining) if remaining > 0 else None
            if event is None:
                return await self._abort(rid, AbortReason.TIMEOUT)
            msg = self._ours(event, rid)
            if isinstance(msg, RequestAccept):
                self._log.info("link.receiver.accepted", request_id=rid, eta_s=msg.eta_s)
                return None
            if isinstance(msg, RequestReject):
                return Rejected(rid, msg.reason)
            if isinstance(msg, Abort):
                return Aborted(rid, msg.reason, by_peer=True)

    async def _handoff(self, rid: int) -> HandoffOutcome:
        self._enter("hold")
        deadline = self.session.clock.now() + self.cfg.handoff_timeout_s
        while True:
            remaining = deadline - self.session.clock.now()
            event = await self._next(remaining) if remaining > 0 else None
            if event is None:
                return await self._abort(rid, AbortReason.TIMEOUT)
            if isinstance(event, PeerLost) and event.sysid == self.ebs_sysid:
                return LinkLost(rid, self.phase)
            msg = self._ours(event, rid)
            if isinstance(msg, Abort):
                return Aborted(rid, msg.reason, by_peer=True)
            if isinstance(msg, SyncPrepare):
                outcome = await self._on_prepare(rid)
            elif isinstance(msg, SyncOpenAt):
                outcome = await self._on_open_at(rid, msg.open_at_unix_s)
            elif isinstance(msg, Complete):
                self._enter("complete")
                return Completed(rid)
            else:
                continue
            if outcome is not None:
                return outcome

    async def _on_prepare(self, rid: int) -> HandoffOutcome | None:
        self._enter("prepare")
        # The open time will need the clock offset: make sure one ping round trip happened.
        if not await self.session.wait_clock_sample(self.ebs_sysid, self.cfg.command_deadline_s):
            return await self._abort(rid, AbortReason.CLOCK_SKEW)
        ready = await self._during(rid, self.ports.prepare())
        if not isinstance(ready, bool):
            return ready
        if not ready:
            return await self._abort(rid, AbortReason.POSITION)
        return await self._command(rid, SyncReady(request_id=rid))

    async def _on_open_at(self, rid: int, open_at_ebs_s: float) -> HandoffOutcome | None:
        health = self.session.health(self.ebs_sysid)
        offset, uncertainty = health.clock_offset_s, health.clock_uncertainty_s
        if offset is None or uncertainty is None:
            return await self._abort(rid, AbortReason.CLOCK_SKEW)
        skew = abs(offset) + uncertainty
        if skew > self.cfg.max_clock_skew_s:
            self._log.warning(
                "link.receiver.clock_skew", skew_s=skew, limit_s=self.cfg.max_clock_skew_s
            )
            return await self._abort(rid, AbortReason.CLOCK_SKEW)
        open_at_local = open_at_ebs_s - offset
        now = self.session.wall.unix_s()
        if open_at_local < now - self.cfg.max_clock_skew_s:
            self._log.warning("link.receiver.open_at_past", late_s=now - open_at_local)
            return await self._abort(rid, AbortReason.PROTOCOL)
        self._enter("opening", open_at_unix_s=open_at_local)
        self._slide_open = True  # from here on, any ending closes the slide
        opened = await self._during(rid, self.ports.open_slide_at(open_at_local))
        if not isinstance(opened, bool):
            return opened
        if not opened:
            await self._best_effort(
                SlideState(request_id=rid, side=SlideSide.RECEIVER, position=SlidePosition.FAULT)
            )
            return await self._abort(rid, AbortReason.SLIDE_FAULT)
        outcome = await self._command(
            rid, SlideState(request_id=rid, side=SlideSide.RECEIVER, position=SlidePosition.OPEN)
        )
        if outcome is not None:
            return outcome
        self._enter("await_battery")
        got = await self._during(rid, self.ports.wait_battery(self.cfg.battery_timeout_s))
        if not isinstance(got, bool):
            return got
        if not got:
            return await self._abort(rid, AbortReason.BATTERY_NOT_RECEIVED)
        self._enter("received")
        return await self._command(rid, BatteryReceived(request_id=rid))

    async def _stream_status(self, rid: int) -> None:
        period_s = 1.0 / self.cfg.status_rate_hz
        while True:
            s = self.ports.status()
            msg = ReceiverStatus(
                request_id=rid,
                lat_deg=s.lat_deg,
                lon_deg=s.lon_deg,
                alt_amsl_m=s.alt_amsl_m,
                vn_m_s=s.vn_m_s,
                ve_m_s=s.ve_m_s,
                vd_m_s=s.vd_m_s,
                heading_deg=s.heading_deg % 360.0,
                mode=s.mode,
            )
            await self.session.send(msg, self.ebs_sysid)
            await self.session.clock.sleep(period_s)

    # -- helpers ----------------------------------------------------------------------------

    async def _next(self, timeout_s: float) -> SessionEvent | None:
        if self._backlog:
            return self._backlog.popleft()
        return await self.session.next_event(timeout_s)

    def _ours(self, event: SessionEvent, rid: int) -> LinkMessage | None:
        """The message if it is from our EBS and about this request; None otherwise."""
        if not isinstance(event, Incoming) or event.src_sysid != self.ebs_sysid:
            return None
        if getattr(event.message, "request_id", rid) != rid:
            self._log.debug("link.receiver.other_request", kind=type(event.message).__name__)
            return None
        return event.message

    async def _during(self, rid: int, work: Awaitable[T]) -> T | HandoffOutcome:
        """Run ``work`` while watching for an abort or peer loss, which cancels it."""
        task = asyncio.ensure_future(work)
        try:
            while True:
                getter = asyncio.ensure_future(self.session.next_event())
                done, _ = await asyncio.wait({task, getter}, return_when=asyncio.FIRST_COMPLETED)
                if getter in done:
                    event = getter.result()
                    if event is None:
                        continue
                    if isinstance(event, PeerLost) and event.sysid == self.ebs_sysid:
                        return LinkLost(rid, self.phase)
                    msg = self._ours(event, rid)
                    if isinstance(msg, Abort):
                        return Aborted(rid, msg.reason, by_peer=True)
                    if msg is not None:
                        self._backlog.append(event)
                else:
                    getter.cancel()
                if task in done:
                    return task.result()
        finally:
            if not task.done():
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task

    async def _command(self, rid: int, msg: LinkMessage) -> HandoffOutcome | None:
        try:
            await self.session.command(msg, self.ebs_sysid)
        except CommandTimeout:
            return LinkLost(rid, self.phase)
        return None

    async def _abort(self, rid: int, reason: AbortReason) -> Aborted:
        self._log.warning("link.receiver.abort", request_id=rid, reason=reason.name)
        await self._best_effort(Abort(request_id=rid, reason=reason))
        return Aborted(rid, reason, by_peer=False)

    async def _best_effort(self, msg: LinkMessage) -> None:
        with contextlib.suppress(CommandTimeout, LinkClosed):
            await self.session.command(msg, self.ebs_sysid, deadline_s=self.cfg.peer_lost_s)


# -- EBS --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IncomingRequest:
    src_sysid: int
    request: BatteryRequest
    t_rx_s: float


class EbsConversation:
    """The EBS side. Start it, take requests, accept one at a time, drive the handoff::

    async with EbsConversation(session, cfg) as ebs:
        req = await ebs.next_request()
        handoff = await ebs.accept(req, eta_s=40.0)      # or: await ebs.reject(req, reason)
        try:
            open_at = await handoff.commit_open()         # UNIX time, EBS clock
            ... open the slide at open_at, dispense ...
            await handoff.wait_received(timeout_s)
            outcome = await handoff.complete()
        except HandoffEnded as ended:                     # abort by peer, peer lost
            outcome = ended.outcome                       # close the slide
    """

    def __init__(self, session: LinkSession, cfg: LinkConfig) -> None:
        self.session = session
        self.cfg = cfg
        self._log = get_logger("link.ebs")
        self._requests: asyncio.Queue[IncomingRequest] = asyncio.Queue()
        self._active: EbsHandoff | None = None
        self._router: asyncio.Task[None] | None = None
        self._background: set[asyncio.Task[None]] = set()

    async def start(self) -> None:
        self._router = asyncio.create_task(self._route(), name="link.ebs.router")

    async def close(self) -> None:
        tasks = [t for t in (self._router, *self._background) if t is not None]
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def __aenter__(self) -> EbsConversation:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def next_request(self) -> IncomingRequest:
        return await self._requests.get()

    async def accept(self, req: IncomingRequest, eta_s: float) -> EbsHandoff:
        rid = req.request.request_id
        handoff = EbsHandoff(self, req)
        self._active = handoff
        self.session.watch_peer(req.src_sysid)
        self._log.info("link.ebs.accept", request_id=rid, receiver=req.src_sysid, eta_s=eta_s)
        try:
            await self.session.command(RequestAccept(request_id=rid, eta_s=eta_s), req.src_sysid)
        except CommandTimeout:
            handoff._finish(LinkLost(rid, "accept"))
        return handoff

    async def reject(self, req: IncomingRequest, reason: RejectReason) -> Rejected:
        rid = req.request.request_id
        self._log.info(
            "link.ebs.reject", request_id=rid, receiver=req.src_sysid, reason=reason.name
        )
        with contextlib.suppress(CommandTimeout):
            await self.session.command(RequestReject(request_id=rid, reason=reason), req.src_sysid)
        return Rejected(rid, reason)

    def _ended(self, handoff: EbsHandoff) -> None:
        if self._active is handoff:
            self._active = None
            self.session.watch_peer(None)

    def _reject_later(self, req: IncomingRequest, reason: RejectReason) -> None:
        task = asyncio.create_task(self._reject_quietly(req, reason))
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def _reject_quietly(self, req: IncomingRequest, reason: RejectReason) -> None:
        await self.reject(req, reason)

    async def _route(self) -> None:
        while True:
            try:
                event = await self.session.next_event()
            except LinkClosed:
                return
            active = self._active
            if isinstance(event, (PeerLost, PeerRegained)):
                if active is not None and event.sysid == active.receiver_sysid:
                    active._inbox.put_nowait(event)
                continue
            if event is None:
                continue
            msg = event.message
            if isinstance(msg, BatteryRequest):
                req = IncomingRequest(event.src_sysid, msg, event.t_rx_s)
                if msg.receiver_system_id != event.src_sysid:
                    self._log.warning(
                        "link.ebs.request.mismatch",
                        src_sysid=event.src_sysid,
                        claimed=msg.receiver_system_id,
                    )
                    self._reject_later(req, RejectReason.OTHER)
                elif active is not None and not active.done:
                    self._reject_later(req, RejectReason.BUSY)
                else:
                    self._requests.put_nowait(req)
                continue
            if active is None or event.src_sysid != active.receiver_sysid:
                continue
            if getattr(msg, "request_id", None) != active.request_id:
                continue
            if isinstance(msg, ReceiverStatus):
                active.latest_status = msg
                active.latest_status_t_s = event.t_rx_s
                active.status_received.set()
            else:
                active._inbox.put_nowait(event)


class EbsHandoff:
    """One accepted request, from the EBS's side. Steps raise ``HandoffEnded`` when it is over."""

    def __init__(self, owner: EbsConversation, req: IncomingRequest) -> None:
        self._owner = owner
        self.session = owner.session
        self.cfg = owner.cfg
        self.request = req.request
        self.request_id = req.request.request_id
        self.receiver_sysid = req.src_sysid
        self.latest_status: ReceiverStatus | None = None
        self.latest_status_t_s: float | None = None
        self.receiver_slide = SlidePosition.CLOSED
        self.status_received = asyncio.Event()  # set on the first status sample
        self.outcome: HandoffOutcome | None = None
        self._inbox: asyncio.Queue[SessionEvent] = asyncio.Queue()
        self._log = get_logger("link.ebs")

    @property
    def done(self) -> bool:
        return self.outcome is not None

    async def commit_open(self, lead_s: float | None = None) -> float:
        """Two-phase commit: prepare -> receiver ready -> open_at. Returns open_at (UNIX s)."""
        self.check()
        await self._command(SyncPrepare(request_id=self.request_id), "prepare")
        await self._expect(SyncReady, self.cfg.command_deadline_s * 2, "await_ready")
        lead = self.cfg.open_lead_s if lead_s is None else lead_s
        open_at = self.session.wall.unix_s() + lead
        await self._command(
            SyncOpenAt(request_id=self.request_id, open_at_unix_s=open_at), "open_at"
        )
        self._log.info("link.ebs.open_at", request_id=self.request_id, open_at_unix_s=open_at)
        return open_at

    async def wait_received(self, timeout_s: float | None = None) -> None:
        """Until the receiver confirms the battery (its slide state is recorded on the way)."""
        self.check()
        timeout = self.cfg.battery_timeout_s * 2 if timeout_s is None else timeout_s
        await self._expect(BatteryReceived, timeout, "await_received")

    async def complete(self) -> Completed:
        """Tell the receiver it is done. The battery is already confirmed, so an unacked
        Complete still completes (the receiver closes its slide on link loss anyway)."""
        self.check()
        try:
            await self.session.command(Complete(request_id=self.request_id), self.receiver_sysid)
        except CommandTimeout:
            self._log.warning("link.ebs.complete.unacked", request_id=self.request_id)
        outcome = Completed(self.request_id)
        self._finish(outcome)
        return outcome

    async def abort(self, reason: AbortReason) -> Aborted:
        self._log.warning("link.ebs.abort", request_id=self.request_id, reason=reason.name)
        if self.outcome is None:
            with contextlib.suppress(CommandTimeout, LinkClosed):
                await self.session.command(
                    Abort(request_id=self.request_id, reason=reason),
                    self.receiver_sysid,
                    deadline_s=self.cfg.peer_lost_s,
                )
        outcome = Aborted(self.request_id, reason, by_peer=False)
        self._finish(outcome)
        return outcome

    async def report_slide(self, position: SlidePosition) -> None:
        await self._command(
            SlideState(request_id=self.request_id, side=SlideSide.EBS, position=position), "slide"
        )

    # -- helpers ----------------------------------------------------------------------------

    def _finish(self, outcome: HandoffOutcome) -> None:
        if self.outcome is None:
            self.outcome = outcome
            self._log.info("link.ebs.outcome", outcome=type(outcome).__name__, **_fields(outcome))
        self._owner._ended(self)

    def check(self) -> None:
        """Raise HandoffEnded if the handoff is over or an abort / peer loss is waiting.

        Never blocks: call it right before an irreversible step (opening the slide).
        """
        if self.outcome is not None:
            raise HandoffEnded(self.outcome)
        kept: list[SessionEvent] = []
        try:
            while True:
                event = self._inbox.get_nowait()
                if isinstance(event, PeerLost):
                    raise self._end(LinkLost(self.request_id, "check"))
                if isinstance(event, Incoming) and isinstance(event.message, Abort):
                    raise self._end(Aborted(self.request_id, event.message.reason, by_peer=True))
                kept.append(event)
        except asyncio.QueueEmpty:
            pass
        finally:
            for event in kept:
                self._inbox.put_nowait(event)

    def _end(self, outcome: HandoffOutcome) -> HandoffEnded:
        self._finish(outcome)
        return HandoffEnded(outcome)

    async def _command(self, msg: LinkMessage, phase: str) -> None:
        try:
            await self.session.command(msg, self.receiver_sysid)
        except (CommandTimeout, LinkClosed) as err:
            raise self._end(LinkLost(self.request_id, phase)) from err

    async def _expect(self, kind: type[LinkMessage], timeout_s: float, phase: str) -> LinkMessage:
        deadline = self.session.clock.now() + timeout_s
        while True:
            remaining = deadline - self.session.clock.now()
            event = await self._next(remaining) if remaining > 0 else None
            if event is None:
                await self.abort(AbortReason.TIMEOUT)
                raise HandoffEnded(
                    self.outcome or Aborted(self.request_id, AbortReason.TIMEOUT, False)
                )
            if isinstance(event, PeerLost):
                raise self._end(LinkLost(self.request_id, phase))
            if not isinstance(event, Incoming):
                continue
            msg = event.message
            if isinstance(msg, Abort):
                raise self._end(Aborted(self.request_id, msg.reason, by_peer=True))
            if isinstance(msg, SlideState):
                self.receiver_slide = msg.position
                if msg.position == SlidePosition.FAULT:
                    raise self._end(Aborted(self.request_id, AbortReason.SLIDE_FAULT, by_peer=True))
                continue
            if isinstance(msg, kind):
                return msg

    async def _next(self, timeout_s: float) -> SessionEvent | None:
        getter = asyncio.ensure_future(self._inbox.get())
        sleeper = asyncio.ensure_future(self.session.clock.sleep(timeout_s))
        try:
            await asyncio.wait({getter, sleeper}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            sleeper.cancel()
        if getter.done():
            return getter.result()
        getter.cancel()
        return None


def _fields(outcome: HandoffOutcome) -> dict[str, object]:
    out: dict[str, object] = {}
    for name, value in vars(outcome).items():
        out[name] = value.name if hasattr(value, "name") else value
    return out
