#!/usr/bin/env python3
"""Lock-law benchmark: the hold of the handoff pose on PX4-like vehicles, by gain set.

Two simulated PX4 quads (``aerobridge.sim.vehicle.SimVehicle``, in-process, stepped at 200 Hz:
PX4's velocity loop against SIH's drag, EKF2-sized velocity, attitude and heading errors, GPS
error) hover as receiver and EBS. The EBS runs the app's own pieces on its *estimated* state, as
in the air: the relative-state filter (``control.estimator``) fed with board poses placed at
their capture time, the lock law (``control.lock``: P + feed-forward + lag compensation +
integral, saturated, rate limited) through the safety envelope (``control.safety.control_step``:
the keep-out and the speed caps near the receiver, as the app's setpoint path; the altitude floor
off), the NED-to-body conversion the flight layer sends. The
camera is the inverse of the app's chain on the *true* poses (the board tilted with the
receiver, as ``sim.camera_server`` renders it), with a per-run mount misalignment (+-1 deg, issue 11), 1.5 mm / 0.3 deg pose noise
(``../shared/reference/vision-facts.md``: 0.1-1.3 mm at 0.5-0.7 m) at 30 fps, 50 ms from
exposure to the filter. Wind: steady plus Gauss-Markov gusts (2 s), the same on both drones.
Not modelled here: downwash, frame drops, the go-round (``aerobridge sim`` has them).

Prints, per gain set and condition (mean over seeds; worst in brackets): true 3-D distance of
the EBS from the handoff pose over the hold (mean, p95, max), the share of time within 1.5 cm,
and the time from a 30 cm offset start to the first 1 s inside the 2 cm lock tolerance. Then the
slide ends' junction (``aerobridge.slides.junction_error`` on both drones' *true* positions and
attitudes, the slides as ``sim.world_battery`` mounts them): its RMS along / lateral / vertical
at 10 Hz over the hold, the RMS of the part the two drones' tilts make (``junction_tilt_ned``),
and "gate %", the share of the hold during which ``dispense_gate.start_verdict`` (the config's
limits, 1 s window, 2 cm/s) says a push may start, on true relative samples at 30 Hz; "cam %"
the same on the camera's view as the app builds it (``relative_sample``, the EBS's own attitude
estimate, mount misalignment and pose noise included).

Conditions: "ideal vehicle" has no estimator or GPS errors; "PX4-like" both drones with them;
"PX4-like rx, ideal EBS" only the receiver (it wanders as in PX4 HOLD, the EBS flies true);
"exact own": both PX4-like but the app flies on the EBS's true state; "no cam err": no mount
misalignment or pose noise.

    python scripts/bench_lock.py [--seeds 4] [--hold-s 30] [--sets "a;b"] [--conds "c;d"]
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from aerobridge.config import AppConfig
from aerobridge.control.accel_loop import AccelLoop, AccelLoopGains
from aerobridge.control.approach import ApproachGeometry, handoff_target
from aerobridge.control.dispense_gate import (
    RelativeSample,
    junctions,
    relative_sample,
    start_verdict,
)
from aerobridge.control.estimator import PoseHistory, RelativeStateFilter
from aerobridge.control.lock import (
    AccelFeedforward,
    FeedforwardFilter,
    JunctionTrim,
    LockGains,
    LockIntegrator,
    VelocityCommand,
    junction_tilt_ned,
    saturate_ned,
)
from aerobridge.control.relative import R_BODY_BOARD, CameraMount, OwnPose, observe_receiver
from aerobridge.control.safety import SafetyMonitor, StepInputs, control_step
from aerobridge.flight.convert import velocity_body_from_ned
from aerobridge.geometry import R_ned_body, geodetic_from_ned
from aerobridge.log import configure_logging
from aerobridge.missions.ebs_dispense import gate_limits, slide_geometry
from aerobridge.missions.ebs_setpoints import (
    FEEDFORWARD_MAX_M_S,
    FEEDFORWARD_MAX_STD_M_S,
    accel_loop_gains,
    hold_law_gains,
    safety_limits,
)
from aerobridge.missions.ebs_tracker import _filter, camera_mount
from aerobridge.sim.px4_autopilot import FRAME_LOCAL_NED, OffboardSetpoint
from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.vehicle import DEFAULT_HOME, SimVehicle, SimVehicleParams
from aerobridge.slides import Pose, SlideGeometry, nominal_geometry

PHYSICS_DT_S = 0.005
FRAME_BODY_NED = 8
VELOCITY_AND_YAW_RATE = 0x5C7  # ignore position, acceleration, yaw (MAVSDK's body velocity)
ACCELERATION_AND_YAW = 0x83F  # ignore position, velocity, yaw rate (AccelerationNed)
BOARD_UP_M = 0.06  # the board's centre above the receiver's reference point
VISION_LATENCY_S = 0.05  # exposure to the filter


@dataclass(frozen=True)
class GainSet:
    name: str
    gains: LockGains
    status_velocity_std_m_s: float | None  # None: the receiver's velocity is not fused
    # The safety envelope's cap on the motion relative to the receiver while holding
    # (horizontal, vertical m/s); None: the config's (``safety.hold_speed_m_s``).
    hold_cap_m_s: tuple[float, float] | None = None
    # Acceleration setpoints instead of the velocity law (kp 1/s^2, kd 1/s, ki 1/s^3): on the
    # filter's relative state, a = kp e + kd (v_ff - v_ebs) + ki int(e), sent as PX4's
    # acceleration-only offboard (scripts/bench_actuation.py). Not through the safety envelope
    # (it shapes velocities): a measurement of the actuation path, not a flyable law yet.
    accel_pid: tuple[float, float, float] | None = None
    # The app's hold on acceleration setpoints (mission.hold_accel): the law (its hold gains,
    # ebs_setpoints.hold_law_gains) through the envelope, then control/accel_loop.py.
    hold_accel: AccelLoopGains | None = None


@dataclass(frozen=True)
class Condition:
    name: str
    wind_m_s: float
    gust_sigma_m_s: float
    ideal: bool  # the vehicles' estimator and GPS errors off
    camera_errors: bool = True  # mount misalignment and pose noise (off with ``ideal``)
    # The app flies on the EBS's true state (position, velocity, attitude) while both vehicles
    # still fly on their EKF-like errors (the receiver wanders): "ideal app sensors".
    exact_own: bool = False
    ideal_ebs: bool = False  # the EBS vehicle without estimator/GPS errors, the receiver PX4-like
    # The camera's mount misalignment (roll, pitch, yaw deg) instead of the per-run +-1 deg draw.
    mount_error_deg: tuple[float, float, float] | None = None


def _gains(cfg: AppConfig) -> LockGains:
    g = cfg.mission.lock_gains
    return LockGains(**{k: getattr(g, k) for k in LockGains.__dataclass_fields__})


def _send_acceleration(ebs: SimVehicle, a_ned_m_s2: np.ndarray, yaw_deg: float) -> None:
    """PX4's acceleration-only offboard setpoint, as ``MavsdkVehicle.set_acceleration_ned``."""
    ebs.autopilot.on_setpoint(
        OffboardSetpoint(
            FRAME_LOCAL_NED,
            ACCELERATION_AND_YAW,
            np.zeros(3),
            np.zeros(3),
            yaw_deg,
            0.0,
            ebs.sim_time_s(),
            a_ned_m_s2=a_ned_m_s2,
        )
    )


