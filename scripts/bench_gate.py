#!/usr/bin/env python3
"""Dispense-gate benchmark: which start/stop rule lets a battery go, and does it ever drop one.

The hold of the handoff pose is ``scripts/bench_lock.py``'s simulation (two PX4-like simulated
quads, the app's filter and lock law with the config's defaults, the camera with mount error and
pose noise, 50 ms from exposure to the app), replayed through each candidate rule. Per run it
records at 30 Hz the camera's view of the slide ends' junction as the app builds it
(``dispense_gate.relative_sample``, delivered 50 ms after capture) and the TRUE junction (both
drones' true poses, the slides as the world mounts them).

Each rule is asked at the handoff phase's 20 Hz tick, on what the app has by then. When it says
"start", the push is replayed: the rule's stop check runs at each tick while the pusher runs
(0.4 s, ``sim.payload_model``'s servo stroke; a stop counts if it comes by 0.35 s, the last tick
with the ABORT_DISPENSE still ahead of the stroke's end), and the TRUE junction over the next
``HORIZON_S`` decides: inside the world's ``CaptureEnvelope`` throughout = a safe start, else a
false start (the battery would fall unless the stop check caught it). 0.75 s covers the push and
the slide: the battery's tail leaves the EBS slide 0.71 s after the push starts at the nominal
45 deg (``handoff_physics.nominal_slide_times_s`` after the 0.4 s stroke).

The replay is sequential like the app: a stopped push goes back to waiting; a completed one is a
delivery (a drop if false) and the next battery may start 0.75 s later. Columns (over all seeds
of a condition): "open %" the share of ticks the rule says start; "starts/min"; "false" false
starts (count, % of starts); "uncaught" false starts the stop check did not stop (dropped
batteries); "stops/start"; "first s" median over seeds of the time from the hold's start to the
first delivered safe start ("-": none in a run, count in brackets); "any-tick uncaught": every
tick the rule says start treated as a start (not only the sequential ones), how many would have
dropped the battery (the stricter test; must be 0) and, of those, "at crossing" how many had the
true junction outside while the battery is over it (0.6-0.75 s: what the world drops; the rest
left the envelope earlier in the push and came back). Also, per condition, the camera's junction
error against the true one (p99 per axis, mm) and the true junction's share inside the envelope.

Rules ("env" is the world's envelope as a box at 3 deg relative yaw: gap 5.25, overlap 1.5,
lateral 1.72, below 1.0, above 2.5 cm; no magnet credit): "today (config)" ``start_verdict`` /
``push_breach`` with ``mission.dispense_gate``; "box N% env" the same rule on N % of the
envelope, the push stopped outside (1 + N) / 2 of it; "today, 0.5 s window"; "quantile 90% +
env-5mm" 90 % of the window inside today's limits, all of it inside the envelope shrunk 5 mm,
today's speed limit and push check; "forecast W s, env-M mm" every sample of the window, the
line fitted through it at the newest sample, and that line carried to the slide's end, inside
the envelope shrunk M mm, the push stopped when the newest sample or the line's forecast leaves
the envelope shrunk M/2 mm. Two references that are not candidates show the bench sees drops:
"box 100% env" and "newest in env" (start on the newest sample inside the envelope).

    python scripts/bench_gate.py [--seeds 4] [--seed0 0] [--hold-s 30] [--rules "a;b"] [--conds "c;d"]
"""

from __future__ import annotations

import argparse
import bisect
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_lock

from aerobridge.config import AppConfig
from aerobridge.control.dispense_gate import (
    GateLimits,
    Point,
    _speed_m_s,
    junctions,
    outside,
    push_breach,
    start_verdict,
)
from aerobridge.log import configure_logging
from aerobridge.missions.ebs_dispense import gate_limits
from aerobridge.sim.handoff_physics import CaptureEnvelope
from aerobridge.slides import JunctionError

TICK_S = 0.05  # the handoff phase's step (mission.ebs.control_rate_hz)
PUSH_S = 0.4  # servo stroke: a stop after this is too late
LAST_STOP_S = 0.35  # the last tick whose ABORT_DISPENSE is ahead of the stroke's end
HORIZON_S = 0.75  # push + slide until the battery's tail has left the EBS slide
CROSSING_S = 0.6  # the battery's nose reaches the junction (0.4 s stroke + 0.23 s slide)


