#!/usr/bin/env python3
"""Hold a point: velocity setpoints (PX4's velocity loop on its EKF) against acceleration setpoints.

The lock is bounded by what PX4 does with a velocity setpoint (docs/control.md): it closes its
velocity loop on EKF2's estimate, which on SIH is 0.3 m/s RMS off the truth for seconds at a
time, so the vehicle flies that error. An acceleration setpoint (``AccelerationNed``: position
and velocity NaN) leaves the loop out. This bench gives both the same information -- the
vehicle's *true* position and velocity, 50 ms late at 30 Hz, as the camera would give the lock
-- and holds a fixed point for ``--hold-s`` after an 8 s settle, on PX4 SITL (SIH; truth from
HIL_STATE_QUATERNION, whose 1e-7 deg position steps are 1.1 cm north, 0.75 cm east here) and on
the simulated vehicle (PX4-like; truth exact), each through the flight layer over real UDP.
Rows are interleaved round by round: a PX4 flight differs from the next.

    AEROBRIDGE_PX4_SITL=../shared/px4-sitl/run-px4 python scripts/bench_actuation.py --rounds 3

"vel": ``v = kp e + ki int(e) - kv v`` (the lock's kp 8, ki 4, kv 3 on the true velocity);
"acc": ``a = w^2 e + 2 zeta w (-v) + ki int(e)`` (w 2.5 rad/s, zeta 0.9). Error = true distance
from the held point. ``--only sim`` skips PX4.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerobridge.config.flight import FlightConfig
from aerobridge.control.lock import saturate_ned
from aerobridge.flight.mavsdk_vehicle import MavsdkVehicle
from aerobridge.flight.types import AccelerationNed, VelocityNed
from aerobridge.geometry import GeoPoint, ned_from_geodetic
from aerobridge.log import configure_logging
from aerobridge.sim.px4_sitl import Px4Options, Px4Sitl, free_udp_port
from aerobridge.sim.vehicle import DEFAULT_HOME, SimVehicle, SimVehicleParams

CFG = FlightConfig(command_timeout_s=10.0, setpoint_stale_s=1.5)
RATE_HZ = 30.0  # the camera's rate
DELAY_S = 0.05  # exposure to the lock (docs/control.md)
SETTLE_S = 8.0
INTEGRAL_RADIUS_M = 0.3
# (position m, velocity m/s): the held point's frame, NED about the vehicle's first fix.
TruthFn = Callable[[], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Law:
    name: str
    kind: str  # "vel" | "acc"
    kp: float
    kd: float
    ki: float
    limit: float  # horizontal speed (vel) or acceleration (acc)
    vertical_limit: float


LAWS = (
    Law("vel: lock gains (kp 8, ki 4, kv 3)", "vel", 8.0, 3.0, 4.0, 1.0, 0.6),
    Law("acc: w 2.5 rad/s, zeta 0.9", "acc", 6.25, 4.5, 3.0, 3.0, 3.0),
    # Stiffer: on PX4 SITL w 3 oscillated at 0.75 Hz in 3 of 7 flights, w 4-5 in every one
    # (2026-12-25); the simulated vehicle must not be kinder (docs/simulated-vehicle.md).
    Law("acc: w 3 rad/s, zeta 0.9", "acc", 9.0, 5.4, 6.0, 3.0, 3.0),
    Law("acc: w 4 rad/s, zeta 0.9", "acc", 16.0, 7.2, 8.0, 3.0, 3.0),
)
DEFAULT_LAWS = LAWS[:2]


def command(law: Law, e: np.ndarray, v: np.ndarray, integ: np.ndarray) -> np.ndarray:
    """The law's NED output (velocity or acceleration), saturated."""
    return saturate_ned(law.kp * e - law.kd * v + law.ki * integ, law.limit, law.vertical_limit)


async def hold(v: MavsdkVehicle, truth: TruthFn, law: Law, hold_s: float) -> dict[str, float]:
    await v.wait_until_ready(60.0)
    await v.arm()
    await v.takeoff(5.0, 60.0)
    await asyncio.sleep(6.0)
    att = v.attitude()
    assert att is not None
    yaw = att.value.yaw_deg
    await v.start_offboard(VelocityNed(yaw_deg=yaw))
    loop = asyncio.get_running_loop()
    hist: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=64)
    p0, _ = truth()
    target, integ = p0.copy(), np.zeros(3)
    errs: list[np.ndarray] = []
    dt = 1.0 / RATE_HZ
    t0 = loop.time()
    k = 0
    while loop.time() - t0 < SETTLE_S + hold_s:
        now = loop.time()
        p, vel = truth()
        hist.append((now, p, vel))
        _, p_seen, v_seen = next((h for h in reversed(hist) if now - h[0] >= DELAY_S), hist[0])
        e = target - p_seen
        if float(np.linalg.norm(e)) < INTEGRAL_RADIUS_M:
            integ = integ + e * dt
        out = command(law, e, v_seen, integ)
        if law.kind == "vel":
            n, e_, d_ = (float(x) for x in out)
            await v.set_velocity_ned(VelocityNed(n, e_, d_, yaw))
        else:
            n, e_, d_ = (float(x) for x in out)
            await v.set_acceleration_ned(AccelerationNed(n, e_, d_, yaw))
        if now - t0 >= SETTLE_S:
            errs.append(target - p)
        k += 1
        await asyncio.sleep(max(0.0, t0 + k * dt - loop.time()))
    await v.set_velocity_ned(VelocityNed(yaw_deg=yaw))
    d = np.linalg.norm(np.asarray(errs), axis=1)
    dh = np.linalg.norm(np.asarray(errs)[:, :2], axis=1)
    return {
        "mean_cm": float(d.mean() * 100),
        "p95_cm": float(np.percentile(d, 95) * 100),
        "max_cm": float(d.max() * 100),
        "h_rms_cm": float(np.sqrt((dh**2).mean()) * 100),
        "within_2cm_pct": float((d <= 0.02).mean() * 100),
    }


