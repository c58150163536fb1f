"""Multirotor dynamics with PX4's inner loops, and wind. Pure: state in, state out, no I/O.

The model stands for "airframe + PX4's velocity, attitude and yaw-rate loops", calibrated
against PX4 v1.16 SITL with SIH physics (``scripts/bench_vehicle.py``, docs/simulated-vehicle.md):

- PX4's multicopter velocity controller (``PositionControl::_velocityControl``) with PX4's
  default gains: acceleration = P * (v_sp - v_est) + I * integral - D * dv_est/dt
  (MPC_XY_VEL_P/I/D_ACC 1.8/0.4/0.2, MPC_Z_VEL_P/I/D_ACC 4/2/0). It acts on the *estimated*
  velocity (``DynamicsInput.v_est_error_ned_m_s``), as PX4 acts on EKF2's, so an estimator error
  moves the true vehicle.
- The commanded thrust is tilt-limited (MPC_TILTMAX_AIR 45 deg) and reached through a first-order
  lag standing for the attitude loop (MC_ROLL_P 6.5 /s with its rate loop).
- The plant: gravity, thrust, linear drag on the air-relative velocity (SIH_KDV / SIH_MASS =
  1 /s), an external disturbance (another drone's downwash) and a thrust scale. PX4 does not
  compensate drag: its integrator slowly takes it over, which is why a 1 m/s step reaches only
  about 0.7-0.8 m/s within 4 s in SIH.
- Yaw rate follows its command first-order (PX4's yaw-rate loop with its torque low-pass).

The autopilot's position loops live in ``aerobridge.sim.px4_autopilot``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

Vec3 = npt.NDArray[np.float64]

GRAVITY_M_S2 = 9.80665


def _zeros() -> Vec3:
    return np.zeros(3, dtype=np.float64)


@dataclass(frozen=True)
class DynamicsParams:
    """PX4 v1.16 defaults and SIH's airframe (each figure's source in docs/simulated-vehicle.md)."""

    vel_p_xy: float = 1.8  # MPC_XY_VEL_P_ACC
    vel_i_xy: float = 0.4  # MPC_XY_VEL_I_ACC
    vel_d_xy: float = 0.2  # MPC_XY_VEL_D_ACC
    vel_p_z: float = 4.0  # MPC_Z_VEL_P_ACC
    vel_i_z: float = 2.0  # MPC_Z_VEL_I_ACC
    vel_d_z: float = 0.0  # MPC_Z_VEL_D_ACC
    # PX4 low-passes the velocity derivative for the D term (MPC_VELD_LP, 5 Hz).
    vel_d_cutoff_hz: float = 5.0
    max_tilt_deg: float = 45.0  # MPC_TILTMAX_AIR
    # Collective thrust limits as accelerations (SIH: 4 x 5 N on 1 kg; PX4 MPC_THR_MIN 0.12).
    max_thrust_m_s2: float = 2.0 * GRAVITY_M_S2
    min_thrust_m_s2: float = 0.12 * 2.0 * GRAVITY_M_S2
    attitude_tau_s: float = 0.1  # thrust-direction lag of the attitude loop
    integrator_limit_m_s2: float = 5.0
    max_speed_horizontal_m_s: float = 12.0  # MPC_XY_VEL_MAX
    max_speed_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    max_speed_down_m_s: float = 1.5  # MPC_Z_VEL_MAX_DN
    max_yaw_rate_deg_s: float = 200.0  # MC_YAWRATE_MAX
    yaw_rate_tau_s: float = 0.32  # SIH: 10-90 % of a 30 deg/s step in 0.7 s
    yaw_rate_gain: float = 0.97  # SIH turns at 29.1 deg/s when asked for 30
    # Linear drag on the air-relative velocity, per second (a = k * (v_wind - v)); SIH_KDV on
    # SIH_MASS.
    drag_per_s: float = 1.0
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
    # PX4's velocity-controller integrator (an acceleration) and the D term's filtered
    # derivative of the estimated velocity.
    vel_integral_m_s2: Vec3 = field(default_factory=_zeros)
    v_est_prev_m_s: Vec3 | None = None
    v_est_dot_m_s2: Vec3 = field(default_factory=_zeros)
    # The specific thrust the airframe produces now (lags the command by the attitude loop).
    thrust_ned_m_s2: Vec3 | None = None

    @staticmethod
    def at_rest(p_ned_m: Vec3 | None = None, yaw_deg: float = 0.0) -> DynamicsState:
        p = _zeros() if p_ned_m is None else np.asarray(p_ned_m, dtype=np.float64).copy()
        return DynamicsState(p_ned_m=p, v_ned_m_s=_zeros(), yaw_deg=yaw_deg, a_ned_m_s2=_zeros())


@dataclass(frozen=True)
class DynamicsInput:
    """What the autopilot commands: a velocity in NED and a yaw rate. ``thrust_on`` is false when
    disarmed (motors stopped: the vehicle falls or rests on the ground). The velocity loop
    closes on truth + ``v_est_error_ned_m_s`` (the estimator's error; None: none).

    An axis whose velocity is NaN has no velocity loop, as in PX4's ``PositionControl`` (a NaN
    setpoint has no influence, and its velocity error is set to zero, so the integrator keeps
    its value and comes back with the next velocity setpoint); ``a_ff_ned_m_s2`` is added to the
    acceleration setpoint on every axis (PX4's acceleration feed-forward, an offboard
    acceleration setpoint). Velocity NaN plus an acceleration is PX4's acceleration-only
    offboard: the estimator's velocity error then moves nothing, its attitude error still does
    (the push, ``accel_disturbance_ned_m_s2`` in ``step``)."""

    v_cmd_ned_m_s: Vec3
    yaw_rate_cmd_deg_s: float = 0.0
    thrust_on: bool = True
    v_est_error_ned_m_s: Vec3 | None = None
    # Armed on the ground at idle (PX4's landed state): minimum thrust, no velocity loop.
    idle: bool = False
    a_ff_ned_m_s2: Vec3 | None = None


def limit_velocity_command(v_cmd_ned_m_s: Vec3, params: DynamicsParams) -> Vec3:
    """Clamp a velocity command to the airframe's horizontal, climb and descent speeds."""
    v = np.asarray(v_cmd_ned_m_s, dtype=np.float64).copy()
    h = math.hypot(*(float(x) for x in v[:2] if math.isfinite(x)))  # NaN: that axis is free
    if h > params.max_speed_horizontal_m_s:
        v[:2] *= params.max_speed_horizontal_m_s / h
    if math.isfinite(v[2]):
        v[2] = min(max(float(v[2]), -params.max_speed_up_m_s), params.max_speed_down_m_s)
    return v