@dataclass(frozen=True)
class Rule:
    name: str
    start: Callable[[Sequence[Point], float], bool]
    # (points, now, push start) -> stop the push?
    stop: Callable[[Sequence[Point], float, float], bool]


def envelope_box(env: CaptureEnvelope, yaw_deg: float) -> GateLimits:
    """The world's envelope as a box for relative yaw up to ``yaw_deg`` (the lateral room the
    battery's footprint leaves at that yaw), no magnet credit."""
    lateral = env.battery_width_m / 2 + env.lateral_m - env.footprint_half_width_m(yaw_deg)
    return GateLimits(
        -env.gap_m,
        env.overlap_m,
        lateral,
        env.below_m,
        env.above_m,
        yaw_deg,
        1.0,
        15,
        0.02,
        0.15,
        0.0,
    )


def shrunk(box: GateLimits, margin_m: float) -> GateLimits:
    return replace(
        box,
        along_min_m=box.along_min_m + margin_m,
        along_max_m=box.along_max_m - margin_m,
        lateral_m=box.lateral_m - margin_m,
        below_m=box.below_m - margin_m,
        above_m=box.above_m - margin_m,
    )


def scaled(box: GateLimits, f: float, base: GateLimits) -> GateLimits:
    return replace(
        base,
        along_min_m=box.along_min_m * f,
        along_max_m=box.along_max_m * f,
        lateral_m=box.lateral_m * f,
        below_m=box.below_m * f,
        above_m=box.above_m * f,
    )


def _window(points: Sequence[Point], now_s: float, window_s: float) -> list[Point]:
    return [p for p in points if now_s - window_s <= p[0] <= now_s]


def _fit(points: Sequence[Point]) -> tuple[np.ndarray, np.ndarray, float]:
    """A line through along/lateral/vertical over the window: (value at the newest, slope, t)."""
    t = np.array([p[0] for p in points])
    xyz = np.array([[e.along_m, e.lateral_m, e.vertical_m] for _, e in points])
    slope, icpt = np.polyfit(t - t[-1], xyz, 1)
    return icpt, slope, float(t[-1])


def _inside_xyz(xyz: np.ndarray, yaw_deg: float, lim: GateLimits) -> bool:
    return outside(JunctionError(float(xyz[0]), float(xyz[1]), float(xyz[2]), yaw_deg), lim) is None


def forecast_start(
    inner: GateLimits, window_s: float, min_samples: int, max_age_s: float, horizon_s: float
) -> Callable[[Sequence[Point], float], bool]:
    """Every sample of the window, the fitted junction now, and its straight-line forecast to the
    push's end + slide inside ``inner`` (the envelope shrunk by a noise margin)."""

    def start(points: Sequence[Point], now_s: float) -> bool:
        w = _window(points, now_s, window_s)
        if len(w) < min_samples or now_s - w[-1][0] > max_age_s:
            return False
        if any(outside(e, inner) is not None for _, e in w):
            return False
        p0, v, t_new = _fit(w)
        yaw = w[-1][1].yaw_deg
        ahead = now_s - t_new + horizon_s
        return _inside_xyz(p0, yaw, inner) and _inside_xyz(p0 + v * ahead, yaw, inner)

    return start


def forecast_stop(
    inner: GateLimits, window_s: float, max_age_s: float, horizon_s: float
) -> Callable[[Sequence[Point], float, float], bool]:
    """Stop when the newest sample leaves ``inner``, or the line through the last ``window_s``
    carried to the slide's end does."""

    def stop(points: Sequence[Point], now_s: float, t_push_s: float) -> bool:
        if not points or now_s - points[-1][0] > max_age_s:
            return True
        t_new, newest = points[-1]
        if outside(newest, inner) is not None:
            return True
        w = _window(points, now_s, window_s)
        if len(w) < 3:
            return False
        p0, v, _ = _fit(w)
        ahead = max(t_push_s + horizon_s - t_new, 0.0)
        return not _inside_xyz(p0 + v * ahead, newest.yaw_deg, inner)

    return stop