async def on_px4(law: Law, hold_s: float, instance: int) -> dict[str, float]:
    opts = Px4Options(
        instance=instance,
        run_dir=Path(tempfile.mkdtemp(prefix=f"bench-act-{instance}-")),
        home=DEFAULT_HOME,
        params={"COM_DISARM_PRFLT": -1.0},
        truth_rate_hz=50.0,
    )
    async with Px4Sitl(opts) as px4:
        origin: GeoPoint = (await px4.wait_truth(10.0)).position

        def truth() -> tuple[np.ndarray, np.ndarray]:
            gt = px4.truth()
            assert gt is not None
            return np.asarray(ned_from_geodetic(gt.position, origin)), np.asarray(gt.v_ned_m_s)

        v = MavsdkVehicle(CFG, name="px4")
        try:
            await v.connect(px4.mavsdk_url, 30.0)
            return await hold(v, truth, law, hold_s)
        finally:
            await v.close()


async def on_sim(law: Law, hold_s: float, seed: int) -> dict[str, float]:
    port = free_udp_port()
    sim = SimVehicle(
        instance=0,
        listen_port=0,
        target=("127.0.0.1", port),
        params=SimVehicleParams(px4_params={"COM_DISARM_PRFLT": -1.0}),
        seed=seed,
    )
    await sim.start()

    def truth() -> tuple[np.ndarray, np.ndarray]:
        tr = sim.truth
        return np.asarray(tr.p_ned_m, dtype=float), np.asarray(tr.v_ned_m_s, dtype=float)

    v = MavsdkVehicle(CFG, name="sim")
    try:
        await v.connect(f"udpin://0.0.0.0:{port}", 30.0)
        return await hold(v, truth, law, hold_s)
    finally:
        await v.close()
        await sim.stop()


async def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--hold-s", type=float, default=20.0)
    ap.add_argument("--only", choices=("px4", "sim"))
    ap.add_argument("--instance", type=int, default=4, help="PX4 SITL instance")
    ap.add_argument("--seed", type=int, default=0, help="first seed of the simulated vehicle")
    ap.add_argument("--laws", default="", help="';'-separated law names (default: the first two)")
    args = ap.parse_args()
    configure_logging(level="warning")
    targets = ["px4", "sim"] if args.only is None else [args.only]
    picked = [x.strip() for x in args.laws.split(";") if x.strip()]
    laws = [law for law in LAWS if law.name in picked] if picked else list(DEFAULT_LAWS)
    if picked and len(laws) != len(picked):
        names = "; ".join(law.name for law in LAWS)
        print(f"bench_actuation: unknown law in {args.laws!r}; known: {names}", file=sys.stderr)
        return 2
    if "px4" in targets and not os.environ.get("AEROBRIDGE_PX4_SITL"):
        print("bench_actuation: AEROBRIDGE_PX4_SITL is not set (docs/sitl.md); --only sim", file=sys.stderr)  # fmt: skip
        return 2
    rows: list[tuple[str, str, dict[str, float]]] = []
    for r in range(args.rounds):
        for tgt in targets:
            for law in laws:
                if tgt == "px4":
                    res = await on_px4(law, args.hold_s, args.instance)
                else:
                    res = await on_sim(law, args.hold_s, args.seed + r)
                rows.append((tgt, law.name, res))
                print(f"round {r} {tgt:4s} {law.name:36s} mean {res['mean_cm']:.2f} cm", flush=True)
    print(f"\nbench_actuation: hold {args.hold_s:.0f} s after {SETTLE_S:.0f} s, true error, {args.rounds} round(s)")  # fmt: skip
    print(f"{'target':6s} {'law':36s} {'mean cm':>8s} {'p95 cm':>7s} {'max cm':>7s} {'h rms cm':>9s} {'<=2cm %':>8s}")  # fmt: skip
    for tgt, name, res in rows:
        print(f"{tgt:6s} {name:36s} {res['mean_cm']:8.2f} {res['p95_cm']:7.2f} {res['max_cm']:7.2f} {res['h_rms_cm']:9.2f} {res['within_2cm_pct']:8.1f}")  # fmt: skip
    print("mean over rounds:")
    for tgt in targets:
        for law in laws:
            got = [res for t, n, res in rows if t == tgt and n == law.name]
            m = {k: float(np.mean([g[k] for g in got])) for k in got[0]}
            print(f"{tgt:6s} {law.name:36s} {m['mean_cm']:8.2f} {m['p95_cm']:7.2f} {m['max_cm']:7.2f} {m['h_rms_cm']:9.2f} {m['within_2cm_pct']:8.1f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(asyncio.run(main()))
