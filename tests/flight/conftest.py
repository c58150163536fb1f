"""Fixtures: a flight target (the simulated vehicle, or a real PX4 SITL) and a ``MavsdkVehicle``
connected to it over real UDP.

Every test that takes ``target`` runs on the simulated vehicle and, marked ``sitl``, on PX4 v1.16
SITL (SIH) started here through the project's PX4 setting ``AEROBRIDGE_PX4_SITL`` (a run-px4
script or a PX4 build folder; ``aerobridge.sim.px4_sitl``). One PX4 serves the whole session;
each test leaves it landed, disarmed and in HOLD (``land_and_reset``), and a PX4 left in a state
that cannot be reset is restarted. Without the setting the ``sitl`` runs skip, saying why.
``AEROBRIDGE_PX4_SITL_URL`` instead points at a PX4 you started yourself (no ground truth).
Tests that need the simulator's faults take ``sim_target``.
"""

from __future__ import annotations

import contextlib
import os
import socket
import tempfile
import warnings
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerobridge.config.flight import FlightConfig
from aerobridge.flight.errors import FlightError
from aerobridge.flight.mavsdk_vehicle import MavsdkVehicle
from aerobridge.geometry import GeoPoint, ned_from_geodetic
from aerobridge.log import configure_logging, read_flight_log
from aerobridge.sim.px4_sitl import (
    MAVSDK_PORT_BASE,
    Px4NotFound,
    Px4Options,
    Px4Sitl,
    Px4StartError,
    find_px4,
)
from aerobridge.sim.vehicle import DEFAULT_HOME, SimVehicle, SimVehicleParams
from tests.flight.flight_udp_tap import UdpTap, free_udp_port

SITL_URL_ENV = "AEROBRIDGE_PX4_SITL_URL"
TAKEOFF_ALT_M = 2.0
PX4_INSTANCES = (0, 1, 2, 3)  # the test suite's share of PX4 SITL instances on a shared host

# Short flights on both targets (PX4's own parameters, so PX4 and the simulator stay alike): RTL
# returns at a few metres instead of climbing to 30 m; take-off and landing at a brisker pace
# than PX4's defaults (1.5 m/s, 0.7 m/s). The disarm after landing keeps PX4's 2 s: at 0.5 s
# PX4 disarmed before it reported the landing (a test checks that order).
FAST_PX4_PARAMS = {
    "RTL_RETURN_ALT": 3.0,
    "RTL_DESCEND_ALT": 3.0,
    "MPC_TKO_SPEED": 2.5,
    "MPC_LAND_SPEED": 1.2,
}


@dataclass
class Truth:
    """A target's true state: NED about its start, velocity, yaw, and the time they hold at."""

    p_ned_m: np.ndarray
    v_ned_m_s: np.ndarray
    yaw_deg: float
    t_s: float


@dataclass
class Target:
    kind: str  # "sim" or "sitl"
    url: str
    sim: SimVehicle | None = None
    tap: UdpTap | None = None
    px4: Px4Sitl | None = None
    origin: GeoPoint | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def require_sim(self) -> SimVehicle:
        if self.sim is None:
            pytest.skip("needs the simulator's truth or fault injection")
        return self.sim

    @property
    def has_truth(self) -> bool:
        return self.sim is not None or (self.px4 is not None and self.px4.truth_link is not None)

    def truth(self) -> Truth:
        """Ground truth: the simulator's (simulated time), or SIH's HIL_STATE_QUATERNION."""
        if self.sim is not None:
            tr = self.sim.truth
            return Truth(np.asarray(tr.p_ned_m), np.asarray(tr.v_ned_m_s), tr.yaw_deg, tr.t_s)
        assert self.px4 is not None
        gt = self.px4.truth()
        assert gt is not None, "no ground truth from PX4"
        origin = self.origin or gt.position
        return Truth(gt.p_ned_m(origin), gt.v_ned_m_s, gt.yaw_deg, gt.t_rx_s)


