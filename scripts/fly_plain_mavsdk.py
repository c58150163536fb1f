#!/usr/bin/env python3
"""Fly a short flight card with plain MAVSDK-Python (native 4.x): nothing of AeroBridge imported.

connect -> wait for health -> arm -> takeoff -> offboard body velocity + yaw rate -> goto ->
RTL -> wait until disarmed. Works against PX4 SITL and against `aerobridge sim vehicle`.
Exit code 0 on success, 1 on a failed step (the step is named on stderr).

    python scripts/fly_plain_mavsdk.py --url udpin://0.0.0.0:14540 --timeout-s 120
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
import time
from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityBodyYawspeed
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

T = TypeVar("T")


class StepFailed(Exception):
    pass


def log(text: str) -> None:
    print(f"[fly_plain_mavsdk {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


async def wait_for(
    stream: AsyncIterator[T], ok: Callable[[T], bool], timeout_s: float, what: str
) -> T:
    """The first stream value satisfying ``ok``; StepFailed naming ``what`` on timeout."""

    async def first() -> T:
        async for value in stream:
            if ok(value):
                return value
        raise StepFailed(f"stream ended while waiting for {what}")

    try:
        return await asyncio.wait_for(first(), timeout_s)
    except asyncio.TimeoutError as err:
        raise StepFailed(f"timed out after {timeout_s:.0f} s waiting for {what}") from err


def offset(lat_deg: float, lon_deg: float, north_m: float, east_m: float) -> tuple[float, float]:
    r = 6378137.0
    dlat = math.degrees(north_m / r)
    dlon = math.degrees(east_m / (r * math.cos(math.radians(lat_deg))))
    return lat_deg + dlat, lon_deg + dlon


async def fly(args: argparse.Namespace) -> None:
    step_s = args.step_timeout_s
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    mavsdk = Mavsdk(cfg)
    try:
        await mavsdk.add_any_connection(args.url)
        log(f"waiting for an autopilot on {args.url}")
        system = await mavsdk.first_autopilot(timeout_s=step_s)
        if system is None:
            raise StepFailed("no autopilot heartbeat")
        action, offboard, telemetry = (
            ActionAsync(system),
            OffboardAsync(system),
            TelemetryAsync(system),
        )

        log("waiting for health (global position, home, armable)")
        await wait_for(
            telemetry.subscribe_health(),
            lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable,
            step_s,
            "health ok",
        )
        home = await telemetry.home()
        await action.set_takeoff_altitude(args.altitude_m)
        await action.set_return_to_launch_altitude(args.altitude_m + 1.0)

        log("arm")
        await action.arm()
        log(f"takeoff to {args.altitude_m} m")
        await action.takeoff()
        await wait_for(
            telemetry.subscribe_position(),
            lambda p: p.relative_altitude_m > args.altitude_m - 0.5,
            step_s,
            "takeoff altitude",
        )

        log("offboard: body velocity forward 1 m/s, yaw rate 20 deg/s")
        await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 20.0))
        await asyncio.sleep(args.offboard_s)  # a flight card step of fixed duration
        await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await offboard.stop()

        lat, lon = offset(home.latitude_deg, home.longitude_deg, args.goto_north_m, 0.0)
        alt = home.absolute_altitude_m + args.altitude_m
        log(f"goto {args.goto_north_m} m north of home")
        await action.goto_location(lat, lon, alt, 0.0)

        def near(p: Any) -> bool:
            dn = math.radians(p.latitude_deg - lat) * 6378137.0
            de = math.radians(p.longitude_deg - lon) * 6378137.0 * math.cos(math.radians(lat))
            return math.hypot(dn, de) < 1.0 and abs(p.absolute_altitude_m - alt) < 1.0

        await wait_for(telemetry.subscribe_position(), near, step_s, "goto target")

        log("return to launch")
        await action.return_to_launch()
        await wait_for(telemetry.subscribe_armed(), lambda armed: not armed, step_s, "disarm")
        log("landed and disarmed: success")
    finally:
        mavsdk.destroy()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    parser.add_argument("--timeout-s", type=float, default=180.0, help="whole flight deadline")
    parser.add_argument("--step-timeout-s", type=float, default=60.0, help="per step deadline")
    parser.add_argument("--altitude-m", type=float, default=3.0, help="takeoff altitude")
    parser.add_argument("--offboard-s", type=float, default=3.0, help="offboard flight time")
    parser.add_argument("--goto-north-m", type=float, default=4.0, help="goto target north")
    args = parser.parse_args()
    try:
        asyncio.run(asyncio.wait_for(fly(args), args.timeout_s))
    except asyncio.TimeoutError:
        log(f"FAILED: flight not done within {args.timeout_s:.0f} s")
        return 1
    except StepFailed as err:
        log(f"FAILED: {err}")
        return 1
    except Exception as err:  # a MAVSDK ActionError/OffboardError names the failed call
        log(f"FAILED: {type(err).__name__}: {err}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
