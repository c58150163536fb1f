#!/usr/bin/env python3
"""Coarse search before the board is seen: time to the first detection and closest approach to
the true receiver, over random GPS errors, for the search as it flies (``control.search``) beside
the close-in it replaced (straight in to 1.0 m from the receiver's GPS position, 1.0 m above it).

The receiver's true position is its reported one plus both drones' GPS errors, drawn as the
simulator draws them (``sim/vehicle_sensors.GpsErrorParams``: 0.7 m per horizontal axis, 0.5 m
vertically, per drone, clipped at 3 sigma). The detector is the same pinhole model the search
plans with but with a 1 deg edge margin instead of 4 (a real detector reaches a little beyond
the planner's conservative footprint); flight is straight at the search speed (1.0 m/s;
the replaced close-in: the 0.5 m/s near-receiver cap) plus the dwell. No I/O, no simulator: a geometric benchmark of the plan.

    python scripts/bench_search.py [--runs 300] [--seed 1]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace

import numpy as np

from aerobridge.config.mission import MissionConfig
from aerobridge.control.search import (
    CameraFootprint,
    Candidates,
    GpsUncertainty,
    SearchSpec,
    next_look,
)

SIGMA_H_M = 0.7
SIGMA_V_M = 0.5
CLIP_SIGMA = 3.0
KEEPOUT_M = 0.40


@dataclass
class Result:
    found: bool
    t_first_s: float
    min_sep_m: float
    looks: int


def _camera(width: int, height: int, min_px: float) -> CameraFootprint:
    fx = (width / 2.0) / math.tan(math.radians(69.0 / 2.0))
    return CameraFootprint.from_intrinsics(fx, fx, width, height, 45.0, 0.0, 0.07, min_px)


def _segment_sep(a: np.ndarray, b: np.ndarray, q: np.ndarray) -> float:
    d = b[:2] - a[:2]
    dd = float(d @ d)
    s = 0.0 if dd < 1e-12 else min(1.0, max(0.0, float((q[:2] - a[:2]) @ d) / dd))
    return float(np.linalg.norm(a[:2] + s * d - q[:2]))


def _draw_error(rng: np.random.Generator) -> np.ndarray:
    sig = np.array([SIGMA_H_M, SIGMA_H_M, SIGMA_V_M])
    e = [np.clip(rng.standard_normal(3) * sig, -CLIP_SIGMA * sig, CLIP_SIGMA * sig) for _ in "ab"]
    return np.asarray(e[0] - e[1])


def run_search(
    true_off: np.ndarray, camera: CameraFootprint, m: MissionConfig, speed_m_s: float
) -> Result:
    s = m.search
    truth = replace(camera, edge_margin_deg=1.0)
    unc = GpsUncertainty.combine(SIGMA_H_M, SIGMA_H_M, SIGMA_V_M, SIGMA_V_M, s.coverage_sigma)
    clearance = m.safety.column_m + s.drift_margin_m
    spec = SearchSpec(
        clearance,
        (s.look_height_m,),
        s.ring_step_m,
        s.azimuth_step_deg,
        tuple(s.yaw_offsets_deg),
        speed_m_s,
        m.approach_gains.max_yaw_rate_deg_s,
        s.dwell_s,
        s.grid_step_m,
    )
    cands = Candidates(unc, s.grid_step_m)
    p_rep = np.zeros(3)
    standoff = max(m.handoff.standoff_distance_m, unc.radius_m + clearance + s.ring_step_m)
    p = np.array([-standoff, 0.0, -s.look_height_m])  # arrives on the handoff side
    yaw, t, sep = 0.0, 0.0, math.inf
    for k in range(s.max_looks):
        if truth.sees(p, yaw, true_off[None, :])[0]:
            return Result(True, t, sep, k + 1)
        cands.rule_out(camera, p_rep, p, yaw)
        look = next_look(cands, camera, spec, p_rep, p, yaw)
        if look is None or t + look.cost_s > s.budget_s:
            break
        sep = min(sep, _segment_sep(p, look.p_ned_m, true_off))
        t += look.cost_s
        p, yaw = look.p_ned_m, look.yaw_deg
    return Result(False, math.inf, sep, s.max_looks)


def run_old_close_in(true_off: np.ndarray, speed_m_s: float) -> Result:
    """The replaced close-in: from the 2.5 m standoff, 1.0 m above, straight in to 1.0 m from
    the reported position, looking with the old 640x480 camera (1.8 m range)."""
    camera = replace(_camera(640, 480, 16.5), edge_margin_deg=1.0)
    a = np.array([-2.5, 0.0, -1.0])
    b = np.array([-1.0, 0.0, -1.0])
    steps = 30
    for i in range(steps + 1):
        p = a + (b - a) * i / steps
        if camera.sees(p, 0.0, true_off[None, :])[0]:
            return Result(True, 1.5 * i / steps / speed_m_s, _segment_sep(a, p, true_off), 1)
    return Result(False, math.inf, _segment_sep(a, b, true_off), 1)


def _row(name: str, results: list[Result]) -> str:
    found = [r for r in results if r.found]
    t = np.array([r.t_first_s for r in found]) if found else np.array([math.nan])
    seps = np.array([r.min_sep_m for r in results])
    violations = int(np.sum(seps < KEEPOUT_M))
    return (
        f"| {name} | {100.0 * len(found) / len(results):.1f} % | {np.median(t):.1f} | "
        f"{np.percentile(t, 95):.1f} | {np.min(seps):.2f} | {violations} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    m = MissionConfig()
    speed = min(m.approach_gains.max_horizontal_speed_m_s, m.search.speed_m_s)
    rng = np.random.default_rng(args.seed)
    offsets = [_draw_error(rng) for _ in range(args.runs)]
    print(f"{args.runs} draws of the relative GPS error (seed {args.seed})\n")
    print(
        "| search | found | first detection median s | p95 s | closest to receiver m | "
        "inside 0.40 m keep-out |"
    )
    print("|---|---|---|---|---|---|")
    old = [run_old_close_in(o, m.safety.near_speed_m_s) for o in offsets]
    print(_row("baseline: close-in to 1.0 m, 640x480", old))
    for w, h in ((1280, 720), (1920, 1080)):
        cam = _camera(w, h, m.search.min_marker_px)
        rows = [run_search(o, cam, m, speed) for o in offsets]
        print(_row(f"search, {w}x{h} (range {cam.range_m:.1f} m)", rows))


if __name__ == "__main__":
    main()
