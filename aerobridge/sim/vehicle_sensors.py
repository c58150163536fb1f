"""Simulated sensors with their own error state: GPS position error and the battery.

Pure models: each has an explicit state object and a ``step`` taking the seeded generator or the
load; the vehicle owns the instances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerobridge.sim.dynamics import Vec3


@dataclass(frozen=True)
class GpsErrorParams:
    """Seeded, slowly varying, bounded error of the reported position.

    A leaky integral of a Gauss-Markov "error velocity": the position error is smooth (as after
    PX4's EKF) and wanders with a standard deviation of ``sigma_*_m`` over ``correlation_s``.
    """

    sigma_horizontal_m: float = 0.7  # per axis: about 1 m horizontally
    sigma_vertical_m: float = 0.5  # PX4 fuses the baro, so height wanders less
    correlation_s: float = 30.0
    velocity_correlation_s: float = 5.0
    bound_sigma: float = 3.0  # hard clip, so the walk stays bounded


class GpsError:
    """The error added to the true position before it is reported (never to the truth)."""

    def __init__(self, params: GpsErrorParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._sigma = np.array(
            [params.sigma_horizontal_m, params.sigma_horizontal_m, params.sigma_vertical_m]
        )
        t, tv = params.correlation_s, params.velocity_correlation_s
        # Stationary variance of the leaky integral: T^2 * sigma_v^2 * tv / (tv + T).
        self._sigma_v = self._sigma / (t * math.sqrt(tv / (tv + t)))
        # Start inside the stationary distribution, so a test sees a realistic offset at once.
        self.walk_ned_m: Vec3 = self._rng.standard_normal(3) * self._sigma
        self._walk_v_ned_m_s: Vec3 = self._rng.standard_normal(3) * self._sigma_v
        self.glitch_ned_m: Vec3 = np.zeros(3)
        self._clip()

    def _clip(self) -> None:
        bound = self._sigma * self.params.bound_sigma
        self.walk_ned_m = np.clip(self.walk_ned_m, -bound, bound)

    def step(self, dt_s: float) -> None:
        p = self.params
        a = math.exp(-dt_s / p.velocity_correlation_s)
        noise = self._rng.standard_normal(3)
        self._walk_v_ned_m_s = (
            self._walk_v_ned_m_s * a + self._sigma_v * math.sqrt(1.0 - a * a) * noise
        )
        self.walk_ned_m = (
            self.walk_ned_m + (self._walk_v_ned_m_s - self.walk_ned_m / p.correlation_s) * dt_s
        )
        self._clip()

    @property
    def error_ned_m(self) -> Vec3:
        return np.asarray(self.walk_ned_m + self.glitch_ned_m, dtype=np.float64)


@dataclass(frozen=True)
class BatteryParams:
    """A 6S pack; currents are for the paper's ~3 kg quad."""

    cells: int = 6
    capacity_mah: float = 10000.0
    idle_current_a: float = 0.4  # disarmed: companion + FC
    armed_ground_current_a: float = 3.0  # props at idle
    hover_current_a: float = 24.0
    per_m_s2_current_a: float = 2.0  # extra per m/s^2 of manoeuvre acceleration
    internal_resistance_ohm: float = 0.015


class Battery:
    """Coulomb counter with an open-circuit-voltage curve and an IR sag."""

    def __init__(self, params: BatteryParams, remaining_percent: float = 100.0) -> None:
        self.params = params
        self.consumed_mah = params.capacity_mah * (1.0 - remaining_percent / 100.0)
        self.current_a = params.idle_current_a
        self._drain: tuple[float, float] | None = None  # (down to %, extra %/s)

    def set_remaining_percent(self, percent: float) -> None:
        p = min(max(percent, 0.0), 100.0)
        self.consumed_mah = self.params.capacity_mah * (1.0 - p / 100.0)

    def drain_to(self, percent: float, rate_percent_s: float) -> None:
        self._drain = (min(max(percent, 0.0), 100.0), max(rate_percent_s, 0.0))

    def step(self, dt_s: float, armed: bool, in_air: bool, accel_m_s2: float) -> None:
        p = self.params
        if not armed:
            current = p.idle_current_a
        elif not in_air:
            current = p.armed_ground_current_a
        else:
            current = p.hover_current_a + p.per_m_s2_current_a * accel_m_s2
        self.current_a = current
        self.consumed_mah += current * dt_s / 3.6  # A*s -> mAh
        if self._drain is not None:
            floor, rate = self._drain
            if self.remaining_percent > floor:
                extra = p.capacity_mah * rate * dt_s / 100.0
                limit = p.capacity_mah * (1.0 - floor / 100.0)
                self.consumed_mah = min(self.consumed_mah + extra, max(limit, self.consumed_mah))

    @property
    def remaining_percent(self) -> float:
        return max(0.0, 100.0 * (1.0 - self.consumed_mah / self.params.capacity_mah))

    @property
    def cell_voltage_v(self) -> float:
        # Roughly a LiPo's open-circuit curve: 4.2 V full, a long plateau, a knee below 10 %.
        r = self.remaining_percent / 100.0
        ocv = 3.5 + 0.55 * r + 0.15 * (1.0 - math.exp(-r * 12.0))
        return ocv - self.current_a * self.params.internal_resistance_ohm

    @property
    def voltage_v(self) -> float:
        return self.cell_voltage_v * self.params.cells