def quantile_start(
    tight: GateLimits, loose: GateLimits, share: float
) -> Callable[[Sequence[Point], float], bool]:
    """Today's rule with ``share`` of the window inside ``tight`` and all of it inside ``loose``."""

    def start(points: Sequence[Point], now_s: float) -> bool:
        w = _window(points, now_s, tight.window_s)
        if len(w) < tight.min_samples or now_s - w[-1][0] > tight.max_age_s:
            return False
        if any(outside(e, loose) is not None for _, e in w):
            return False
        n_in = sum(outside(e, tight) is None for _, e in w)
        if n_in < share * len(w):
            return False
        return _speed_m_s(w) <= tight.max_speed_m_s

    return start


StartCheck = Callable[[Sequence[Point], float], bool]
StopCheck = Callable[[Sequence[Point], float, float], bool]


def steady(start_lim: GateLimits, push_lim: GateLimits) -> tuple[StartCheck, StopCheck]:
    """Today's rule (``start_verdict``, ``push_breach``) on the given limits."""

    def start(pts: Sequence[Point], now: float) -> bool:
        return start_verdict(pts, start_lim, now).ok

    def stop(pts: Sequence[Point], now: float, _t_push: float) -> bool:
        return push_breach(pts, push_lim, now) is not None

    return start, stop


def today(lim: GateLimits) -> tuple[StartCheck, StopCheck]:
    return steady(lim, lim)


def candidate_rules(cfg: AppConfig) -> list[Rule]:
    lim = gate_limits(cfg)
    env = CaptureEnvelope.derived()
    box = envelope_box(env, lim.yaw_deg)
    rules = [Rule("today (config)", *today(lim))]
    for f in (0.6, 0.75, 1.0):
        s_lim = scaled(box, f, lim)
        p_lim = replace(scaled(box, (1 + f) / 2, lim), push_margin_m=0.0)
        name = f"box {f:.0%} env" + (" (reference)" if f == 1.0 else "")
        rules.append(Rule(name, *steady(s_lim, p_lim)))

    def newest_in(pts: Sequence[Point], now: float) -> bool:
        return bool(pts) and now - pts[-1][0] <= lim.max_age_s and outside(pts[-1][1], box) is None

    rules.append(
        Rule("newest in env (reference)", newest_in, lambda pts, now, _t0: not newest_in(pts, now))
    )
    short = replace(lim, window_s=0.5, min_samples=8)
    rules.append(Rule("today, 0.5 s window", *today(short)))
    rules.append(
        Rule("quantile 90% + env-5mm", quantile_start(lim, shrunk(box, 0.005), 0.9), today(lim)[1])
    )
    for margin, w in ((0.004, 1.0), (0.005, 1.0), (0.006, 1.0), (0.005, 0.5)):
        inner = shrunk(box, margin)
        rules.append(
            Rule(
                f"forecast {w:g} s, env-{margin * 1000:.0f}mm",
                forecast_start(inner, w, int(15 * w), lim.max_age_s, HORIZON_S),
                forecast_stop(shrunk(box, margin / 2), w, lim.max_age_s, HORIZON_S),
            )
        )
    return rules


def conditions() -> list[bench_lock.Condition]:
    by_name = {c.name: c for c in bench_lock.conditions()}
    ideal = by_name["calm, ideal vehicle"]
    # The worst a +-1 deg mount can do to the seen junction: 1 deg up in pitch shows it 4.3 mm
    # higher than it is (toward "below" passing), 1 deg in yaw 2.4 mm lateral.
    worst_mount = (0.0, -1.0, 1.0)
    return [
        by_name[n]
        for n in (
            "calm, ideal vehicle",
            "calm, PX4-like rx, ideal EBS",
            "calm, PX4-like",
            "4 m/s + 1 m/s gusts, PX4-like",
        )
    ] + [
        # Ideal vehicles in light gusts: the junction wanders about the envelope's size (the
        # ideal-sensor campaign's 0.4-0.9 cm vertical RMS), in and out of it: the rules' test.
        replace(ideal, name="0.15 m/s gusts, ideal", gust_sigma_m_s=0.15),
        replace(
            ideal,
            name="0.15 m/s gusts, ideal, mount -1/+1",
            gust_sigma_m_s=0.15,
            mount_error_deg=worst_mount,
        ),
        replace(ideal, name="0.2 m/s gusts, ideal", gust_sigma_m_s=0.2),
        replace(ideal, name="0.3 m/s gusts, ideal", gust_sigma_m_s=0.3),
        replace(
            ideal,
            name="0.3 m/s gusts, ideal, mount -1/+1",
            gust_sigma_m_s=0.3,
            mount_error_deg=worst_mount,
        ),
        replace(ideal, name="calm, ideal, mount -1/+1", mount_error_deg=worst_mount),
    ]


