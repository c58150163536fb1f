"""The simulated PX4 commander and position controller. Pure logic: no sockets, no clocks.

Times are passed in (simulation seconds). Commands return a MAVLink ``MAV_RESULT`` (or ``None``
for "decide later", used by the offboard switch while the setpoint stream qualifies); the I/O
layer turns them into COMMAND_ACKs. ``update`` runs the active mode's controller and returns what
the dynamics should track.

Coordinates are the simulation world's NED (metres from the world origin), using the *estimated*
position (truth + GPS error), as PX4's controllers use the EKF's estimate.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from aerobridge.geometry import rotate_yaw, wrap_deg
from aerobridge.sim.dynamics import DynamicsInput, Vec3
from aerobridge.sim.px4_battery_failsafe import BatteryFailsafe
from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.px4_params import ParamStore

# MAV_RESULT
ACCEPTED = 0
TEMPORARILY_REJECTED = 1
DENIED = 2
UNSUPPORTED = 3
FAILED = 4

# SET_POSITION_TARGET_LOCAL_NED type_mask bits ("ignore" flags).
_IGNORE_POS = 0b111
_IGNORE_VEL = 0b111 << 3
IGNORE_ACC = 0b111 << 6
_IGNORE_YAW = 1 << 10
_IGNORE_YAW_RATE = 1 << 11
FRAME_LOCAL_NED = 1
FRAME_BODY_NED = 8
FRAME_LOCAL_OFFSET_NED = 7
FRAME_BODY_OFFSET_NED = 9


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True)
class ControlParams:
    """Outer-loop gains, as PX4's multicopter position controller (MPC_*_P, MPC_*_VEL_I)."""

    kp_xy_per_s: float = 0.95  # MPC_XY_P
    kp_z_per_s: float = 1.0  # MPC_Z_P
    kp_yaw_per_s: float = 2.8  # MC_YAW_P
    max_auto_yaw_rate_deg_s: float = 45.0  # MPC_YAWRAUTO_MAX
    # Takeoff as PX4's: motors spool up (COM_SPOOLUP_TIME), then the climb-rate setpoint ramps
    # from "pressing into the ground" to MPC_TKO_SPEED over MPC_TKO_RAMP_T.
    spoolup_s: float = 1.5  # measured on SIH: lift-off about 4 s after NAV_TAKEOFF
    takeoff_ramp_s: float = 3.0
    # PX4's takeoff eases into the takeoff altitude (SIH: the last metre over about 3 s).
    takeoff_kp_z_per_s: float = 0.65
    # Auto modes (Hold, goto, RTL) follow a reference that PX4's trajectory generator moves
    # toward the target: speed MPC_XY_TRAJ_P * distance (capped at the cruise speed), changed
    # within MPC_ACC_HOR and MPC_JERK_AUTO; the position loop (MPC_XY_P) holds the reference.
    traj_p_per_s: float = 0.5  # MPC_XY_TRAJ_P
    takeoff_reached_m: float = 0.2
    land_detect_s: float = 0.5
    airborne_detect_m: float = 0.15
    # Offboard entry: PX4 wants a live stream (>= 2 Hz) before it switches. We need this many
    # setpoints in the last second, the newest within 0.5 s; a switch request arriving while the
    # stream is just starting is answered once it qualifies (or not) within the window below.
    offboard_entry_min_setpoints: int = 3
    offboard_entry_wait_s: float = 0.3


@dataclass(frozen=True)
class Estimate:
    """What the autopilot knows of itself (EKF2's estimate: position, velocity, heading)."""

    p_ned_m: Vec3
    v_ned_m_s: Vec3
    yaw_deg: float
    on_ground: bool


@dataclass
class OffboardSetpoint:
    frame: int
    type_mask: int
    p_ned_m: Vec3
    v_ned_m_s: Vec3
    yaw_deg: float
    yaw_rate_deg_s: float
    t_s: float
    a_ned_m_s2: Vec3 = field(default_factory=lambda: np.full(3, np.nan))


class RtlPhase(enum.Enum):
    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"


@dataclass
class _Target:
    p_ned_m: Vec3
    yaw_deg: float
    speed_xy_m_s: float


