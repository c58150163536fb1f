"""``Vehicle`` over native MAVSDK 4.1 (in-process ``libcmavsdk``, no mavsdk_server).

One ``MavsdkVehicle`` owns one ``Mavsdk`` instance, so several vehicles live in one process
without sharing ports or system ids. MAVSDK's blocking calls run in the loop's default executor
(the ``mavsdk.asyncio`` wrappers do that); every call here is raced against its deadline on the
injected clock and against connection loss, so no operation hangs on a silent autopilot.

PX4 conventions kept here (checked on PX4 v1.16 SITL): arming happens in HOLD (after a disarm
PX4 returns to the last mode it can arm from, and OFFBOARD without a setpoint stream refuses to
arm); a refusal carries PX4's own reasons (``aerobridge.flight.arming``); every change of armed
state, landed state, flight mode and link is numbered and stamped (``state``, ``watch_state``).

Over the ~400-line guideline: one class owns one MAVSDK system and every call on it; the pure
parts (conversion, arming reasons, state changes, the watchdog) live in their own modules.
"""

from __future__ import annotations

import asyncio
import enum
import json
import math
from collections import deque
from collections.abc import AsyncGenerator, Awaitable, Callable
from typing import Any, TypeVar

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.events import EventsAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.offboard import AccelerationNed as MavsdkAccelerationNed
from mavsdk.asyncio.plugins.offboard import (
    OffboardAsync,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.server_utility import ServerUtilityAsync, StatusTextType
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from aerobridge.clock import Clock, MonotonicClock
from aerobridge.config.flight import FlightConfig
from aerobridge.flight import arming, convert
from aerobridge.flight.errors import (
    ArmingDenied,
    CommandRejected,
    CommandTimeout,
    ConnectFailed,
    ConnectionLost,
    ConnectTimeout,
    FlightError,
    InvalidConnectionUrl,
    NotReady,
    OffboardDeactivated,
    OffboardNotActive,
    WatchdogTripped,
)
from aerobridge.flight.tasks import TaskOwner
from aerobridge.flight.telemetry import Latest, TelemetryStore
from aerobridge.flight.types import (
    AccelerationNed,
    Attitude,
    AutopilotMessage,
    Battery,
    FlightMode,
    Health,
    LandedState,
    Position,
    Setpoint,
    Stamped,
    StatusSeverity,
    VehicleState,
    VelocityBody,
    VelocityNed,
    VelocityNedMeas,
)
from aerobridge.flight.urls import ConnectionUrl, parse_connection_url
from aerobridge.flight.vehicle_state import StateTracker, StateWatcher
from aerobridge.flight.watchdog import SetpointWatchdog, WatchdogState, run_watchdog
from aerobridge.geometry import GeoPoint, ned_from_geodetic
from aerobridge.log import get_logger

# PX4 arms from these modes without complaint; from any other the flight layer switches to HOLD
# first (PX4 refuses RTL/MISSION/LAND, and OFFBOARD without a setpoint stream).
_ARM_FROM = (FlightMode.HOLD,)
_MESSAGES_KEPT = 64

T = TypeVar("T")

_COMPONENT_TYPES = {
    "companion_computer": ComponentType.COMPANION_COMPUTER,
    "ground_station": ComponentType.GROUND_STATION,
}


class _Offboard(enum.Enum):
    IDLE = "idle"
    ACTIVE = "active"
    ENDED = "ended"  # left by the autopilot or by our watchdog; the error says which


def distance_3d_m(a: Position, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> float:
    """Straight-line distance from ``a`` to a WGS84 point (AMSL altitudes), in metres."""
    p_ned_m = ned_from_geodetic(
        GeoPoint(a.lat_deg, a.lon_deg, a.alt_amsl_m), GeoPoint(lat_deg, lon_deg, alt_amsl_m)
    )
    return float(math.sqrt(float(p_ned_m @ p_ned_m)))


class MavsdkVehicle:
    """The flight layer for one PX4 vehicle. See ``docs/flight.md``.

    ``name`` tags every log event (``vehicle=...``) so two vehicles in one log stay apart.
    """

    def __init__(
        self, cfg: FlightConfig, clock: Clock | None = None, *, name: str = "vehicle"
    ) -> None:
        self.cfg = cfg
        self.name = name
        self._clock: Clock = clock or MonotonicClock()
        self._log = get_logger("flight").bind(vehicle=name)
        self.telemetry = TelemetryStore(self._clock)
        self.states = StateTracker(self._clock)
        self._messages: deque[AutopilotMessage] = deque(maxlen=_MESSAGES_KEPT)
        self._arming_checks: Stamped[arming.ArmingChecks] | None = None
        self._sensors: Stamped[arming.SensorStatus] | None = None
        self._tasks = TaskOwner(self._log)
        self._inflight: set[asyncio.Future[Any]] = set()
        self._mavsdk: Any = None
        self._system: Any = None
        self._action: Any = None
        self._offboard: Any = None
        self._telemetry_plugin: Any = None
        self._server_utility: Any = None
        self._events: Any = None
        self._direct: Any = None
        self._url: ConnectionUrl | None = None
        self._closed = False
        # Connection state: MAVSDK's own view and our heartbeat-staleness view.
        self._mavsdk_connected = False
        self._lost = asyncio.Event()
        self._lost_reason = ""
        # Offboard bookkeeping.
        self._offboard_state = _Offboard.IDLE
        self._offboard_error: OffboardDeactivated | None = None
        self._offboard_seen_mode = False
        self._offboard_ended = asyncio.Event()
        # What the watchdog's zero is sent as: body or NED velocity (after an acceleration, NED).
        self._setpoint_kind: type[VelocityBody] | type[VelocityNed] = VelocityBody
        self._last_ned_yaw_deg = 0.0
        self._setpoint_count = 0
        self._watchdog = SetpointWatchdog(cfg.setpoint_stale_s, cfg.setpoint_brake_s)
        self._watchdog_task: asyncio.Task[None] | None = None
        self._offboard_busy = 0
        self._retired_offboard: list[Any] = []

    # ------------------------------------------------------------------ connection

    async def connect(self, url: str | None = None, timeout_s: float | None = None) -> None:
        """Open ``url`` (default ``cfg.connection_url``) and wait for an autopilot's heartbeat.

        Raises ``InvalidConnectionUrl`` (bad string, says why), ``ConnectFailed`` (MAVSDK could
        not open it, e.g. port in use) or ``ConnectTimeout`` (nothing heard within the timeout).
        """
        if self._mavsdk is not None:
            raise FlightError(f"{self.name}: already connected to {self._url}")
        url = url or self.cfg.connection_url
        timeout_s = self.cfg.connect_timeout_s if timeout_s is None else timeout_s
        parsed = parse_connection_url(url)
        if parsed.deprecated:
            self._log.warning("flight.connect.deprecated_url", url=url)
        self._log.info("flight.connect", url=url, timeout_s=timeout_s)
        config = Configuration.create_with_component_type(_COMPONENT_TYPES[self.cfg.component_type])
        if self.cfg.mavlink_system_id is not None:
            config.system_id = self.cfg.mavlink_system_id
        if self.cfg.mavlink_component_id is not None:
            config.component_id = self.cfg.mavlink_component_id
        mavsdk = Mavsdk(config)
        try:
            await mavsdk.add_any_connection(url)
        except MavsdkError as err:
            self._destroy(mavsdk)
            text = str(err)
            if "URL_INVALID" in text:
                raise InvalidConnectionUrl(f"MAVSDK refused {url!r}: {text}") from err
            raise ConnectFailed(f"could not open {url!r}: {text}") from err
        try:
            system = await mavsdk.first_autopilot(timeout_s=timeout_s)
        except BaseException:
            self._destroy(mavsdk)  # cancelled while waiting: release the port
            raise
        if system is None:
            self._destroy(mavsdk)
            self._log.warning("flight.connect.timeout", url=url, timeout_s=timeout_s)
            raise ConnectTimeout(f"no autopilot heartbeat on {url} within {timeout_s} s")
        self._mavsdk, self._system, self._url = mavsdk, system, parsed
        self._mavsdk_connected = True
        self._action = ActionAsync(system)
        self._offboard = OffboardAsync(system)
        self._telemetry_plugin = TelemetryAsync(system)
        self._server_utility = ServerUtilityAsync(system)
        self._events = EventsAsync(system)
        self._direct = MavlinkDirectAsync(system)
        self.states.update("connected", True)
        self._start_readers()
        self._log.info("flight.connected", url=url, system_id=await system.get_system_id())

    def _destroy(self, mavsdk: Any, plugins: tuple[Any, ...] = ()) -> None:
        # In this thread and in order, plugins first: the bindings' destroy() is not safe when
        # a plugin's __del__ (GC, on the loop thread) runs while Mavsdk.destroy runs in another
        # thread -- that aborts the process. It takes a few milliseconds.
        for plugin in plugins:
            if plugin is not None:
                plugin.destroy()
        mavsdk.destroy()

    @property
    def connection_lost(self) -> asyncio.Event:
        """Set while the vehicle is lost (MAVSDK disconnected or heartbeats stale); cleared on
        recovery. Missions may ``await vehicle.connection_lost.wait()``; do not set it yourself."""
        return self._lost

    def is_connected(self) -> bool:
        return self._mavsdk is not None and not self._lost.is_set()

    async def wait_connection_lost(self) -> str:
        """Return (with the reason) once the connection is lost."""
        await self._lost.wait()
        return self._lost_reason

    def _mark_lost(self, reason: str) -> None:
        if self._lost.is_set():
            return
        self._lost_reason = reason
        self._lost.set()
        self._log.warning("flight.connection.lost", reason=reason)
        self.states.update("connected", False)
        self.telemetry.notify()

    def _mark_restored(self) -> None:
        if self._lost.is_set() and self._mavsdk_connected and self._heartbeat_fresh():
            self._lost.clear()
            self._log.info("flight.connection.restored", after=self._lost_reason)
            self.states.update("connected", True)

    def _last_heartbeat_s(self) -> float | None:
        # MAVSDK publishes health, armed and flight mode on every HEARTBEAT (1 Hz from PX4), so
        # the newest of their receive times is the last heartbeat's.
        t = self.telemetry
        stamps = [s.sample.t_rx_s for s in (t.health, t.armed, t.flight_mode) if s.sample]
        return max(stamps) if stamps else None

    def _heartbeat_fresh(self) -> bool:
        last_s = self._last_heartbeat_s()
        return last_s is not None and self._clock.now() - last_s <= self.cfg.connection_lost_s

    def _require_link(self, what: str) -> None:
        if self._closed:
            raise FlightError(f"{self.name}: {what} after close()")
        if self._mavsdk is None:
            raise FlightError(f"{self.name}: {what} before connect()")
        if self._lost.is_set():
            raise ConnectionLost(f"{self.name}: {what}: connection lost ({self._lost_reason})")

    # ------------------------------------------------------------------ telemetry readers

    def _start_readers(self) -> None:
        tp = self._telemetry_plugin
        t = self.telemetry
        self._reader("position", tp.subscribe_position, t.position, convert.position)
        self._reader(
            "velocity_ned", tp.subscribe_velocity_ned, t.velocity_ned, convert.velocity_ned
        )
        self._reader("attitude_euler", tp.subscribe_attitude_euler, t.attitude, convert.attitude)
        self._reader("heading", tp.subscribe_heading, t.heading_deg, convert.heading_deg)
        self._reader(
            "flight_mode",
            tp.subscribe_flight_mode,
            t.flight_mode,
            convert.flight_mode,
            self._on_flight_mode,
        )
        self._reader("armed", tp.subscribe_armed, t.armed, bool, self._on_armed)
        self._reader("in_air", tp.subscribe_in_air, t.in_air, bool)
        self._reader(
            "landed_state",
            tp.subscribe_landed_state,
            t.landed_state,
            convert.landed_state,
            lambda v: self._state_change("landed_state", v),
        )
        self._listener("status_text", tp.subscribe_status_text, self._on_status_text)
        self._listener("events", self._events.subscribe_events, self._on_event)
        self._listener(
            "arming_checks", self._events.subscribe_health_and_arming_checks, self._on_checks
        )
        self._listener(
            "sys_status", lambda: self._direct.subscribe_message("SYS_STATUS"), self._on_sys_status
        )
        self._reader("battery", tp.subscribe_battery, t.battery, convert.battery)
        self._reader("home", tp.subscribe_home, t.home, convert.position)
        self._reader(
            "health",
            tp.subscribe_health,
            t.health,
            convert.health,
            lambda _h: self._mark_restored(),
        )
        self._tasks.spawn(self._watch_connected(), name=f"{self.name}.connected")
        self._tasks.spawn(self._watch_heartbeat(), name=f"{self.name}.heartbeat")

    def _reader(
        self,
        stream: str,
        subscribe: Callable[[], AsyncGenerator[Any, None]],
        slot: Latest[T],
        conv: Callable[[Any], T],
        on_sample: Callable[[T], None] | None = None,
    ) -> None:
        async def read() -> None:
            gen = subscribe()
            try:
                async for raw in gen:
                    value = conv(raw)
                    self.telemetry.put(slot, value)
                    if on_sample is not None:
                        on_sample(value)
            finally:
                # Unsubscribes in MAVSDK even if we were cancelled outside the generator.
                await gen.aclose()

        self._tasks.spawn(read(), name=f"{self.name}.telemetry.{stream}")

    def _listener(
        self,
        stream: str,
        subscribe: Callable[[], AsyncGenerator[Any, None]],
        handle: Callable[[Any], None],
    ) -> None:
        """A reader whose samples go to ``handle`` only (not into the telemetry store)."""

        async def read() -> None:
            gen = subscribe()
            try:
                async for raw in gen:
                    handle(raw)
            finally:
                await gen.aclose()

        self._tasks.spawn(read(), name=f"{self.name}.telemetry.{stream}")

    def _state_change(self, name: str, value: object) -> None:
        change = self.states.update(name, value)
        if change is not None and change.old is not None:
            self._log.info(
                "flight.state.change",
                field=name,
                old=getattr(change.old, "value", change.old),
                new=getattr(value, "value", value),
            )

    def _on_armed(self, armed: bool) -> None:
        self._state_change("armed", armed)

    def _add_message(self, text: str, severity: StatusSeverity, source: str) -> None:
        msg = AutopilotMessage(text, severity, source, self._clock.now())
        self._messages.append(msg)
        self._log.info(
            "flight.autopilot.message", text=text, severity=severity.name.lower(), source=source
        )
        self.telemetry.notify()

    def _on_status_text(self, raw: Any) -> None:
        self._add_message(str(raw.text), convert.status_severity(raw.type), "statustext")

    def _on_event(self, raw: Any) -> None:
        self._add_message(str(raw.message), convert.event_severity(raw.log_level), "event")

    def _on_checks(self, raw: Any) -> None:
        checks = arming.checks_from_report(raw)
        if checks is not None:
            self._arming_checks = Stamped(checks, self._clock.now())
            self.telemetry.notify()

    def _on_sys_status(self, raw: Any) -> None:
        try:
            fields = json.loads(raw.fields_json)
        except (TypeError, ValueError):
            return
        status = arming.sensor_status_from_fields(fields) if isinstance(fields, dict) else None
        if status is not None:
            self._sensors = Stamped(status, self._clock.now())

    async def _watch_connected(self) -> None:
        gen = self._system.is_connected_state()
        try:
            async for connected in gen:
                self._mavsdk_connected = bool(connected)
                if connected:
                    self._mark_restored()
                else:
                    self._mark_lost("MAVSDK reports the system disconnected")
        finally:
            await gen.aclose()

    async def _watch_heartbeat(self) -> None:
        period_s = min(0.25, self.cfg.connection_lost_s / 4)
        while True:
            await self._clock.sleep(period_s)
            if self._last_heartbeat_s() is not None and not self._heartbeat_fresh():
                self._mark_lost(f"no heartbeat for more than {self.cfg.connection_lost_s} s")

    # ------------------------------------------------------------------ calls and waits

    async def _call(
        self, what: str, op: Callable[[], Awaitable[T]], timeout_s: float | None = None
    ) -> T:
        """Run one MAVSDK call: its error -> ours, bounded by ``timeout_s`` and by link loss."""
        self._require_link(what)
        timeout_s = self.cfg.command_timeout_s if timeout_s is None else timeout_s
        task = asyncio.ensure_future(op())
        lost = asyncio.ensure_future(self._lost.wait())
        timer = asyncio.ensure_future(self._clock.sleep(timeout_s))
        try:
            await asyncio.wait({task, lost, timer}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            lost.cancel()
            timer.cancel()
            if not task.done():
                # Cancelling would not stop the executor thread inside MAVSDK (it ends on
                # MAVSDK's own timeout); keep it so close() can wait for it, drop its result.
                self._inflight.add(task)
                task.add_done_callback(self._inflight_done)
        if task.done() and not task.cancelled():
            try:
                return task.result()
            except MavsdkError as err:
                raise self._convert_error(what, err) from err
        if self._lost.is_set():
            raise ConnectionLost(f"{self.name}: {what}: connection lost ({self._lost_reason})")
        raise CommandTimeout(f"{self.name}: {what}: no answer within {timeout_s} s")

    def _inflight_done(self, task: asyncio.Future[Any]) -> None:
        self._inflight.discard(task)
        self._reap_retired()
        if not task.cancelled() and task.exception() is not None:
            self._log.debug("flight.late_result", error=repr(task.exception()))

    def _convert_error(self, what: str, err: MavsdkError) -> FlightError:
        result = getattr(getattr(err, "result", None), "name", None) or str(err)
        self._log.warning(f"flight.{what}.failed", result=result)
        if result == "TIMEOUT":
            return CommandTimeout(f"{self.name}: {what}: MAVSDK timed out waiting for an ack")
        if result in ("CONNECTION_ERROR", "NO_SYSTEM") and self._lost.is_set():
            return ConnectionLost(f"{self.name}: {what}: {result} ({self._lost_reason})")
        return CommandRejected(what, result)

    async def _command(
        self,
        what: str,
        op: Callable[[], Awaitable[T]],
        timeout_s: float | None = None,
        **fields: Any,
    ) -> T:
        self._require_link(what)
        self._log.info(f"flight.{what}", **fields)
        return await self._call(what, op, timeout_s)

    async def _wait_for(
        self, what: str, done: Callable[[], bool], describe: Callable[[], str], timeout_s: float
    ) -> None:
        def check() -> bool:
            if self._lost.is_set():
                raise ConnectionLost(f"{self.name}: {what}: connection lost ({self._lost_reason})")
            return done()

        if not await self.telemetry.wait_until(check, timeout_s):
            self._log.warning(f"flight.{what}.timeout", timeout_s=timeout_s, state=describe())
            raise CommandTimeout(f"{self.name}: {what}: not done after {timeout_s} s: {describe()}")

    # ------------------------------------------------------------------ readiness and actions

    def readiness_failures(self) -> list[str]:
        """The unmet pre-flight checks now, each with PX4's reason where it gave one."""
        sample = self.telemetry.health.sample
        checks = self._arming_checks.value if self._arming_checks else None
        sensors = self._sensors.value if self._sensors else None
        denials = arming.denial_texts(self._messages, self._clock.now())
        return arming.readiness_failures(sample.value if sample else None, checks, sensors, denials)

    async def wait_until_ready(self, timeout_s: float | None = None) -> None:
        """Wait for global position, home and armable; ``NotReady`` names the checks that failed
        with PX4's reasons (its arming checks, unhealthy sensors, its refusal texts).

        A disarmed vehicle in another mode is first switched to HOLD: PX4 judges "armable" for
        the mode it is in, and the flight layer arms in HOLD. A vehicle already flying (armed
        and in the air: the companion restarted in flight) needs position and home only: PX4
        calls a vehicle in LAND or RTL not armable, and it needs no arming."""
        self._require_link("wait_until_ready")
        timeout_s = self.cfg.ready_timeout_s if timeout_s is None else timeout_s
        self._log.info("flight.wait_ready", timeout_s=timeout_s)
        await self._hold_if_disarmed_elsewhere("wait_ready")

        def failures() -> list[str]:
            out = self.readiness_failures()
            if self._flying():
                out = [f for f in out if not f.startswith("not armable")]
            return out

        try:
            await self._wait_for(
                "wait_ready", lambda: not failures(), lambda: ", ".join(failures()), timeout_s
            )
        except CommandTimeout as err:
            raise NotReady(
                f"{self.name}: not ready after {timeout_s} s: " + ", ".join(failures())
            ) from err
        self._log.info("flight.ready", flying=self._flying())

    def _flying(self) -> bool:
        t = self.telemetry
        armed, in_air = t.armed.sample, t.in_air.sample
        return bool(armed is not None and armed.value and in_air is not None and in_air.value)

    async def _hold_if_disarmed_elsewhere(self, why: str) -> None:
        t = self.telemetry
        # Right after connect the first HEARTBEAT-derived samples may still be on their way.
        await t.wait_until(
            lambda: t.armed.sample is not None and t.flight_mode.sample is not None,
            min(self.cfg.command_timeout_s, 3.0),
        )
        armed, mode = t.armed.sample, t.flight_mode.sample
        if armed is None or armed.value or mode is None or mode.value in _ARM_FROM:
            return
        self._log.info("flight.arm.hold_first", mode=mode.value.value, by=why)
        await self.hold()
        await self.wait_flight_mode(FlightMode.HOLD, self.cfg.command_timeout_s)

    async def arm(self) -> None:
        """Arm in HOLD (a disarmed vehicle in another mode is switched to HOLD first); returns on
        the autopilot's ack. A refusal raises ``ArmingDenied`` with PX4's reasons."""
        self._require_link("arm")
        await self._hold_if_disarmed_elsewhere("arm")
        t_cmd = self._clock.now()
        try:
            await self._command("arm", lambda: self._action.arm())
        except CommandRejected as err:
            # PX4 says why in a text (event or STATUSTEXT) right after its ack.
            await self.telemetry.wait_until(lambda: bool(self._denials_since(t_cmd)), 1.0)
            failures = self.readiness_failures()
            why = "; ".join(self._denials_since(t_cmd) + [f for f in failures])
            self._log.warning("flight.arm.denied", result=err.result, reasons=why)
            raise ArmingDenied(err.result, why or "the autopilot gave no reason") from err

    def _denials_since(self, t_s: float) -> list[str]:
        recent = [m for m in self._messages if m.t_rx_s >= t_s]
        return arming.denial_texts(recent, self._clock.now())

    async def disarm(self) -> None:
        await self._command("disarm", lambda: self._action.disarm())

    async def takeoff(self, altitude_m: float, timeout_s: float) -> None:
        """Take off to ``altitude_m`` above home; return within ``cfg.takeoff_tolerance_m`` of it."""
        await self._command(
            "takeoff.set_altitude",
            lambda: self._action.set_takeoff_altitude(altitude_m),
            altitude_m=altitude_m,
        )
        await self._command("takeoff", lambda: self._action.takeoff(), altitude_m=altitude_m)
        pos = self.telemetry.position
        target_m = altitude_m - self.cfg.takeoff_tolerance_m
        await self._wait_for(
            "takeoff",
            lambda: pos.sample is not None and pos.sample.value.alt_rel_m >= target_m,
            lambda: f"alt_rel_m={pos.sample.value.alt_rel_m if pos.sample else None}",
            timeout_s,
        )
        self._log.info("flight.takeoff.reached", alt_rel_m=pos.sample.value.alt_rel_m)  # type: ignore[union-attr]

    async def goto(
        self,
        lat_deg: float,
        lon_deg: float,
        alt_amsl_m: float,
        yaw_deg: float,
        tolerance_m: float,
        timeout_s: float,
    ) -> None:
        """Fly to a WGS84 point (altitude AMSL) and return once within ``tolerance_m`` (3D)."""
        self._end_offboard_bookkeeping("goto")
        await self._command(
            "goto",
            lambda: self._action.goto_location(lat_deg, lon_deg, alt_amsl_m, yaw_deg),
            lat_deg=lat_deg,
            lon_deg=lon_deg,
            alt_amsl_m=alt_amsl_m,
            yaw_deg=yaw_deg,
        )
        pos = self.telemetry.position

        def distance() -> float:
            if pos.sample is None:
                return math.inf
            return distance_3d_m(pos.sample.value, lat_deg, lon_deg, alt_amsl_m)

        await self._wait_for(
            "goto",
            lambda: distance() <= tolerance_m,
            lambda: f"distance_m={distance():.2f} (tolerance {tolerance_m})",
            timeout_s,
        )
        self._log.info("flight.goto.reached", distance_m=round(distance(), 3))

    async def hold(self) -> None:
        self._end_offboard_bookkeeping("hold")
        await self._command("hold", lambda: self._action.hold())

    async def land(self) -> None:
        """Command LAND; returns on the ack. ``wait_landed`` awaits touchdown."""
        self._end_offboard_bookkeeping("land")
        await self._command("land", lambda: self._action.land())

    async def return_to_launch(self) -> None:
        """Command RTL; returns on the ack."""
        self._end_offboard_bookkeeping("return_to_launch")
        await self._command("return_to_launch", lambda: self._action.return_to_launch())

    async def wait_landed(self, timeout_s: float) -> None:
        in_air = self.telemetry.in_air
        await self._wait_for(
            "wait_landed",
            lambda: in_air.sample is not None and not in_air.sample.value,
            lambda: f"in_air={in_air.sample.value if in_air.sample else None}",
            timeout_s,
        )
        self._log.info("flight.landed")

    async def wait_flight_mode(self, mode: FlightMode, timeout_s: float) -> None:
        slot = self.telemetry.flight_mode
        await self._wait_for(
            f"wait_mode.{mode.value}",
            lambda: slot.sample is not None and slot.sample.value is mode,
            lambda: f"flight_mode={slot.sample.value.value if slot.sample else None}",
            timeout_s,
        )

    async def land_and_reset(self, timeout_s: float = 120.0) -> None:
        """Leave the vehicle landed, disarmed and in HOLD, ready for the next arm (tests, and an
        operator's "reset"): LAND if airborne, wait for touchdown and PX4's disarm by landing
        (disarm ourselves if it does not come), then HOLD."""
        self._require_link("land_and_reset")
        self._log.info("flight.land_and_reset")
        self._end_offboard_bookkeeping("land_and_reset")
        landed = self.telemetry.landed_state.sample
        in_air = self.telemetry.in_air.sample
        if (in_air is not None and in_air.value) or (
            landed is not None and landed.value is not LandedState.ON_GROUND
        ):
            await self.land()
            await self.wait_landed(timeout_s)
        armed = self.telemetry.armed
        t_check = self._clock.now()

        def disarmed() -> bool:
            # A sample heard after this check began: a stale "disarmed" from before an arm
            # whose HEARTBEAT is still on its way must not pass.
            sample = armed.sample
            return sample is not None and sample.t_rx_s > t_check and not sample.value

        # PX4 disarms COM_DISARM_LAND (2 s) after landing is detected.
        if not await self.telemetry.wait_until(disarmed, 10.0):
            await self.disarm()
            t_check = self._clock.now()
            await self._wait_for(
                "wait_disarmed",
                disarmed,
                lambda: f"armed={armed.sample.value if armed.sample else None}",
                self.cfg.command_timeout_s,
            )
        if not self._mode_is(FlightMode.HOLD):
            await self.hold()
            await self.wait_flight_mode(FlightMode.HOLD, self.cfg.command_timeout_s)
        self._log.info("flight.land_and_reset.done")

    async def send_status_text(
        self, text: str, severity: StatusSeverity = StatusSeverity.INFO
    ) -> None:
        """Send a STATUSTEXT from our own MAVLink identity; PX4 forwards it to the GCS link.

        MAVSDK splits texts longer than 50 characters into chunks (MAVLink 2 ``id``/``chunk_seq``).
        """
        await self._command(
            "status_text",
            lambda: self._server_utility.send_status_text(StatusTextType[severity.name], text),
            text=text,
            severity=severity.name.lower(),
        )

    # ------------------------------------------------------------------ offboard

    async def start_offboard(self, initial: VelocityBody | VelocityNed | None = None) -> None:
        """Enter offboard, sending ``initial`` (default: zero body velocity) first, as MAVSDK
        requires. Starts the setpoint watchdog: feed it with ``set_velocity_*`` at least every
        ``cfg.setpoint_stale_s``."""
        setpoint: Setpoint = initial if initial is not None else VelocityBody()
        if self._offboard_state is _Offboard.ACTIVE:
            await self._set_velocity(setpoint)
            return
        await self._cancel_watchdog()
        await self._send_setpoint(setpoint)
        try:
            await self._offboard_call(
                "offboard.start", lambda p: p.start(), log=True, kind=type(setpoint).__name__
            )
        except FlightError:
            self._drop_stream()
            raise
        mode = self.telemetry.flight_mode.sample
        self._offboard_seen_mode = mode is not None and mode.value is FlightMode.OFFBOARD
        self._offboard_state = _Offboard.ACTIVE
        self._offboard_error = None
        self._offboard_ended.clear()
        self._setpoint_count = 0
        self._watchdog.start(self._clock.now())
        self._watchdog_task = self._tasks.spawn(
            run_watchdog(
                self._watchdog,
                self._clock,
                self.cfg.watchdog_period_s,
                self._watchdog_zero,
                self._watchdog_hold,
            ),
            name=f"{self.name}.watchdog",
        )

    async def set_velocity_body(self, setpoint: VelocityBody) -> None:
        """Body-frame (FRD) velocity and yaw rate (PX4: BODY_NED frame, velocity + yaw rate)."""
        await self._set_velocity(setpoint)

    async def set_velocity_ned(self, setpoint: VelocityNed) -> None:
        """Local NED velocity and an absolute yaw."""
        await self._set_velocity(setpoint)

    async def set_acceleration_ned(self, setpoint: AccelerationNed) -> None:
        """Local NED acceleration and an absolute yaw (``AccelerationNed``). Sent as MAVSDK's
        position-velocity-acceleration setpoint with NaN position and velocity: its own
        acceleration-only call ignores the yaw, and PX4 then lets the heading wander (seen on
        SIH: 7 deg/s)."""
        await self._set_velocity(setpoint)

    async def _set_velocity(self, setpoint: Setpoint) -> None:
        self._require_link("setpoint")
        if self._offboard_state is _Offboard.ENDED and self._offboard_error is not None:
            raise self._offboard_error
        if self._offboard_state is not _Offboard.ACTIVE:
            raise OffboardNotActive(f"{self.name}: setpoint without start_offboard()")
        if not self._watchdog.feed(self._clock.now()):
            raise self._offboard_error or WatchdogTripped(f"{self.name}: watchdog tripped")
        await self._send_setpoint(setpoint)
        self._setpoint_count += 1

    async def _send_setpoint(self, setpoint: Setpoint) -> None:
        if isinstance(setpoint, VelocityBody):
            raw: Any = VelocityBodyYawspeed(
                setpoint.forward_m_s, setpoint.right_m_s, setpoint.down_m_s, setpoint.yawspeed_deg_s
            )
            self._setpoint_kind = VelocityBody
            await self._offboard_call("setpoint.body", lambda p: p.set_velocity_body(raw))
        elif isinstance(setpoint, AccelerationNed):
            nan = math.nan
            pos = PositionNedYaw(nan, nan, nan, setpoint.yaw_deg)
            vel = VelocityNedYaw(nan, nan, nan, setpoint.yaw_deg)
            acc = MavsdkAccelerationNed(setpoint.north_m_s2, setpoint.east_m_s2, setpoint.down_m_s2)
            self._setpoint_kind = VelocityNed
            self._last_ned_yaw_deg = setpoint.yaw_deg
            await self._offboard_call(
                "setpoint.accel",
                lambda p: p.set_position_velocity_acceleration_ned(pos, vel, acc),
            )
        else:
            raw = VelocityNedYaw(
                setpoint.north_m_s, setpoint.east_m_s, setpoint.down_m_s, setpoint.yaw_deg
            )
            self._setpoint_kind = VelocityNed
            self._last_ned_yaw_deg = setpoint.yaw_deg
            await self._offboard_call("setpoint.ned", lambda p: p.set_velocity_ned(raw))

    async def stop_offboard(self) -> None:
        """Leave offboard into HOLD. If the autopilot already left offboard by itself, command
        nothing (do not fight a failsafe)."""
        was, error = self._offboard_state, self._offboard_error
        braking = self._watchdog.state is WatchdogState.BRAKING
        await self._cancel_watchdog()
        self._offboard_state = _Offboard.IDLE
        self._offboard_error = None
        if was is _Offboard.ACTIVE or (braking and self._mode_is(FlightMode.OFFBOARD)):
            await self._offboard_call(
                "offboard.stop", lambda p: p.stop(), log=True, setpoints=self._setpoint_count
            )
        else:
            self._log.info(
                "flight.offboard.stop",
                skipped=True,
                reason=str(error) if error else "offboard not active",
            )

    def offboard_error(self) -> OffboardDeactivated | None:
        """Why offboard ended if it ended on its own (autopilot or watchdog), else None."""
        return self._offboard_error

    @property
    def offboard_ended(self) -> asyncio.Event:
        """Set when offboard ends without ``stop_offboard`` (failsafe, pilot, watchdog)."""
        return self._offboard_ended

    def abandon_offboard(self) -> None:
        """Fault injection: stop the setpoint stream and our watchdog without commanding a mode,
        as a hung companion computer would. PX4's offboard-loss failsafe (COM_OF_LOSS_T) then acts,
        and the flight layer reports ``OffboardDeactivated`` when the mode changes."""
        self._log.warning("flight.offboard.abandoned")
        self._watchdog.stop()
        if self._watchdog_task is not None:
            self._watchdog_task.cancel()
            self._watchdog_task = None
        self._drop_stream()

    def _mode_is(self, mode: FlightMode) -> bool:
        sample = self.telemetry.flight_mode.sample
        return sample is not None and sample.value is mode

    def _on_flight_mode(self, mode: FlightMode) -> None:
        self._state_change("flight_mode", mode)
        if self._offboard_state is not _Offboard.ACTIVE:
            return
        if mode is FlightMode.OFFBOARD:
            self._offboard_seen_mode = True
        elif self._offboard_seen_mode:
            self._end_offboard(
                OffboardDeactivated(f"{self.name}: vehicle left offboard for {mode.value}")
            )
            self._log.warning("flight.offboard.deactivated", mode=mode.value)

    def _end_offboard(self, error: OffboardDeactivated) -> None:
        self._offboard_state = _Offboard.ENDED
        self._offboard_error = error
        self._offboard_ended.set()
        if isinstance(error, WatchdogTripped):
            return  # the watchdog task still has to brake and hold
        self._watchdog.stop()
        if self._watchdog_task is not None:
            self._watchdog_task.cancel()
            self._watchdog_task = None
        # MAVSDK would keep re-sending our last setpoint; the autopilot is in charge now.
        self._drop_stream()

    def _end_offboard_bookkeeping(self, why: str) -> None:
        # A mode command of ours ends offboard; the mode change must not read as a failsafe.
        if self._offboard_state is _Offboard.IDLE:
            return
        self._log.info("flight.offboard.end", by=why)
        self._watchdog.stop()
        if self._watchdog_task is not None:
            self._watchdog_task.cancel()
            self._watchdog_task = None
        self._offboard_state = _Offboard.IDLE
        self._offboard_error = None
        self._drop_stream()

    def _drop_stream(self) -> None:
        """Stop MAVSDK's 20 Hz setpoint re-send without sending any mode command.

        MAVSDK's offboard ``stop()`` always commands HOLD; destroying the plugin (its deinit stops
        the re-send) and taking a fresh one does not.
        """
        if self._system is None:
            return
        old, self._offboard = self._offboard, OffboardAsync(self._system)
        if old is not None:
            self._retired_offboard.append(old)
            self._reap_retired()

    async def _offboard_call(
        self, what: str, op: Callable[[Any], Awaitable[T]], log: bool = False, **fields: Any
    ) -> T:
        """An offboard-plugin call that pins the plugin: ``_drop_stream`` may replace it
        meanwhile, and destroying a plugin under a call running in an executor thread would
        crash MAVSDK, so a retired plugin is destroyed only once no call is in flight."""
        plugin = self._offboard
        self._offboard_busy += 1
        try:
            if log:
                return await self._command(what, lambda: op(plugin), **fields)
            return await self._call(what, lambda: op(plugin))
        finally:
            self._offboard_busy -= 1
            self._reap_retired()

    def _reap_retired(self) -> None:
        if self._offboard_busy == 0 and not self._inflight:
            retired, self._retired_offboard = self._retired_offboard, []
            for plugin in retired:
                plugin.destroy()

    async def _cancel_watchdog(self) -> None:
        self._watchdog.stop()
        task, self._watchdog_task = self._watchdog_task, None
        if task is not None and not task.done():
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    async def _watchdog_zero(self, age_s: float) -> None:
        self._log.warning(
            "flight.watchdog.tripped", age_s=round(age_s, 3), stale_s=self.cfg.setpoint_stale_s
        )
        self._end_offboard(
            WatchdogTripped(
                f"{self.name}: no fresh setpoint for {age_s:.2f} s "
                f"(> {self.cfg.setpoint_stale_s} s): zero velocity, then HOLD"
            )
        )
        zero: Setpoint = (
            VelocityBody()
            if self._setpoint_kind is VelocityBody
            else VelocityNed(yaw_deg=self._last_ned_yaw_deg)
        )
        try:
            await self._send_setpoint(zero)
        except FlightError as err:
            self._log.error("flight.watchdog.zero_failed", error=str(err))

    async def _watchdog_hold(self) -> None:
        if not self._mode_is(FlightMode.OFFBOARD):
            # The autopilot already left offboard (failsafe, pilot): leave it in charge.
            self._log.warning("flight.watchdog.hold_skipped", mode=self._mode_name())
            self._drop_stream()
            return
        try:
            await self._offboard_call("watchdog.hold", lambda p: p.stop(), log=True)
        except FlightError as err:
            self._log.error("flight.watchdog.hold_failed", error=str(err))

    def _mode_name(self) -> str | None:
        sample = self.telemetry.flight_mode.sample
        return sample.value.value if sample else None

    # ------------------------------------------------------------------ teardown

    async def close(self) -> None:
        """Stop offboard if active (HOLD, best effort), cancel every task, release MAVSDK."""
        if self._closed:
            return
        self._closed = True
        if self._offboard_state is _Offboard.ACTIVE and self.is_connected():
            try:
                await self.stop_offboard()
            except FlightError as err:
                self._log.warning("flight.close.offboard_stop_failed", error=str(err))
        # Wake anyone still waiting on this vehicle (they get ConnectionLost), without logging
        # a loss that did not happen.
        self._lost_reason = "vehicle closed"
        self._lost.set()
        self.telemetry.notify()
        await self._cancel_watchdog()
        await self._tasks.cancel_all()
        if self._inflight:
            # Calls we stopped waiting for still run in executor threads, inside MAVSDK; let
            # MAVSDK's own timeouts end them before their plugins go away.
            await asyncio.wait(set(self._inflight), timeout=self.cfg.command_timeout_s + 5.0)
        mavsdk, self._mavsdk = self._mavsdk, None
        plugins = (
            *self._retired_offboard,
            self._offboard,
            self._action,
            self._telemetry_plugin,
            self._server_utility,
            self._events,
            self._direct,
        )
        self._retired_offboard = []
        if mavsdk is not None:
            self._destroy(mavsdk, plugins)
        self._action = self._offboard = self._telemetry_plugin = self._server_utility = None
        self._events = self._direct = None
        self._system = None
        self._log.info("flight.close")

    async def __aenter__(self) -> MavsdkVehicle:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # ------------------------------------------------------------------ latest telemetry

    def position(self) -> Stamped[Position] | None:
        return self.telemetry.position.sample

    def velocity_ned(self) -> Stamped[VelocityNedMeas] | None:
        return self.telemetry.velocity_ned.sample

    def attitude(self) -> Stamped[Attitude] | None:
        return self.telemetry.attitude.sample

    def heading_deg(self) -> Stamped[float] | None:
        return self.telemetry.heading_deg.sample

    def flight_mode(self) -> Stamped[FlightMode] | None:
        return self.telemetry.flight_mode.sample

    def armed(self) -> Stamped[bool] | None:
        return self.telemetry.armed.sample

    def in_air(self) -> Stamped[bool] | None:
        return self.telemetry.in_air.sample

    def battery(self) -> Stamped[Battery] | None:
        return self.telemetry.battery.sample

    def home(self) -> Stamped[Position] | None:
        return self.telemetry.home.sample

    def landed_state(self) -> Stamped[LandedState] | None:
        return self.telemetry.landed_state.sample

    def state(self) -> VehicleState:
        """Armed, landed state, flight mode (each with its receive time) and link, right now."""
        t = self.telemetry
        return VehicleState(
            armed=t.armed.sample,
            landed_state=t.landed_state.sample,
            flight_mode=t.flight_mode.sample,
            connected=self.is_connected(),
            last_change_seq=self.states.seq,
        )

    def watch_state(self) -> StateWatcher:
        """Every later change of armed, landed_state, flight_mode and connected, in order:
        ``w.pending()`` (no wait) or ``await w.next(timeout_s)``; ``w.close()`` when done."""
        return self.states.watch()

    def messages(self) -> list[AutopilotMessage]:
        """The autopilot's recent texts (STATUSTEXT and PX4 events), oldest first."""
        return list(self._messages)

    def health(self) -> Stamped[Health] | None:
        return self.telemetry.health.sample

    def fresh_position(self, max_age_s: float | None = None) -> Position:
        """The latest position, or ``StaleTelemetry`` if older than ``cfg.telemetry_stale_s``."""
        return self.telemetry.fresh(
            self.telemetry.position, self.cfg.telemetry_stale_s if max_age_s is None else max_age_s
        )
