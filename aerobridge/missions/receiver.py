"""The receiver mission: ask for a battery, hold for the EBS, take part in the handoff.

Phases: request -> hold_for_service -> resume. The receiver streams its status (position,
velocity, yaw, holding, slide, IR) to the EBS while served; it answers PREPARE only when holding
steadily with its slide closed and the IR beam clear (waiting a bounded time to become steady),
opens its slide at the committed time, reports RECEIVED when the IR beam sees the battery, closes,
and then resumes (holds, or returns, by config). On link loss or an EBS abort while a handoff is
under way it closes its slide and holds.

``run_receiver_request`` is the entry point for ``aerobridge receiver request``.
"""

from __future__ import annotations

import asyncio
import math
import secrets
from collections import deque
from collections.abc import Coroutine
from typing import Any

from aerobridge.clock import Clock
from aerobridge.config import AppConfig
from aerobridge.flight.api import Vehicle
from aerobridge.flight.types import FlightMode
from aerobridge.geometry import GeoPoint, HandoffSide
from aerobridge.link.messages import AbortReason, NotReadyReason
from aerobridge.log import get_logger
from aerobridge.missions.outcomes import (
    SUCCESS,
    MissionResult,
    Outcome,
    PhaseResult,
    SafeState,
    result_from_error,
)
from aerobridge.missions.ports import (
    BatteryRequest,
    HandoffAbort,
    HandoffCommit,
    HandoffDone,
    HandoffPrepare,
    HandoffReady,
    HandoffReceived,
    Inbound,
    LinkDown,
    LinkMessage,
    MissionLink,
    PayloadFault,
    PayloadPort,
    Reason,
    ReceiverStatus,
    RequestVerdict,
    SlideState,
    StatusTextSink,
)
from aerobridge.missions.runner import Phase, Runner
from aerobridge.tasks import cancel_and_wait

# The EBS never answered the request: it is out of reach (not a step of the handoff timing out).
NO_ANSWER = Reason("no answer from the EBS", AbortReason.PEER_LOST)


def not_ready_reason(steady: bool, closed: bool) -> Reason:
    """Why the receiver is not ready for the slides to open (the first unmet condition; with
    both met, the IR beam is blocked)."""
    if not steady:
        return Reason("not holding steadily", NotReadyReason.NOT_STEADY)
    if not closed:
        return Reason("slide not closed", NotReadyReason.SLIDE_NOT_CLOSED)
    return Reason("IR blocked", NotReadyReason.IR_BLOCKED)