def _fly_to_hover(v: SimVehicle, alt_m: float) -> None:
    while not v.arming_inputs().home_set:
        v.step(PHYSICS_DT_S)
    v.autopilot.arm(v.sim_time_s(), True, False, v.arming_inputs())
    v.autopilot.set_mode(v.sim_time_s(), Px4Mode.TAKEOFF)
    target = float(v.truth.p_ned_m[2]) - alt_m
    t_end = v.sim_time_s() + 60.0
    while v.sim_time_s() < t_end:
        v.step(PHYSICS_DT_S)
        if abs(float(v.truth.p_ned_m[2]) - target) < 0.2 and abs(v.truth.v_ned_m_s[2]) < 0.1:
            break
    v.autopilot.set_mode(v.sim_time_s(), Px4Mode.HOLD)


def _telemetry_velocity(v: SimVehicle) -> np.ndarray:
    """The velocity the app's telemetry carries: the estimate, its vertical part reported late
    (``vehicle_estimator.reported_velocity_error``; the autopilot flies on the undelayed one)."""
    t = v.truth
    return np.asarray(t.v_ned_m_s + v._est.reported_velocity_error(t.v_ned_m_s), dtype=np.float64)


def _own_pose(v: SimVehicle, dr_p: np.ndarray) -> OwnPose:
    """What the EBS app flies on: the telemetry (dead-reckoned position, reported velocity)."""
    est = v._estimate()
    err = v.estimator_error
    t = v.truth
    return OwnPose(
        v.sim_time_s(),
        dr_p.copy(),
        _telemetry_velocity(v),
        t.roll_deg + err.roll_deg,
        t.pitch_deg + err.pitch_deg,
        est.yaw_deg,
    )


