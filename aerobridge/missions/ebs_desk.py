"""The EBS's side of the conversation: every inbound message dispatched, battery requests
verified and queued (or refused with a reason), the current job's inbox, and the heartbeat.

A request is served only from a receiver that is in the air and holding (its request says so
and its latest status agrees), within range and the EBS's battery, with a charged battery left
to promise, and known well enough by GPS to search for it safely.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from aerobridge.clock import Clock
from aerobridge.config import AppConfig
from aerobridge.control.search import GpsUncertainty
from aerobridge.geometry import HandoffSide, Vec3
from aerobridge.link.messages import AbortReason, RejectReason
from aerobridge.missions.ebs_journal import SortieJournal, SortieRecord
from aerobridge.missions.ebs_state import OwnState
from aerobridge.missions.ebs_tracker import ReceiverTracker
from aerobridge.missions.ports import (
    BatteryRequest,
    EbsStatus,
    HandoffAbort,
    Inbound,
    LinkDown,
    LinkMessage,
    MissionLink,
    PayloadPort,
    Reason,
    ReceiverStatus,
    RequestVerdict,
)
from aerobridge.missions.verification import EbsCapacity, verify_request


@dataclass
class ServiceJob:
    request: BatteryRequest
    receiver_id: int
    p_receiver_ned_m: Vec3  # from the receiver's GPS: metres off, for planning only
    yaw_deg: float
    side: HandoffSide
    handoff_id: int
    # Where the receiver may be until vision has it: both drones' GPS accuracies together.
    uncertainty: GpsUncertainty


class RequestDesk:
    def __init__(
        self,
        cfg: AppConfig,
        link: MissionLink,
        own: OwnState,
        tracker: ReceiverTracker,
        clock: Clock,
        log: Any,
    ) -> None:
        self.cfg = cfg
        self.m = cfg.mission
        self.link = link
        self.own = own
        self.tracker = tracker
        self.clock = clock
        self.log = log
        self.queue: deque[ServiceJob] = deque()
        self.job: ServiceJob | None = None
        self.last_receiver_ned_m: Vec3 | None = None  # the last receiver served (the way home)
        self.inbox: list[Inbound] = []
        self.receiver_abort: HandoffAbort | None = None  # the current job's receiver gave up
        self.magazine: tuple[bool, ...] = ()
        self.deliveries_sortie = 0
        self.deliveries_total = 0
        self._next_handoff_id = 1
        self._t_heartbeat = -float("inf")
        # Whom we serve, on disk for a restart in flight (set by the service; none in tests).
        self.journal = SortieJournal(None)

    async def send(self, peer_id: int, message: LinkMessage) -> None:
        try:
            await self.link.send(peer_id, message)
        except LinkDown as err:
            self.log.warning("link.send_failed", message=type(message).__name__, error=str(err))

    async def refresh_magazine(self, payload: PayloadPort) -> None:
        self.magazine = await payload.slots()

    def take_inbox(self) -> list[Inbound]:
        items, self.inbox = self.inbox, []
        return items

    def next_job(self) -> bool:
        """The next queued receiver becomes the current job; False if none is waiting."""
        if not self.queue:
            return False
        job = self.job = self.queue.popleft()
        self.receiver_abort = None
        p = job.request.position
        self.journal.begin(
            SortieRecord(
                receiver_id=job.receiver_id,
                handoff_id=job.handoff_id,
                request_id=job.request.request_id,
                lat_deg=p.lat_deg,
                lon_deg=p.lon_deg,
                alt_amsl_m=p.alt_amsl_m,
            )
        )
        return True

    def finish_job(self, p_receiver_ned_m: Vec3) -> None:
        """The job is done (or given up): remember where its receiver was."""
        self.last_receiver_ned_m = p_receiver_ned_m
        self.job = None
        self.receiver_abort = None

    async def poll(self, now: float, phase_name: str) -> None:
        """Once per tick: everything received, the job's status fused, the heartbeat."""
        for inbound in self.link.poll():
            await self._dispatch(inbound)
        job = self.job
        if job is None:
            return
        self.tracker.fuse_status(job.receiver_id)
        if now - self._t_heartbeat >= self.m.ebs.status_period_s:
            self._t_heartbeat = now
            await self.send(job.receiver_id, EbsStatus(phase_name, job.request.request_id))

    async def release_queue(self, reason: str) -> None:
        """After an aborted sortie, tell the receivers still waiting in the queue not to."""
        while self.queue:
            job = self.queue.popleft()
            await self.send(
                job.receiver_id, HandoffAbort(job.handoff_id, f"sortie aborted: {reason}")
            )
            self.log.info("request.released", receiver=job.receiver_id)

    async def _dispatch(self, inbound: Inbound) -> None:
        msg = inbound.message
        if isinstance(msg, BatteryRequest):
            await self._on_request(inbound, msg)
        elif isinstance(msg, ReceiverStatus):
            self.tracker.on_status(inbound.sender_id, msg, inbound.t_rx_s)
        elif self.job is not None and inbound.sender_id == self.job.receiver_id:
            if isinstance(msg, HandoffAbort):
                self.receiver_abort = msg
            self.inbox.append(inbound)

    def _promised(self) -> int:
        return len(self.queue) + (1 if self.job is not None else 0)

    def _refusal(self, inbound: Inbound, req: BatteryRequest, p_rec: Vec3) -> str | None:
        own = self.own.gps_pose()
        home = self.own.home_ned()
        if own is None or home is None:
            return "EBS not ready (no position yet)"
        if not req.airborne or not req.holding:
            return "receiver not airborne and holding"
        status = self.tracker.status_of(inbound.sender_id, fresh_s=2.0)
        if status is not None and not status.airborne:
            return "receiver not airborne and holding"
        free_slots = sum(self.magazine)
        sortie_left = self.m.ebs.max_deliveries_per_sortie - self.deliveries_sortie
        capacity = EbsCapacity(
            self.own.battery_percent(),
            own.p_ned_m,
            home,
            min(free_slots, sortie_left) - self._promised(),
        )
        return verify_request(
            inbound.sender_id,
            inbound.authenticated,
            [i for i in self.cfg.link.fleet_system_ids if i != self.m.system_id],
            p_rec,
            req.wind_m_s,
            capacity,
            self.m.verification,
        )

    async def _on_request(self, inbound: Inbound, req: BatteryRequest) -> None:
        self.log.info("request.received", receiver=inbound.sender_id, request_id=req.request_id)
        job = self.job
        if (
            job is not None
            and job.receiver_id == inbound.sender_id
            and req.request_id != job.request.request_id
        ):
            # The receiver we are serving asks anew: its app restarted (a retry keeps its id),
            # and what it knew of our handoff went with it. The service ends here (the running
            # phase aborts: back off, return); the new request waits until then.
            self.log.warning(
                "request.renewed_in_service",
                receiver=inbound.sender_id,
                request_id=req.request_id,
                serving=job.request.request_id,
            )
            self.receiver_abort = HandoffAbort(
                job.handoff_id,
                Reason("receiver asked anew (restarted) during the service", AbortReason.PROTOCOL),
            )
            busy = Reason("busy: ending the handoff of your earlier request", RejectReason.BUSY)
            await self.send(inbound.sender_id, RequestVerdict(req.request_id, False, busy))
            return
        if any(j.receiver_id == inbound.sender_id for j in self.queue) or (
            self.job is not None and self.job.receiver_id == inbound.sender_id
        ):
            # A retry of a request we already accepted: answer again, do not queue twice.
            await self.send(
                inbound.sender_id, RequestVerdict(req.request_id, True, "already accepted")
            )
            return
        p_rec = self.own.ned(req.position) if self.own.origin is not None else np.zeros(3)
        reason = self._refusal(inbound, req, p_rec)
        own_h, own_v = self.own.gps_accuracy()
        uncertainty = GpsUncertainty.combine(
            req.h_acc_m, own_h, req.v_acc_m, own_v, self.m.search.coverage_sigma
        )
        if reason is None and uncertainty.radius_m > self.m.search.max_uncertainty_m:
            reason = (
                f"GPS too uncertain to search safely: {uncertainty.radius_m:.1f} m > "
                f"{self.m.search.max_uncertainty_m:.1f} m"
            )
        if reason is not None:
            self.log.info("request.rejected", receiver=inbound.sender_id, reason=reason)
            await self.send(inbound.sender_id, RequestVerdict(req.request_id, False, reason))
            return
        own = self.own.gps_pose()
        assert own is not None
        job = ServiceJob(
            req, inbound.sender_id, p_rec, req.yaw_deg, req.side, self._next_handoff_id, uncertainty
        )
        self._next_handoff_id += 1
        self.queue.append(job)
        eta = float(np.linalg.norm(p_rec - own.p_ned_m)) / self.m.verification.cruise_speed_m_s
        self.log.info("request.accepted", receiver=inbound.sender_id, queue=len(self.queue))
        await self.send(inbound.sender_id, RequestVerdict(req.request_id, True, "", eta))
