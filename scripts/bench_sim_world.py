#!/usr/bin/env python3
"""Simulator costs per frame / per step, measured in one run with the baseline beside each:

- sim camera frame (pose -> degraded image -> sim_wire bytes) vs the bare clean render;
- world step of two vehicles with downwash vs the same step with the drones too far apart for
  downwash (the early-out), i.e. the cost the downwash model adds.

Usage: .venv/bin/python scripts/bench_sim_world.py [--frames 200] [--steps 2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from aerobridge.geometry import GeoPoint, geodetic_from_ned
from aerobridge.sim.camera_server import CameraGeometry, FrameMaker, camera_board_pose
from aerobridge.sim.scenario import CameraSpec
from aerobridge.sim.vehicle import SimVehicle, SimVehicleParams
from aerobridge.sim.world import BodyPose, World
from aerobridge.vision.board import Board
from aerobridge.vision.calibration import CameraCalibration
from aerobridge.vision.render import BoardRenderer
from aerobridge.vision.sim_wire import encode_frame
from aerobridge.vision.types import Frame

ORIGIN = GeoPoint(47.397742, 8.545594, 488.0)


def _ms(fn: object, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()  # type: ignore[operator]
    return 1000.0 * (time.perf_counter() - t0) / n


def bench_camera(frames: int) -> tuple[float, float]:
    geom = CameraGeometry(CameraCalibration.default(), Board.default())
    ebs = BodyPose(np.array([-0.5, 0.0, -5.5]), np.zeros(3), 0.0, 0.0, 0.0, 0.0)
    rec = BodyPose(np.array([0.0, 0.0, -5.0]), np.zeros(3), 0.0, 0.0, 0.0, 0.0)
    maker = FrameMaker(geom, CameraSpec(glare_probability=0.1), seed=0)
    seq = iter(range(10**9))

    def full() -> None:
        img = maker.make(ebs, rec, 1 / 30)
        encode_frame(Frame(img, 0.0, next(seq)))

    bare = BoardRenderer(geom.board, geom.calib)
    R, t = camera_board_pose(ebs, rec, geom)
    full()
    bare.render(R, t)
    return _ms(full, frames), _ms(lambda: bare.render(R, t), frames)


def _world(ebs_north_m: float) -> World:
    vehicles = {}
    for i, (name, north, alt) in enumerate([("ebs", ebs_north_m, 5.5), ("receiver", 0.0, 5.0)]):
        params = SimVehicleParams(gps_error=False, px4_params={"MIS_TAKEOFF_ALT": alt})
        home = geodetic_from_ned(np.array([north, 0.0, 0.0]), ORIGIN)
        v = SimVehicle(i, home=home, origin=ORIGIN, params=params, seed=i, run_physics=False)
        for _ in range(150):
            v.step(0.01)
        v.autopilot.arm(v.sim_time_s(), True, False, v.arming_inputs())
        v.autopilot.takeoff(v.sim_time_s())
        vehicles[name] = v
    world = World(vehicles, seed=0)
    for _ in range(800):
        world.step(0.01)
    return world


def bench_world(steps: int) -> tuple[float, float]:
    near, far = _world(-0.5), _world(-10.0)
    return _ms(lambda: near.step(0.01), steps), _ms(lambda: far.step(0.01), steps)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    cam, cam_base = bench_camera(args.frames)
    world, world_base = bench_world(args.steps)
    print(f"{'measure':<46}{'this':>10}{'baseline':>10}  baseline is")
    print(f"{'sim camera frame, 640x480 [ms]':<46}{cam:>10.2f}{cam_base:>10.2f}  clean render only")
    print(
        f"{'world step, 2 vehicles at handoff pose [ms]':<46}{world:>10.3f}{world_base:>10.3f}"
        "  drones 10 m apart"
    )
    print(
        f"camera budget at 30 fps: {cam / (1000 / 30):.0%} of one core; "
        f"world at 100 Hz: {world / 10:.0%} of one core"
    )


if __name__ == "__main__":
    main()