def thrust_from_acceleration(a_sp_ned_m_s2: Vec3, params: DynamicsParams) -> tuple[Vec3, bool]:
    """PX4's ``_accelerationControl``: the specific-thrust vector for an acceleration setpoint,
    its tilt limited to ``max_tilt_deg`` and its magnitude to the thrust range. Also whether it
    saturated (then PX4 stops integrating)."""
    a = np.asarray(a_sp_ned_m_s2, dtype=np.float64)
    t = a - np.array([0.0, 0.0, GRAVITY_M_S2])  # thrust must cancel gravity (NED: g is +down)
    up = -float(t[2])
    h = math.hypot(float(t[0]), float(t[1]))
    saturated = False
    h_max = max(up, 0.0) * math.tan(math.radians(params.max_tilt_deg))
    if h > h_max:
        if h > 0:
            t[:2] *= h_max / h
        saturated = True
    norm = float(np.linalg.norm(t))
    if norm > params.max_thrust_m_s2:
        t *= params.max_thrust_m_s2 / norm
        saturated = True
    elif norm < params.min_thrust_m_s2:
        t = (
            t * (params.min_thrust_m_s2 / norm)
            if norm > 1e-9
            else np.array([0.0, 0.0, -params.min_thrust_m_s2])
        )
        saturated = True
    return t, saturated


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


def _hover_thrust() -> Vec3:
    return np.array([0.0, 0.0, -GRAVITY_M_S2])


