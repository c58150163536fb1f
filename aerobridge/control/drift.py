"""The drift the envelope cancels while vision is stale.

The drift is the relative motion our setpoints do not explain (vision's relative velocity minus
the last setpoint: the autopilot's velocity bias, the receiver's own wander). It is measured only
on a fresh track; when the board drops out the envelope still needs it, because on PX4 a zero
setpoint is not standing still (SIH's EKF carried the EBS down at 0.1 m/s while it believed it
climbed at 0.3: a 0.4 m/s bias, ``docs/safety.md``). The bias changes over seconds, so the value
smoothed over the last half second stands for the next two.
"""

from __future__ import annotations

import math

import numpy as np

from aerobridge.geometry import Vec3


class DriftHold:
    def __init__(self, tau_s: float = 0.5, max_age_s: float = 2.5) -> None:
        if not (tau_s > 0 and max_age_s > 0):
            raise ValueError("tau_s and max_age_s must be positive")
        self.tau_s = tau_s
        self.max_age_s = max_age_s
        self._value: np.ndarray | None = None
        self._t_s = -math.inf

    def reset(self) -> None:
        self._value, self._t_s = None, -math.inf

    def update(self, drift_ned_m_s: Vec3, t_s: float) -> None:
        """One fresh measurement (non-finite ones are ignored)."""
        d = np.asarray(drift_ned_m_s, dtype=np.float64)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not math.isfinite(t_s):
            return
        if self._value is None or t_s - self._t_s > self.max_age_s:
            self._value = d.copy()
        else:
            a = min(1.0, max(0.0, t_s - self._t_s) / self.tau_s)
            self._value = self._value + a * (d - self._value)
        self._t_s = t_s

    def held(self, t_s: float) -> Vec3 | None:
        """The smoothed drift, if measured within ``max_age_s`` of ``t_s``."""
        if self._value is None or not (0.0 <= t_s - self._t_s <= self.max_age_s):
            return None
        return self._value.copy()
