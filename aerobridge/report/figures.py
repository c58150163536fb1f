"""Report figures (matplotlib, Agg). Each builder returns a figure, or None and why not.

A figure whose events the log lacks is skipped with a note, so a real flight's log (no ground
truth, perhaps no vision events) still gets every figure it can.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from aerobridge.geometry import GeoPoint, ned_from_geodetic
from aerobridge.report.summary import (
    LOCK_PHASES,
    LogSource,
    Summary,
    all_events,
    event_counts,
    number,
    t_of,
    truth_samples,
)

DEFAULT_KEEPOUT_RADIUS_M = 0.4


@dataclass(frozen=True)
class Built:
    title: str
    figure: Figure | None
    note: str = ""


def _rel(t: float, summary: Summary) -> float:
    return t - (summary.t0_s or 0.0)


def _tracks_from_truth(truth: list[dict[str, Any]]) -> dict[str, list[tuple[float, float, float]]]:
    tracks: dict[str, list[tuple[float, float, float]]] = defaultdict(list)
    for e in truth:
        for role in ("ebs", "receiver"):
            p = e.get(f"{role}_p_ned_m")
            if isinstance(p, list) and len(p) == 3 and all(number(x) is not None for x in p):
                tracks[role].append((float(p[0]), float(p[1]), float(p[2])))
    return tracks


def _tracks_from_gps(sources: list[LogSource]) -> dict[str, list[tuple[float, float, float]]]:
    origin: GeoPoint | None = None
    tracks: dict[str, list[tuple[float, float, float]]] = defaultdict(list)
    for name, e in all_events(sources):
        lat, lon, alt = (
            number(e.get("lat_deg")),
            number(e.get("lon_deg")),
            number(e.get("alt_amsl_m")),
        )
        if lat is None or lon is None or alt is None:
            continue
        point = GeoPoint(lat, lon, alt)
        origin = origin or point
        n, east, d = ned_from_geodetic(point, origin)
        tracks[name].append((float(n), float(east), float(d)))
    return tracks


def _closest_receiver(truth: list[dict[str, Any]]) -> tuple[float, float] | None:
    best: tuple[float, float] | None = None
    best_sep = math.inf
    for e in truth:
        sep = number(e.get("separation_m"))
        p = e.get("receiver_p_ned_m")
        if sep is not None and sep < best_sep and isinstance(p, list) and len(p) == 3:
            best_sep, best = sep, (float(p[0]), float(p[1]))
    return best


def trajectories(sources: list[LogSource], summary: Summary) -> Built:
    title = "Trajectories: top and side views with the keep-out column"
    truth = truth_samples(sources)
    tracks = _tracks_from_truth(truth) if truth else _tracks_from_gps(sources)
    if not tracks:
        return Built(title, None, "no ground truth and no GPS positions in the log")
    fig, (top, side) = plt.subplots(1, 2, figsize=(12, 5))
    for name, pts in tracks.items():
        n = [p[0] for p in pts]
        e = [p[1] for p in pts]
        up = [-p[2] for p in pts]
        top.plot(e, n, label=name)
        side.plot(n, up, label=name)
    radius = DEFAULT_KEEPOUT_RADIUS_M
    if truth:
        radius = number(truth[-1].get("keepout_radius_m")) or radius
    rec = tracks.get("receiver")
    if rec:
        # The column moves with the receiver: draw it where the drones came closest.
        rn, re_ = _closest_receiver(truth) or (
            sum(p[0] for p in rec) / len(rec),
            sum(p[1] for p in rec) / len(rec),
        )
        top.add_patch(plt.Circle((re_, rn), radius, color="red", alpha=0.25, label="keep-out"))
        side.axvspan(rn - radius, rn + radius, color="red", alpha=0.15, label="keep-out")
    top.set_xlabel("east [m]")
    top.set_ylabel("north [m]")
    top.set_aspect("equal", adjustable="datalim")
    top.legend()
    top.set_title("top view")
    side.set_xlabel("north [m]")
    side.set_ylabel("up [m]")
    side.legend()
    side.set_title("side view")
    fig.tight_layout()
    return Built(title, fig)


def lock_errors(sources: list[LogSource], summary: Summary) -> Built:
    title = "Position and yaw error during the lock (true, cf. the paper's Figures 16-17)"
    truth = truth_samples(sources)
    if not truth:
        return Built(title, None, "no ground truth (world.truth) in the log: a real flight")
    spans = [p for p in summary.phases if p.name in LOCK_PHASES]
    if spans:
        t_lo = min(p.start_s for p in spans)
        t_hi = max((p.end_s if p.end_s is not None else math.inf) for p in spans)
        note = ""
    else:
        t_lo, t_hi = -math.inf, math.inf
        note = "no lock phase in the logs: the whole run is shown"
    rows = [
        (t, number(e.get("lock_error_m")), number(e.get("lock_yaw_error_deg")))
        for e in truth
        if (t := t_of(e)) is not None and t_lo <= t <= t_hi
    ]
    rows = [r for r in rows if r[1] is not None]
    if not rows:
        return Built(title, None, "no lock error samples")
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    ts = [_rel(r[0], summary) for r in rows]
    # Log scales: the approach starts metres out, the lock itself is millimetres; a linear axis
    # would hide the part that matters.
    ax1.semilogy(ts, [max(100.0 * (r[1] or 0.0), 1e-2) for r in rows])
    ax1.set_ylabel("position error [cm]")
    ax1.axhline(2.0, color="grey", ls="--", lw=0.8, label="lock tolerance 2 cm")
    ax1.axhline(0.9, color="tab:red", ls=":", lw=0.8, label="paper 0.9 cm")
    ax1.legend(loc="upper right")
    ax2.semilogy(ts, [max(r[2], 1e-3) if r[2] is not None else math.nan for r in rows])
    ax2.set_ylabel("yaw error [deg]")
    ax2.axhline(1.7, color="tab:red", ls=":", lw=0.8, label="paper 1.7 deg")
    ax2.legend(loc="upper right")
    ax2.set_xlabel("time [s]")
    fig.tight_layout()
    return Built(title, fig, note)


def timeline(sources: list[LogSource], summary: Summary) -> Built:
    title = "Phase timeline"
    if not summary.phases:
        return Built(title, None, "no phase.entered events in the log")
    names = sorted({p.source for p in summary.phases})
    fig, ax = plt.subplots(figsize=(12, 1.2 + 0.8 * len(names)))
    colours = plt.get_cmap("tab20")
    phase_names = sorted({p.name for p in summary.phases})
    for row, source in enumerate(names):
        for p in (q for q in summary.phases if q.source == source):
            start = _rel(p.start_s, summary)
            end = _rel(p.end_s, summary) if p.end_s is not None else start
            c = colours(phase_names.index(p.name) % 20)
            ax.barh(row, max(end - start, 0.05), left=start, color=c, edgecolor="k", lw=0.3)
            ax.text(start, row, p.name, fontsize=7, va="center", rotation=0, clip_on=True)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("time [s]")
    fig.tight_layout()
    return Built(title, fig)


def _latency_ms(e: dict[str, Any]) -> float | None:
    for key in ("latency_ms", "total_ms", "process_ms"):
        v = number(e.get(key))
        if v is not None:
            return v
    stages = e.get("stage_ms")
    if isinstance(stages, dict):
        vals = [v for v in (number(x) for x in stages.values()) if v is not None]
        return sum(vals) if vals else None
    return None


def vision(sources: list[LogSource], summary: Summary) -> Built:
    title = "Vision: detection rate and latency"
    events = [
        (t, e)
        for _, e in all_events(sources)
        if str(e.get("event", "")).startswith("vision.") and (t := t_of(e)) is not None
    ]
    if not events:
        return Built(title, None, "no vision.* events in the log")
    detections = [
        t for t, e in events if "pose" in str(e.get("event")) or e.get("detected") is True
    ]
    latencies = [(t, v) for t, e in events if (v := _latency_ms(e)) is not None]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    if detections:
        t0 = min(detections)
        bins = int(max(detections) - t0) + 1
        counts = [0] * bins
        for t in detections:
            counts[min(bins - 1, int(t - t0))] += 1
        ax1.step([_rel(t0 + i, summary) for i in range(bins)], counts, where="post")
    ax1.set_ylabel("detections / s")
    if latencies:
        ax2.plot([_rel(t, summary) for t, _ in latencies], [v for _, v in latencies], ".", ms=2)
    ax2.set_ylabel("latency [ms]")
    ax2.set_xlabel("time [s]")
    fig.tight_layout()
    note = "" if latencies else "no latency fields in the vision events"
    return Built(title, fig, note)


def link(sources: list[LogSource], summary: Summary) -> Built:
    title = "Link statistics"
    counts = event_counts(sources, "link.")
    if not counts:
        return Built(title, None, "no link.* events in the log")
    fig, ax = plt.subplots(figsize=(10, 0.6 + 0.3 * len(counts)))
    names = sorted(counts)
    ax.barh(names, [counts[n] for n in names])
    ax.set_xlabel("events")
    fig.tight_layout()
    return Built(title, fig)


BUILDERS = (trajectories, lock_errors, timeline, vision, link)


def build_all(sources: list[LogSource], summary: Summary) -> list[Built]:
    out = []
    for builder in BUILDERS:
        try:
            out.append(builder(sources, summary))
        except (ValueError, TypeError, KeyError) as err:
            # A malformed event must cost one figure, not the report.
            out.append(Built(builder.__name__, None, f"could not draw: {err}"))
    return out