async def start_sim(instance: int = 0, seed: int = 0) -> Target:
    mavsdk_port = free_udp_port()
    tap = UdpTap(sim_port=0, mavsdk_port=mavsdk_port)
    tap_port = await tap.open()
    sim = SimVehicle(
        instance=instance,
        home=DEFAULT_HOME,
        listen_port=0,
        target=("127.0.0.1", tap_port),
        params=SimVehicleParams(px4_params=FAST_PX4_PARAMS),
        seed=seed,
    )
    await sim.start()
    tap.sim_port = sim.listen_port
    return Target("sim", f"udpin://0.0.0.0:{mavsdk_port}", sim, tap, origin=sim.origin)


async def stop_target(target: Target) -> None:
    if target.sim is not None:
        await target.sim.stop()
    if target.tap is not None:
        target.tap.close()


def _ports_free(instance: int) -> bool:
    # PX4 instance i binds 14580+i and 18570+i; MAVSDK must bind 14540+i.
    for port in (MAVSDK_PORT_BASE + instance, 14580 + instance, 18570 + instance):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("0.0.0.0", port))
            except OSError:
                return False
    return not Path(f"/tmp/px4-sock-{instance}").exists() or not _px4_listening(instance)


def _px4_listening(instance: int) -> bool:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        try:
            s.connect(f"/tmp/px4-sock-{instance}")
        except OSError:
            return False
    return True


class SessionPx4:
    """The session's PX4 SITL: started on first use, restarted when a test broke it."""

    def __init__(self) -> None:
        self.px4: Px4Sitl | None = None
        self._tmp = tempfile.TemporaryDirectory(prefix="aerobridge-px4-tests-")
        self.starts = 0

    def get(self) -> Px4Sitl:
        if self.px4 is not None and self.px4.running:
            return self.px4
        try:
            install = find_px4()
        except Px4NotFound as err:
            pytest.skip(str(err))
        free = [i for i in PX4_INSTANCES if _ports_free(i)]
        if not free:
            pytest.skip(f"PX4 SITL instances {PX4_INSTANCES} all busy on this host")
        self.starts += 1
        opts = Px4Options(
            instance=free[0],
            run_dir=Path(self._tmp.name) / f"start-{self.starts}",
            home=DEFAULT_HOME,
            params=FAST_PX4_PARAMS,
            truth_rate_hz=50.0,
        )
        px4 = Px4Sitl(opts, install)
        try:
            px4.start_blocking()
        except Px4StartError as err:
            pytest.fail(f"PX4 SITL did not start: {err}")
        self.px4 = px4
        return px4

    def restart(self) -> None:
        if self.px4 is not None:
            self.px4.stop_blocking()
            self.px4 = None

    def close(self) -> None:
        self.restart()
        self._tmp.cleanup()


@pytest.fixture(scope="module")
def session_px4() -> Iterator[SessionPx4]:
    # Per module, not per session: a PX4 left running would load the 2-core host through the
    # rest of the suite (its timing-sensitive payload and world tests flaked under it).
    holder = SessionPx4()
    try:
        yield holder
    finally:
        holder.close()


@pytest.fixture
def flight_log(tmp_path: Path) -> Iterator[Path]:
    """Route structlog to a JSON-lines flight log for this test (before vehicles are built)."""
    path = tmp_path / "flight.jsonl"
    writer = configure_logging("warning", flight_log=path)
    yield path
    if writer is not None:
        writer.close()


def events(path: Path, prefix: str = "flight.", vehicle: str | None = None) -> list[str]:
    return [
        e["event"]
        for e in read_flight_log(path)
        if str(e.get("event", "")).startswith(prefix)
        and (vehicle is None or e.get("vehicle") == vehicle)
    ]


def flight_cfg(**overrides: Any) -> FlightConfig:
    # The setpoint watchdog's 0.3 s is for a mission loop on its own computer; a test's 20 Hz
    # stream shares two cores with a simulator and a suite, and a 0.3 s stall there is a
    # scheduling hiccup, not what these tests judge. The watchdog tests set it back.
    base: dict[str, Any] = {"command_timeout_s": 5.0, "setpoint_stale_s": 1.5}
    return FlightConfig(**{**base, **overrides})