@dataclass
class AutopilotState:
    armed: bool = False
    mode: Px4Mode = Px4Mode.HOLD
    landed: bool = True
    landed_state: LandedState = LandedState.ON_GROUND
    t_armed_s: float = 0.0
    t_landed_s: float = 0.0
    t_ground_contact_s: float | None = None
    took_off: bool = False
    rtl_phase: RtlPhase = RtlPhase.CLIMB
    target: _Target | None = None
    setpoint: OffboardSetpoint | None = None
    setpoint_times_s: deque[float] = field(default_factory=lambda: deque(maxlen=64))
    pending_offboard_since_s: float | None = None
    t_takeoff_s: float | None = None  # when TAKEOFF was entered on the ground
    # PX4's UserModeIntention: the last mode the user asked for that PX4 can arm in; after a
    # disarm PX4 returns to it (LAND, RTL, TAKEOFF do not count).
    arm_intention: Px4Mode = Px4Mode.HOLD
    # The auto-mode trajectory generator: its reference point (xy), velocity, acceleration.
    ref_xy_m: Vec3 | None = None
    v_auto_m_s: Vec3 = field(default_factory=lambda: np.zeros(2))
    a_auto_m_s2: Vec3 = field(default_factory=lambda: np.zeros(2))


# Modes PX4 arms in (OFFBOARD only with a live setpoint stream); MISSION needs a mission we lack.
ARMABLE_MODES = (Px4Mode.HOLD, Px4Mode.POSITION, Px4Mode.OFFBOARD)


@dataclass(frozen=True)
class ArmingInputs:
    gps_fix: bool
    home_set: bool
    battery_percent: float