def _board_in_camera(
    receiver: Pose, ebs: Pose, mount: CameraMount
) -> tuple[np.ndarray, np.ndarray]:
    """The receiver's board in the EBS camera, the receiver tilted as it flies (as
    ``aerobridge.sim.camera_server`` renders it; ``control.relative.board_in_camera`` is level)."""
    R_nr = receiver.R()
    board = receiver.p_ned_m + R_nr @ np.array([0.0, 0.0, -BOARD_UP_M])
    R_nb = ebs.R()
    R_bc = mount.R_body_cam()
    R_cam_board = R_bc.T @ R_nb.T @ R_nr @ R_BODY_BOARD
    t = R_bc.T @ (R_nb.T @ (board - ebs.p_ned_m) - mount.offset_body_m)
    return R_cam_board, t


@dataclass
class GateTrace:
    """What ``scripts/bench_gate.py`` replays: the true relative poses at each camera frame and
    the camera's view as the app gets it (delivered at, the sample at its capture time)."""

    true_geom: SlideGeometry | None = None  # the world's slides (round the receiver's origin)
    app_geom: SlideGeometry | None = None  # the app's (round the board centre)
    settle_s: float = 0.0
    true_samples: list[RelativeSample] = field(default_factory=list)
    cam_samples: list[tuple[float, RelativeSample]] = field(default_factory=list)