def step(
    state: DynamicsState,
    cmd: DynamicsInput,
    params: DynamicsParams,
    dt_s: float,
    wind_ned_m_s: Vec3 | None = None,
    accel_disturbance_ned_m_s2: Vec3 | None = None,
    thrust_scale: float = 1.0,
) -> DynamicsState:
    """Advance by ``dt_s`` (semi-implicit Euler; stable for dt_s <= 0.02)."""
    wind = _zeros() if wind_ned_m_s is None else np.asarray(wind_ned_m_s, dtype=np.float64)
    dist = (
        _zeros()
        if accel_disturbance_ned_m_s2 is None
        else np.asarray(accel_disturbance_ned_m_s2, dtype=np.float64)
    )
    g = np.array([0.0, 0.0, GRAVITY_M_S2])
    v = state.v_ned_m_s
    err = _zeros() if cmd.v_est_error_ned_m_s is None else np.asarray(cmd.v_est_error_ned_m_s)
    v_est = v + err
    integral = state.vel_integral_m_s2
    v_dot = state.v_est_dot_m_s2
    if state.v_est_prev_m_s is not None and dt_s > 0:
        alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * params.vel_d_cutoff_hz))
        v_dot = v_dot + alpha * ((v_est - state.v_est_prev_m_s) / dt_s - v_dot)
    thrust_now = state.thrust_ned_m_s2 if state.thrust_ned_m_s2 is not None else _hover_thrust()

    if cmd.thrust_on and cmd.idle:
        thrust = np.array([0.0, 0.0, -params.min_thrust_m_s2]) * thrust_scale
        rate = 0.0
        integral = _zeros()
        thrust_state = None
    elif cmd.thrust_on:
        v_sp = limit_velocity_command(cmd.v_cmd_ned_m_s, params)
        kp = np.array([params.vel_p_xy, params.vel_p_xy, params.vel_p_z])
        ki = np.array([params.vel_i_xy, params.vel_i_xy, params.vel_i_z])
        kd = np.array([params.vel_d_xy, params.vel_d_xy, params.vel_d_z])
        looped = np.isfinite(v_sp)
        e = np.where(looped, v_sp - v_est, 0.0)
        a_sp = np.where(looped, kp * e + integral - kd * v_dot, 0.0)
        if cmd.a_ff_ned_m_s2 is not None:
            a_ff = np.asarray(cmd.a_ff_ned_m_s2, dtype=np.float64)
            a_sp = a_sp + np.where(np.isfinite(a_ff), a_ff, 0.0)
        thrust_cmd, saturated = thrust_from_acceleration(a_sp, params)
        if not saturated and not state.on_ground:
            lim = params.integrator_limit_m_s2
            integral = np.clip(integral + ki * e * dt_s, -lim, lim)
        # The attitude loop turns the thrust vector toward the command.
        w = min(1.0, dt_s / params.attitude_tau_s)
        thrust = (thrust_now + (thrust_cmd - thrust_now) * w) * thrust_scale
        rate_cmd = max(
            -params.max_yaw_rate_deg_s, min(params.max_yaw_rate_deg_s, cmd.yaw_rate_cmd_deg_s)
        )
        rate_cmd *= params.yaw_rate_gain
        rate = state.yaw_rate_deg_s + (rate_cmd - state.yaw_rate_deg_s) * min(
            1.0, dt_s / params.yaw_rate_tau_s
        )
        thrust_state = thrust / thrust_scale if thrust_scale > 0 else thrust
    else:
        thrust = _zeros()
        rate = 0.0
        integral = _zeros()
        thrust_state = None

    drag = params.drag_per_s * (wind - v)
    on_ground = state.on_ground
    if on_ground:
        # Resting on the ground: no drag-induced sliding, and it lifts only if thrust beats gravity.
        drag = _zeros()
    a = thrust + g + drag + dist
    if on_ground and a[2] > 0:
        a = _zeros()  # the ground carries what thrust does not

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
    if on_ground:
        integral = np.array([0.0, 0.0, min(0.0, float(integral[2]))])
    a_report = (v_new - v) / dt_s if dt_s > 0 else _zeros()

    yaw = (state.yaw_deg + rate * dt_s + 180.0) % 360.0 - 180.0
    if on_ground or not cmd.thrust_on:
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
        vel_integral_m_s2=integral,
        v_est_prev_m_s=v_est.copy(),
        v_est_dot_m_s2=v_dot,
        thrust_ned_m_s2=thrust_state,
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
