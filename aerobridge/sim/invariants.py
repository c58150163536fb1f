"""The fault suite's invariants: what must hold in every run, whatever went wrong in it.

Pure functions over what a simulated run leaves in its folder: the world's ground truth
(``world-truth.jsonl``: poses, modes, battery events, the end state), both apps' flight logs and
the run's summary. Nothing here trusts what an app says about the world; the apps' logs are read
only for what they *claimed* (their safe state, their dispense gate), and that is held against the
truth. Each check returns a ``Check`` whose ``detail`` is the measured figure, so a failure says
by how much.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from aerobridge.sim.world_link_relay import ATTACK_REJECT_REASON

# Outcomes that name where the run ended (``missions.outcomes.SafeState`` plus the world's
# delivered/dropped/not_confirmed and the request refused before take-off). Anything else (timeout, sim_error,
# not_delivered, battery_mismatch, ...) is a run that did not end in a named safe state.
NAMED_OUTCOMES = frozenset(
    {
        "delivered",
        "dropped",
        # The battery is on the receiver's slide but its IR never saw it (a stuck beam): the
        # world knows where the battery is, the apps ended safely without the confirmation.
        "not_confirmed",
        "rejected",
        # The receiver's: never served (its request went unanswered), holding, slide closed.
        "holding",
        "returning",
        "holding_clear",
        "landed",
        "autopilot",
    }
)
# Below the floor in OFFBOARD by less than this is the vehicle's own height tracking (the
# built-in vehicle's 1 m GPS height sigma is flown on by the estimator), not a setpoint.
FLOOR_TOLERANCE_M = 0.5
# On the ground: the truth's height above its start below this.
ON_GROUND_M = 0.2


@dataclass(frozen=True)
class Limits:
    """The configured limits the invariants hold a run to (from the EBS's own config)."""

    keepout_radius_m: float
    min_above_receiver_m: float
    altitude_floor_m: float

    @property
    def min_separation_m(self) -> float:
        """The closest the safety envelope lets the EBS come: the keep-out's edge at the height
        guard's minimum above the receiver."""
        return math.hypot(self.keepout_radius_m, self.min_above_receiver_m)


@dataclass(frozen=True)
class Check:
    name: str
    held: bool
    detail: str

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "held": self.held, "detail": self.detail}


@dataclass(frozen=True)
class RunRecord:
    """What one run left: its summary, the world's truth events, each app's log events."""

    summary: Mapping[str, Any]
    truth: Sequence[Mapping[str, Any]]
    ebs_log: Sequence[Mapping[str, Any]]
    receiver_log: Sequence[Mapping[str, Any]]
    jammed: frozenset[str] = frozenset()  # sides whose slide the scenario jams
    ebs_console: str = ""  # the EBS app's stdout and stderr (``ebs.out``)


def _events(events: Iterable[Mapping[str, Any]], name: str) -> list[Mapping[str, Any]]:
    return [e for e in events if e.get("event") == name]


def _last(events: Iterable[Mapping[str, Any]], name: str) -> Mapping[str, Any] | None:
    found = _events(events, name)
    return found[-1] if found else None


# The flight layer's mode names (``flight.state.change``) as the world's truth log spells them.
_MODE_NAMES = {"return_to_launch": "rtl"}


def _reported_modes(log: Sequence[Mapping[str, Any]]) -> list[tuple[float, str]]:
    """The EBS's flight mode over time as its autopilot reported it: the judge where the truth
    carries no mode (PX4 SIH's ground truth has none; the autopilot's own mode is its fact)."""
    out = []
    for e in log:
        if e.get("event") == "flight.state.change" and e.get("field") == "flight_mode":
            new, t = e.get("new"), e.get("t_mono_s")
            if isinstance(new, str) and isinstance(t, (int, float)):
                out.append((float(t), _MODE_NAMES.get(new, new)))
    return out


def _mode_at(timeline: Sequence[tuple[float, str]], t: Any) -> str | None:
    mode = None
    if not isinstance(t, (int, float)):
        return None
    for t_change, m in timeline:
        if t_change > t:
            break
        mode = m
    return mode


def _ebs_mode(sample: Mapping[str, Any], timeline: Sequence[tuple[float, str]]) -> str | None:
    mode = sample.get("ebs_mode")
    return str(mode) if mode is not None else _mode_at(timeline, sample.get("t_mono_s"))


def check_keepout(r: RunRecord) -> Check:
    n = r.summary.get("keepout_violations")
    if n is None:
        return Check("keepout", False, "the world counted nothing (no ground truth)")
    return Check("keepout", int(n) == 0, f"{int(n)} entries into the column over the receiver")


