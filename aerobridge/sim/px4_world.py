"""The world of ``aerobridge sim --autopilot px4``: two PX4 SITL (SIH) instances, judged on their
ground truth.

PX4 flies the vehicles (SIH physics); this module only watches. ``TruthVehicle`` turns a PX4's
ground-truth stream (HIL_STATE_QUATERNION, ``px4_truth``) into the ``World``'s vehicle interface
(position in the run's NED, velocity, attitude, in-air from the height above its home), with
``step`` doing nothing: the ``World`` then measures separation, true lock error and keep-out and
steps the batteries on the slides (``world_battery``) on those true poses, exactly as in the
built-in world. What cannot apply on SIH (wind, gusts, drift, the simulated vehicle's GPS and
link faults, ``ideal`` sensors) is refused up front (``px4_incompatible``).
"""

from __future__ import annotations

import asyncio
import contextlib
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aerobridge.geometry import GeoPoint, Vec3, geodetic_from_ned, ned_from_geodetic
from aerobridge.log import get_logger
from aerobridge.sim.px4_sitl import Px4Install, Px4Options, Px4Sitl, Px4StartError, instance_free
from aerobridge.sim.px4_truth import GroundTruth
from aerobridge.sim.scenario import Scenario

_log = get_logger("sim.px4.world")

# (EBS, receiver) PX4 instances this project may use on a shared host (0-3; others use 4-7):
# the first pair whose ports are free.
INSTANCE_PAIRS = ((0, 1), (2, 3))
TRUTH_RATE_HZ = 50.0  # the camera renders at up to 30 Hz; poses are extrapolated in between
IN_AIR_ABOVE_HOME_M = 0.15  # SIH's body origin sits ~0 m above its home on the ground
# Faults that act on the simulated vehicle or its air (``world_faults``): SIH has none of that.
SIM_ONLY_FAULTS = ("gust", "receiver_drift", "gps_glitch", "vehicle_link_drop")


def px4_incompatible(
    scenario: Scenario,
    wind_mps: float | None = None,
    gust_mps: float | None = None,
    ideal: bool = False,
) -> str | None:
    """Why this run cannot be flown on PX4 SITL (or external vehicles), or None."""
    if wind_mps is not None or gust_mps is not None:
        return "--wind-mps/--gust-mps cannot apply: PX4's SIH has no wind"
    if ideal:
        return "--ideal cannot apply: PX4's estimator and sensors are its own"
    if scenario.wind.speed_m_s > 0 or scenario.wind.gust_sigma_m_s > 0:
        return f"scenario {scenario.name!r} has wind: PX4's SIH has no wind"
    if scenario.ideal:
        return f"scenario {scenario.name!r} is ideal: PX4's estimator and sensors are its own"
    kinds = sorted({f.kind for f in scenario.faults if f.kind in SIM_ONLY_FAULTS})
    if kinds:
        return (
            f"scenario {scenario.name!r} has faults only the built-in world can apply: "
            + ", ".join(kinds)
        )
    return None


@dataclass(frozen=True)
class TruthState:
    """A true state in the run's NED (``world.TruthLike``)."""

    p_ned_m: Vec3
    v_ned_m_s: Vec3
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    in_air: bool


class TruthVehicle:
    """One PX4's ground truth as a ``World`` vehicle; ``step`` does nothing (PX4 flies it).

    ``truth`` is the latest sample carried forward to now with its velocity (samples arrive at
    ``TRUTH_RATE_HZ``; the camera and the slides want the pose of this instant).
    """

    def __init__(
        self,
        latest: Callable[[], GroundTruth | None],
        origin: GeoPoint,
        home: GeoPoint,
        clock: Callable[[], float],
        max_extrapolate_s: float = 0.1,
        sitl: Px4Sitl | None = None,
    ) -> None:
        self._sitl = sitl
        self._tasks: set[asyncio.Task[None]] = set()
        self._latest = latest
        self.origin = origin
        self.home = home
        self._home_ned = ned_from_geodetic(home, origin)
        self._clock = clock
        self._max_dt = max_extrapolate_s
        self._fallback = TruthState(self._home_ned.copy(), np.zeros(3), 0.0, 0.0, 0.0, False)

    def step(self, *_args: Any, **_kwargs: Any) -> None:
        return None

    def battery_drain(self, to_percent: float, rate_percent_s: float) -> None:
        """Fault: SIH's battery drains at ``rate_percent_s`` down to ``to_percent`` (PX4 v1.16's
        battery simulator: SIM_BAT_DRAIN is the seconds from full to empty, SIM_BAT_MIN_PCT its
        floor; measured: 50 % to 6 % in about 6 s with SIM_BAT_DRAIN 10)."""
        if self._sitl is None:
            _log.warning("sim.px4.fault.skipped", kind="battery_drain", why="no PX4 handle")
            return
        params = {"SIM_BAT_MIN_PCT": to_percent, "SIM_BAT_DRAIN": 100.0 / rate_percent_s}
        task = asyncio.get_running_loop().create_task(self._set(params))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _set(self, params: dict[str, float]) -> None:
        assert self._sitl is not None
        try:
            await self._sitl.set_params(params)
        except (Px4StartError, ValueError) as err:  # a fault that could not apply is logged
            _log.warning("sim.px4.fault.failed", kind="battery_drain", error=str(err))

    @property
    def truth(self) -> TruthState:
        gt = self._latest()
        if gt is None:
            return self._fallback
        dt = min(max(0.0, self._clock() - gt.t_rx_s), self._max_dt)
        p = gt.p_ned_m(self.origin) + gt.v_ned_m_s * dt
        height = float(self._home_ned[2] - p[2])
        return TruthState(
            p,
            gt.v_ned_m_s,
            gt.roll_deg,
            gt.pitch_deg,
            gt.yaw_deg,
            height > IN_AIR_ABOVE_HOME_M,
        )