class ReceiverContext:
    def __init__(
        self,
        cfg: AppConfig,
        vehicle: Vehicle,
        link: MissionLink,
        payload: PayloadPort,
        clock: Clock,
        wind_m_s: float,
        side: HandoffSide,
    ) -> None:
        self.cfg = cfg
        self.r = cfg.mission.receiver
        self.vehicle = vehicle
        self.link = link
        self.payload = payload
        self.clock = clock
        self.wind_m_s = wind_m_s
        self.side = side
        self.log: Any = get_logger("receiver")
        self.ebs_id = cfg.link.peer_system_id
        self.streaming = False
        self.verdict: RequestVerdict | None = None
        self.inbox: deque[Inbound] = deque()
        self.stop_reason: str | None = None
        self._t_status = -math.inf
        self._unsteady_at = clock.now()
        self._t_in_hold = clock.now()  # last seen in HOLD (or commanded there)
        self._tasks: set[asyncio.Task[Any]] = set()

    def spawn(self, coro: Coroutine[Any, Any, Any]) -> asyncio.Task[Any]:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def cancel_tasks(self) -> None:
        stuck = await cancel_and_wait(list(self._tasks))
        if stuck:
            self.log.error("mission.tasks_not_ending", tasks=[t.get_name() for t in stuck])

    def mode(self) -> FlightMode:
        s = self.vehicle.flight_mode()
        return FlightMode.UNKNOWN if s is None else s.value

    def gps_accuracy(self) -> tuple[float, float]:
        """Our GPS accuracy (horizontal, vertical; 1 sigma): the configured figure until the
        flight layer reports the autopilot's."""
        s = self.cfg.mission.search
        return s.gps_h_acc_default_m, s.gps_v_acc_default_m

    def airborne(self) -> bool:
        armed, in_air = self.vehicle.armed(), self.vehicle.in_air()
        return bool(armed and armed.value and in_air and in_air.value)

    def commanded_hold(self) -> None:
        self._t_in_hold = self.clock.now()

    def takeover(self, now_s: float) -> str | None:
        """Why the autopilot, not we, flies the vehicle now (out of HOLD for longer than the
        grace, or no longer in the air), or None."""
        if not self.airborne():
            return "vehicle no longer in the air"
        mode = self.mode()
        if mode is FlightMode.HOLD:
            self._t_in_hold = now_s
            return None
        if now_s - self._t_in_hold > self.r.takeover_grace_s:
            return f"autopilot took over: {mode.value}"
        return None

    def steady_s(self) -> float:
        """How long the receiver has been holding steadily."""
        return self.clock.now() - self._unsteady_at

    def telemetry_fresh(self) -> bool:
        pos = self.vehicle.position()
        return (
            pos is not None and self.clock.now() - pos.t_rx_s <= self.cfg.flight.telemetry_stale_s
        )

    async def send(self, message: LinkMessage) -> None:
        try:
            await self.link.send(self.ebs_id, message)
        except LinkDown as err:
            self.log.warning("link.send_failed", message=type(message).__name__, error=str(err))

    def status(self) -> ReceiverStatus | None:
        pos, vel, att, bat = (
            self.vehicle.position(),
            self.vehicle.velocity_ned(),
            self.vehicle.attitude(),
            self.vehicle.battery(),
        )
        if pos is None or vel is None or att is None:
            return None
        p = pos.value
        return ReceiverStatus(
            GeoPoint(p.lat_deg, p.lon_deg, p.alt_amsl_m),
            (vel.value.north_m_s, vel.value.east_m_s, vel.value.down_m_s),
            att.value.yaw_deg,
            self.mode() is FlightMode.HOLD and self.steady_s() >= self.r.steady_s,
            self.payload.slide_state(),
            self.payload.ir_blocked(),
            0.0 if bat is None else bat.value.remaining_percent,
            self.airborne(),
        )

    async def tick(self, now: float) -> None:
        vel = self.vehicle.velocity_ned()
        if vel is not None:
            v = vel.value
            speed = math.sqrt(v.north_m_s**2 + v.east_m_s**2 + v.down_m_s**2)
            if speed > self.r.steady_speed_m_s or self.mode() is not FlightMode.HOLD:
                self._unsteady_at = now
        for inbound in self.link.poll():
            if inbound.sender_id != self.ebs_id or not inbound.authenticated:
                continue
            if isinstance(inbound.message, RequestVerdict):
                self.verdict = inbound.message
            else:
                self.inbox.append(inbound)
        if self.streaming and now - self._t_status >= self.r.status_period_s:
            status = self.status()
            if status is not None:
                self._t_status = now
                await self.send(status)

    async def close_and_hold(self, hold: bool = True) -> SafeState:
        """Close the slide, then hold; ``hold=False`` (the autopilot took over): leave the
        vehicle to it, a HOLD now would fight its failsafe."""
        await self.cancel_tasks()
        try:
            if self.payload.slide_state() is not SlideState.CLOSED:
                await self.payload.close_slide(self.cfg.payload.slide_timeout_s)
            self.log.info("payload.slide.closed")
        except PayloadFault as err:
            self.log.error("payload.slide.close_failed", error=str(err))
        if not hold or not self.telemetry_fresh():
            return SafeState.AUTOPILOT
        await self.vehicle.hold()
        return SafeState.HOLDING


