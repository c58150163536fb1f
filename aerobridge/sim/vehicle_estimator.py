"""The estimator's errors: what PX4's EKF2 gets wrong about velocity, attitude and heading. Pure.

PX4's controllers and telemetry use EKF2's estimate, not the truth. Measured on PX4 v1.16 SITL
(SIH, GPS + baro + mag, no vision) against SIH's ground truth (``scripts/bench_vehicle.py``;
figures and sources in docs/simulated-vehicle.md): in a hover the EKF's horizontal velocity is
off by 0.3-0.5 m/s for seconds at a time while the estimate itself stays smooth (the *vehicle*
wanders, the EKF does not see it); roll and pitch are off by 1-1.5 degrees, the heading by
several degrees (nearly constant over a flight); vertical speed is over-read by about a quarter.

The missed velocity ``u`` (truth minus estimate) obeys u' = push - drag*u (the airframe's drag),
and the estimate is truth - u: the estimate follows the autopilot's own loop smoothly, the truth
wanders, as in SIH. Its push has two parts. A small one is physical: the autopilot levels the
vehicle to its *estimated* attitude, so the true thrust leans by ``thrust_tilt`` and pushes the
vehicle by g*tan(tilt), which the EKF does not see; it acts on the truth (``push_ned_m_s2``) in
every mode. The larger one is the estimator's own drift (``estimate_drift``): it moves the
estimate, not the vehicle, so it moves the truth only through a velocity loop that flies the
estimate. PX4 says which is which: holding a point on 50 ms-late true feedback with
acceleration setpoints (no velocity loop) it stayed within 1.7-2.2 cm mean, against 4.4-5.5 cm
with velocity setpoints (``scripts/bench_actuation.py``, 3 rounds, 2026-12-25); when all of the
push was the reported 1.4 deg tilt, the simulated vehicle gave 3.1-3.6 and 2.6-3.2 cm, the wrong
way round. A vertical thrust error pushes vertically; a scale error over-reads vertical speed.
Position error is the GNSS model's (``vehicle_sensors.GpsError``).

Each random process is first-order Gauss-Markov (seeded), started inside its stationary
distribution; the heading also has a per-flight offset. ``ideal`` parameters give zero errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerobridge.sim.dynamics import GRAVITY_M_S2, Vec3


@dataclass(frozen=True)
class EstimatorErrorParams:
    tilt_sigma_deg: float = 1.4  # roll and pitch estimate error (what telemetry reports)
    tilt_correlation_s: float = 3.0
    # The part of it that tilts the true thrust, and the estimator's own drift: together the
    # 1.4 deg push of before (0.24 m/s^2), so a velocity loop wanders as much as it did.
    thrust_tilt_sigma_deg: float = 0.5
    estimate_drift_sigma_m_s2: float = 0.28  # per horizontal axis
    vertical_push_sigma_m_s2: float = 0.2  # thrust error the EKF's vertical speed misses
    vertical_push_correlation_s: float = 1.5
    # EKF2 on SIH over-reads vertical speed by about a quarter (its climbs, descents and
    # landings are that much slower than it believes), and the reported vertical speed lags
    # (a 0.5 m/s climb step shows in the truth within 0.3 s, in the telemetry within 0.9 s).
    vertical_speed_scale_error: float = 0.25
    vertical_speed_lag_s: float = 0.4
    # The EKF's position follows its own velocity and is pulled back to GNSS with this time
    # constant: the pushed vehicle drifts until the position estimate notices (SIH: position
    # estimate 0.25 m RMS from the truth, the hover wandering with a period of about 8 s).
    position_correction_s: float = 1.0
    heading_offset_sigma_deg: float = 12.0  # per flight
    heading_sigma_deg: float = 2.0  # slow wander on top
    heading_correlation_s: float = 30.0

    @staticmethod
    def ideal() -> EstimatorErrorParams:
        return EstimatorErrorParams(
            tilt_sigma_deg=0.0,
            thrust_tilt_sigma_deg=0.0,
            estimate_drift_sigma_m_s2=0.0,
            vertical_push_sigma_m_s2=0.0,
            vertical_speed_scale_error=0.0,
            vertical_speed_lag_s=0.0,
            heading_offset_sigma_deg=0.0,
            heading_sigma_deg=0.0,
        )


def _gm(x: np.ndarray, sigma: float, tau_s: float, dt_s: float, noise: np.ndarray) -> np.ndarray:
    a = math.exp(-dt_s / tau_s)
    return np.asarray(x * a + sigma * math.sqrt(1.0 - a * a) * noise, dtype=np.float64)


class EstimatorError:
    """The estimate minus the truth, and the push the estimate misses; advanced with ``step``.

    ``drag_per_s`` is the airframe's linear drag (the missed velocity decays with it).
    """

    def __init__(
        self, params: EstimatorErrorParams, rng: np.random.Generator, drag_per_s: float = 1.0
    ) -> None:
        self.params = params
        self._rng = rng
        self._drag = drag_per_s
        p = params
        self.tilt_deg: np.ndarray = rng.standard_normal(2) * p.tilt_sigma_deg  # roll, pitch
        # Spawned: the processes above draw what they drew before this split.
        self._rng_push = rng.spawn(1)[0]
        self.thrust_tilt_deg: np.ndarray = (
            self._rng_push.standard_normal(2) * p.thrust_tilt_sigma_deg
        )
        self._drift_push: np.ndarray = (
            self._rng_push.standard_normal(2) * p.estimate_drift_sigma_m_s2
        )  # forward, right
        self._push_z = float(rng.standard_normal()) * p.vertical_push_sigma_m_s2
        self.heading_offset_deg = float(rng.standard_normal()) * p.heading_offset_sigma_deg
        self._heading_walk_deg = float(rng.standard_normal()) * p.heading_sigma_deg
        self.missed_velocity_ned_m_s: Vec3 = np.zeros(3)  # truth minus estimate
        self.missed_position_ned_m: Vec3 = np.zeros(3)  # truth minus estimate (beside GNSS)
        self.push_ned_m_s2: Vec3 = np.zeros(3)
        self._vz_seen_m_s = 0.0  # the EKF's (scaled) view of the vertical speed
        self._vz_reported_m_s = 0.0  # the same in telemetry (lagged)

    @property
    def roll_deg(self) -> float:
        return float(self.tilt_deg[0])

    @property
    def pitch_deg(self) -> float:
        return float(self.tilt_deg[1])

    @property
    def heading_deg(self) -> float:
        return self.heading_offset_deg + self._heading_walk_deg

    def velocity_error(self, v_true_ned_m_s: Vec3) -> Vec3:
        """Estimated minus true velocity (what the autopilot flies on) at ``v_true_ned_m_s``."""
        u = self.missed_velocity_ned_m_s
        err = -u.copy()
        # Vertically the EKF also over-reads what it does see.
        err[2] += self.params.vertical_speed_scale_error * (float(v_true_ned_m_s[2]) - float(u[2]))
        return np.asarray(err, dtype=np.float64)

    def reported_velocity_error(self, v_true_ned_m_s: Vec3) -> Vec3:
        """As ``velocity_error``, for the velocity telemetry reports (vertical lagged)."""
        err = self.velocity_error(v_true_ned_m_s)
        if self.params.vertical_speed_lag_s > 0:
            err[2] = self._vz_reported_m_s - float(v_true_ned_m_s[2])
        return err

    @property
    def position_error_ned_m(self) -> Vec3:
        """Estimated minus true position, beside the GNSS error."""
        return np.asarray(-self.missed_position_ned_m, dtype=np.float64)

    def step(
        self, dt_s: float, in_air: bool, yaw_deg: float = 0.0, v_true_ned_m_s: Vec3 | None = None
    ) -> None:
        """Advance by ``dt_s``; ``push_ned_m_s2`` is then the acceleration to apply to the truth
        (zero on the ground, where the missed velocity is zero too)."""
        p, rng = self.params, self._rng
        vz = (
            0.0
            if v_true_ned_m_s is None
            else float(v_true_ned_m_s[2]) - float(self.missed_velocity_ned_m_s[2])
        )
        self._vz_seen_m_s = (1.0 + p.vertical_speed_scale_error) * vz
        if p.vertical_speed_lag_s > 0:  # telemetry only
            w = min(1.0, dt_s / p.vertical_speed_lag_s)
            self._vz_reported_m_s += (self._vz_seen_m_s - self._vz_reported_m_s) * w
        else:
            self._vz_reported_m_s = self._vz_seen_m_s
        self.tilt_deg = _gm(
            self.tilt_deg, p.tilt_sigma_deg, p.tilt_correlation_s, dt_s, rng.standard_normal(2)
        )
        self.thrust_tilt_deg = _gm(
            self.thrust_tilt_deg,
            p.thrust_tilt_sigma_deg,
            p.tilt_correlation_s,
            dt_s,
            self._rng_push.standard_normal(2),
        )
        self._drift_push = _gm(
            self._drift_push,
            p.estimate_drift_sigma_m_s2,
            p.tilt_correlation_s,
            dt_s,
            self._rng_push.standard_normal(2),
        )
        self._push_z = float(
            _gm(
                np.array([self._push_z]),
                p.vertical_push_sigma_m_s2,
                p.vertical_push_correlation_s,
                dt_s,
                rng.standard_normal(1),
            )[0]
        )
        self._heading_walk_deg = float(
            _gm(
                np.array([self._heading_walk_deg]),
                p.heading_sigma_deg,
                p.heading_correlation_s,
                dt_s,
                rng.standard_normal(1),
            )[0]
        )
        if not in_air:
            self.push_ned_m_s2 = np.zeros(3)
            self.missed_velocity_ned_m_s = np.zeros(3)
            self.missed_position_ned_m = self.missed_position_ned_m * math.exp(-dt_s / 1.0)
            return
        # Levelled to the estimate: the true thrust leans by the error (pitch error -> along
        # the heading, roll error -> across it).
        roll_t, pitch_t = (math.radians(float(x)) for x in self.thrust_tilt_deg)
        fwd = -GRAVITY_M_S2 * math.tan(pitch_t)
        right = GRAVITY_M_S2 * math.tan(roll_t)
        c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        self.push_ned_m_s2 = np.array([c * fwd - s * right, s * fwd + c * right, self._push_z])
        df, dr = (float(x) for x in self._drift_push)
        drift = np.array([c * df - s * dr, s * df + c * dr, 0.0])
        u = self.missed_velocity_ned_m_s
        self.missed_velocity_ned_m_s = u + (self.push_ned_m_s2 + drift - self._drag * u) * dt_s
        m = self.missed_position_ned_m
        self.missed_position_ned_m = m + (u - m / p.position_correction_s) * dt_s