def run_once(
    gs: GainSet, cond: Condition, seed: int, hold_s: float, trace: GateTrace | None = None
) -> dict[str, float]:
    cfg = AppConfig()
    rng = np.random.default_rng(seed)
    base = SimVehicleParams(ideal=cond.ideal, gps_error=not cond.ideal)
    origin = DEFAULT_HOME
    rx_yaw = float(rng.uniform(-180, 180))
    rx = SimVehicle(
        1,
        geodetic_from_ned(np.array([10.0, 0.0, 0.0]), origin),
        origin,
        params=replace(base, initial_yaw_deg=rx_yaw),
        seed=seed * 2 + 1,
        run_physics=False,
    )
    h = cfg.mission.handoff
    geom = ApproachGeometry(
        h.side, h.vertical_separation_m, h.horizontal_separation_m, h.standoff_distance_m, 3.0, 1.0
    )
    # Start the EBS where the handoff pose will be, give or take 30 cm.
    target0, yaw0 = handoff_target(np.array([10.0, 0.0, -5.0]), rx_yaw, geom)
    ebs_home = geodetic_from_ned(np.array([target0[0] + 0.3, target0[1], 0.0]), origin)
    ebs = SimVehicle(
        0,
        ebs_home,
        origin,
        params=replace(
            SimVehicleParams(ideal=True, gps_error=False) if cond.ideal_ebs else base,
            initial_yaw_deg=yaw0,
        ),
        seed=seed * 2,
        run_physics=False,
    )
    alt = float(-target0[2])
    _fly_to_hover(rx, 5.0)
    _fly_to_hover(ebs, alt)
    # Both on one clock from here.
    mount_cfg = camera_mount(cfg)
    cam_err = cond.camera_errors
    mount_err = rng.uniform(-1.0, 1.0, 3) if cam_err else np.zeros(3)
    if cond.mount_error_deg is not None:
        mount_err = np.asarray(cond.mount_error_deg, dtype=np.float64)
    true_mount = CameraMount(
        mount_cfg.pitch_down_deg + mount_err[1],
        mount_cfg.yaw_deg + mount_err[2],
        mount_cfg.offset_body_m,
    )
    filt: RelativeStateFilter = _filter(cfg)
    if gs.status_velocity_std_m_s is not None:
        filt = RelativeStateFilter(
            replace(filt.params, status_velocity_std_m_s=gs.status_velocity_std_m_s)
        )
    history = PoseHistory(cfg.mission.filter.history_s)
    integ = LockIntegrator()
    jtrim = JunctionTrim()
    ff_filter = FeedforwardFilter()
    accel_ff = AccelFeedforward()
    gains = gs.gains
    # No altitude floor: the bench's frames are not tied to a home the floor is defined above.
    monitor = SafetyMonitor(replace(safety_limits(cfg), floor_down_m=None))
    sc = cfg.mission.safety
    hold_cap = gs.hold_cap_m_s or (sc.hold_speed_m_s, sc.hold_vertical_speed_m_s)
    column_m = sc.column_m  # the app's column round the estimate
    # The slides: in the world as mounted round the receiver's body origin (the sim's board
    # offset, as aerobridge.sim.world_battery), in the app round the board centre (ebs_dispense).
    a = cfg.airframe
    true_geom = nominal_geometry(
        h.side,
        h.vertical_separation_m,
        h.horizontal_separation_m,
        board_offset_body_m=(0.0, 0.0, -BOARD_UP_M),
        ebs_length_m=a.ebs_slide_length_mm / 1000.0,
        receiver_length_m=a.receiver_slide_length_mm / 1000.0,
    )
    app_geom = slide_geometry(cfg, h.side)
    lim = gate_limits(cfg)
    true_rel: deque[RelativeSample] = deque(maxlen=120)
    cam_rel: deque[RelativeSample] = deque(maxlen=120)
    cam_junction_ned: Any = None  # newest camera-measured tilt part of the junction, NED
    wind = np.array([cond.wind_m_s, 0.0, 0.0])
    gust = np.zeros(3)
    ctrl_dt = 1.0 / cfg.mission.ebs.control_rate_hz
    frame_dt = 1.0 / 30.0
    t0 = ebs.sim_time_s()
    t = 0.0
    next_ctrl = next_frame = 0.0
    pending: list[tuple[float, Any]] = []  # (deliver_at, (R, tvec, t_capture))
    dr_p = np.asarray(ebs._estimate().p_ned_m, dtype=np.float64).copy()
    prev: VelocityCommand | None = None
    offboard = False
    errs: list[float] = []
    errs_hv: list[tuple[float, float]] = []  # horizontal distance, vertical (down) error
    acc_integral = np.zeros(3)
    accel_loop = AccelLoop()
    jerrs: list[tuple[float, float, float]] = []
    gate_true: list[bool] = []
    jtilts: list[float] = []
    gate_cam: list[bool] = []
    next_gate = 0.0
    t_lock = math.nan
    within_since: float | None = None
    settle_s = 10.0
    last_status_t = -1.0
    if trace is not None:
        trace.true_geom, trace.app_geom, trace.settle_s = true_geom, app_geom, settle_s
    while t < settle_s + hold_s:
        # Physics.
        gust = gust * math.exp(-PHYSICS_DT_S / 2.0) + cond.gust_sigma_m_s * math.sqrt(
            1 - math.exp(-2 * PHYSICS_DT_S / 2.0)
        ) * rng.standard_normal(3) * np.array([1.0, 1.0, 0.3])
        for v in (ebs, rx):
            v.step(PHYSICS_DT_S, wind_ned_m_s=wind + gust)
        t += PHYSICS_DT_S
        # Dead-reckoned on the telemetry's velocity, as the app (its vertical part late).
        dr_p = dr_p + _telemetry_velocity(ebs) * PHYSICS_DT_S
        own = _own_pose(ebs, dr_p)
        if cond.exact_own:
            et = ebs.truth
            own = OwnPose(
                t, et.p_ned_m.copy(), et.v_ned_m_s.copy(), et.roll_deg, et.pitch_deg, et.yaw_deg
            )
        history.add(replace(own, t_s=t))
        rt, et = rx.truth, ebs.truth
        board = rt.p_ned_m + np.array([0.0, 0.0, -BOARD_UP_M])
        if t >= next_frame:
            next_frame += frame_dt
            rx_pose = Pose(rt.p_ned_m.copy(), rt.roll_deg, rt.pitch_deg, rt.yaw_deg)
            ebs_pose = Pose(et.p_ned_m.copy(), et.roll_deg, et.pitch_deg, et.yaw_deg)
            true_rel.append(RelativeSample(t, ebs_pose, rx_pose))
            if trace is not None:
                trace.true_samples.append(true_rel[-1])
            R, tv = _board_in_camera(rx_pose, ebs_pose, true_mount)
            if cam_err:
                tv = tv + rng.normal(0.0, 0.0015, 3)
                ang = np.radians(rng.normal(0.0, 0.3, 3))
                R = R @ R_ned_body(*np.degrees(ang))
            pending.append((t + VISION_LATENCY_S, (R, tv, t)))
        while pending and pending[0][0] <= t:
            _, (R, tv, t_cap) = pending.pop(0)
            at = history.at(t_cap)
            if at is not None:
                filt.update_vision(observe_receiver(R, tv, at, mount_cfg))
                rs = relative_sample(t_cap, R, tv, at.roll_deg, at.pitch_deg, mount_cfg)
                cam_rel.append(rs)
                if trace is not None:
                    trace.cam_samples.append((t, rs))
                cam_junction_ned = junction_tilt_ned(rs.ebs, rs.receiver, app_geom, at.yaw_deg)
        if t >= settle_s and t >= next_gate:
            # The dispense gate's verdict at 10 Hz over the hold: on the true poses (could a
            # push start now?) and on the camera's view (would the app start one?).
            next_gate = t + 0.1

            since = t - lim.window_s
            true_w = junctions([x for x in true_rel if x.t_s >= since], true_geom)
            cam_w = junctions([x for x in cam_rel if x.t_s >= since], app_geom)
            gate_true.append(start_verdict(true_w, lim, t).ok)
            gate_cam.append(start_verdict(cam_w, lim, t).ok)
            j = junctions([true_rel[-1]], true_geom)[0][1]
            jerrs.append((j.along_m, j.lateral_m, j.vertical_m))
            s_now = true_rel[-1]
            jtilts.append(
                float(np.linalg.norm(junction_tilt_ned(s_now.ebs, s_now.receiver, true_geom)))
            )
        if gs.status_velocity_std_m_s is not None and t - last_status_t >= 0.05:
            last_status_t = t
            filt.update_receiver_velocity(np.asarray(rx._estimate().v_ned_m_s), t)
        if t < next_ctrl:
            continue
        next_ctrl += ctrl_dt
        est = filt.estimate(t)
        if est is None:
            continue
        target, yaw_t = handoff_target(est.p_ned_m, est.yaw_deg, geom)
        v_ff = np.zeros(3)
        if est.velocity_std_m_s < FEEDFORWARD_MAX_STD_M_S:
            v_ff = est.v_ned_m_s
            n = float(np.linalg.norm(v_ff))
            if n > FEEDFORWARD_MAX_M_S:
                v_ff = v_ff * FEEDFORWARD_MAX_M_S / n
        v_lead = accel_ff.update(v_ff, ctrl_dt, gains)
        v_ff = ff_filter.update(v_ff, ctrl_dt, gains)
        # The junction trim on the newest camera view (each view once).
        target = target + jtrim.update(cam_junction_ned, ctrl_dt, gains)
        cam_junction_ned = None
        trim = integ.update(target - own.p_ned_m, ctrl_dt, gains)
        if gs.accel_pid is not None:
            kp_a, kd_a, ki_a = gs.accel_pid
            e_a = target - own.p_ned_m
            if float(np.linalg.norm(e_a)) < gains.integral_radius_m:
                acc_integral = acc_integral + e_a * ctrl_dt
            a_cmd = saturate_ned(
                kp_a * e_a + kd_a * (v_ff - own.v_ned_m_s) + ki_a * acc_integral,
                gains.max_accel_m_s2,
                gains.max_accel_m_s2,
            )
            _send_acceleration(ebs, a_cmd, yaw_t)
        else:
            # The law through the safety envelope, as the app's SetpointPath sends it (the keep-out,
            # the speed caps near the receiver, the drift the setpoints do not explain).
            drift = None
            if est.velocity_std_m_s < FEEDFORWARD_MAX_STD_M_S:
                drift = own.v_ned_m_s - est.v_ned_m_s - (prev.v_ned_m_s if prev else np.zeros(3))
            cmd = control_step(
                StepInputs(
                    target, yaw_t, own.p_ned_m, own.yaw_deg, v_ff, own.v_ned_m_s, trim + v_lead
                ),
                gains,
                prev,
                ctrl_dt,
                monitor,
                est.p_ned_m,
                est.vision_age_s,
                True,
                column_m,
                hold_cap[0],
                drift,
                0.0,
                hold_cap[1],
            ).command
            prev = cmd
            if gs.hold_accel is not None:
                # The app's SetpointPath._send_accel (which flies every envelope answer but a
                # hold or a retreat this way; this bench never has a stale board).
                a_cmd = accel_loop.update(cmd.v_ned_m_s, own.v_ned_m_s, ctrl_dt, gs.hold_accel)
                yaw_sp = own.yaw_deg + cmd.yaw_rate_deg_s / gains.kp_yaw_1_s
                _send_acceleration(ebs, a_cmd, yaw_sp)
            else:
                body = velocity_body_from_ned(
                    cmd.north_m_s, cmd.east_m_s, cmd.down_m_s, cmd.yaw_rate_deg_s, own.yaw_deg
                )
                ebs.autopilot.on_setpoint(
                    OffboardSetpoint(
                        FRAME_BODY_NED,
                        VELOCITY_AND_YAW_RATE,
                        np.zeros(3),
                        np.array([body.forward_m_s, body.right_m_s, body.down_m_s]),
                        0.0,
                        body.yawspeed_deg_s,
                        ebs.sim_time_s(),
                    )
                )
        if not offboard:
            offboard = ebs.autopilot.set_mode(ebs.sim_time_s(), Px4Mode.OFFBOARD) == 0
            if not offboard:
                offboard = ebs.autopilot.poll_pending_offboard(ebs.sim_time_s()) == 0
        # Ground truth: the EBS against the handoff pose of the true receiver.
        true_target, _ = handoff_target(board, rt.yaw_deg, geom)
        e_vec = et.p_ned_m - true_target
        e = float(np.linalg.norm(e_vec))
        if t >= settle_s:
            errs.append(e)
            errs_hv.append((float(np.hypot(e_vec[0], e_vec[1])), float(e_vec[2])))
        est_err = float(np.linalg.norm(target - own.p_ned_m))
        if est_err <= cfg.mission.lock_tolerance_m:
            within_since = t if within_since is None else within_since
            if math.isnan(t_lock) and t - within_since >= 1.0:
                t_lock = t
        else:
            within_since = None
    del t0
    arr = np.array(errs)
    jrms = np.sqrt(np.mean(np.square(np.array(jerrs)), axis=0)) * 100
    return {
        "mean_cm": float(arr.mean() * 100),
        "h_rms_cm": float(np.sqrt(np.mean(np.square([x[0] for x in errs_hv]))) * 100),
        "v_rms_cm": float(np.sqrt(np.mean(np.square([x[1] for x in errs_hv]))) * 100),
        "p95_cm": float(np.percentile(arr, 95) * 100),
        "max_cm": float(arr.max() * 100),
        "within_1p5_pct": float((arr <= 0.015).mean() * 100),
        "time_to_lock_s": t_lock,
        "j_along_cm": float(jrms[0]),
        "j_lateral_cm": float(jrms[1]),
        "j_vertical_cm": float(jrms[2]),
        "j_tilt_cm": float(np.sqrt(np.mean(np.square(jtilts))) * 100),
        "gate_true_pct": float(np.mean(gate_true) * 100),
        "gate_cam_pct": float(np.mean(gate_cam) * 100),
    }