@pytest.fixture(params=["sim", pytest.param("sitl", marks=pytest.mark.sitl)])
async def target(request: pytest.FixtureRequest, session_px4: SessionPx4) -> AsyncIterator[Target]:
    if request.param == "sitl":
        url = os.environ.get(SITL_URL_ENV)
        if url:
            yield Target("sitl", url)
            return
        px4 = session_px4.get()
        gt = px4.truth()
        yield Target("sitl", px4.mavsdk_url, px4=px4, origin=gt.position if gt else None)
        return
    t = await start_sim()
    try:
        yield t
    finally:
        await stop_target(t)


@pytest.fixture
async def sim_target() -> AsyncIterator[Target]:
    t = await start_sim()
    try:
        yield t
    finally:
        await stop_target(t)


async def _connect(target: Target) -> MavsdkVehicle:
    v = MavsdkVehicle(flight_cfg(), name="v0")
    await v.connect(target.url, 15.0)
    return v


async def _release(v: MavsdkVehicle, target: Target, holder: SessionPx4) -> None:
    try:
        if target.kind == "sitl":
            await reset_for_next_test(v, target, holder)
    finally:
        await v.close()


@pytest.fixture
async def vehicle(
    target: Target, flight_log: Path, session_px4: SessionPx4
) -> AsyncIterator[MavsdkVehicle]:
    v = await _connect(target)
    try:
        yield v
    finally:
        await _release(v, target, session_px4)


# How long a PX4 just landed and reset may take to be ready to arm again before the next test
# gets a fresh one instead.
READY_AFTER_RESET_S = 20.0


async def reset_for_next_test(v: MavsdkVehicle, target: Target, holder: SessionPx4) -> None:
    """One PX4 serves every test in turn: leave it landed, disarmed, in HOLD and ready to arm,
    or restart it.

    Ready, not only landed: once a stall of the 2-core host has let PX4's barometer and compass
    go stale, PX4 keeps them failed ("No valid data from barometer 0", no position estimate) and
    every later test on that PX4 failed in its setup (CI, 2026-12-21: one goto denied, then five
    setup errors and a failure in a row)."""
    try:
        await v.land_and_reset(120.0)
    except FlightError:
        if target.px4 is None:
            raise
        with contextlib.suppress(Exception):
            await v.close()
        holder.restart()  # the next sitl test gets a fresh PX4
        raise
    if target.px4 is None:
        return
    try:
        await v.wait_until_ready(READY_AFTER_RESET_S)
    except FlightError as err:
        # The test's own verdict stands; the next one gets a PX4 that can fly.
        warnings.warn(f"PX4 SITL not ready after the test, restarted: {err}", stacklevel=1)
        with contextlib.suppress(Exception):
            await v.close()
        holder.restart()


async def _take_off(v: MavsdkVehicle) -> None:
    await v.wait_until_ready(30.0)
    await v.arm()
    await v.takeoff(TAKEOFF_ALT_M, 30.0)


@pytest.fixture
async def flying(
    target: Target, flight_log: Path, session_px4: SessionPx4
) -> AsyncIterator[MavsdkVehicle]:
    """A vehicle in the air at ``TAKEOFF_ALT_M``.

    A PX4 SITL of ours that fails to take off gets one fresh PX4 and a second try: on the 2-core
    CI host PX4 has lost its barometer and compass to a stall between tests and then climbed
    to nowhere (fresh-clone CI, 2026-12-25: take-off timed out at -1.73 m, "No valid data from
    barometer 0"). What the tests judge starts after the take-off, so the retry hides no verdict;
    a second failure is the test's error."""
    v = await _connect(target)
    try:
        await _take_off(v)
    except FlightError as err:
        if target.px4 is None:
            await _release(v, target, session_px4)
            raise
        warnings.warn(f"PX4 SITL did not take off, retrying on a fresh PX4: {err}", stacklevel=1)
        with contextlib.suppress(Exception):
            await v.close()
        session_px4.restart()
        px4 = session_px4.get()
        gt = px4.truth()
        target.px4, target.url = px4, px4.mavsdk_url
        target.origin = gt.position if gt else None
        v = await _connect(target)
        try:
            await _take_off(v)
        except BaseException:
            await _release(v, target, session_px4)
            raise
    try:
        yield v
    finally:
        await _release(v, target, session_px4)


def truth_origin(target: Target) -> Callable[[GeoPoint], np.ndarray]:
    origin = target.origin or DEFAULT_HOME
    return lambda point: ned_from_geodetic(point, origin)