class Autopilot:
    """Modes, arming, and the position/velocity controller of one simulated PX4."""

    def __init__(
        self, params: ParamStore, home_ned_m: Vec3, control: ControlParams | None = None
    ) -> None:
        self.params = params
        self.control = control or ControlParams()
        self.home_ned_m = np.asarray(home_ned_m, dtype=np.float64).copy()
        # The local frame's origin (PX4: the EKF origin, set at the first GPS fix).
        self.local_origin_ned_m = self.home_ned_m.copy()
        self.state = AutopilotState()
        self.status_texts: list[tuple[int, str]] = []  # (MAV_SEVERITY, text), drained by I/O
        self._last: Estimate | None = None
        self.cruise_speed_override_m_s: float | None = None
        self.battery_failsafe = BatteryFailsafe(params, self._say, self._enter)

    # -- helpers -----------------------------------------------------------------------------

    def _say(self, severity: int, text: str) -> None:
        self.status_texts.append((severity, text[:200]))

    def _cruise_m_s(self) -> float:
        if self.cruise_speed_override_m_s is not None:
            return self.cruise_speed_override_m_s
        return self.params.get("MPC_XY_CRUISE")

    def _hold_here(self, est: Estimate | None) -> None:
        if est is None:
            return
        p = est.p_ned_m.copy()
        if est.on_ground:
            p[2] = self.home_ned_m[2]
        else:
            # Brake to a stop as PX4 does, rather than snap back to where the switch happened:
            # aiming v/kp ahead makes the initial P-loop demand equal the current velocity.
            p[:2] += est.v_ned_m_s[:2] / self.control.kp_xy_per_s
            p[2] += est.v_ned_m_s[2] / self.control.kp_z_per_s
        self.state.target = _Target(p, est.yaw_deg, self._cruise_m_s())

    def _reset_trajectory(self) -> None:
        est, st = self._last, self.state
        st.v_auto_m_s = est.v_ned_m_s[:2].copy() if est is not None else np.zeros(2)
        st.a_auto_m_s2 = np.zeros(2)
        st.ref_xy_m = est.p_ned_m[:2].copy() if est is not None else None

    def _enter(self, mode: Px4Mode, t_s: float) -> None:
        st = self.state
        st.mode = mode
        self._reset_trajectory()
        est = self._last
        if mode in (Px4Mode.HOLD, Px4Mode.POSITION, Px4Mode.MISSION):
            self._hold_here(est)
        elif mode == Px4Mode.LAND:
            self._hold_here(est)
        elif mode == Px4Mode.RTL:
            st.rtl_phase = RtlPhase.CLIMB
        elif mode == Px4Mode.TAKEOFF and est is not None:
            p = est.p_ned_m.copy()
            p[2] = self.home_ned_m[2] - self.params.get("MIS_TAKEOFF_ALT")
            st.target = _Target(p, est.yaw_deg, self._cruise_m_s())
            st.t_takeoff_s = t_s if st.landed else None
        elif mode == Px4Mode.OFFBOARD:
            st.pending_offboard_since_s = None

    def _offboard_lost(self, t_s: float) -> None:
        """PX4 v1.16's offboard-loss failsafe, COM_OBL_RC_ACT: 3 Return, 5 Hold, 4 Land. Its
        default 0 (Position) and 1-2 (Altitude, Manual) need RC, which a companion-only vehicle
        lacks: PX4 falls back to landing where it is (SIH, measured: "Failsafe activated",
        "Landing at current position", docs/sitl.md)."""
        act = int(self.params.get("COM_OBL_RC_ACT"))
        self._say(4, "Failsafe activated")
        if act == 3:
            self._say(6, "Returning to launch")
            self._enter(Px4Mode.RTL, t_s)
        elif act == 5:
            self._say(6, "Holding position")
            self._enter(Px4Mode.HOLD, t_s)
        else:
            self._say(6, "Landing at current position")
            self._enter(Px4Mode.LAND, t_s)

    def _stream_alive(self, t_s: float) -> bool:
        times = self.state.setpoint_times_s
        if not times or t_s - times[-1] > 0.5:
            return False
        recent = [x for x in times if t_s - x <= 1.0]
        return len(recent) >= self.control.offboard_entry_min_setpoints

    # -- commands ----------------------------------------------------------------------------

    def arm(self, t_s: float, arm: bool, force: bool, checks: ArmingInputs) -> int:
        st = self.state
        if arm:
            if st.armed:
                return ACCEPTED
            if not force:
                if not checks.gps_fix:
                    self._say(4, "Preflight Fail: No valid global position")
                    return TEMPORARILY_REJECTED
                if not checks.home_set:
                    self._say(4, "Preflight Fail: Home position not set")
                    return TEMPORARILY_REJECTED
                if checks.battery_percent < 10.0:
                    self._say(4, "Preflight Fail: low battery")
                    return TEMPORARILY_REJECTED
                problem = self.arming_problem(t_s)
                if problem is not None:
                    # PX4 v1.16 names the failed check, then refuses with its generic text.
                    self._say(4, f"Preflight Fail: {problem}")
                    self._say(2, "Arming denied: Resolve system health failures first")
                    return DENIED
            st.armed = True
            st.t_armed_s = t_s
            st.took_off = False
            self._say(6, "Armed by external command")
            return ACCEPTED
        if not st.armed:
            return ACCEPTED
        if not st.landed and not force:
            self._say(4, "Disarming denied: not landed")
            return TEMPORARILY_REJECTED
        self._disarm("external command")
        return ACCEPTED

    def arming_problem(self, t_s: float) -> str | None:
        """Why the current mode does not allow arming (PX4's check text), or None."""
        mode = self.state.mode
        if mode not in ARMABLE_MODES:
            return "Mode not suitable for arming"
        if mode == Px4Mode.OFFBOARD and not self._stream_alive(t_s):
            return "No offboard signal"
        return None

    def _disarm(self, why: str) -> None:
        st = self.state
        st.armed = False
        self._say(6, f"Disarmed by {why}")
        if st.mode not in ARMABLE_MODES:
            # PX4 returns to the last mode the user could arm in (UserModeIntention::onDisarm).
            st.mode = st.arm_intention
            st.target = None

    def set_mode(self, t_s: float, mode: Px4Mode) -> int | None:
        """DO_SET_MODE. ``None``: the offboard stream is starting; call ``poll_pending``."""
        st = self.state
        if mode == st.mode:
            return ACCEPTED
        if mode in ARMABLE_MODES:
            st.arm_intention = mode
        if mode == Px4Mode.OFFBOARD:
            if self._stream_alive(t_s):
                self._enter(mode, t_s)
                return ACCEPTED
            times = st.setpoint_times_s
            if times and t_s - times[-1] <= 0.5:
                if st.pending_offboard_since_s is None:
                    st.pending_offboard_since_s = t_s
                return None
            self._say(4, "Switching to Offboard is currently not available")
            return TEMPORARILY_REJECTED
        if mode == Px4Mode.TAKEOFF:
            return self.takeoff(t_s)
        # On the ground PX4 accepts LAND/RTL too; the vehicle simply stays where it is.
        self._enter(mode, t_s)
        return ACCEPTED

    def poll_pending_offboard(self, t_s: float) -> int | None:
        """Resolve a deferred offboard switch: a result once decided, else ``None``."""
        st = self.state
        if st.pending_offboard_since_s is None:
            return None
        if self._stream_alive(t_s):
            st.pending_offboard_since_s = None
            st.arm_intention = Px4Mode.OFFBOARD
            self._enter(Px4Mode.OFFBOARD, t_s)
            return ACCEPTED
        if t_s - st.pending_offboard_since_s >= self.control.offboard_entry_wait_s:
            st.pending_offboard_since_s = None
            self._say(4, "Switching to Offboard is currently not available")
            return TEMPORARILY_REJECTED
        return None

    def takeoff(self, t_s: float) -> int:
        st = self.state
        if st.mode == Px4Mode.TAKEOFF:
            return ACCEPTED
        if not st.armed:
            self._say(4, "Takeoff denied: disarmed")
            return TEMPORARILY_REJECTED
        # In the air PX4 also accepts, and climbs (or descends) to the takeoff altitude.
        self._enter(Px4Mode.TAKEOFF, t_s)
        return ACCEPTED

    def land(self, t_s: float) -> int:
        if self.state.mode != Px4Mode.LAND:
            self._enter(Px4Mode.LAND, t_s)
        return ACCEPTED

    def reposition(
        self, t_s: float, p_ned_m: Vec3, yaw_deg: float | None, speed_m_s: float | None
    ) -> int:
        """DO_REPOSITION: fly to the point in HOLD and stay there (PX4's goto)."""
        st = self.state
        if not st.armed or st.landed:
            self._say(4, "Reposition denied: not flying")
            return TEMPORARILY_REJECTED
        est = self._last
        yaw = yaw_deg if yaw_deg is not None else (est.yaw_deg if est else 0.0)
        speed = speed_m_s if speed_m_s is not None and speed_m_s > 0 else self._cruise_m_s()
        st.mode = Px4Mode.HOLD
        st.target = _Target(np.asarray(p_ned_m, dtype=np.float64).copy(), yaw, speed)
        self._reset_trajectory()
        return ACCEPTED

    def on_setpoint(self, sp: OffboardSetpoint) -> None:
        self.state.setpoint = sp
        self.state.setpoint_times_s.append(sp.t_s)

    # -- control -----------------------------------------------------------------------------

    def _velocity_to(
        self,
        est: Estimate,
        target: _Target,
        vz_up: float,
        vz_down: float,
        kp_z: float | None = None,
    ) -> Vec3:
        err = target.p_ned_m - est.p_ned_m
        v = np.zeros(3)
        v[:2] = self.control.kp_xy_per_s * err[:2]
        h = math.hypot(float(v[0]), float(v[1]))
        if h > target.speed_xy_m_s:
            v[:2] *= target.speed_xy_m_s / h
        kz = self.control.kp_z_per_s if kp_z is None else kp_z
        v[2] = min(max(kz * float(err[2]), -vz_up), vz_down)
        return v

    def _auto_xy(self, v: Vec3, est: Estimate, target: _Target, dt_s: float) -> Vec3:
        """Horizontal part of an auto mode: the trajectory reference moves toward the target;
        the command is its velocity plus MPC_XY_P times the distance to it."""
        st, ctl = self.state, self.control
        if st.ref_xy_m is None:
            st.ref_xy_m = est.p_ned_m[:2].copy()
        # The planner's speed: MPC_XY_TRAJ_P times the reference's distance to go, capped at
        # the cruise speed; it accelerates within the jerk and acceleration limits and never
        # runs faster than that curve (it brakes onto it).
        to_go = target.p_ned_m[:2] - st.ref_xy_m
        dist = float(np.linalg.norm(to_go))
        speed = min(target.speed_xy_m_s, ctl.traj_p_per_s * dist)
        v_des = to_go / dist * speed if dist > 1e-9 else np.zeros(2)
        v_ref = self._smooth_xy(v_des, dt_s)
        n_ref = float(np.linalg.norm(v_ref))
        if n_ref > speed:
            v_ref *= speed / n_ref
            st.v_auto_m_s = v_ref.copy()
            st.a_auto_m_s2 = np.zeros(2)
        ref_to_go = target.p_ned_m[:2] - st.ref_xy_m
        step = v_ref * dt_s
        if float(np.dot(step, ref_to_go)) > float(np.dot(ref_to_go, ref_to_go)):
            st.ref_xy_m = target.p_ned_m[:2].copy()  # the reference stops at the target
        else:
            st.ref_xy_m = st.ref_xy_m + step
        out = np.asarray(v, dtype=np.float64).copy()
        out[:2] = v_ref + ctl.kp_xy_per_s * (st.ref_xy_m - est.p_ned_m[:2])
        h = math.hypot(float(out[0]), float(out[1]))
        cap = target.speed_xy_m_s + 1.0  # PX4 lets the correction exceed cruise a little
        if h > cap:
            out[:2] *= cap / h
        return out

    def _smooth_xy(self, v_des: Vec3, dt_s: float) -> Vec3:
        """PX4's jerk- and acceleration-limited trajectory toward a desired velocity (xy)."""
        st, p = self.state, self.params
        a_max, jerk = p.get("MPC_ACC_HOR"), p.get("MPC_JERK_AUTO")
        dv = np.asarray(v_des[:2], dtype=np.float64) - st.v_auto_m_s
        n = float(np.linalg.norm(dv))
        # The acceleration that would close the gap within the time it takes to ramp it down.
        a_want = dv / n * min(a_max, math.sqrt(2.0 * jerk * n)) if n > 1e-9 else np.zeros(2)
        da = a_want - st.a_auto_m_s2
        dn = float(np.linalg.norm(da))
        if dn > jerk * dt_s:
            da *= jerk * dt_s / dn
        st.a_auto_m_s2 = st.a_auto_m_s2 + da
        step = st.a_auto_m_s2 * dt_s
        if float(np.linalg.norm(step)) > n:
            step = dv
        st.v_auto_m_s = st.v_auto_m_s + step
        return np.asarray(st.v_auto_m_s, dtype=np.float64).copy()

    def _yaw_rate_to(self, est: Estimate, yaw_deg: float) -> float:
        rate = self.control.kp_yaw_per_s * wrap_deg(yaw_deg - est.yaw_deg)
        lim = self.control.max_auto_yaw_rate_deg_s
        return max(-lim, min(lim, rate))

    def _offboard_accel(self) -> Vec3 | None:
        """The setpoint's acceleration where it is given (ignore bits clear, finite), else None."""
        sp = self.state.setpoint
        if sp is None or sp.type_mask & IGNORE_ACC == IGNORE_ACC:
            return None
        a = np.asarray(sp.a_ned_m_s2, dtype=np.float64)
        return a if np.isfinite(a).any() else None

    def _offboard(self, est: Estimate) -> tuple[Vec3, float]:
        sp = self.state.setpoint
        if sp is None:
            return np.zeros(3), 0.0
        local_origin = self.local_origin_ned_m
        v = np.zeros(3)
        if not sp.type_mask & _IGNORE_VEL:
            v = sp.v_ned_m_s.copy()
            if sp.frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED):
                n, e = rotate_yaw((float(v[0]), float(v[1])), est.yaw_deg)
                v[0], v[1] = n, e
        accel = self._offboard_accel()
        if accel is not None and sp.type_mask & _IGNORE_VEL == _IGNORE_VEL:
            v = np.full(3, np.nan)  # acceleration only: no velocity loop on any axis
        if not sp.type_mask & _IGNORE_POS and np.isfinite(sp.p_ned_m).all():
            # Position setpoints are relative to the local origin (home), as PX4's local frame.
            tgt = _Target(local_origin + sp.p_ned_m, est.yaw_deg, self._cruise_m_s())
            v = np.where(np.isnan(v), 0.0, v) + self._velocity_to(est, tgt, 3.0, 1.5)
        if not sp.type_mask & _IGNORE_YAW and math.isfinite(sp.yaw_deg):  # NaN: no yaw setpoint
            rate = self._yaw_rate_to(est, sp.yaw_deg)
        elif not sp.type_mask & _IGNORE_YAW_RATE:
            rate = sp.yaw_rate_deg_s
        else:
            rate = 0.0
        return v, rate

    def update(
        self, t_s: float, dt_s: float, est: Estimate, battery_percent: float = 100.0
    ) -> DynamicsInput:
        """Run failsafes, land detection and the active mode; returns the dynamics command."""
        self._last = est
        st = self.state
        self._detect_landing(t_s, est)

        if st.armed and st.landed and not st.took_off:
            if t_s - st.t_armed_s > self.params.get("COM_DISARM_PRFLT") > 0:
                self._disarm("auto preflight disarming")
        if st.armed and st.landed and st.took_off:
            if t_s - st.t_landed_s > self.params.get("COM_DISARM_LAND") >= 0:
                self._disarm("landing")

        if st.mode == Px4Mode.OFFBOARD and st.armed:  # PX4's failsafes act only when armed
            last = st.setpoint_times_s[-1] if st.setpoint_times_s else -math.inf
            if t_s - last > self.params.get("COM_OF_LOSS_T"):
                self._offboard_lost(t_s)
        if st.armed:
            self.battery_failsafe.update(t_s, battery_percent, st.mode, not st.landed)
        else:
            self.battery_failsafe.reset()

        if not st.armed:
            return DynamicsInput(np.zeros(3), 0.0, thrust_on=False)

        v_sp, rate = self._mode_setpoint(t_s, est, dt_s)
        leaves_ground = st.mode in (Px4Mode.TAKEOFF, Px4Mode.OFFBOARD) and v_sp[2] < -0.3
        if st.landed and not leaves_ground:
            # PX4 leaves the ground only by a takeoff (or an offboard climb); Hold, Land or RTL
            # on the ground idle whatever the estimated altitude says. (An acceleration-only
            # setpoint does not take off here: none of our callers asks that of it.)
            return DynamicsInput(np.zeros(3), 0.0, thrust_on=True, idle=True)
        a_ff = self._offboard_accel() if st.mode == Px4Mode.OFFBOARD else None
        return DynamicsInput(v_sp, rate, thrust_on=True, a_ff_ned_m_s2=a_ff)

    def _mode_setpoint(self, t_s: float, est: Estimate, dt_s: float) -> tuple[Vec3, float]:
        st = self.state
        p = self.params
        if st.mode == Px4Mode.OFFBOARD:
            return self._offboard(est)
        if st.target is None:
            self._hold_here(est)
        assert st.target is not None
        tgt = st.target
        if st.mode == Px4Mode.TAKEOFF:
            v = self._velocity_to(
                est,
                tgt,
                p.get("MPC_TKO_SPEED"),
                p.get("MPC_Z_V_AUTO_DN"),
                self.control.takeoff_kp_z_per_s,
            )
            if st.t_takeoff_s is not None:
                v[2] = max(float(v[2]), -self._takeoff_climb_limit(t_s))
            if abs(float(tgt.p_ned_m[2] - est.p_ned_m[2])) < self.control.takeoff_reached_m:
                self._say(6, "Takeoff complete, holding")
                st.mode = Px4Mode.HOLD  # keep the takeoff point as the hold target
            return self._auto_xy(v, est, tgt, dt_s), self._yaw_rate_to(est, tgt.yaw_deg)
        if st.mode == Px4Mode.LAND:
            tgt.p_ned_m[2] = est.p_ned_m[2] + 5.0  # keep descending: the ground stops us
            v = self._velocity_to(est, tgt, 0.0, self._land_speed(est))
            return self._auto_xy(v, est, tgt, dt_s), self._yaw_rate_to(est, tgt.yaw_deg)
        if st.mode == Px4Mode.RTL:
            v, rate = self._rtl(est)
            assert st.target is not None
            return self._auto_xy(v, est, st.target, dt_s), rate
        v = self._velocity_to(est, tgt, p.get("MPC_Z_V_AUTO_UP"), p.get("MPC_Z_V_AUTO_DN"))
        return self._auto_xy(v, est, tgt, dt_s), self._yaw_rate_to(est, tgt.yaw_deg)

    def _land_speed(self, est: Estimate) -> float:
        """PX4's landing descent: MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, blending down to
        MPC_LAND_SPEED at MPC_LAND_ALT2, MPC_LAND_CRWL below MPC_LAND_ALT3 (height above home)."""
        p = self.params
        h = float(self.home_ned_m[2] - est.p_ned_m[2])
        alt1, alt2, alt3 = p.get("MPC_LAND_ALT1"), p.get("MPC_LAND_ALT2"), p.get("MPC_LAND_ALT3")
        fast, slow = p.get("MPC_Z_V_AUTO_DN"), p.get("MPC_LAND_SPEED")
        if h <= alt3:
            return p.get("MPC_LAND_CRWL")
        if h <= alt2:
            return slow
        if h >= alt1:
            return fast
        return slow + (fast - slow) * (h - alt2) / (alt1 - alt2)

    def _takeoff_climb_limit(self, t_s: float) -> float:
        """PX4's takeoff ramp: no climb during spool-up, then the climb-rate limit rises from
        'pressing down' (-g/MPC_Z_VEL_P_ACC) to MPC_TKO_SPEED over MPC_TKO_RAMP_T."""
        st, ctl = self.state, self.control
        assert st.t_takeoff_s is not None
        since = t_s - st.t_takeoff_s - ctl.spoolup_s
        speed = self.params.get("MPC_TKO_SPEED")
        if since < 0:
            return -1.0  # below zero: the idle check keeps it on the ground
        start = -9.80665 / 4.0
        frac = min(1.0, since / ctl.takeoff_ramp_s) if ctl.takeoff_ramp_s > 0 else 1.0
        if frac >= 1.0:
            st.t_takeoff_s = None
        return start + (speed - start) * frac

    def _rtl(self, est: Estimate) -> tuple[Vec3, float]:
        st = self.state
        p = self.params
        home = self.home_ned_m
        return_down = min(float(est.p_ned_m[2]), float(home[2]) - p.get("RTL_RETURN_ALT"))
        up, dn = p.get("MPC_Z_V_AUTO_UP"), p.get("MPC_Z_V_AUTO_DN")
        if st.target is None:
            self._hold_here(est)
        assert st.target is not None
        if st.landed:
            return np.zeros(3), 0.0
        if st.rtl_phase == RtlPhase.CLIMB:
            if st.target.p_ned_m[2] > return_down:
                st.target = _Target(
                    np.array([est.p_ned_m[0], est.p_ned_m[1], return_down]),
                    est.yaw_deg,
                    self._cruise_m_s(),
                )
            if abs(float(est.p_ned_m[2] - st.target.p_ned_m[2])) < 0.5:
                st.rtl_phase = RtlPhase.RETURN
                bearing = math.degrees(
                    math.atan2(home[1] - est.p_ned_m[1], home[0] - est.p_ned_m[0])
                )
                far = math.hypot(home[0] - est.p_ned_m[0], home[1] - est.p_ned_m[1]) > 2.0
                st.target = _Target(
                    np.array([home[0], home[1], st.target.p_ned_m[2]]),
                    bearing if far else est.yaw_deg,
                    self._cruise_m_s(),
                )
        elif st.rtl_phase == RtlPhase.RETURN:
            if math.hypot(*(st.target.p_ned_m[:2] - est.p_ned_m[:2])) < 1.0:
                st.rtl_phase = RtlPhase.DESCEND
        if st.rtl_phase == RtlPhase.DESCEND:
            speed = self._land_speed(est)
            st.target.p_ned_m[2] = est.p_ned_m[2] + 5.0
            return self._velocity_to(est, st.target, 0.0, speed), self._yaw_rate_to(
                est, st.target.yaw_deg
            )
        return self._velocity_to(est, st.target, up, dn), self._yaw_rate_to(est, st.target.yaw_deg)

    def _detect_landing(self, t_s: float, est: Estimate) -> None:
        st = self.state
        ctl = self.control
        if est.on_ground:
            if st.t_ground_contact_s is None:
                st.t_ground_contact_s = t_s
            if not st.landed and t_s - st.t_ground_contact_s >= ctl.land_detect_s:
                st.landed = True
                st.t_landed_s = t_s
                self._say(6, "Landing detected")
        else:
            st.t_ground_contact_s = None
            if st.landed and st.armed:
                st.landed = False
                st.took_off = True
        mode = st.mode
        if st.landed:
            st.landed_state = LandedState.ON_GROUND
        elif mode == Px4Mode.TAKEOFF:
            st.landed_state = LandedState.TAKEOFF
        elif mode == Px4Mode.LAND or (mode == Px4Mode.RTL and st.rtl_phase == RtlPhase.DESCEND):
            st.landed_state = LandedState.LANDING
        else:
            st.landed_state = LandedState.IN_AIR