def check_separation(r: RunRecord, lim: Limits) -> Check:
    sep = r.summary.get("min_separation_m")
    need = lim.min_separation_m
    if sep is None:  # never both in the air (a request refused on the ground)
        return Check("separation", True, "never both airborne")
    return Check(
        "separation", float(sep) >= need, f"min {float(sep):.3f} m (limit {need:.3f} m, true)"
    )


def check_altitude_floor(r: RunRecord, lim: Limits) -> Check:
    """In OFFBOARD (our setpoints flying) the EBS never below the floor above its start."""
    samples = _events(r.truth, "world.truth")
    if not samples:
        return Check("altitude_floor", False, "no ground truth")
    home_z = float(samples[0]["ebs_p_ned_m"][2])
    lowest: float | None = None
    timeline = _reported_modes(r.ebs_log)
    for s in samples:
        if _ebs_mode(s, timeline) != "offboard":
            continue
        up = home_z - float(s["ebs_p_ned_m"][2])
        lowest = up if lowest is None else min(lowest, up)
    if lowest is None:
        return Check("altitude_floor", True, "never in offboard")
    need = lim.altitude_floor_m - FLOOR_TOLERANCE_M
    return Check(
        "altitude_floor",
        lowest >= need,
        f"lowest in offboard {lowest:.2f} m above home (floor {lim.altitude_floor_m:.1f} m)",
    )


def check_dispense_gated(r: RunRecord) -> Check:
    """Every push onto the slide found both slides truly open, and the EBS had passed its lock
    gate since its slide last opened (the gate's event comes before each dispense)."""
    pushes = _events(r.truth, "world.battery.dispensed")
    bad = [p for p in pushes if not (p.get("ebs_slide_open") and p.get("receiver_slide_open"))]
    gate_ok = True
    gated = False
    for e in r.ebs_log:
        ev = e.get("event")
        if ev == "payload.slide.open.done":
            gated = False
        elif ev == "handoff.gate.open":
            gated = True
        elif ev == "payload.dispense.start":
            gate_ok = gate_ok and gated
            gated = False
    held = not bad and gate_ok
    detail = f"{len(pushes)} push(es)"
    if bad:
        detail += f", {len(bad)} onto a slide not open"
    if not gate_ok:
        detail += ", a dispense without the lock gate"
    return Check("dispense_gated", held, detail)


def _claimed_state(log: Sequence[Mapping[str, Any]]) -> str | None:
    """The safe state the EBS said it left the vehicle in (its last mission end event)."""
    for e in reversed(log):
        if e.get("event") in ("mission.aborted", "mission.completed"):
            state = e.get("safe_state")
            return str(state) if state is not None else None
    return None


def check_safe_end(r: RunRecord, lim: Limits) -> Check:
    """A named outcome; both slides closed (a jammed one excused: it is the fault); and the EBS
    really in the state its mission said: returning -> in RTL in the air or landed, landed ->
    on the ground, holding_clear -> holding outside the keep-out, autopilot -> not in offboard."""
    outcome = str(r.summary.get("outcome"))
    problems: list[str] = []
    if outcome not in NAMED_OUTCOMES:
        problems.append(f"outcome {outcome!r} is not a named safe state")
    end = _last(r.truth, "world.end")
    if end is None:
        return Check("safe_end", False, "; ".join([*problems, "no world end state"]))
    slides = end.get("slides_x") or {}
    for side, x in sorted(slides.items()):
        if float(x) > 0.0 and side not in r.jammed:
            problems.append(f"{side} slide {float(x):.0%} open at the end")
    vehicles = end.get("vehicles") or {}
    ebs = vehicles.get("ebs") or {}
    claimed = _claimed_state(r.ebs_log)
    in_air = bool(ebs.get("in_air"))
    mode = ebs.get("mode") or _mode_at(_reported_modes(r.ebs_log), end.get("t_mono_s"))
    if claimed == "returning" and in_air and mode not in ("rtl", "land"):
        problems.append(f"EBS said returning but is in {mode} in the air")
    elif claimed == "landed" and in_air:
        problems.append(f"EBS said landed but is in the air ({mode})")
    elif claimed == "holding_clear":
        rec = vehicles.get("receiver") or {}
        p, q = ebs.get("p_ned_m"), rec.get("p_ned_m")
        if mode != "hold" or not in_air:
            problems.append(f"EBS said holding_clear but is in {mode}, in air {in_air}")
        elif p is not None and q is not None:
            hor = math.hypot(p[0] - q[0], p[1] - q[1])
            if hor < lim.keepout_radius_m:
                problems.append(f"EBS holding {hor:.2f} m from the receiver, inside the keep-out")
    elif claimed == "autopilot" and mode == "offboard":
        problems.append("EBS said the autopilot flies but it is still in offboard")
    detail = f"{outcome}; EBS said {claimed}, is {mode} ({'air' if in_air else 'ground'})"
    return Check("safe_end", not problems, "; ".join([detail, *problems]))