def _hold_accel_set(name: str, cfg: AppConfig, overrides: dict[str, float]) -> GainSet:
    ha = cfg.mission.hold_accel.model_copy(update={"enabled": True, **overrides})
    return GainSet(
        name,
        hold_law_gains(_gains(cfg), ha),
        cfg.mission.filter.status_velocity_std_m_s,
        hold_accel=accel_loop_gains(ha),
    )


def candidate_sets(cfg: AppConfig) -> list[GainSet]:
    now = _gains(cfg)
    fused = cfg.mission.filter.status_velocity_std_m_s
    return [
        # The defaults before the PX4-like vehicle: tuned on a vehicle that tracked a velocity
        # step in 0.4 s with exact telemetry.
        GainSet(
            "before (0.5 m/s)",
            replace(
                now, max_horizontal_speed_m_s=0.5, max_vertical_speed_m_s=0.3, max_accel_m_s2=1.5
            ),
            0.03,
        ),
        GainSet("config defaults", now, fused),
        GainSet("accel w2.5", now, fused, accel_pid=(6.25, 4.5, 3.0)),
        GainSet("accel w3", now, fused, accel_pid=(9.0, 5.4, 6.0)),
        # The app's hold on acceleration setpoints (mission.hold_accel, its defaults) and the
        # neighbours it was chosen from (docs/control.md).
        _hold_accel_set("hold accel", cfg, {}),
        # The simulated vehicle's best (oscillated at 0.8-1.5 Hz on PX4 SITL), and neighbours.
        _hold_accel_set(
            "hold accel kv6", cfg, {"kp_position_1_s": 2.0, "kv_1_s": 6.0, "ki_1_s2": 6.0}
        ),
        _hold_accel_set("hold accel kp1", cfg, {"kp_position_1_s": 1.0}),
        _hold_accel_set("hold accel kp3", cfg, {"kp_position_1_s": 3.0}),
        _hold_accel_set("hold accel z1.5", cfg, {"kv_vertical_1_s": 1.5, "ki_vertical_1_s2": 1.5}),
        replace(_hold_accel_set("hold accel wide", cfg, {}), hold_cap_m_s=(1.0, 0.6)),
        GainSet("jtrim 0.3 s", replace(now, junction_trim_tau_s=0.3), fused),
        GainSet("accel lim 1.5", replace(now, max_accel_m_s2=1.5), fused),
        GainSet("ff lp 0.3 s", replace(now, feedforward_tau_s=0.3), fused),
        GainSet("accel ff 0.3 s", replace(now, accel_feedforward_s=0.3), fused),
        GainSet("accel ff 0.6 s", replace(now, accel_feedforward_s=0.6), fused),
        GainSet("accel ff 1.0 s", replace(now, accel_feedforward_s=1.0), fused),
        GainSet(
            "jtrim+accel ff 0.6",
            replace(now, junction_trim_tau_s=0.3, accel_feedforward_s=0.6),
            fused,
        ),
        GainSet("jtrim 1 s", replace(now, junction_trim_tau_s=1.0), fused),
        GainSet(
            "jtrim 1 s+aff 1.0",
            replace(now, junction_trim_tau_s=1.0, accel_feedforward_s=1.0),
            fused,
        ),
    ]


