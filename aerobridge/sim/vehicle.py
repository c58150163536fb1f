"""A PX4-compatible simulated multirotor: MAVSDK connects to it on UDP as to PX4 SITL.

``SimVehicle`` composes the pure parts (dynamics, sensors, the autopilot's modes and
controllers) with the MAVLink server on a real UDP socket. Physics runs in its own asyncio task
(``run_physics=True``) or is stepped by an external world (``step``). The true state
(``truth``) is kept apart from what the autopilot believes and telemetry reports: position with
a seeded GNSS error, velocity, attitude and heading with seeded estimator errors of PX4 EKF2's
size (``vehicle_estimator``); ``SimVehicleParams(ideal=True)`` turns the estimator errors off.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from aerobridge.geometry import GeoPoint, geodetic_from_ned, ned_from_geodetic
from aerobridge.log import get_logger
from aerobridge.sim import dynamics as dyn
from aerobridge.sim import px4_telemetry as tm
from aerobridge.sim.dynamics import Vec3
from aerobridge.sim.px4_autopilot import ArmingInputs, Autopilot, ControlParams, Estimate
from aerobridge.sim.px4_link import MavlinkUdpEndpoint
from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.px4_params import ParamStore
from aerobridge.sim.px4_server import Px4Server
from aerobridge.sim.vehicle_estimator import EstimatorError, EstimatorErrorParams
from aerobridge.sim.vehicle_sensors import Battery, BatteryParams, GpsError, GpsErrorParams

PX4_SITL_LISTEN_BASE = 14580
PX4_SITL_TARGET_BASE = 14540
_MAX_STEP_S = 0.05
_HOME_PERIOD_S = 2.0
DEFAULT_HOME = GeoPoint(47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)


@dataclass(frozen=True)
class SimVehicleParams:
    """Everything tunable about one simulated vehicle (defaults: a realistic 3 kg quad)."""

    dynamics: dyn.DynamicsParams = field(default_factory=dyn.DynamicsParams)
    control: ControlParams = field(default_factory=ControlParams)
    gps: GpsErrorParams = field(default_factory=GpsErrorParams)
    # EKF2-like errors of the velocity, attitude and heading the autopilot flies on and reports.
    estimator: EstimatorErrorParams = field(default_factory=EstimatorErrorParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    # The vehicle's own wind, used only by its own physics task (run_physics=True).
    wind: dyn.WindParams = field(default_factory=dyn.WindParams)
    # PX4 parameter overrides by name (MIS_TAKEOFF_ALT, RTL_RETURN_ALT, COM_OF_LOSS_T, ...).
    px4_params: Mapping[str, float] = field(default_factory=dict)
    physics_rate_hz: float = 200.0
    gps_fix_delay_s: float = 1.0
    gps_error: bool = True
    # True: the autopilot and telemetry use the true velocity, attitude and heading (no
    # estimator errors; the GPS error stays under ``gps_error``), as before the estimator model.
    ideal: bool = False
    initial_yaw_deg: float = 0.0
    battery_percent: float = 100.0
    # Also stream to a GCS here, as PX4 SITL does to UDP 14550 (None: only the target).
    gcs: tuple[str, int] | None = None


@dataclass(frozen=True)
class TrueState:
    """The vehicle's true state in the world's NED (no GPS error)."""

    p_ned_m: Vec3
    v_ned_m_s: Vec3
    yaw_deg: float
    roll_deg: float
    pitch_deg: float
    armed: bool
    in_air: bool
    mode: Px4Mode
    a_ned_m_s2: Vec3
    t_s: float


class SimVehicle:
    """One simulated PX4 quad on UDP (listen 14580+i, send to 127.0.0.1:14540+i by default)."""

    def __init__(
        self,
        instance: int = 0,
        home: GeoPoint = DEFAULT_HOME,
        origin: GeoPoint | None = None,
        listen_port: int | None = None,
        target: tuple[str, int] | None = None,
        params: SimVehicleParams | None = None,
        seed: int = 0,
        run_physics: bool = True,
    ) -> None:
        self._log = get_logger("sim.vehicle")
        self.instance = instance
        self.sysid = instance + 1
        self.params = params or SimVehicleParams()
        self.origin = origin or home
        self.run_physics = run_physics
        self._site = home  # where the vehicle stands at start; home is set at the first fix
        self._listen_port = PX4_SITL_LISTEN_BASE + instance if listen_port is None else listen_port
        self._target = target or ("127.0.0.1", PX4_SITL_TARGET_BASE + instance)

        # Spawned streams: adding one keeps the earlier ones (GPS, wind) as they were.
        rng_gps, rng_wind, rng_est = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
        )
        self._rng_wind = rng_wind
        site_ned = ned_from_geodetic(home, self.origin)
        self._dyn_params = replace(self.params.dynamics, ground_down_m=float(site_ned[2]))
        self._state = dyn.DynamicsState.at_rest(site_ned, self.params.initial_yaw_deg)
        self._gust = dyn.GustState.calm()
        self._gps = GpsError(self.params.gps, rng_gps)
        est_params = EstimatorErrorParams.ideal() if self.params.ideal else self.params.estimator
        self._est = EstimatorError(est_params, rng_est, self.params.dynamics.drag_per_s)
        self._gps_fix_allowed = True
        self._gps_fix = False
        self._battery = Battery(self.params.battery, self.params.battery_percent)
        self.px4_params = ParamStore(dict(self.params.px4_params))
        self.px4_params.set("MAV_SYS_ID", self.sysid)
        self.autopilot = Autopilot(self.px4_params, site_ned, self.params.control)
        self._home: GeoPoint | None = None
        self._ekf_origin_ned_m: Vec3 = site_ned.copy()
        self._home_dirty = False
        self._home_sent_t = -math.inf
        self._t_s = 0.0
        self._t0_mono = time.monotonic()
        self._endpoint: MavlinkUdpEndpoint | None = None
        self._server: Px4Server | None = None
        self._task: asyncio.Task[None] | None = None
        self._uid = int(np.random.default_rng(seed + 7919 * (instance + 1)).integers(1, 2**63))

    # -- lifecycle ---------------------------------------------------------------------------

    @property
    def listen_port(self) -> int:
        """The bound UDP port (the real one after ``start``, also when 0 was asked for)."""
        return self._endpoint.listen[1] if self._endpoint is not None else self._listen_port

    @property
    def target(self) -> tuple[str, int]:
        return self._target

    async def start(self) -> None:
        """Bind the MAVLink socket and start telemetry (and physics if ``run_physics``)."""
        if self._task is not None:
            return
        endpoint = MavlinkUdpEndpoint(
            self.sysid,
            ("0.0.0.0", self._listen_port),
            self._target,
            self._on_message,
            gcs=self.params.gcs,
        )
        await endpoint.open()
        self._endpoint = endpoint
        self._server = Px4Server(endpoint, self.autopilot, self.px4_params, self, self._uid)
        self._task = asyncio.create_task(self._run(), name=f"sim-vehicle-{self.instance}")
        self._log.info(
            "sim.vehicle.started",
            instance=self.instance,
            sysid=self.sysid,
            listen_port=self.listen_port,
            target=list(self._target),
        )

    async def stop(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if self._endpoint is not None:
            self._endpoint.close()
            self._endpoint = None
        self._log.info("sim.vehicle.stopped", instance=self.instance)

    async def __aenter__(self) -> SimVehicle:
        await self.start()
        return self

    async def __aexit__(self, *_exc: object) -> None:
        await self.stop()

    def _on_message(self, msg: object, sender: tuple[str, int]) -> None:
        if self._server is not None:
            self._server.on_message(msg, sender)

    async def _run(self) -> None:
        try:
            await self._loop()
        except asyncio.CancelledError:
            raise
        except Exception:
            # A bug here would silently freeze the vehicle: make it loud in the log.
            self._log.exception("sim.vehicle.crashed", instance=self.instance)
            raise

    async def _loop(self) -> None:
        period = 1.0 / tm.TICK_HZ
        substeps = max(1, round(self.params.physics_rate_hz / tm.TICK_HZ))
        next_t = time.monotonic()
        last_t = next_t
        while True:
            now = time.monotonic()
            if self.run_physics:
                # Step by the time that really passed (capped), so a busy host slows the
                # simulation a little instead of bursting.
                elapsed = min(now - last_t, _MAX_STEP_S)
                for _ in range(substeps):
                    dt = elapsed / substeps
                    if dt > 0:
                        self._gust = dyn.step_gust(self._gust, self.params.wind, dt, self._rng_wind)
                        self.step(dt, wind_ned_m_s=dyn.wind_at(self._gust, self.params.wind))
            last_t = now
            assert self._server is not None
            # PX4 streams HOME_POSITION at 0.5 Hz besides answering requests; without the stream
            # a subscriber that starts after the one answer never hears home at all.
            if self._home_dirty or now - self._home_sent_t >= _HOME_PERIOD_S:
                sent = self._server.send_home()
                self._home_dirty = self._home_dirty and not sent
                if sent:
                    self._home_sent_t = now
            self._server.tick()
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -0.1:
                next_t = time.monotonic()  # far behind: resynchronise rather than burst
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))

    # -- physics -----------------------------------------------------------------------------

    def step(
        self,
        dt_s: float,
        wind_ned_m_s: Vec3 | None = None,
        accel_disturbance_ned_m_s2: Vec3 | None = None,
        thrust_scale: float = 1.0,
    ) -> None:
        """Advance autopilot, dynamics and sensors by ``dt_s`` of simulated time."""
        self._t_s += dt_s
        self._update_gps_fix()
        self._gps.step(dt_s)
        self._est.step(dt_s, not self._state.on_ground, self._state.yaw_deg, self._state.v_ned_m_s)
        est = self._estimate()
        cmd = replace(
            self.autopilot.update(self._t_s, dt_s, est, self._battery.remaining_percent),
            v_est_error_ned_m_s=self._est.velocity_error(self._state.v_ned_m_s),
        )
        # The estimator's attitude error tilts the true thrust: a push the EKF does not see.
        push = self._est.push_ned_m_s2
        dist = push if accel_disturbance_ned_m_s2 is None else accel_disturbance_ned_m_s2 + push
        self._state = dyn.step(
            self._state,
            cmd,
            self._dyn_params,
            dt_s,
            wind_ned_m_s=wind_ned_m_s,
            accel_disturbance_ned_m_s2=dist,
            thrust_scale=thrust_scale,
        )
        accel = self._state.a_ned_m_s2
        a_norm = float(np.linalg.norm(accel)) if accel is not None else 0.0
        self._battery.step(dt_s, self.autopilot.state.armed, not self._state.on_ground, a_norm)

    def _update_gps_fix(self) -> None:
        fix = self._gps_fix_allowed and self._t_s >= self.params.gps_fix_delay_s
        if fix and not self._gps_fix and self._home is None:
            # First fix: PX4's EKF sets its local origin and the home position here.
            self._gps_fix = True
            self._ekf_origin_ned_m = self._reported_world_ned()
            self.set_home_geo(None)
            self._log.info("sim.vehicle.gps.fix", instance=self.instance)
        self._gps_fix = fix

    def _reported_world_ned(self) -> Vec3:
        # The estimate: truth, plus what the EKF's position has not caught up with yet, plus
        # the GNSS error.
        p = self._state.p_ned_m + self._est.position_error_ned_m
        if not self.params.gps_error:
            return np.asarray(p, dtype=np.float64).copy()
        return np.asarray(p + self._gps.error_ned_m, dtype=np.float64)

    def _estimate(self) -> Estimate:
        return Estimate(
            p_ned_m=self._reported_world_ned(),
            v_ned_m_s=self._state.v_ned_m_s + self._est.velocity_error(self._state.v_ned_m_s),
            yaw_deg=self._estimated_yaw_deg(),
            on_ground=self._state.on_ground,
        )

    def _estimated_yaw_deg(self) -> float:
        return (self._state.yaw_deg + self._est.heading_deg + 180.0) % 360.0 - 180.0

    # -- hooks for the MAVLink server ---------------------------------------------------------

    def sim_time_s(self) -> float:
        return self._t_s

    def snapshot(self) -> tm.Snapshot:
        p_world = self._reported_world_ned()
        position = geodetic_from_ned(p_world, self.origin)
        home_alt = self._home.alt_amsl_m if self._home is not None else self._site.alt_amsl_m
        s = self._state
        return tm.Snapshot(
            time_boot_ms=int((time.monotonic() - self._t0_mono) * 1000.0),
            position=position,
            alt_rel_m=position.alt_amsl_m - home_alt,
            p_local_ned_m=p_world - self._ekf_origin_ned_m,
            v_ned_m_s=s.v_ned_m_s + self._est.reported_velocity_error(s.v_ned_m_s),
            roll_deg=s.roll_deg + self._est.roll_deg,
            pitch_deg=s.pitch_deg + self._est.pitch_deg,
            yaw_deg=self._estimated_yaw_deg(),
            rates_deg_s=(0.0, 0.0, s.yaw_rate_deg_s),
            armed=self.autopilot.state.armed,
            mode=self.autopilot.state.mode,
            landed_state=int(self.autopilot.state.landed_state),
            gps_fix=self._gps_fix,
            voltage_v=self._battery.voltage_v,
            current_a=self._battery.current_a,
            consumed_mah=self._battery.consumed_mah,
            remaining_percent=self._battery.remaining_percent,
            cells=self._battery.params.cells,
            armable_mode=self.autopilot.arming_problem(self._t_s) is None,
        )

    def home_report(self) -> tuple[GeoPoint, Vec3] | None:
        if self._home is None:
            return None
        local = ned_from_geodetic(self._home, self.origin) - self._ekf_origin_ned_m
        return self._home, local

    def arming_inputs(self) -> ArmingInputs:
        return ArmingInputs(
            gps_fix=self._gps_fix,
            home_set=self._home is not None,
            battery_percent=self._battery.remaining_percent,
        )

    def world_ned_from_geo(self, point: GeoPoint) -> Vec3:
        return ned_from_geodetic(point, self.origin)

    def home_alt_amsl_m(self) -> float:
        return self._home.alt_amsl_m if self._home is not None else self._site.alt_amsl_m

    def on_armed(self) -> None:
        # PX4 moves home to where the vehicle arms.
        self.set_home_geo(None)

    def set_home_geo(self, point: GeoPoint | None) -> None:
        """Set home to ``point``, or to the current reported position when None."""
        if point is None:
            point = geodetic_from_ned(self._reported_world_ned(), self.origin)
        self._home = point
        self.autopilot.home_ned_m = ned_from_geodetic(point, self.origin)
        self.autopilot.local_origin_ned_m = self._ekf_origin_ned_m.copy()
        self._home_dirty = True

    # -- truth and faults --------------------------------------------------------------------

    @property
    def truth(self) -> TrueState:
        s = self._state
        return TrueState(
            p_ned_m=s.p_ned_m.copy(),
            v_ned_m_s=s.v_ned_m_s.copy(),
            yaw_deg=s.yaw_deg,
            roll_deg=s.roll_deg,
            pitch_deg=s.pitch_deg,
            armed=self.autopilot.state.armed,
            in_air=not s.on_ground,
            mode=self.autopilot.state.mode,
            a_ned_m_s2=(s.a_ned_m_s2 if s.a_ned_m_s2 is not None else np.zeros(3)).copy(),
            t_s=self._t_s,
        )

    @property
    def estimator_error(self) -> EstimatorError:
        """The estimator's current errors (estimate minus truth), for tests and the bench."""
        return self._est

    @property
    def home(self) -> GeoPoint | None:
        return self._home

    @property
    def reported_p_ned_m(self) -> Vec3:
        """The position telemetry reports, in the world's NED (the estimate: truth plus the
        EKF's lag behind the push it misses plus the GPS error)."""
        return self._reported_world_ned()

    @property
    def unhandled_messages(self) -> dict[str, int]:
        """Counts of received MAVLink message types the autopilot does not handle."""
        return dict(self._server.unknown_messages) if self._server is not None else {}

    @property
    def battery_percent(self) -> float:
        return self._battery.remaining_percent

    def set_link_up(self, up: bool) -> None:
        """Fault: with False the vehicle neither sends nor receives MAVLink."""
        if self._endpoint is not None:
            self._endpoint.set_up(up)
        self._log.info("sim.vehicle.fault.link", instance=self.instance, up=up)

    def gps_glitch(self, offset_ned_m: Vec3) -> None:
        """Fault: a step of ``offset_ned_m`` in the reported position (zeros clear it)."""
        self._gps.glitch_ned_m = np.asarray(offset_ned_m, dtype=np.float64).copy()
        self._log.info(
            "sim.vehicle.fault.gps_glitch", instance=self.instance, offset_ned_m=offset_ned_m
        )

    def set_gps_fix(self, ok: bool) -> None:
        """Fault: lose (False) or regain the GPS fix; arming is refused without one."""
        self._gps_fix_allowed = ok
        self._log.info("sim.vehicle.fault.gps_fix", instance=self.instance, ok=ok)

    def set_battery_percent(self, percent: float) -> None:
        self._battery.set_remaining_percent(percent)

    def battery_drain(self, to_percent: float, rate_percent_s: float) -> None:
        """Fault: the pack drains at ``rate_percent_s`` on top of its load, down to
        ``to_percent`` (a failing cell; PX4 SITL's SIM_BAT_MIN_PCT and SIM_BAT_DRAIN)."""
        self._battery.drain_to(to_percent, rate_percent_s)
        self._log.info(
            "sim.vehicle.fault.battery_drain", instance=self.instance, to_percent=to_percent
        )
