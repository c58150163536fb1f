"""What every EBS phase shares: the context it is handed and what the monitor checks.

``airborne`` and ``expected_modes`` tell the mission's monitor what the autopilot must be doing
while the phase runs: a phase that flies aborts on a disarm, a landing, or a flight mode nobody
here asked for.
"""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np

from aerobridge.control.approach import Waypoint, route_around
from aerobridge.control.keepout import KeepOut
from aerobridge.flight.types import FlightMode
from aerobridge.geometry import Vec3
from aerobridge.missions.ebs_context import EbsContext
from aerobridge.missions.outcomes import SUCCESS, PhaseResult, result_from_error
from aerobridge.missions.runner import Phase

POSITION_MODES = frozenset({FlightMode.HOLD})  # goto: PX4 Hold with a reposition target
OFFBOARD_MODES = frozenset({FlightMode.OFFBOARD})
DEPARTURE_MARGIN_M = 1.0  # the way home keeps this much more than the keep-out from the receiver


def task_result(task: asyncio.Task[Any] | None) -> PhaseResult | None:
    """None while running; SUCCESS, or the outcome its I/O error means."""
    if task is None or not task.done():
        return None
    err = task.exception()
    return SUCCESS if err is None else result_from_error(err)


class EbsPhase(Phase):
    airborne: bool = True  # the vehicle must be armed and in the air throughout
    expected_modes: frozenset[FlightMode] | None = None  # None: any mode will do
    # On the way to a receiver: it must still be heard (``link.peer_lost_s``), or the EBS would
    # close in on a drone it can neither agree a handoff with nor hear the status of.
    needs_receiver: bool = False
    # Closing in on or serving a receiver: its abort, or its status saying it is no longer in
    # the air (its own failsafe is landing it), ends the phase: never follow it down.
    serves_receiver: bool = False

    def __init__(self, ctx: EbsContext) -> None:
        self.ctx = ctx


def receiver_gps_ned_m(ctx: EbsContext) -> Vec3 | None:
    """The current job's receiver in the GPS frame: where vision put it (converted out of the
    dead-reckoned frame), else its reported GPS position; None without a job."""
    job = ctx.job
    if job is None:
        return None
    seen = ctx.tracker.receiver_gps_ned_m(job.handoff_id)
    return seen if seen is not None else job.p_receiver_ned_m


def departure_legs(ctx: EbsContext, p_rec: Vec3 | None = None) -> list[Waypoint]:
    """Before RTL: round the receiver's column (``p_rec``, else the last one served) at our
    height if the straight line home would pass over it (PX4's RTL flies straight home)."""
    own, home = ctx.own.gps_pose(), ctx.own.home_ned()
    p_rec = ctx.desk.last_receiver_ned_m if p_rec is None else p_rec
    if own is None or home is None or p_rec is None:
        return []
    s = ctx.m.safety
    keepout = KeepOut(p_rec, s.column_m + DEPARTURE_MARGIN_M)
    goal = np.array([home[0], home[1], own.p_ned_m[2]])
    if keepout.segment_clear(own.p_ned_m, goal):
        return []
    radius = max(keepout.horizontal_distance(own.p_ned_m), keepout.radius_m + 0.5)
    route = route_around(own.p_ned_m, goal, keepout, radius)[:-1]  # the last leg is RTL's
    return [Waypoint(p, own.yaw_deg, "depart") for p in route]