@dataclass
class Replay:
    """One run's trace, indexed for the rules."""

    deliver_t: list[float]
    cam: list[Point]
    true_t: np.ndarray
    true_out_cum: np.ndarray  # cumulative count of true samples outside the envelope
    t0: float
    t_end: float
    cam_err_mm: np.ndarray  # |camera - true| junction per axis per frame (mm)
    inside_share: float

    def points(self, now_s: float) -> list[Point]:
        k = bisect.bisect_right(self.deliver_t, now_s)
        return self.cam[max(0, k - 60) : k]

    def safe(self, t_s: float, from_s: float = 0.0) -> bool:
        """The true junction inside the envelope from ``t_s + from_s`` to the horizon."""
        a = int(np.searchsorted(self.true_t, t_s + from_s, "left"))
        b = int(np.searchsorted(self.true_t, t_s + HORIZON_S, "right"))
        return bool(self.true_out_cum[b] - self.true_out_cum[a] == 0)


def record(cond: bench_lock.Condition, seed: int, hold_s: float) -> Replay:
    cfg = AppConfig()
    gs = next(g for g in bench_lock.candidate_sets(cfg) if g.name == "config defaults")
    tr = bench_lock.GateTrace()
    bench_lock.run_once(gs, cond, seed, hold_s, trace=tr)
    assert tr.true_geom is not None and tr.app_geom is not None
    env = CaptureEnvelope.derived()
    true_pts = junctions(tr.true_samples, tr.true_geom)
    cam_pts = junctions([s for _, s in tr.cam_samples], tr.app_geom)
    true_t = np.array([p[0] for p in true_pts])
    out = np.array([not env.contains(e) for _, e in true_pts], dtype=np.int64)
    by_t = {p[0]: p[1] for p in true_pts}
    errs = [
        [
            abs(c.along_m - by_t[t].along_m),
            abs(c.lateral_m - by_t[t].lateral_m),
            abs(c.vertical_m - by_t[t].vertical_m),
        ]
        for t, c in cam_pts
        if t in by_t and t >= tr.settle_s
    ]
    hold = true_t >= tr.settle_s
    return Replay(
        [d for d, _ in tr.cam_samples],
        cam_pts,
        true_t,
        np.concatenate([[0], np.cumsum(out)]),
        tr.settle_s,
        tr.settle_s + hold_s - HORIZON_S,
        np.array(errs) * 1000,
        float(1.0 - out[hold].mean()),
    )


@dataclass
class Tally:
    ticks: int = 0
    open_ticks: int = 0
    starts: int = 0
    false: int = 0
    uncaught: int = 0
    stops: int = 0
    any_uncaught: int = 0
    any_crossing: int = 0  # of those, outside while the battery is over the junction
    minutes: float = 0.0


def _stopped_at(rule: Rule, rp: Replay, t_push: float) -> float | None:
    k = 1
    while k * TICK_S <= LAST_STOP_S + 1e-9:
        ts = t_push + k * TICK_S
        if rule.stop(rp.points(ts), ts, t_push):
            return ts
        k += 1
    return None


