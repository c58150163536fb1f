"""Mission settings: handoff geometry, tolerances, timeouts (the missions issue owns this)."""

from __future__ import annotations

from pydantic import Field

from aerobridge.config.base import Section


class HandoffGeometryConfig(Section):
    vertical_separation_m: float = Field(0.5, gt=0, description="EBS above receiver at handoff")
    horizontal_separation_m: float = Field(
        0.5, gt=0, description="EBS across from receiver at handoff (45 deg, ~50 % rotor overlap)"
    )
    standoff_distance_m: float = Field(2.5, gt=0, description="V-H approach standoff")
    standoff_extra_altitude_m: float = Field(2.0, ge=0, description="Above handoff height")


class MissionConfig(Section):
    system_id: int = Field(1, ge=1, le=255, description="This drone's MAVLink system id")
    handoff: HandoffGeometryConfig = Field(default_factory=HandoffGeometryConfig)
    lock_tolerance_m: float = Field(0.02, gt=0)
    lock_yaw_tolerance_deg: float = Field(2.0, gt=0)
    lock_hold_s: float = Field(0.5, gt=0)