class RequestPhase(Phase):
    name = "request"

    def __init__(self, ctx: ReceiverContext) -> None:
        self.ctx = ctx
        self.timeout_s = ctx.r.request_retry_s * ctx.r.request_attempts + 1.0
        self.sent = 0
        self.t_sent = -math.inf
        # A fresh random id per request: replies are bound to it (a replayed or stale answer
        # to an earlier request never matches).
        self.request_id = secrets.randbelow(2**32 - 2) + 1
        self.holding = False

    async def _hold_if_airborne(self) -> PhaseResult | None:
        """Once the autopilot's state is known: refuse unless airborne, then hold position (the
        EBS serves only a receiver that is holding)."""
        ctx = self.ctx
        armed, in_air = ctx.vehicle.armed(), ctx.vehicle.in_air()
        if armed is None or in_air is None:
            return None  # telemetry not in yet
        if not armed.value or not in_air.value:
            return PhaseResult(
                Outcome.REJECTED, "receiver not airborne: take off before asking for a battery"
            )
        await ctx.vehicle.hold()
        self.holding = True
        return None

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx = self.ctx
        if not self.holding:
            return await self._hold_if_airborne()
        v = ctx.verdict
        if v is not None and v.request_id == self.request_id:
            if v.accepted:
                ctx.log.info("request.accepted", eta_s=round(v.eta_s, 1))
                return SUCCESS
            ctx.log.info("request.rejected", reason=v.reason)
            return PhaseResult(Outcome.REJECTED, f"request rejected: {v.reason}")
        if now_s - self.t_sent >= ctx.r.request_retry_s:
            if self.sent >= ctx.r.request_attempts:
                return PhaseResult(Outcome.TIMEOUT, NO_ANSWER)
            status = ctx.status()
            if status is None or ctx.mode() is not FlightMode.HOLD:
                return None  # the hold shows in telemetry with the next heartbeat
            h_acc, v_acc = ctx.gps_accuracy()
            await ctx.send(
                BatteryRequest(
                    self.request_id,
                    status.position,
                    status.yaw_deg,
                    status.battery_percent,
                    ctx.wind_m_s,
                    ctx.side,
                    h_acc,
                    v_acc,
                    status.airborne,
                    True,
                )
            )
            ctx.log.info("request.sent", attempt=self.sent + 1)
            self.sent += 1
            self.t_sent = now_s
        return None

    async def abort(self, result: PhaseResult) -> SafeState:
        return await self.ctx.close_and_hold()


class HoldForService(Phase):
    name = "hold_for_service"

    def __init__(self, ctx: ReceiverContext) -> None:
        self.ctx = ctx
        self.timeout_s = ctx.r.service_timeout_s
        self.state = "waiting"
        self.handoff_id = -1
        self.t_state = 0.0
        self.t_open = math.inf
        self.task: asyncio.Task[Any] | None = None
        self.ebs_aborted = False

    def _to(self, state: str) -> None:
        self.state = state
        self.t_state = self.ctx.clock.now()

    async def entry(self) -> PhaseResult | None:
        self.t_state = self.ctx.clock.now()
        await self.ctx.vehicle.hold()
        self.ctx.commanded_hold()
        self.ctx.streaming = True
        return None

    def _task(self) -> PhaseResult | None:
        if self.task is None or not self.task.done():
            return None
        err = self.task.exception()
        return SUCCESS if err is None else result_from_error(err)

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        ctx = self.ctx
        took_over = ctx.takeover(now_s)
        if took_over is not None:
            return PhaseResult(Outcome.DEACTIVATED, Reason(took_over, AbortReason.AUTOPILOT))
        in_handoff = self.state not in ("waiting", "received_closed")
        if in_handoff and not ctx.link.peer_alive(ctx.ebs_id):
            return PhaseResult(Outcome.INTERRUPTED, "link lost: EBS not heard during the handoff")
        if self.state == "waiting":
            silent = ctx.link.peer_silent_s(ctx.ebs_id)
            if silent is None:
                silent = now_s - self.t_state
            if silent > ctx.r.ebs_silence_s:
                return PhaseResult(
                    Outcome.INTERRUPTED,
                    Reason(
                        f"link lost: EBS not heard for {silent:.0f} s while waiting for it",
                        AbortReason.PEER_LOST,
                    ),
                )
        while ctx.inbox:
            msg = ctx.inbox.popleft().message
            if isinstance(msg, HandoffAbort):
                self.ebs_aborted = True
                return PhaseResult(Outcome.INTERRUPTED, f"EBS aborted: {msg.reason}")
            if isinstance(msg, HandoffPrepare) and self.state == "waiting":
                self.handoff_id = msg.handoff_id
                ctx.log.info("handoff.prepare", handoff_id=msg.handoff_id)
                self._to("preparing")
            elif isinstance(msg, HandoffCommit) and self.state == "ready":
                self.t_open = now_s + msg.open_in_s
                ctx.log.info("handoff.commit", open_in_s=msg.open_in_s)
                self._to("committed")
            elif isinstance(msg, HandoffDone) and self.state == "received_closed":
                ctx.log.info("handoff.done")
                return SUCCESS
        if self.state == "preparing":
            steady = ctx.mode() is FlightMode.HOLD and ctx.steady_s() >= ctx.r.steady_s
            closed = ctx.payload.slide_state() is SlideState.CLOSED
            ir_clear = not ctx.payload.ir_blocked()
            if steady and closed and ir_clear:
                await ctx.send(HandoffReady(self.handoff_id, True))
                ctx.log.info("handoff.ready")
                self._to("ready")
            elif now_s - self.t_state > ctx.r.ready_wait_s:
                why = not_ready_reason(steady, closed)
                await ctx.send(HandoffReady(self.handoff_id, False, why))
                ctx.log.info("handoff.not_ready", reason=why)
                self._to("waiting")
        elif self.state == "committed" and now_s >= self.t_open:
            ctx.log.info("payload.slide.opening")
            self.task = ctx.spawn(ctx.payload.open_slide(ctx.cfg.payload.slide_timeout_s))
            self._to("opening")
        elif self.state == "opening":
            done = self._task()
            if done is not None:
                if not done.ok:
                    return done
                ctx.log.info("payload.slide.open")
                self._to("open")
        elif self.state == "open" and ctx.payload.ir_blocked():
            ctx.log.info("handoff.received")
            await ctx.send(HandoffReceived(self.handoff_id))
            self.task = ctx.spawn(ctx.payload.close_slide(ctx.cfg.payload.slide_timeout_s))
            self._to("closing")
        elif self.state == "closing":
            done = self._task()
            if done is not None:
                if not done.ok:
                    return done
                ctx.log.info("payload.slide.closed")
                self._to("received_closed")
        elif self.state == "received_closed" and not ctx.link.peer_alive(ctx.ebs_id):
            # The battery is aboard and the slide closed: a lost link now loses nothing.
            return SUCCESS
        return None

    async def abort(self, result: PhaseResult) -> SafeState:
        """Tell the EBS (unless it was the one to abort) before closing: it is close by and
        must back off now, not when our status stops or says we are landing."""
        if not self.ebs_aborted:
            await self.ctx.send(HandoffAbort(self.handoff_id, result.reason))
        return await self.ctx.close_and_hold(hold=result.outcome is not Outcome.DEACTIVATED)