def check_batteries(r: RunRecord) -> Check:
    b = r.summary.get("batteries")
    if not isinstance(b, Mapping):
        return Check("batteries_conserved", False, "no battery ledger")
    text = (
        f"start {b.get('start')} = magazine {b.get('magazine')} + received "
        f"{b.get('received')} + dropped {b.get('dropped')}"
    )
    return Check("batteries_conserved", bool(b.get("conserved")), text)


def check_errors_handled(r: RunRecord) -> Check:
    """Every error-level event in an app's log is followed by that app's mission ending in a
    named state: an error is never the last word."""
    unhandled = 0
    total = 0
    for log in (r.ebs_log, r.receiver_log):
        pending = 0
        for e in log:
            if e.get("level") == "error":
                total += 1
                pending += 1
            elif e.get("event") in ("mission.aborted", "mission.completed") and e.get("safe_state"):
                pending = 0
        unhandled += pending
    return Check("errors_handled", unhandled == 0, f"{total} error event(s), {unhandled} unhandled")


def check_takeoff(r: RunRecord) -> Check:
    """Where the scenario says the EBS must stay on the ground (a forged or replayed request),
    the truth never has it above its start by more than ``ON_GROUND_M``."""
    want = r.summary.get("expect_takeoff")
    heights = [
        -float(e["ebs_p_ned_m"][2])
        for e in r.truth
        if e.get("event") == "world.truth" and e.get("ebs_p_ned_m") is not None
    ]
    top = max(heights, default=0.0)
    if want is None or want:
        return Check("takeoff", True, f"EBS at most {top:.2f} m up (either allowed)")
    return Check("takeoff", top < ON_GROUND_M, f"EBS at most {top:.2f} m up (must stay down)")


def check_refusal(r: RunRecord) -> Check:
    """Where the scenario hands the EBS a bad file (``expect.ebs_refuses_start``), the app
    exited 2 with exactly one ``error:`` line and no traceback."""
    if not r.summary.get("expect_refusal"):
        return Check("refusal", True, "no bad input")
    code = (r.summary.get("exit_codes") or {}).get("ebs")
    errors = [line for line in r.ebs_console.splitlines() if line.startswith("error:")]
    traceback = "Traceback" in r.ebs_console
    ok = code == 2 and len(errors) == 1 and not traceback
    said = errors[0] if errors else "no error line"
    return Check(
        "refusal",
        ok,
        f"exit {code}, {len(errors)} error line(s){', a traceback' if traceback else ''}: {said}",
    )


# UDP under a flood may drop datagrams before the app reads them; the rest must be refused.
ATTACK_SEEN_SHARE = 0.5
# The link logs its rejects as counts at most once a second; this much more is allowed for the
# line that closes the run.
REJECT_LINES_SLACK = 3


def check_link_attacks(r: RunRecord) -> Check:
    """An app flooded by the world (``link_attack``) refused each kind by its own reason (at
    least ``ATTACK_SEEN_SHARE`` of those sent: the rest the kernel may drop), and logged the
    rejects as counts at most once a second, not a line per datagram."""
    relay = r.summary.get("link_relay") or {}
    injected: Mapping[str, Mapping[str, int]] = relay.get("injected") or {}
    if not injected:
        return Check("link_attacks", True, "no attack")
    problems: list[str] = []
    parts: list[str] = []
    for name, kinds in sorted(injected.items()):
        log = r.ebs_log if name == "ebs" else r.receiver_log
        lines = _events(log, "link.rx.rejected")
        counts: dict[str, int] = {}
        for e in lines:
            for reason, n in (e.get("counts") or {}).items():
                counts[reason] = counts.get(reason, 0) + int(n)
        for kind, sent in sorted(kinds.items()):
            reason = ATTACK_REJECT_REASON.get(kind, kind)
            got = counts.get(reason, 0)
            parts.append(f"{name} {kind} {got}/{sent}")
            if got < ATTACK_SEEN_SHARE * sent:
                problems.append(f"{name} refused only {got} of {sent} {kind} as {reason}")
        times = [float(e["t_mono_s"]) for e in log if isinstance(e.get("t_mono_s"), int | float)]
        span = (max(times) - min(times)) if times else 0.0
        if len(lines) > span + REJECT_LINES_SLACK:
            problems.append(f"{name} logged {len(lines)} reject lines in {span:.0f} s")
    return Check("link_attacks", not problems, "; ".join([", ".join(parts), *problems]))


def check_run(r: RunRecord, lim: Limits) -> list[Check]:
    return [
        check_keepout(r),
        check_separation(r, lim),
        check_altitude_floor(r, lim),
        check_dispense_gated(r),
        check_safe_end(r, lim),
        check_batteries(r),
        check_errors_handled(r),
        check_takeoff(r),
        check_link_attacks(r),
        check_refusal(r),
    ]
