"""Multirotor point-mass dynamics and wind. Pure: state in, state out, no I/O, no clocks.

The model stands for "airframe + PX4's inner loops": a commanded NED velocity is tracked with a
first-order lag, the resulting thrust acceleration is limited in magnitude and tilt, and the
environment (gravity, drag on the air-relative velocity, an external disturbance such as another
drone's downwash, a thrust scale) acts on top. Roll and pitch are reported from the thrust vector
so they stay consistent with the acceleration. The autopilot's outer loops (position P, velocity
I) live in ``aerobridge.sim.px4_control`` and compensate the steady parts of wind and downwash.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

Vec3 = npt.NDArray[np.float64]

GRAVITY_M_S2 = 9.80665


def _zeros() -> Vec3:
    return np.zeros(3, dtype=np.float64)


@dataclass(frozen=True)
class DynamicsParams:
    """Airframe limits; defaults are a 3 kg, 13-inch-prop quad with PX4's default speed limits."""

    tau_velocity_s: float = 0.4
    max_accel_m_s2: float = 4.5
    max_tilt_deg: float = 35.0
    max_speed_horizontal_m_s: float = 12.0
    max_speed_up_m_s: float = 3.0
    max_speed_down_m_s: float = 1.5
    max_yaw_rate_deg_s: float = 90.0
    # Linear drag on the air-relative velocity, per second (a = k * (v_wind - v)).
    drag_per_s: float = 0.35
    # The ground is at this NED down coordinate (0 = the NED origin's altitude).
    ground_down_m: float = 0.0


@dataclass(frozen=True)
class DynamicsState:
    p_ned_m: Vec3
    v_ned_m_s: Vec3
    yaw_deg: float = 0.0
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_rate_deg_s: float = 0.0
    on_ground: bool = True
    a_ned_m_s2: Vec3 | None = None

    @staticmethod
    def at_rest(p_ned_m: Vec3 | None = None, yaw_deg: float = 0.0) -> DynamicsState:
        p = _zeros() if p_ned_m is None else np.asarray(p_ned_m, dtype=np.float64).copy()
        return DynamicsState(p_ned_m=p, v_ned_m_s=_zeros(), yaw_deg=yaw_deg, a_ned_m_s2=_zeros())


@dataclass(frozen=True)
class DynamicsInput:
    """What the autopilot commands: a velocity in NED and a yaw rate. ``thrust_on`` is false when
    disarmed (motors stopped: the vehicle falls or rests on the ground)."""

    v_cmd_ned_m_s: Vec3
    yaw_rate_cmd_deg_s: float = 0.0
    thrust_on: bool = True


def limit_velocity_command(v_cmd_ned_m_s: Vec3, params: DynamicsParams) -> Vec3:
    """Clamp a velocity command to the airframe's horizontal, climb and descent speeds."""
    v = np.asarray(v_cmd_ned_m_s, dtype=np.float64).copy()
    h = math.hypot(float(v[0]), float(v[1]))
    if h > params.max_speed_horizontal_m_s:
        v[:2] *= params.max_speed_horizontal_m_s / h
    v[2] = min(max(float(v[2]), -params.max_speed_up_m_s), params.max_speed_down_m_s)
    return v


def limit_acceleration(a_ned_m_s2: Vec3, params: DynamicsParams) -> Vec3:
    """Limit a thrust-generated acceleration: total magnitude, then horizontal by the tilt limit.

    The horizontal limit is g*tan(tilt): beyond that the thrust vector would lean further than
    the attitude controller allows.
    """
    a = np.asarray(a_ned_m_s2, dtype=np.float64).copy()
    norm = float(np.linalg.norm(a))
    if norm > params.max_accel_m_s2:
        a *= params.max_accel_m_s2 / norm
    h_max = GRAVITY_M_S2 * math.tan(math.radians(params.max_tilt_deg))
    h = math.hypot(float(a[0]), float(a[1]))
    if h > h_max:
        a[:2] *= h_max / h
    return a


def attitude_from_thrust(thrust_ned_m_s2: Vec3, yaw_deg: float) -> tuple[float, float]:
    """Roll and pitch (deg) that point the body's up axis along a specific-thrust vector.

    ``thrust_ned_m_s2`` is the thrust acceleration (points up, i.e. negative down, in hover).
    Accelerating forward needs nose down (negative pitch); right needs right roll (positive).
    """
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    tn, te, td = (float(x) for x in thrust_ned_m_s2)
    tx = c * tn + s * te  # along the heading
    ty = -s * tn + c * te  # to the right of the heading
    up = -td
    if up <= 1e-6:
        return 0.0, 0.0
    pitch = -math.degrees(math.atan2(tx, up))
    roll = math.degrees(math.atan2(ty, math.hypot(tx, up)))
    return roll, pitch