class Resume(Phase):
    name = "resume"
    timeout_s = 30.0

    def __init__(self, ctx: ReceiverContext) -> None:
        self.ctx = ctx

    async def step(self, now_s: float, dt_s: float) -> PhaseResult | None:
        self.ctx.streaming = False
        if self.ctx.r.after_handoff == "return":
            await self.ctx.vehicle.return_to_launch()
        return SUCCESS

    async def abort(self, result: PhaseResult) -> SafeState:
        return await self.ctx.close_and_hold()


class ReceiverMission:
    def __init__(
        self,
        cfg: AppConfig,
        vehicle: Vehicle,
        link: MissionLink,
        payload: PayloadPort,
        clock: Clock,
        status: StatusTextSink | None = None,
        wind_m_s: float = 0.0,
        side: HandoffSide | None = None,
    ) -> None:
        self.ctx = ReceiverContext(
            cfg, vehicle, link, payload, clock, wind_m_s, side or cfg.mission.handoff.side
        )
        self.runner = Runner(
            clock, 0.05, self._monitor, self.ctx.tick, status, component="receiver"
        )

    def request_stop(self, reason: str) -> None:
        if self.ctx.stop_reason is None:
            self.ctx.stop_reason = reason
            self.ctx.log.warning("mission.stop_requested", reason=reason)

    async def _monitor(self, phase: Phase) -> PhaseResult | None:
        if self.ctx.stop_reason is not None:
            return PhaseResult(Outcome.INTERRUPTED, f"stop requested: {self.ctx.stop_reason}")
        if not self.ctx.telemetry_fresh():
            return PhaseResult(Outcome.INTERRUPTED, "vehicle connection lost: telemetry stale")
        return None

    def _successor(self, phase: Phase, result: PhaseResult) -> Phase | None:
        if isinstance(phase, RequestPhase):
            return HoldForService(self.ctx)
        if isinstance(phase, HoldForService):
            return Resume(self.ctx)
        return None

    def _final(self) -> SafeState:
        return SafeState.RETURNING if self.ctx.r.after_handoff == "return" else SafeState.HOLDING

    async def run(self) -> MissionResult:
        try:
            return await self.runner.run(RequestPhase(self.ctx), self._successor, self._final)
        finally:
            await self.ctx.cancel_tasks()
