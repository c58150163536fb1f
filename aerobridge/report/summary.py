"""Reading flight logs into what the report and the ``--json`` summary need. Pure, tolerant.

Works on any flight log: an event the log lacks leaves its field ``None`` (or empty), never an
error. Events used (all optional): ``phase.entered`` / ``phase.exited`` (``phase``, ``result``),
``mission.outcome`` (``outcome``), ``world.truth`` samples (the simulator's ground truth, see
``aerobridge.sim.world``), ``vision.*`` (detections and latency), ``link.*`` (traffic).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aerobridge.log import read_flight_log

TRUTH_EVENT = "world.truth"
# Phases during which the true lock error counts (names used by the missions' EBS pipeline).
LOCK_PHASES = ("lock", "handoff", "transfer")
TRANSFER_PHASES = ("handoff", "transfer")
GATE_OPEN_EVENT = "handoff.gate.open"
GATE_WAITING_EVENT = "handoff.gate.waiting"
GATE_STOPPED_EVENT = "payload.dispense.stopped"
LOCK_WINDOW_LABEL = "handoff phase (true EBS pose vs the handoff pose)"
# No handoff phase (the lock never held): the same figure over the lock phase, said so.
LOCK_ONLY_WINDOW_LABEL = "lock phase, no handoff reached (true EBS pose vs the handoff pose)"
TRANSFER_WINDOW_LABEL = "battery dispensed ... arrived (or fell), world truth"
# The transfer as the paper times it: the EBS starts opening its slide ... its slide is closed
# again (open, hand off, close). The two-phase commit before it is the handoff phase's too.
TRANSFER_START_EVENT = "payload.slide.opening"
TRANSFER_END_EVENT = "payload.slide.closed"
# The missions' runner: ``mission.completed`` (safe_state) or ``mission.aborted`` (phase,
# reason, safe_state); an abort's outcome is its named safe state.
COMPLETED_EVENT = "mission.completed"
ABORTED_EVENT = "mission.aborted"


@dataclass(frozen=True)
class LogSource:
    """One flight log: its name (file stem or role) and its events in file order."""

    name: str
    path: Path | None
    events: tuple[dict[str, Any], ...]


@dataclass(frozen=True)
class PhaseSpan:
    source: str
    name: str
    start_s: float
    end_s: float | None
    result: str | None


@dataclass
class Stats:
    mean: float | None = None
    max: float | None = None
    n: int = 0

    def as_dict(self) -> dict[str, float | None]:
        return {"mean": self.mean, "max": self.max}


# The world's battery events (``aerobridge.sim.world_battery``), in the truth log.
DISPENSED_EVENT = "world.battery.dispensed"
ARRIVED_EVENT = "world.battery.arrived"
DROPPED_EVENT = "world.battery.dropped"
CROSSING_EVENT = "world.battery.crossing"
REQUEST_PHASE = "request"


@dataclass
class Summary:
    outcome: str | None = None
    phases: list[PhaseSpan] = field(default_factory=list)
    transfer_s: float | None = None
    handoff_phase_s: float | None = None
    lock_error_m: Stats = field(default_factory=Stats)
    lock_window: str = LOCK_WINDOW_LABEL
    lock_yaw_error_deg: Stats = field(default_factory=Stats)
    # The true lock error from the battery's dispense to its arrival (or its fall).
    transfer_lock_error_m: Stats = field(default_factory=Stats)
    transfer_window_s: tuple[float, float] | None = None
    transfer_window_end: str | None = None  # "arrived", "dropped" or "log_end"
    time_to_lock_s: float | None = None
    request_to_delivered_s: float | None = None
    junction: dict[str, Any] | None = None  # slide end vs mouth when the battery crossed/fell
    # The dispense gate (EBS log) and, from the world's truth, the share of the handoff phase
    # during which the slide ends truly were inside the capture envelope.
    dispense_gate: dict[str, Any] | None = None
    # The EBS's abort, if it aborted: the phase and the reason (the campaigns' non-delivery cause).
    ebs_abort: dict[str, str] | None = None
    min_separation_m: float | None = None
    keepout_violations: int | None = None
    t0_s: float | None = None


def load_sources(paths: Iterable[Path]) -> list[LogSource]:
    out = []
    for p in paths:
        out.append(LogSource(p.stem, p, tuple(read_flight_log(p))))
    return out


def number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    f = float(value)
    return f if math.isfinite(f) else None


def t_of(event: Mapping[str, Any]) -> float | None:
    return number(event.get("t_mono_s"))


def all_events(sources: Iterable[LogSource]) -> list[tuple[str, dict[str, Any]]]:
    return [(s.name, e) for s in sources for e in s.events]


def start_time(sources: Iterable[LogSource]) -> float | None:
    times = [t for _, e in all_events(sources) if (t := t_of(e)) is not None]
    return min(times) if times else None


def phase_spans(source: LogSource) -> list[PhaseSpan]:
    """Phases of one log: entered ... exited (or until the next entry / the log's end)."""
    spans: list[PhaseSpan] = []
    open_: dict[str, float] | None = None
    last_t: float | None = None
    for e in source.events:
        t = t_of(e)
        if t is None:
            continue
        last_t = t
        name = e.get("phase") or e.get("name")
        if e.get("event") == "phase.entered" and isinstance(name, str):
            if open_ is not None:
                ((prev, t0),) = open_.items()
                spans.append(PhaseSpan(source.name, prev, t0, t, None))
            open_ = {name: t}
        elif e.get("event") == "phase.exited" and isinstance(name, str):
            if open_ is not None and name in open_:
                result = e.get("result") or e.get("outcome")
                spans.append(
                    PhaseSpan(source.name, name, open_[name], t, str(result) if result else None)
                )
                open_ = None
    if open_ is not None:
        ((prev, t0),) = open_.items()
        spans.append(PhaseSpan(source.name, prev, t0, last_t, None))
    return spans


def truth_samples(sources: Iterable[LogSource]) -> list[dict[str, Any]]:
    return [e for _, e in all_events(sources) if e.get("event") == TRUTH_EVENT]


# The receiver's phase that asks for service; refused there, the run's outcome is "rejected".
REQUEST_PHASE = "request"


def mission_outcome(source: LogSource) -> str | None:
    """One app's outcome: "delivered" once its handoff phase succeeded (what happens on the way
    home after that does not undo a delivered battery), else the safe state of an abort, else an
    explicit ``outcome`` field (``mission.outcome``); the last such event wins."""
    found: str | None = None
    refused = False  # the last request phase ended with the EBS saying no
    for e in source.events:
        name = str(e.get("event", ""))
        if name == "phase.exited" and e.get("phase") in TRANSFER_PHASES:
            if e.get("result") == "success":
                return "delivered"
        elif name == "phase.exited" and e.get("phase") == REQUEST_PHASE:
            refused = e.get("result") == "rejected"
        elif name == ABORTED_EVENT:
            state = e.get("safe_state")
            # A request refused is the run's outcome, whatever state the receiver then holds.
            refused = refused and e.get("phase") == REQUEST_PHASE
            found = "rejected" if refused else (str(state) if state else "aborted")
        elif name == COMPLETED_EVENT:
            found = "delivered"
        elif name.startswith(("mission.", "run.")) and isinstance(e.get("outcome"), str):
            found = str(e["outcome"])
    return found


def outcome_of(sources: list[LogSource]) -> str | None:
    """The run's outcome: an abort anywhere wins (EBS first), then the EBS's, then any."""
    found = {s.name: o for s in sources if (o := mission_outcome(s)) is not None}
    ordered = sorted(found.items(), key=lambda kv: (not kv[0].startswith("ebs"), kv[0]))
    for _, value in ordered:
        if value != "delivered":
            return value
    return ordered[0][1] if ordered else None


def slide_open_to_closed_s(source: LogSource) -> float | None:
    """Seconds from the slide's first opening to its next "closed" (None: not in this log)."""
    t_open: float | None = None
    for e in source.events:
        name, t = e.get("event"), t_of(e)
        if t is None:
            continue
        if name == TRANSFER_START_EVENT and t_open is None:
            t_open = t
        elif name == TRANSFER_END_EVENT and t_open is not None:
            return t - t_open
    return None


def _stats(values: list[float]) -> Stats:
    if not values:
        return Stats()
    return Stats(sum(values) / len(values), max(values), len(values))


def _in_spans(t: float, spans: list[PhaseSpan]) -> bool:
    return any(s.start_s <= t <= (s.end_s if s.end_s is not None else math.inf) for s in spans)


def summarize(sources: list[LogSource]) -> Summary:
    summary = Summary(t0_s=start_time(sources))
    for s in sources:
        summary.phases.extend(phase_spans(s))
    summary.outcome = outcome_of(sources)
    transfer = [p for p in summary.phases if p.name in TRANSFER_PHASES and p.end_s is not None]
    if transfer:
        summary.handoff_phase_s = sum(p.end_s - p.start_s for p in transfer if p.end_s is not None)
    # Open -> closed when a log has the slide events (the EBS's first: it opens first and closes
    # last), else (older or foreign logs) the handoff phase.
    # None when no log shows a slide going open -> closed: a handoff phase is not a transfer.
    ordered = sorted(sources, key=lambda src: (not src.name.startswith("ebs"), src.name))
    slides = [t for src in ordered if (t := slide_open_to_closed_s(src)) is not None]
    summary.transfer_s = slides[0] if slides else None
    summary.time_to_lock_s = _time_to_lock_s(summary.phases)
    _battery_window(sources, summary)
    truth = truth_samples(sources)
    summary.dispense_gate = _dispense_gate(sources, summary.phases, truth)
    summary.ebs_abort = _ebs_abort(sources)
    if truth:
        seps = [v for e in truth if (v := number(e.get("separation_m"))) is not None]
        summary.min_separation_m = min(seps) if seps else None
        viol = [e for _, e in all_events(sources) if e.get("event") == "world.keepout.violation"]
        summary.keepout_violations = len(viol)
        lock = [p for p in summary.phases if p.name in TRANSFER_PHASES]
        if not lock:
            lock = [p for p in summary.phases if p.name in LOCK_PHASES]
            summary.lock_window = LOCK_ONLY_WINDOW_LABEL
        during = [e for e in truth if (t := t_of(e)) is not None and _in_spans(t, lock)]
        summary.lock_error_m = _stats(
            [v for e in during if (v := number(e.get("lock_error_m"))) is not None]
        )
        summary.lock_yaw_error_deg = _stats(
            [abs(v) for e in during if (v := number(e.get("lock_yaw_error_deg"))) is not None]
        )
        if summary.transfer_window_s is not None:
            a, b = summary.transfer_window_s
            window = [e for e in truth if (t := t_of(e)) is not None and a <= t <= b]
            summary.transfer_lock_error_m = _stats(
                [v for e in window if (v := number(e.get("lock_error_m"))) is not None]
            )
    return summary


def _dispense_gate(
    sources: list[LogSource], phases: list[PhaseSpan], truth: list[dict[str, Any]]
) -> dict[str, Any] | None:
    """How often the gate opened, stopped a push, and why it waited (by the reason's first
    word: gap, overlap, lateral, below, above, yaw, slide ends moving, ...); None before any
    handoff phase."""
    handoff = [p for p in phases if p.source.startswith("ebs") and p.name in TRANSFER_PHASES]
    if not handoff:
        return None
    events = [e for _, e in all_events(sources)]
    waiting: Counter[str] = Counter(
        str(e.get("reason", "")).split(" ")[0]
        for e in events
        if e.get("event") == GATE_WAITING_EVENT
    )
    during = [
        e.get("junction_inside")
        for e in truth
        if (t := t_of(e)) is not None and _in_spans(t, handoff) and "junction_inside" in e
    ]
    return {
        "opened": sum(e.get("event") == GATE_OPEN_EVENT for e in events),
        "stopped": sum(e.get("event") == GATE_STOPPED_EVENT for e in events),
        "waiting": dict(waiting.most_common()),
        "true_inside_share": round(sum(bool(v) for v in during) / len(during), 4)
        if during
        else None,
    }


def _ebs_abort(sources: list[LogSource]) -> dict[str, str] | None:
    found = None
    for src in sources:
        if src.name.startswith("ebs"):
            for e in src.events:
                if e.get("event") == ABORTED_EVENT:
                    found = {"phase": str(e.get("phase")), "reason": str(e.get("reason"))}
    return found


def _time_to_lock_s(phases: list[PhaseSpan]) -> float | None:
    """The EBS's first ``lock`` phase, entered ... left with success (None: never locked)."""
    for p in phases:
        if p.source.startswith("ebs") and p.name == "lock" and p.result == "success":
            return None if p.end_s is None else p.end_s - p.start_s
    return None


def _battery_window(sources: list[LogSource], summary: Summary) -> None:
    """The transfer window (the world's dispense ... arrival or fall) and request -> delivered."""
    events = all_events(sources)
    t_disp = _first_t(events, DISPENSED_EVENT)
    if t_disp is None:
        return
    t_arr = _first_t(events, ARRIVED_EVENT, after=t_disp)
    t_drop = _first_t(events, DROPPED_EVENT, after=t_disp)
    if t_arr is not None:
        end, kind = t_arr, "arrived"
    elif t_drop is not None:
        end, kind = t_drop, "dropped"
    else:
        times = [t for _, e in events if (t := t_of(e)) is not None]
        end, kind = max(times), "log_end"
    summary.transfer_window_s = (t_disp, end)
    summary.transfer_window_end = kind
    for _, e in events:
        if e.get("event") in (CROSSING_EVENT, DROPPED_EVENT) and isinstance(
            e.get("junction"), dict
        ):
            summary.junction = {"event": e.get("event"), **e["junction"]}
            if e.get("event") == DROPPED_EVENT:
                summary.junction["reason"] = e.get("reason")
    requests = [
        p.start_s for p in summary.phases if p.name == REQUEST_PHASE and p.source.startswith("rec")
    ]
    if t_arr is not None and requests:
        summary.request_to_delivered_s = t_arr - min(requests)


def _first_t(
    events: list[tuple[str, dict[str, Any]]], name: str, after: float | None = None
) -> float | None:
    times = [
        t
        for _, e in events
        if e.get("event") == name and (t := t_of(e)) is not None and (after is None or t >= after)
    ]
    return min(times) if times else None


def summary_json(summary: Summary, **extra: Any) -> dict[str, Any]:
    """The ``aerobridge sim --json`` object (times relative to the first event)."""
    t0 = summary.t0_s or 0.0
    return {
        "outcome": summary.outcome,
        "phases": [
            {
                "source": p.source,
                "name": p.name,
                "start_s": round(p.start_s - t0, 3),
                "end_s": None if p.end_s is None else round(p.end_s - t0, 3),
                "result": p.result,
            }
            for p in summary.phases
        ],
        "transfer_s": summary.transfer_s,
        "handoff_phase_s": summary.handoff_phase_s,
        "time_to_lock_s": summary.time_to_lock_s,
        "request_to_delivered_s": summary.request_to_delivered_s,
        "lock_error_m": {**summary.lock_error_m.as_dict(), "window": summary.lock_window},
        "transfer_lock_error_m": {
            **summary.transfer_lock_error_m.as_dict(),
            "window": TRANSFER_WINDOW_LABEL,
            "end": summary.transfer_window_end,
            "duration_s": None
            if summary.transfer_window_s is None
            else round(summary.transfer_window_s[1] - summary.transfer_window_s[0], 3),
        },
        "junction": summary.junction,
        "dispense_gate": summary.dispense_gate,
        "ebs_abort": summary.ebs_abort,
        "lock_yaw_error_deg": summary.lock_yaw_error_deg.as_dict(),
        "min_separation_m": summary.min_separation_m,
        "keepout_violations": summary.keepout_violations,
        **extra,
    }


def event_counts(sources: Iterable[LogSource], prefix: str) -> Counter[str]:
    return Counter(
        str(e.get("event"))
        for _, e in all_events(sources)
        if str(e.get("event", "")).startswith(prefix)
    )
