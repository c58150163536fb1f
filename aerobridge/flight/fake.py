"""A fake multirotor implementing ``aerobridge.flight.api.Vehicle`` on an injected clock.

It behaves like PX4 behind MAVSDK where the missions can tell: position modes (takeoff, hold,
goto, RTL, land) track a target at a capped speed; offboard tracks commanded body or NED velocity
with a first-order lag and an acceleration limit; attitude follows acceleration; a seeded
Ornstein-Uhlenbeck drift stands in for gusts; offboard needs a setpoint before it starts; the
vehicle leaves offboard by itself on an injected failsafe, and a dropped link freezes telemetry
and makes commands raise ``ConnectionLost`` (PX4 then falls back to HOLD after its offboard-loss
time). State is integrated lazily in small sub-steps up to the clock's ``now`` whenever it is read
or commanded, so it needs no task of its own.

Positions are truth in a world NED frame about ``origin``; telemetry reports them as WGS84.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from aerobridge.clock import Clock
from aerobridge.flight.errors import (
    CommandRejected,
    CommandTimeout,
    ConnectionLost,
    ConnectTimeout,
    OffboardDeactivated,
)
from aerobridge.flight.types import (
    AccelerationNed,
    Attitude,
    AutopilotMessage,
    Battery,
    FlightMode,
    LandedState,
    Position,
    Stamped,
    StateChange,
    StatusSeverity,
    VehicleState,
    VelocityBody,
    VelocityNed,
    VelocityNedMeas,
)
from aerobridge.flight.vehicle_state import StateTracker, StateWatcher
from aerobridge.geometry import GeoPoint, Vec3, geodetic_from_ned, ned_from_geodetic, wrap_deg

T = TypeVar("T")


class _PollingTracker(StateTracker):
    """The fake integrates lazily: bring its state up to the clock before answering."""

    def __init__(self, clock: Clock, poll: Any) -> None:
        super().__init__(clock)
        self._poll = poll

    def changes_since(self, seq: int) -> list[StateChange]:
        self._poll()
        return super().changes_since(seq)


G_M_S2 = 9.80665
OFFBOARD_LOSS_S = 1.0  # PX4 COM_OF_LOSS_T


@dataclass(frozen=True)
class FakeVehicleParams:
    max_speed_m_s: float = 5.0
    max_vertical_speed_m_s: float = 2.0
    position_gain_1_s: float = 1.0
    velocity_tau_s: float = 0.25
    max_accel_m_s2: float = 4.0
    max_yaw_rate_deg_s: float = 90.0
    yaw_gain_1_s: float = 2.0
    drift_std_m_s: float = 0.0
    drift_tau_s: float = 3.0
    battery_drain_percent_per_s: float = 0.0
    # Reported-position error: a smooth, wandering offset as after PX4's EKF (Gauss-Markov error
    # velocity, leaky-integrated), per horizontal axis; half of it vertically.
    gps_error_sigma_m: float = 0.0
    gps_error_correlation_s: float = 30.0
    gps_error_velocity_correlation_s: float = 5.0
    substep_s: float = 0.01


@dataclass
class TrueState:
    p_ned_m: Vec3
    v_ned_m_s: Vec3
    yaw_deg: float
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    armed: bool = False
    in_air: bool = False
    mode: FlightMode = FlightMode.READY


@dataclass
class _Commands:
    target_p: Vec3 | None = None
    target_yaw_deg: float | None = None
    setpoint: VelocityBody | VelocityNed | AccelerationNed | None = None
    offboard_started: bool = False
    rtl_stage: str = ""
    t_link_lost_s: float | None = None
    status_texts: list[tuple[StatusSeverity, str]] = field(default_factory=list)


class FakeVehicle:
    def __init__(
        self,
        clock: Clock,
        origin: GeoPoint,
        start_ned_m: Vec3 | None = None,
        yaw_deg: float = 0.0,
        params: FakeVehicleParams | None = None,
        seed: int = 0,
        battery_percent: float = 95.0,
    ) -> None:
        self.clock = clock
        self.origin = origin
        self.params = params or FakeVehicleParams()
        p0 = np.zeros(3) if start_ned_m is None else np.asarray(start_ned_m, dtype=np.float64)
        self.truth = TrueState(p0.copy(), np.zeros(3), yaw_deg)
        self.home_ned_m = p0.copy()
        self._cmd = _Commands()
        self._rng = np.random.default_rng(seed)
        self._drift = np.zeros(3)
        self._t = clock.now()
        self._battery = battery_percent
        self._link_up = True
        self._t_rx = self._t
        self._frozen: dict[str, Stamped[Any]] = {}
        self.gps_offset_ned_m = np.zeros(3)
        self._home_error: Vec3 | None = None
        p = self.params
        self._gps_sigma = np.array([1.0, 1.0, 0.5]) * p.gps_error_sigma_m
        t, tv = p.gps_error_correlation_s, p.gps_error_velocity_correlation_s
        self._gps_sigma_v = self._gps_sigma / (t * math.sqrt(tv / (tv + t)))
        self._gps_walk = self._rng.standard_normal(3) * self._gps_sigma
        self._gps_walk_v = self._rng.standard_normal(3) * self._gps_sigma_v
        self.states = _PollingTracker(clock, self._advance)
        self._track_states()

    # --- faults -------------------------------------------------------------------------------

    def set_link_up(self, up: bool) -> None:
        self._advance()
        if not up and self._link_up:
            self._cmd.t_link_lost_s = self._t
        self._link_up = up

    def inject_mode(self, mode: FlightMode) -> None:
        """The autopilot changes mode by itself (failsafe, pilot takeover)."""
        self._advance()
        self._enter_position_mode(mode)

    def set_battery_percent(self, percent: float) -> None:
        self._advance()
        self._battery = percent

    @property
    def status_texts(self) -> list[tuple[StatusSeverity, str]]:
        return self._cmd.status_texts

    # --- physics ------------------------------------------------------------------------------

    def _enter_position_mode(self, mode: FlightMode, target: Vec3 | None = None) -> None:
        self.truth.mode = mode
        self._cmd.target_p = self.truth.p_ned_m.copy() if target is None else target
        # offboard_started stays set: the next setpoint then raises OffboardDeactivated, as the
        # real flight layer does when PX4 leaves offboard by itself.
        self._cmd.target_yaw_deg = None

    def _advance(self) -> None:
        now = self.clock.now()
        while self._t < now - 1e-12:
            dt = min(self.params.substep_s, now - self._t)
            self._substep(dt)
            self._t += dt
        if self._link_up:
            self._t_rx = self._t
        self._track_states()

    def _landed(self) -> LandedState:
        s = self.truth
        if not s.in_air:
            return LandedState.ON_GROUND
        if s.mode is FlightMode.TAKEOFF:
            return LandedState.TAKING_OFF
        if s.mode is FlightMode.LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def _track_states(self) -> None:
        # With the link down the companion hears nothing: the last values stand, and the loss
        # itself is the change.
        tracker = getattr(self, "states", None)
        if tracker is None:
            return
        StateTracker.update(tracker, "connected", self._link_up)
        if self._link_up:
            StateTracker.update(tracker, "armed", self.truth.armed)
            StateTracker.update(tracker, "landed_state", self._landed())
            StateTracker.update(tracker, "flight_mode", self.truth.mode)

    def _velocity_command(self) -> tuple[Vec3, float | None, float | None]:
        """(v_cmd_ned, yaw_rate_cmd or None, yaw_target or None)."""
        s, c, p = self.truth, self._cmd, self.params
        if s.mode is FlightMode.OFFBOARD and c.setpoint is not None:
            sp = c.setpoint
            if isinstance(sp, AccelerationNed):
                # Through the first-order velocity response below, this command changes the
                # velocity by exactly the acceleration asked for (within max_accel_m_s2).
                a = np.array([sp.north_m_s2, sp.east_m_s2, sp.down_m_s2])
                return s.v_ned_m_s + a * p.velocity_tau_s, None, sp.yaw_deg
            if isinstance(sp, VelocityBody):
                cy, sy = math.cos(math.radians(s.yaw_deg)), math.sin(math.radians(s.yaw_deg))
                v = np.array(
                    [
                        cy * sp.forward_m_s - sy * sp.right_m_s,
                        sy * sp.forward_m_s + cy * sp.right_m_s,
                        sp.down_m_s,
                    ]
                )
                return v, sp.yawspeed_deg_s, None
            return np.array([sp.north_m_s, sp.east_m_s, sp.down_m_s]), None, sp.yaw_deg
        if not s.armed or c.target_p is None:
            return np.zeros(3), 0.0, None
        err = c.target_p - s.p_ned_m
        v = p.position_gain_1_s * err
        h = math.hypot(v[0], v[1])
        if h > p.max_speed_m_s:
            v[0:2] *= p.max_speed_m_s / h
        v[2] = max(-p.max_vertical_speed_m_s, min(p.max_vertical_speed_m_s, v[2]))
        return v, None, c.target_yaw_deg

    def _substep(self, dt: float) -> None:
        s, c, p = self.truth, self._cmd, self.params
        if c.t_link_lost_s is not None and not self._link_up and s.mode is FlightMode.OFFBOARD:
            if self._t - c.t_link_lost_s > OFFBOARD_LOSS_S:
                self._enter_position_mode(FlightMode.HOLD)
        if s.mode is FlightMode.LAND and c.target_p is not None:
            c.target_p = np.array([s.p_ned_m[0], s.p_ned_m[1], self.home_ned_m[2] + 0.5])
        if s.mode is FlightMode.RETURN_TO_LAUNCH and c.target_p is not None:
            if math.hypot(*(s.p_ned_m[0:2] - self.home_ned_m[0:2])) < 0.5:
                self._enter_position_mode(FlightMode.LAND)
        v_cmd, yaw_rate, yaw_target = self._velocity_command()
        if not s.armed:
            v_cmd = np.zeros(3)
        dv = (v_cmd - s.v_ned_m_s) * min(1.0, dt / p.velocity_tau_s)
        n = float(np.linalg.norm(dv))
        if n > p.max_accel_m_s2 * dt:
            dv *= p.max_accel_m_s2 * dt / n
        a = dv / dt if dt > 0 else np.zeros(3)
        s.v_ned_m_s = s.v_ned_m_s + dv
        if p.drift_std_m_s > 0 and s.in_air:
            k = dt / p.drift_tau_s
            self._drift += -self._drift * k + p.drift_std_m_s * math.sqrt(
                2 * k
            ) * self._rng.standard_normal(3) * np.array([1.0, 1.0, 0.3])
        s.p_ned_m = s.p_ned_m + (s.v_ned_m_s + (self._drift if s.in_air else 0.0)) * dt
        if yaw_rate is None:
            target = s.yaw_deg if yaw_target is None else yaw_target
            yaw_rate = p.yaw_gain_1_s * wrap_deg(target - s.yaw_deg)
        yaw_rate = max(-p.max_yaw_rate_deg_s, min(p.max_yaw_rate_deg_s, yaw_rate))
        s.yaw_deg = wrap_deg(s.yaw_deg + yaw_rate * dt)
        cy, sy = math.cos(math.radians(s.yaw_deg)), math.sin(math.radians(s.yaw_deg))
        a_fwd, a_right = cy * a[0] + sy * a[1], -sy * a[0] + cy * a[1]
        w = min(1.0, dt / 0.1)
        s.pitch_deg += (-math.degrees(math.atan2(a_fwd, G_M_S2)) - s.pitch_deg) * w
        s.roll_deg += (math.degrees(math.atan2(a_right, G_M_S2)) - s.roll_deg) * w
        ground = self.home_ned_m[2]
        if s.p_ned_m[2] >= ground:
            s.p_ned_m[2] = ground
            s.v_ned_m_s[2] = min(0.0, s.v_ned_m_s[2])
            if s.in_air and s.mode is FlightMode.LAND:
                s.in_air, s.armed = False, False
                s.v_ned_m_s = np.zeros(3)
                self._drift = np.zeros(3)
        elif s.armed and ground - s.p_ned_m[2] > 0.2:
            s.in_air = True
        if s.in_air:
            self._battery = max(0.0, self._battery - p.battery_drain_percent_per_s * dt)
        if p.gps_error_sigma_m > 0:
            a_v = math.exp(-dt / p.gps_error_velocity_correlation_s)
            self._gps_walk_v = self._gps_walk_v * a_v + self._gps_sigma_v * math.sqrt(
                1.0 - a_v * a_v
            ) * self._rng.standard_normal(3)
            self._gps_walk += (self._gps_walk_v - self._gps_walk / p.gps_error_correlation_s) * dt

    # --- Vehicle API --------------------------------------------------------------------------

    def _require_link(self, what: str) -> None:
        self._advance()
        if not self._link_up:
            raise ConnectionLost(f"{what}: no heartbeat from the vehicle")

    async def _wait(self, done: object, timeout_s: float, what: str) -> None:
        deadline = self.clock.now() + timeout_s
        while True:
            self._require_link(what)
            if callable(done) and done():
                return
            if self.clock.now() >= deadline:
                raise CommandTimeout(f"{what} not reached within {timeout_s:g} s")
            await self.clock.sleep(0.05)

    async def connect(self, url: str, timeout_s: float) -> None:
        if not self._link_up:
            raise ConnectTimeout(f"no autopilot on {url} within {timeout_s:g} s")

    async def wait_until_ready(self, timeout_s: float) -> None:
        self._require_link("wait_until_ready")

    async def arm(self) -> None:
        self._require_link("arm")
        if not self.truth.armed and self.truth.mode not in (FlightMode.READY, FlightMode.HOLD):
            self._enter_position_mode(FlightMode.HOLD)  # as the real flight layer: arm in HOLD
        self.truth.armed = True
        if self.truth.mode is FlightMode.READY:
            self._enter_position_mode(FlightMode.HOLD)

    async def takeoff(self, altitude_m: float, timeout_s: float) -> None:
        self._require_link("takeoff")
        if not self.truth.armed:
            raise CommandRejected("takeoff", "COMMAND_DENIED (not armed)")
        target = self.truth.p_ned_m.copy()
        target[2] = self.home_ned_m[2] - altitude_m
        self._enter_position_mode(FlightMode.TAKEOFF, target)

        def reached() -> bool:
            return float(np.linalg.norm(self.truth.p_ned_m - target)) < 0.5

        await self._wait(reached, timeout_s, "takeoff")
        if self.truth.mode is FlightMode.TAKEOFF:
            self.truth.mode = FlightMode.HOLD

    async def goto(
        self,
        lat_deg: float,
        lon_deg: float,
        alt_amsl_m: float,
        yaw_deg: float,
        tolerance_m: float,
        timeout_s: float,
    ) -> None:
        self._require_link("goto")
        target = (
            ned_from_geodetic(GeoPoint(lat_deg, lon_deg, alt_amsl_m), self.origin)
            - self.gps_error_ned_m
        )
        self._enter_position_mode(FlightMode.HOLD, target)
        self._cmd.target_yaw_deg = None if math.isnan(yaw_deg) else yaw_deg

        def reached() -> bool:
            if self.truth.mode is not FlightMode.HOLD or self._cmd.target_p is not target:
                raise CommandRejected("goto", f"interrupted by mode {self.truth.mode.value}")
            return float(np.linalg.norm(self.truth.p_ned_m - target)) < tolerance_m

        await self._wait(reached, timeout_s, "goto")

    async def start_offboard(self, initial: VelocityBody | VelocityNed | None = None) -> None:
        self._require_link("start_offboard")
        if initial is not None:
            self._cmd.setpoint = initial
        if self._cmd.setpoint is None:
            raise CommandRejected("start_offboard", "NO_SETPOINT_SET")
        self.truth.mode = FlightMode.OFFBOARD
        self._cmd.offboard_started = True

    def _set(self, setpoint: VelocityBody | VelocityNed | AccelerationNed) -> None:
        self._require_link("set_velocity")
        if self._cmd.offboard_started and self.truth.mode is not FlightMode.OFFBOARD:
            raise OffboardDeactivated(f"vehicle switched to {self.truth.mode.value}")
        self._cmd.setpoint = setpoint

    async def set_velocity_body(self, setpoint: VelocityBody) -> None:
        self._set(setpoint)

    async def set_velocity_ned(self, setpoint: VelocityNed) -> None:
        self._set(setpoint)

    async def set_acceleration_ned(self, setpoint: AccelerationNed) -> None:
        self._set(setpoint)

    async def stop_offboard(self) -> None:
        self._require_link("stop_offboard")
        self._cmd.offboard_started = False
        self._cmd.setpoint = None
        self._enter_position_mode(FlightMode.HOLD)

    async def hold(self) -> None:
        self._require_link("hold")
        self._enter_position_mode(FlightMode.HOLD)

    async def land(self) -> None:
        self._require_link("land")
        self._enter_position_mode(FlightMode.LAND)

    async def return_to_launch(self) -> None:
        self._require_link("return_to_launch")
        target = np.array(
            [
                self.home_ned_m[0],
                self.home_ned_m[1],
                min(self.truth.p_ned_m[2], self.home_ned_m[2] - 5.0),
            ]
        )
        self._enter_position_mode(FlightMode.RETURN_TO_LAUNCH, target)

    async def close(self) -> None:
        return None

    async def land_and_reset(self, timeout_s: float = 120.0) -> None:
        self._require_link("land_and_reset")
        self._cmd.offboard_started = False
        if self.truth.in_air:
            self._enter_position_mode(FlightMode.LAND)
            await self._wait(lambda: not self.truth.in_air, timeout_s, "land")
        self.truth.armed = False
        self._enter_position_mode(FlightMode.HOLD)

    def state(self) -> VehicleState:
        self._advance()
        return VehicleState(
            armed=self.armed(),
            landed_state=self.landed_state(),
            flight_mode=self.flight_mode(),
            connected=self._link_up,
            last_change_seq=self.states.seq,
        )

    def watch_state(self) -> StateWatcher:
        self._advance()
        return self.states.watch()

    def messages(self) -> list[AutopilotMessage]:
        return []

    async def send_status_text(
        self, text: str, severity: StatusSeverity = StatusSeverity.INFO
    ) -> None:
        self._require_link("send_status_text")
        self._cmd.status_texts.append((severity, text))

    @property
    def gps_error_ned_m(self) -> Vec3:
        """What the reported position adds to the truth (the walk plus any injected offset)."""
        return np.asarray(self.gps_offset_ned_m + self._gps_walk, dtype=np.float64)

    # --- telemetry ----------------------------------------------------------------------------

    def _stamp(self, key: str, value: T) -> Stamped[T]:
        """The value stamped now; with the link down, the last one that arrived (frozen)."""
        self._advance()
        if self._link_up:
            self._frozen[key] = Stamped(value, self._t_rx)
        stamped: Stamped[T] = self._frozen[key]
        return stamped

    def _geo(self, p_ned_m: Vec3, error_ned_m: Vec3 | None = None) -> Position:
        err = self.gps_error_ned_m if error_ned_m is None else error_ned_m
        g = geodetic_from_ned(p_ned_m + err, self.origin)
        return Position(g.lat_deg, g.lon_deg, g.alt_amsl_m, float(self.home_ned_m[2] - p_ned_m[2]))

    def position(self) -> Stamped[Position] | None:
        self._advance()
        return self._stamp("position", self._geo(self.truth.p_ned_m))

    def velocity_ned(self) -> Stamped[VelocityNedMeas] | None:
        self._advance()
        v = self.truth.v_ned_m_s + (self._drift if self.truth.in_air else 0.0)
        return self._stamp("velocity", VelocityNedMeas(float(v[0]), float(v[1]), float(v[2])))

    def attitude(self) -> Stamped[Attitude] | None:
        self._advance()
        s = self.truth
        return self._stamp("attitude", Attitude(s.roll_deg, s.pitch_deg, s.yaw_deg))

    def flight_mode(self) -> Stamped[FlightMode] | None:
        return self._stamp("mode", self.truth.mode)

    def armed(self) -> Stamped[bool] | None:
        return self._stamp("armed", self.truth.armed)

    def in_air(self) -> Stamped[bool] | None:
        return self._stamp("in_air", self.truth.in_air)

    def landed_state(self) -> Stamped[LandedState] | None:
        return self._stamp("landed_state", self._landed())

    def battery(self) -> Stamped[Battery] | None:
        return self._stamp("battery", Battery(14.8 + 2.0 * self._battery / 100.0, self._battery))

    def home(self) -> Stamped[Position] | None:
        if self._home_error is None:  # PX4 sets home once, from the estimate at that time
            self._home_error = self.gps_error_ned_m.copy()
        return self._stamp("home", self._geo(self.home_ned_m, self._home_error))
