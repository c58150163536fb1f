"""The downwash keep-out: a vertical column of a given radius centred on the receiver.

The EBS must never be above the receiver (its downwash destabilises it, the paper's section 3) and
has no business below it, so the column is unbounded in height. Only horizontal distance counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerobridge.geometry import Vec3


@dataclass(frozen=True)
class KeepOut:
    """The column over the receiver at ``centre_ned_m`` (only north/east are used)."""

    centre_ned_m: Vec3
    radius_m: float

    def horizontal_distance(self, p_ned_m: Vec3) -> float:
        return float(
            math.hypot(p_ned_m[0] - self.centre_ned_m[0], p_ned_m[1] - self.centre_ned_m[1])
        )

    def contains(self, p_ned_m: Vec3) -> bool:
        return self.horizontal_distance(p_ned_m) < self.radius_m

    def segment_distance(self, a_ned_m: Vec3, b_ned_m: Vec3) -> float:
        """Smallest horizontal distance from the column axis to the segment a-b."""
        c = np.asarray(self.centre_ned_m[:2], dtype=np.float64)
        a = np.asarray(a_ned_m[:2], dtype=np.float64) - c
        d = np.asarray(b_ned_m[:2], dtype=np.float64) - c - a
        dd = float(d @ d)
        s = 0.0 if dd < 1e-12 else min(1.0, max(0.0, -float(a @ d) / dd))
        return float(np.linalg.norm(a + s * d))

    def segment_clear(self, a_ned_m: Vec3, b_ned_m: Vec3) -> bool:
        return self.segment_distance(a_ned_m, b_ned_m) >= self.radius_m

    def azimuth_deg(self, p_ned_m: Vec3) -> float:
        """Bearing of ``p`` seen from the column axis (0 = north, clockwise)."""
        return math.degrees(
            math.atan2(p_ned_m[1] - self.centre_ned_m[1], p_ned_m[0] - self.centre_ned_m[0])
        )
