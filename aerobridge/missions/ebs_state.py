"""The EBS's own vehicle as the mission sees it.

Position in local NED (origin = home), the pose history that latency compensation looks up,
dead reckoning near the receiver, and the autopilot's state: armed, in the air, flight mode, with
the checks the runner's monitor makes in every phase (a disarm, a landing, a mode nobody asked
for). PX4 reports a mode change with its next heartbeat (1 Hz at least), so a mode outside a
phase's expected set counts only after ``MODE_GRACE_S`` from our own last mode command.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from aerobridge.clock import Clock
from aerobridge.config import AppConfig
from aerobridge.control.estimator import PoseHistory
from aerobridge.control.relative import OwnPose
from aerobridge.flight.api import Vehicle
from aerobridge.flight.types import FlightMode
from aerobridge.geometry import GeoPoint, Vec3, geodetic_from_ned, ned_from_geodetic

MODE_GRACE_S = 2.5  # a commanded mode shows in telemetry within a heartbeat or two
OFFBOARD_ENGAGE_S = 2.0  # PX4 reports the new mode with its next heartbeat (1 Hz minimum)


class OwnState:
    def __init__(self, cfg: AppConfig, vehicle: Vehicle, clock: Clock, log: Any) -> None:
        self.cfg = cfg
        self.vehicle = vehicle
        self.clock = clock
        self.log = log
        self.origin: GeoPoint | None = None
        self.history = PoseHistory(cfg.mission.filter.history_s)
        self.dead_reckoning = False
        self._dr_p: Vec3 | None = None
        self._dr_t = -math.inf
        self._dr_v: Vec3 = np.zeros(3)
        self._dr_shift: Vec3 = np.zeros(3)
        self._offboard_since = -math.inf
        self._offboard_seen = False
        self._t_mode_command = -math.inf

    # --- frames -------------------------------------------------------------------------------

    def ned(self, point: GeoPoint) -> Vec3:
        assert self.origin is not None
        return ned_from_geodetic(point, self.origin)

    def geo(self, p_ned_m: Vec3) -> GeoPoint:
        assert self.origin is not None
        return geodetic_from_ned(p_ned_m, self.origin)

    def home_ned(self) -> Vec3 | None:
        home = self.vehicle.home()
        if home is None or self.origin is None:
            return None
        h = home.value
        return self.ned(GeoPoint(h.lat_deg, h.lon_deg, h.alt_amsl_m))

    # --- pose ---------------------------------------------------------------------------------

    def gps_pose(self) -> OwnPose | None:
        """The autopilot's estimate as reported (GPS-based), in local NED."""
        pos, vel, att = (
            self.vehicle.position(),
            self.vehicle.velocity_ned(),
            self.vehicle.attitude(),
        )
        if pos is None or vel is None or att is None or self.origin is None:
            return None
        p = pos.value
        return OwnPose(
            pos.t_rx_s,
            self.ned(GeoPoint(p.lat_deg, p.lon_deg, p.alt_amsl_m)),
            np.array([vel.value.north_m_s, vel.value.east_m_s, vel.value.down_m_s]),
            att.value.roll_deg,
            att.value.pitch_deg,
            att.value.yaw_deg,
        )

    def pose(self) -> OwnPose | None:
        """The pose the mission flies on: GPS, or dead-reckoned near the receiver."""
        return self.history.latest()

    def pose_now(self) -> OwnPose | None:
        """Predicted to now (telemetry is up to a stream period old)."""
        return self.history.at(self.clock.now()) or self.history.latest()

    def start_dead_reckoning(self) -> None:
        """From now on the own position is integrated from the velocity telemetry, anchored to
        the GPS position at this moment. The GPS estimate wanders by centimetres per second
        (PX4's EKF following the GPS error); dead reckoning does not, and as vision and control
        use the same frame, its slow drift cancels out."""
        self._dr_p = None
        self.dead_reckoning = True

    def stop_dead_reckoning(self) -> None:
        """Back to GPS at once: the history is the GPS frame's from this tick (a dead-reckoned
        pose left in it would be metres off the points now given in the GPS frame)."""
        self.dead_reckoning = False
        self.history = PoseHistory(self.cfg.mission.filter.history_s)
        self._dr_p = None
        self.update()

    def to_gps_frame(self, p_ned_m: Vec3) -> Vec3:
        """A point of the frame the mission flies on now (dead-reckoned or GPS) in the GPS
        frame. The two part at the velocity estimate's bias: on PX4 SIH, metres after a minute
        of vision phases; a point kept across the switch back to GPS lands where it was meant
        only converted."""
        return np.asarray(p_ned_m, dtype=np.float64) + self._dr_shift

    @property
    def frame_shift_ned_m(self) -> Vec3:
        """The GPS frame minus the frame the mission flies on now (zero out of dead reckoning)."""
        return self._dr_shift.copy()

    def update(self) -> None:
        """Once per control tick: the newest telemetry into the history."""
        gps = self.gps_pose()
        if gps is None:
            return
        if self._dr_p is None or not self.dead_reckoning:
            self._dr_p = gps.p_ned_m.copy()
        elif gps.t_s > self._dr_t:
            self._dr_p = self._dr_p + 0.5 * (self._dr_v + gps.v_ned_m_s) * (gps.t_s - self._dr_t)
        self._dr_t, self._dr_v = gps.t_s, gps.v_ned_m_s
        self._dr_shift = gps.p_ned_m - self._dr_p
        self.history.add(
            OwnPose(
                gps.t_s,
                self._dr_p.copy(),
                gps.v_ned_m_s,
                gps.roll_deg,
                gps.pitch_deg,
                gps.yaw_deg,
            )
        )

    # --- autopilot state ----------------------------------------------------------------------

    def telemetry_fresh(self) -> bool:
        pos = self.vehicle.position()
        return (
            pos is not None and self.clock.now() - pos.t_rx_s <= self.cfg.flight.telemetry_stale_s
        )

    def in_air(self) -> bool:
        s = self.vehicle.in_air()
        return bool(s is not None and s.value)

    def armed(self) -> bool:
        s = self.vehicle.armed()
        return bool(s is not None and s.value)

    def mode(self) -> FlightMode:
        s = self.vehicle.flight_mode()
        return FlightMode.UNKNOWN if s is None else s.value

    def battery_percent(self) -> float:
        b = self.vehicle.battery()
        return 0.0 if b is None else b.value.remaining_percent

    def gps_accuracy(self) -> tuple[float, float]:
        """Our GPS accuracy (horizontal, vertical; 1 sigma): the configured figure until the
        flight layer reports the autopilot's."""
        s = self.cfg.mission.search
        return s.gps_h_acc_default_m, s.gps_v_acc_default_m

    def note_mode_command(self) -> None:
        """We just asked for a mode (goto, hold, offboard, RTL): expect a lag in telemetry."""
        self._t_mode_command = self.clock.now()

    def note_offboard_started(self) -> None:
        self._offboard_since = self.clock.now()
        self._offboard_seen = False
        self.note_mode_command()

    def offboard_lost(self) -> str | None:
        """Why we no longer fly offboard, or None. The mode telemetry lags the switch by up to a
        heartbeat, so OFFBOARD must first be seen (within a grace time) before its absence
        means the autopilot took over."""
        mode = self.mode()
        if mode is FlightMode.OFFBOARD:
            self._offboard_seen = True
            return None
        if self._offboard_seen:
            return f"offboard deactivated: mode {mode.value}"
        if self.clock.now() - self._offboard_since > OFFBOARD_ENGAGE_S:
            return f"offboard deactivated: never engaged (mode {mode.value})"
        return None

    def airborne_fault(self) -> str | None:
        """In a phase that flies: why the vehicle is not flying (disarmed, landed), or None."""
        if not self.armed():
            return "vehicle disarmed"
        if not self.in_air():
            return "vehicle landed"
        return None

    def mode_fault(self, expected: frozenset[FlightMode]) -> str | None:
        """A flight mode outside ``expected`` that nobody here asked for (a failsafe, a pilot
        taking over), or None."""
        mode = self.mode()
        if mode in expected or self.clock.now() - self._t_mode_command < MODE_GRACE_S:
            return None
        return f"unexpected flight mode {mode.value}"