def evaluate(rule: Rule, rp: Replay, tally: Tally) -> float:
    """Replay the rule over one run; returns the time to the first delivered safe start."""
    n = int((rp.t_end - rp.t0) / TICK_S)
    ticks = [rp.t0 + i * TICK_S for i in range(n)]
    opens = [rule.start(rp.points(t), t) for t in ticks]
    tally.ticks += n
    tally.open_ticks += sum(opens)
    tally.minutes += (rp.t_end - rp.t0) / 60.0
    for t, o in zip(ticks, opens, strict=True):
        if o and not rp.safe(t) and _stopped_at(rule, rp, t) is None:
            tally.any_uncaught += 1
            tally.any_crossing += not rp.safe(t, CROSSING_S)
    first = math.nan
    i = 0
    while i < n:
        t = ticks[i]
        if not opens[i]:
            i += 1
            continue
        tally.starts += 1
        safe = rp.safe(t)
        tally.false += not safe
        stop = _stopped_at(rule, rp, t)
        if stop is not None:
            tally.stops += 1
            i = round((stop - rp.t0) / TICK_S) + 1
            continue
        if not safe:
            tally.uncaught += 1
        elif math.isnan(first):
            first = t - rp.t0
        i += round(HORIZON_S / TICK_S)
    return first


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--seed0", type=int, default=0, help="first seed")
    ap.add_argument("--hold-s", type=float, default=30.0)
    ap.add_argument("--rules", default="", help=";-separated rule names (default: all)")
    ap.add_argument("--conds", default="", help=";-separated condition names (default: all)")
    args = ap.parse_args()
    if not 1 <= args.seeds <= 50 or not 0 <= args.seed0 <= 10_000 or not 5.0 <= args.hold_s <= 600:
        print("bench_gate: --seeds 1..50, --seed0 0..10000, --hold-s 5..600", file=sys.stderr)
        return 2
    configure_logging("warning")
    rules, conds = candidate_rules(AppConfig()), conditions()
    pick_r = [x.strip() for x in args.rules.split(";") if x.strip()]
    pick_c = [x.strip() for x in args.conds.split(";") if x.strip()]
    unknown = [x for x in pick_r if x not in {r.name for r in rules}] + [
        x for x in pick_c if x not in {c.name for c in conds}
    ]
    if unknown:
        print(f"bench_gate: unknown rule or condition {unknown[0]!r}", file=sys.stderr)
        return 2
    rules = [r for r in rules if not pick_r or r.name in pick_r or r.name == rules[0].name]
    conds = [c for c in conds if not pick_c or c.name in pick_c]
    for cond in conds:
        runs = [record(cond, s, args.hold_s) for s in range(args.seed0, args.seed0 + args.seeds)]
        err = np.concatenate([r.cam_err_mm for r in runs])
        p99 = np.percentile(err, 99, axis=0)
        inside = np.mean([r.inside_share for r in runs]) * 100
        print(
            f"\n== {cond.name}: seeds {args.seed0}-{args.seed0 + args.seeds - 1} x {args.hold_s:g} s; true junction inside the "
            f"envelope {inside:.0f} % of the hold; camera junction error p99 along/lat/vert "
            f"{p99[0]:.1f}/{p99[1]:.1f}/{p99[2]:.1f} mm"
        )
        print(
            f"{'rule':<28}{'open %':>7}{'starts/min':>11}{'false':>6}{'false %':>8}"
            f"{'uncaught':>9}{'stops/start':>12}{'first s':>12}{'any-tick uncaught':>18}{'at crossing':>12}"
        )
        for rule in rules:
            tally = Tally()
            firsts = [evaluate(rule, rp, tally) for rp in runs]
            got = [f for f in firsts if not math.isnan(f)]
            first = f"{np.median(got):.1f}" if got else "-"
            if got and len(got) < len(firsts):
                first += f" ({len(firsts) - len(got)}-)"
            print(
                f"{rule.name:<28}{100 * tally.open_ticks / max(tally.ticks, 1):7.1f}"
                f"{tally.starts / max(tally.minutes, 1e-9):11.1f}{tally.false:6d}"
                f"{100 * tally.false / max(tally.starts, 1):8.0f}{tally.uncaught:9d}"
                f"{tally.stops / max(tally.starts, 1):12.2f}{first:>12}{tally.any_uncaught:18d}{tally.any_crossing:12d}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
