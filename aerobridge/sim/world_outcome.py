"""Who judges a simulated run: the world. Pure functions over the apps' logs and the batteries.

The apps never judge their own success. A run is ``delivered`` only when the world saw a battery
arrive on the receiver's slide *and* the receiver board's IR beam confirmed it; a battery that
fell makes it ``dropped`` whatever the apps believe. Otherwise the apps' own outcome (an abort's
named safe state) stands, read only from what they logged before the orchestrator told them to
stop (a stop on the EBS's way home is not the handoff's outcome).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from aerobridge.report.summary import LogSource, outcome_of, phase_spans, t_of

# The apps said delivered but the world has no battery on the receiver.
NOT_DELIVERED = "not_delivered"
# A battery is on the receiver's slide but its IR never saw it (e.g. a stuck sensor).
NOT_CONFIRMED = "not_confirmed"
# magazine + received + dropped (+ sliding) != start: a simulator bug, never a result.
BATTERY_MISMATCH = "battery_mismatch"


def before(sources: list[LogSource], t_stop: float | None) -> list[LogSource]:
    """The logs up to ``t_stop`` (monotonic seconds; None: all of them)."""
    if t_stop is None:
        return sources
    return [
        replace(s, events=tuple(e for e in s.events if (t := t_of(e)) is None or t < t_stop))
        for s in sources
    ]


def app_outcome(
    sources: list[LogSource], exit_codes: Mapping[str, int | None], timed_out: bool
) -> str | None:
    """What the apps reported: their logs first, then (old or foreign apps) their exit codes."""
    reported = outcome_of(sources)
    if reported is not None:
        return reported
    for s in sources:
        spans = phase_spans(s)
        if spans and spans[-1].name in ("delivered", "done", "complete"):
            return "delivered"
    if timed_out:
        return "timeout"
    rec = exit_codes.get("receiver")
    if rec == 0:
        return "delivered"
    if rec == 3:
        return "rejected"
    return "aborted" if exit_codes else None


def reconcile(app: str | None, batteries: Mapping[str, Any] | None) -> str:
    """The run's outcome from the world's batteries and the apps' report."""
    if batteries is None:  # no boards (not a simulated run): only the apps can say
        return app or "no_apps"
    if not batteries.get("conserved", False):
        return BATTERY_MISMATCH
    if int(batteries.get("received", 0)) >= 1 and bool(batteries.get("receiver_ir", False)):
        return "delivered"
    if int(batteries.get("dropped", 0)) >= 1:
        return "dropped"
    if int(batteries.get("received", 0)) >= 1:
        return NOT_CONFIRMED
    if app == "delivered":
        return NOT_DELIVERED
    return app or "no_apps"


@dataclass(frozen=True)
class EndState:
    """What the supervision loop knows when deciding whether the handoff is over."""

    ebs_phase: str | None
    ebs_finished: bool
    receiver_finished: bool
    ebs_clear: bool
    ebs_in_air: bool = True


POST_HANDOFF_PHASES = ("return",)
# The EBS's idle phase: on the ground here, it is waiting for the next request (one refused).
IDLE_PHASE = "wait_request"


def handoff_over(s: EndState) -> bool:
    """The handoff is over when the EBS is on its way home (or done), or idle on the ground
    (it refused the request), the receiver's mission has ended, and the EBS can no longer come
    near the receiver."""
    ebs_idle = s.ebs_phase == IDLE_PHASE and not s.ebs_in_air
    ebs_done = s.ebs_finished or s.ebs_phase in POST_HANDOFF_PHASES or ebs_idle
    return ebs_done and s.receiver_finished and s.ebs_clear


def ebs_clear_of_receiver(
    ebs_ne: tuple[float, float],
    receiver_ne: tuple[float, float],
    home_ne: tuple[float, float],
    ebs_in_air: bool,
    clearance_m: float = 1.0,
) -> bool:
    """True when the EBS's return (PX4's RTL: climb where it is, then a straight line home)
    cannot bring it within ``clearance_m`` of the receiver horizontally (2.5 keep-out radii by
    default), or it has landed: the rest of its flight cannot change the run's metrics."""
    if not ebs_in_air:
        return True
    ex, ey = ebs_ne
    rx, ry = receiver_ne
    hx, hy = home_ne
    dx, dy = hx - ex, hy - ey
    seg2 = dx * dx + dy * dy
    t = 0.0 if seg2 <= 0 else max(0.0, min(1.0, ((rx - ex) * dx + (ry - ey) * dy) / seg2))
    return math.hypot(ex + t * dx - rx, ey + t * dy - ry) >= clearance_m