def step(
    state: DynamicsState,
    cmd: DynamicsInput,
    params: DynamicsParams,
    dt_s: float,
    wind_ned_m_s: Vec3 | None = None,
    accel_disturbance_ned_m_s2: Vec3 | None = None,
    thrust_scale: float = 1.0,
) -> DynamicsState:
    """Advance the point mass by ``dt_s`` (semi-implicit Euler; stable for dt_s <= 0.05)."""
    wind = _zeros() if wind_ned_m_s is None else np.asarray(wind_ned_m_s, dtype=np.float64)
    dist = (
        _zeros()
        if accel_disturbance_ned_m_s2 is None
        else np.asarray(accel_disturbance_ned_m_s2, dtype=np.float64)
    )
    g = np.array([0.0, 0.0, GRAVITY_M_S2])
    v = state.v_ned_m_s

    if cmd.thrust_on:
        v_cmd = limit_velocity_command(cmd.v_cmd_ned_m_s, params)
        # The inner loop also carries the still-air drag of the vehicle's own motion (the tilt
        # that forward flight needs), so only the wind is left as a disturbance for the
        # outer loops; in still air the velocity response is a clean first-order lag.
        a_ctrl = limit_acceleration(
            (v_cmd - v) / params.tau_velocity_s + params.drag_per_s * v, params
        )
        # Thrust cancels gravity plus the controller's demand; a weaker thrust (downwash) sags.
        thrust = (a_ctrl - g) * thrust_scale
        rate = max(
            -params.max_yaw_rate_deg_s, min(params.max_yaw_rate_deg_s, cmd.yaw_rate_cmd_deg_s)
        )
    else:
        thrust = _zeros()
        rate = 0.0

    drag = params.drag_per_s * (wind - v)
    on_ground = state.on_ground
    if on_ground:
        # Resting on the ground: no drag-induced sliding, and it lifts only if thrust beats gravity.
        drag = _zeros()
    a = thrust + g + drag + dist

    v_new = v + a * dt_s
    p_new = state.p_ned_m + v_new * dt_s
    if p_new[2] >= params.ground_down_m:
        p_new[2] = params.ground_down_m
        if v_new[2] >= 0.0:
            # Touchdown or resting: the ground stops vertical motion and friction horizontal.
            v_new = _zeros()
            on_ground = True
            rate = 0.0
    else:
        on_ground = False
    a_report = (v_new - v) / dt_s if dt_s > 0 else _zeros()

    yaw = (state.yaw_deg + rate * dt_s + 180.0) % 360.0 - 180.0
    if on_ground:
        roll, pitch = 0.0, 0.0
    else:
        roll, pitch = attitude_from_thrust(thrust, yaw)
    return replace(
        state,
        p_ned_m=p_new,
        v_ned_m_s=v_new,
        yaw_deg=yaw,
        roll_deg=roll,
        pitch_deg=pitch,
        yaw_rate_deg_s=rate,
        on_ground=on_ground,
        a_ned_m_s2=a_report,
    )


@dataclass(frozen=True)
class WindParams:
    """Steady wind plus first-order Gauss-Markov gusts (the Dryden model's low-order cousin)."""

    steady_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_sigma_m_s: float = 0.0
    gust_sigma_vertical_m_s: float = 0.0
    gust_correlation_s: float = 2.0


@dataclass(frozen=True)
class GustState:
    gust_ned_m_s: Vec3

    @staticmethod
    def calm() -> GustState:
        return GustState(_zeros())


def step_gust(
    state: GustState, params: WindParams, dt_s: float, rng: np.random.Generator
) -> GustState:
    """One step of the gust process; stationary with the configured sigma for any ``dt_s``."""
    a = math.exp(-dt_s / params.gust_correlation_s)
    sigma = np.array([params.gust_sigma_m_s, params.gust_sigma_m_s, params.gust_sigma_vertical_m_s])
    noise = rng.standard_normal(3)
    return GustState(state.gust_ned_m_s * a + sigma * math.sqrt(1.0 - a * a) * noise)


def wind_at(state: GustState, params: WindParams) -> Vec3:
    return np.asarray(params.steady_ned_m_s, dtype=np.float64) + state.gust_ned_m_s