def homes(scenario: Scenario, origin: GeoPoint) -> dict[str, GeoPoint]:
    """Each vehicle's home from the scenario's start geometry (the EBS start is the origin's
    offset; the receiver at its distance and bearing from the EBS)."""
    starts = {"ebs": scenario.vehicles.ebs, "receiver": scenario.receiver_start()}
    return {
        name: geodetic_from_ned(np.array([s.north_m, s.east_m, 0.0]), origin)
        for name, s in starts.items()
    }


def px4_params(scenario: Scenario) -> dict[str, dict[str, float]]:
    """Fresh parameters per vehicle (PX4's defaults otherwise)."""
    return scenario.autopilot_params()


def free_pair(pairs: tuple[tuple[int, int], ...] = INSTANCE_PAIRS) -> tuple[int, int]:
    for pair in pairs:
        if all(instance_free(i) for i in pair):
            return pair
    raise Px4StartError(f"PX4 SITL instances {pairs} are all in use on this host")


class Px4Pair:
    """The EBS's and the receiver's PX4, started together and always stopped together."""

    def __init__(
        self,
        scenario: Scenario,
        origin: GeoPoint,
        run_dir: Path,
        install: Px4Install,
        instances: tuple[int, int] = (0, 1),
    ) -> None:
        self.homes = homes(scenario, origin)
        params = px4_params(scenario)
        self.px4 = {
            name: Px4Sitl(
                Px4Options(
                    instance=inst,
                    run_dir=run_dir / f"px4-{name}",
                    home=self.homes[name],
                    params=params[name],
                    truth_rate_hz=TRUTH_RATE_HZ,
                ),
                install,
            )
            for name, inst in zip(("ebs", "receiver"), instances, strict=True)
        }

    async def start(self) -> None:
        """Both at once (each takes ~5 s to boot); a failure of either stops both."""
        try:
            await asyncio.gather(*(p.start() for p in self.px4.values()))
        except BaseException:
            await self.stop()
            raise

    async def stop(self) -> dict[str, int | None]:
        codes = await asyncio.gather(*(p.stop() for p in self.px4.values()))
        return dict(zip(self.px4, codes, strict=True))

    def url(self, name: str) -> str:
        return self.px4[name].mavsdk_url

    def vehicles(self, origin: GeoPoint, clock: Callable[[], float]) -> dict[str, TruthVehicle]:
        return {
            name: TruthVehicle(p.truth, origin, self.homes[name], clock, sitl=p)
            for name, p in self.px4.items()
        }

    def keep_ulogs(self, run_dir: Path) -> dict[str, list[str]]:
        """Copy each PX4's ULogs to ``run_dir/ulog/<name>-<file>.ulg`` (they also stay in PX4's
        working folder, ``run_dir/px4-<name>/px4/rootfs/log/``); paths relative to ``run_dir``."""
        out: dict[str, list[str]] = {}
        dest = run_dir / "ulog"
        for name, p in self.px4.items():
            out[name] = []
            for src in p.ulog_files():
                dest.mkdir(exist_ok=True)
                target = dest / f"{name}-{src.parent.name}-{src.name}"
                with contextlib.suppress(OSError):
                    shutil.copy2(src, target)
                    out[name].append(str(target.relative_to(run_dir)))
        return out