def conditions() -> list[Condition]:
    return [
        Condition("calm, ideal vehicle", 0.0, 0.0, True),
        Condition("calm, PX4-like", 0.0, 0.0, False),
        Condition("calm, PX4-like, exact own", 0.0, 0.0, False, exact_own=True),
        Condition("calm, PX4-like rx, ideal EBS", 0.0, 0.0, False, ideal_ebs=True),
        Condition(
            "calm, PX4-like rx, ideal EBS, no cam err",
            0.0,
            0.0,
            False,
            camera_errors=False,
            ideal_ebs=True,
        ),
        Condition("2 m/s + 0.5 m/s gusts, PX4-like", 2.0, 0.5, False),
        Condition("2 m/s + 0.5 gusts, PX4 rx, ideal EBS", 2.0, 0.5, False, ideal_ebs=True),
        Condition("2 m/s + 0.5 gusts, exact own", 2.0, 0.5, False, exact_own=True),
        Condition("4 m/s + 1 m/s gusts, PX4-like", 4.0, 1.0, False),
    ]


def _rms(per_seed_rms: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(per_seed_rms))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--hold-s", type=float, default=30.0)
    ap.add_argument("--sets", default="", help=";-separated gain-set names (default: all)")
    ap.add_argument("--conds", default="", help=";-separated condition names (default: all)")
    args = ap.parse_args()
    if not 1 <= args.seeds <= 50 or not 5.0 <= args.hold_s <= 600.0:
        print("bench_lock: --seeds 1..50, --hold-s 5..600", file=sys.stderr)
        return 2
    configure_logging("warning")
    cfg = AppConfig()
    sets, conds = candidate_sets(cfg), conditions()
    pick_s = [x.strip() for x in args.sets.split(";") if x.strip()]
    pick_c = [x.strip() for x in args.conds.split(";") if x.strip()]
    unknown = [x for x in pick_s if x not in {g.name for g in sets}] + [
        x for x in pick_c if x not in {c.name for c in conds}
    ]
    if unknown:
        print(f"bench_lock: unknown gain set or condition {unknown[0]!r}", file=sys.stderr)
        return 2
    sets = [g for g in sets if not pick_s or g.name in pick_s]
    conds = [c for c in conds if not pick_c or c.name in pick_c]
    print(
        f"{'gain set':<20}{'condition':<34}{'mean cm':>8}{'p95 cm':>8}{'max cm':>8}"
        f"{'<=1.5cm%':>9}{'lock s':>7}{'h/v rms cm':>12}  {'J rms a/l/v cm':>15}{'tilt cm':>8}{'gate %':>7}{'cam %':>6}"
    )
    for gs in sets:
        for cond in conds:
            runs = [run_once(gs, cond, s, args.hold_s) for s in range(args.seeds)]
            col = {k: [r[k] for r in runs] for k in runs[0]}
            lock = [x for x in col["time_to_lock_s"] if not math.isnan(x)]
            # RMS over seeds of the per-seed RMS.
            jr = [
                float(np.sqrt(np.mean(np.square(col[k]))))
                for k in ("j_along_cm", "j_lateral_cm", "j_vertical_cm")
            ]
            print(
                f"{gs.name:<20}{cond.name:<34}"
                f"{np.mean(col['mean_cm']):8.2f}{np.mean(col['p95_cm']):8.2f}"
                f"{np.max(col['max_cm']):8.2f}{np.mean(col['within_1p5_pct']):9.0f}"
                f"{(np.median(lock) if lock else math.nan):7.1f}"
                f"{_rms(col['h_rms_cm']):6.1f}/{_rms(col['v_rms_cm']):5.1f}"
                f"  {jr[0]:5.1f}/{jr[1]:4.1f}/{jr[2]:4.1f}"
                f"{float(np.sqrt(np.mean(np.square(col['j_tilt_cm'])))):8.1f}"
                f"{np.mean(col['gate_true_pct']):7.1f}{np.mean(col['gate_cam_pct']):6.1f}"
                f"{'' if len(lock) == len(runs) else f'  ({len(runs) - len(lock)} never)'}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
