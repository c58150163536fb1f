"""The hold's own velocity loop: a velocity setpoint turned into an acceleration setpoint.

PX4 flies a velocity setpoint by closing its loop on EKF2's velocity, which on SIH is 0.37 m/s
RMS off the truth for seconds at a time; the vehicle flies that error. An acceleration setpoint
(``flight.types.AccelerationNed``) leaves that loop out, and held a point 2.7 times tighter on
PX4 SITL (``scripts/bench_actuation.py``, docs/control.md "The actuation path").

So while the EBS holds the handoff pose on fresh vision, the lock law and the safety envelope
still shape a *velocity* (caps, keep-out, floor: ``control.safety``), and this PI loop turns it
into an acceleration: ``a = kv * (v_sp - v) + ki * integral(v_sp - v)``. ``v`` is the EBS's own
velocity estimate in the dead-reckoned frame, the same frame the setpoint's receiver
feed-forward lives in: the EKF's velocity bias is in both and cancels, so the loop closes on the
velocity relative to the receiver that vision measures. The integral takes what PX4 no longer
compensates in this mode: drag in wind, thrust and hover-thrust errors. It is frozen while the
output saturates (no wind-up) and clipped on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerobridge.control.lock import saturate_ned
from aerobridge.geometry import Vec3


@dataclass(frozen=True)
class AccelLoopGains:
    kv_1_s: float = 4.0  # acceleration per m/s of velocity error, horizontally
    ki_1_s2: float = 4.0  # its integral
    kv_vertical_1_s: float = 3.0  # the same, vertically
    ki_vertical_1_s2: float = 3.0
    max_horizontal_m_s2: float = 4.0  # the output, at most (a vector, direction kept)
    max_vertical_m_s2: float = 2.0
    max_integral_m_s2: float = 3.0  # the integral's part, at most per axis


def _saturate(a: np.ndarray, gains: AccelLoopGains) -> np.ndarray:
    return saturate_ned(a, gains.max_horizontal_m_s2, gains.max_vertical_m_s2)


class AccelLoop:
    def __init__(self) -> None:
        self.integral_m_s2: Vec3 = np.zeros(3)

    def reset(self) -> None:
        self.integral_m_s2 = np.zeros(3)

    def update(
        self, v_setpoint_ned_m_s: Vec3, v_ned_m_s: Vec3, dt_s: float, gains: AccelLoopGains
    ) -> Vec3:
        """The acceleration (NED, gravity excluded) for one step; a non-finite input gives zero
        acceleration and leaves the integral as it was."""
        err = np.asarray(v_setpoint_ned_m_s, dtype=np.float64) - np.asarray(
            v_ned_m_s, dtype=np.float64
        )
        if err.shape != (3,) or not np.all(np.isfinite(err)) or not math.isfinite(dt_s):
            return np.zeros(3)
        kv = np.array([gains.kv_1_s, gains.kv_1_s, gains.kv_vertical_1_s])
        ki = np.array([gains.ki_1_s2, gains.ki_1_s2, gains.ki_vertical_1_s2])
        a = _saturate(kv * err + self.integral_m_s2, gains)
        if dt_s > 0:
            step = ki * err * dt_s
            # Conditional integration: not in a direction the output is already pinned in.
            pinned = np.abs(kv * err + self.integral_m_s2 - a) > 1e-9
            step[pinned & (np.sign(step) == np.sign(a))] = 0.0
            lim = gains.max_integral_m_s2
            self.integral_m_s2 = np.clip(self.integral_m_s2 + step, -lim, lim)
            a = _saturate(kv * err + self.integral_m_s2, gains)
        return a
